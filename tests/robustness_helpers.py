"""Shared set-up of the robustness and UX tests (tests/test_robustness_*.py, tests/test_cli_ux.py).

:func:`pristine_build` runs the real pipeline (``tbmpc_cli.stages.pipeline.run_pipeline``
on the bundled ``data/`` logs and ``pipelines/ardrone2.yaml``) once per test
process into a temporary folder; tests copy what they need from it before they
damage anything. The other helpers invoke the CLI in-process and check the
contract of docs/design.md §2 for a failed command: the exit code, exactly one
``error:`` line on stderr naming the file/key, no traceback, the artifact at
``--out`` byte-identical, no ``.NAME.*.tmp`` left behind. :func:`resign` edits a JSON
artifact and recomputes its checksum, as anyone can (docs/design.md §2): what the
loaders' re-verification must then catch.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

import yaml
from typer.testing import CliRunner, Result

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.pipeline import run_pipeline

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "pipelines" / "ardrone2.yaml"
LOGS = sorted((ROOT / "data").glob("*.mcap"))

#: every JSON/NPZ artifact a full run writes, by file name
ARTIFACTS = ("dataset.npz", "dataset.json", "model.json", "sweep.json", "disturbance.json",
             "sets.json", "controller.json", "replay.json")

_runner = CliRunner()


@functools.lru_cache(maxsize=None)
def pristine_build() -> Path:
    """A complete build folder made by the real stages (once per process, ~12 s); never modify it."""
    root = Path(tempfile.mkdtemp(prefix="tbmpc-robust-"))
    atexit.register(shutil.rmtree, root, True)
    cfg = load_config(write_config(root / "pipeline.yaml", build_config_doc()))
    build = root / "build"
    run_pipeline(cfg, build, say=lambda _: None, warn=lambda _: None)
    return build


def build_config_doc() -> dict[str, Any]:
    """The config :func:`pristine_build` ran: the paper's, with the bundled logs by absolute path, a
    20 s validation flight and no C code (a `tbmpc run` with it skips every stage of that build)."""
    doc = config_doc()
    doc["run"] = {"logs": [str(p) for p in LOGS], "c_code": False, "validation": {"duration": 20.0}}
    return doc


def invoke(*args: Any) -> Result:
    """Run ``tbmpc ARGS`` in-process (stdout and stderr kept apart)."""
    return _runner.invoke(app, [str(a) for a in args])


def config_doc() -> dict[str, Any]:
    """The paper's config as a fresh, mutable mapping."""
    return yaml.safe_load(CONFIG.read_text())


def write_config(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def digest_tree(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` by relative path (hidden files included)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def temp_leftovers(folder: Path) -> list[Path]:
    """Temporary files or folders of :func:`tbmpc_cli.core.artifacts.atomic_path` (``.NAME.*.tmp``, ``.NAME.old``)."""
    return [p for p in folder.rglob(".*") if p.name.endswith(".tmp") or p.name.endswith(".old")]


def assert_user_error(r: Result, *needles: str, code: int = 2) -> str:
    """The failed command's contract: exit ``code``, nothing on stdout, exactly one stderr line
    ``error: ...`` containing every needle, no traceback. Returns the line."""
    err = r.stderr
    detail = f"exit {r.exit_code}\nstdout: {r.stdout!r}\nstderr: {err!r}\nexception: {r.exception!r}"
    assert r.exit_code == code, detail
    assert "Traceback" not in err and "Traceback" not in r.stdout, detail
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, detail
    assert not [ln for ln in err.splitlines() if ln.startswith(("internal error", "  File "))], detail
    line = errors[0]
    for n in needles:
        assert n in line, f"{n!r} not in {line!r}"
    return line


def assert_untouched(out: Path, before: bytes) -> None:
    """``out`` still holds exactly ``before`` and no temporary file is left beside it."""
    assert out.read_bytes() == before, f"{out} was changed by a failed command"
    assert not temp_leftovers(out.parent), temp_leftovers(out.parent)


def canonical_checksum(doc: dict[str, Any]) -> str:
    """The checksum rule of docs/design.md §2, derived independently: sha256 of the sorted, compact JSON
    of the document without its ``checksum``."""
    body = {k: v for k, v in doc.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()).hexdigest()


def resign(src: Path, edit: Callable[[dict[str, Any]], Any], out: Path | None = None) -> Path:
    """The JSON artifact ``src`` with ``edit`` applied to its document (in place) and its checksum
    recomputed, written to ``out`` (default: over ``src``); returns the path written."""
    doc = json.loads(Path(src).read_text())
    edit(doc)
    doc["checksum"] = canonical_checksum(doc)
    target = Path(out) if out is not None else Path(src)
    target.write_text(json.dumps(doc, indent=1))
    return target
