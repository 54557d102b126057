"""The package's layers (docs/design.md §1): cli → stages → domain → core, read from the source.

* no import runs back up the layers, and the domain packages import each other without a cycle;
* no module outside ``cli/`` and ``stages/`` names a command-line flag (in any string, docstrings
  included) or a ``tbmpc <command>`` in a message, prints, or imports a terminal library.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "tbmpc_cli"
LAYERS = {"cli": 3, "stages": 2, "core": 0}
DOMAIN = ("logs", "ident", "sets", "controller", "replay", "sim", "report", "plants")
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]+")
COMMAND = re.compile(r"\btbmpc (ingest|identify|sweep-alpha-beta|hull|sets|export|simulate|fly|replay|report|run|inspect)\b")


def modules() -> dict[str, ast.Module]:
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = ast.parse(p.read_text(encoding="utf-8"))
    return out


def layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "__main__":
        return 4  # the package's lazy re-exports and the entry point sit above everything
    return LAYERS.get(parts[1], 1 if parts[1] in DOMAIN else -1)


def imports(tree: ast.Module) -> list[str]:
    found = []
    for n in ast.walk(tree):  # module level and function level (lazy imports count too)
        if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("tbmpc_cli"):
            if n.module == "tbmpc_cli":
                found += [f"tbmpc_cli.{a.name}" for a in n.names if a.name != "__version__"]
            else:
                found.append(n.module)
        elif isinstance(n, ast.Import):
            found += [a.name for a in n.names if a.name.startswith("tbmpc_cli")]
    return found


def test_every_module_belongs_to_a_layer() -> None:
    assert [m for m in modules() if layer(m) < 0] == []


def test_no_import_runs_up_the_layers() -> None:
    up = [f"{m} imports {t}" for m, tree in modules().items() for t in imports(tree) if layer(t) > layer(m)]
    assert up == []


def test_the_domain_packages_import_each_other_without_a_cycle() -> None:
    edges: dict[str, set[str]] = {d: set() for d in DOMAIN}
    for m, tree in modules().items():
        if layer(m) == 1:
            src = m.split(".")[1]
            edges[src] |= {t.split(".")[1] for t in imports(tree) if layer(t) == 1 and t.split(".")[1] != src}
    done: set[str] = set()

    def visit(node: str, path: tuple[str, ...]) -> None:
        assert node not in path, f"import cycle {' → '.join((*path, node))}"
        if node not in done:
            for nxt in edges[node]:
                visit(nxt, (*path, node))
            done.add(node)

    for d in DOMAIN:
        visit(d, ())
    assert edges["sets"] <= {"sets"} and "ident" not in edges["sets"]  # the set engine needs no identification


def _strings(tree: ast.Module) -> list[tuple[int, str, bool]]:
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [(n.lineno, n.value, id(n) in docs) for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]


@pytest.mark.parametrize("check", ["flags", "commands", "output"])
def test_only_cli_and_stages_speak_to_the_user(check: str) -> None:
    found = []
    for m, tree in modules().items():
        if layer(m) not in (0, 1):
            continue
        for line, s, doc in _strings(tree):
            if check == "flags" and FLAG.search(s):
                found.append(f"{m}:{line}: {FLAG.search(s).group(0)}")
            if check == "commands" and not doc and COMMAND.search(s):
                found.append(f"{m}:{line}: {COMMAND.search(s).group(0)!r}")
        if check == "output":
            for n in ast.walk(tree):
                if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print":
                    found.append(f"{m}:{n.lineno}: print()")
                if isinstance(n, ast.Attribute) and n.attr in ("stdout", "stderr") and getattr(n.value, "id", "") == "sys":
                    found.append(f"{m}:{n.lineno}: sys.{n.attr}")
                if isinstance(n, (ast.Import, ast.ImportFrom)):
                    names = [a.name for a in n.names] + [getattr(n, "module", None) or ""]
                    found += [f"{m}:{n.lineno}: imports {x}" for x in names if x.split(".")[0] in ("rich", "typer", "click")]
    assert found == []


def test_the_checks_see_a_violation() -> None:
    """The checks above are not vacuous: they find the flags, the prints and the upward import in a
    module written to break every rule."""
    tree = ast.parse('"""Use --recover."""\nimport sys\nfrom tbmpc_cli.stages.export import load_controller\n'
                     'def f():\n    print("x"); sys.stderr.write("tbmpc sets failed")\n    raise ValueError("tbmpc hull first")\n')
    assert [t for t in imports(tree) if layer(t) > layer("tbmpc_cli.sets.fake")] == ["tbmpc_cli.stages.export"]
    strings = _strings(tree)
    assert any(FLAG.search(s) and doc for _, s, doc in strings)
    assert [s for _, s, doc in strings if not doc and COMMAND.search(s)] == ["tbmpc sets failed", "tbmpc hull first"]
