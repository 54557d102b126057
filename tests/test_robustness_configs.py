"""A corpus of bad pipeline configs against every command that takes one (docs/design.md §2).

Every command that reads ``--config`` (and ``tbmpc run CONFIG``) is given an
unknown key (top level and nested), a wrong type, a negative τ, a YAML syntax
error, a YAML alias bomb ("billion laughs"), an empty file, a binary file, a
missing file and a directory, a key given twice (top level and nested), a
horizon, τ, sweep grid or direction count beyond the limits of
:func:`tbmpc_cli.core.config.check_limits`, YAML nested 50 000 levels deep, a
5000-digit and a 400-digit integer and a ``name`` that leaves ``build/``; the
commands that use ``controller.K`` also get the non-Schur K = [0.5, 0.4, 1.0]. Each must exit 2 with exactly one
``error:`` line naming the file or the key, without a traceback, leaving the
artifact already at ``--out`` (for ``run``: the whole build folder)
byte-identical and no temporary file behind. The valid inputs come from the
real stages (:func:`robustness_helpers.pristine_build`).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Callable

import pytest

from robustness_helpers import (
    LOGS,
    assert_untouched,
    assert_user_error,
    build_config_doc,
    config_doc,
    digest_tree,
    invoke,
    pristine_build,
    temp_leftovers,
    write_config,
)

# --------------------------------------------------------------------------- the corpus

ALIAS_BOMB = "\n".join(
    ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    + [f"{n}: &{n} [{', '.join([f'*{p}'] * 9)}]" for p, n in zip("abcdefgh", "bcdefghi")]
) + "\n"  # 9^9 ≈ 3.9e8 strings once expanded


def _doc(change: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    doc = build_config_doc()  # so that `tbmpc run` with the undamaged config skips every stage
    change(doc)
    return doc


def _edit_text(edit: Callable[[str], str]) -> Callable[[Path], Any]:
    """Write the valid config, then ``edit`` its YAML text (for what a document cannot express)."""
    return lambda p: p.write_text(edit(write_config(p, _doc(lambda d: None)).read_text()))


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(doc: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        for k in parents:
            doc = doc[k]
        doc[last] = value
    return change


#: name -> (how to make the file at path p, needles the error line must contain besides the path)
BAD: dict[str, tuple[Callable[[Path], Any], tuple[str, ...]]] = {
    "unknown_key": (lambda p: write_config(p, _doc(_set("tua", 0.05))), ("unknown key 'tua'",)),
    "unknown_nested_key": (lambda p: write_config(p, _doc(_set("controller.horizon", 30))),
                           ("unknown key 'controller.horizon'",)),
    "wrong_type": (lambda p: write_config(p, _doc(_set("controller.N", "thirty"))), ("'controller.N'", "integer")),
    "wrong_type_list": (lambda p: write_config(p, _doc(_set("controller.K", 0.5))), ("'controller.K'", "list")),
    "negative_tau": (lambda p: write_config(p, _doc(_set("tau", -0.05))), ("'tau'", "> 0")),
    "yaml_syntax": (lambda p: p.write_text("name: ardrone2\ntau: [0.05\nlog: {}\n"), ("invalid YAML", "line")),
    "alias_bomb": (lambda p: p.write_text(ALIAS_BOMB), ("aliases",)),
    "empty": (lambda p: p.write_text(""), ("YAML mapping",)),
    "binary": (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x00" * 8), ("cannot read config",)),
    "too_large": (lambda p: p.write_text("name: ardrone2\n" + "# padding\n" * 110_000), ("larger than",)),
    "missing": (lambda p: None, ("not found",)),
    "directory": (lambda p: p.mkdir(), ("directory",)),
    # limits up front (tbmpc_cli.core.config.check_limits and the loader), each message naming its bound
    "duplicate_key": (_edit_text(lambda t: t + "tau: 0.02\n"), ("key 'tau' is given twice", "lines 2 and")),
    "duplicate_nested_key": (_edit_text(lambda t: t.replace("controller:\n", "controller:\n  N: 20\n", 1)),
                             ("key 'controller.N' is given twice", "lines")),
    "huge_horizon": (lambda p: write_config(p, _doc(_set("controller.N", 100_000_000))), ("'controller.N'", "MAX_HORIZON")),
    "tiny_tau": (lambda p: write_config(p, _doc(_set("tau", 1.0e-7))), ("'tau'", "MIN_TAU")),
    "sweep_grid": (lambda p: write_config(p, _doc(_set("identification.sweep.alpha", [0.9, 0.99, 100_000]))),
                   ("'identification.sweep.alpha'", "MAX_SWEEP_COUNT")),
    "directions": (lambda p: write_config(p, _doc(_set("sets.directions", 10_000_000))),
                   ("'sets.directions'", "MAX_DIRECTIONS")),
    "deep_nesting": (lambda p: p.write_text("name: " + "[" * 50_000 + "]" * 50_000 + "\n"), ("nested too deeply",)),
    "long_integer": (_edit_text(lambda t: t.replace("tau: 0.05", "tau: " + "9" * 5000, 1)), ("5000 digits", "line 2")),
    "huge_integer": (lambda p: write_config(p, _doc(_set("tau", 10 ** 400))), ("'tau'", "finite number")),
    "name_escapes_build": (lambda p: write_config(p, _doc(_set("name", "../../escape"))), ("'name'", "build/")),
}
NON_SCHUR = (lambda p: write_config(p, _doc(_set("controller.K", [0.5, 0.4, 1.0]))), ("controller.K",))


# --------------------------------------------------------------------------- the commands


def _copy(src: Path, dst: Path) -> None:
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy2(src, dst)


#: command -> (inputs copied from the pristine build, the output it writes, argv given (work dir, config),
#:             whether it reads controller.K)
COMMANDS: dict[str, tuple[tuple[str, ...], str, Callable[[Path, Path], list[Any]], bool]] = {
    "simulate": ((), "validation.mcap",
                 lambda d, c: ["simulate", "--config", c, "--duration", "2", "--out", d / "validation.mcap"], True),
    "ingest": ((), "dataset.npz", lambda d, c: ["ingest", LOGS[0], "--config", c, "--out", d / "dataset.npz"], False),
    "identify": (("dataset.npz", "dataset.json"), "model.json",
                 lambda d, c: ["identify", d / "dataset.npz", "--config", c, "--out", d / "model.json"], False),
    "sweep-alpha-beta": (("dataset.npz", "dataset.json", "model.json"), "sweep.json",
                         lambda d, c: ["sweep-alpha-beta", d / "dataset.npz", "--config", c, "--out", d / "sweep.json",
                                       "--model-out", d / "model.json", "--alpha-grid", "0.93,0.95,3",
                                       "--beta-grid", "0.9,0.92,3"], True),
    "hull": (("dataset.npz", "dataset.json", "model.json"), "disturbance.json",
             lambda d, c: ["hull", d / "dataset.npz", "--model", d / "model.json", "--config", c,
                           "--out", d / "disturbance.json"], False),
    "sets": (("model.json", "disturbance.json"), "sets.json",
             lambda d, c: ["sets", "--model", d / "model.json", "--disturbance", d / "disturbance.json",
                           "--config", c, "--out", d / "sets.json"], True),
    "export": (("sets.json",), "controller.json",
               lambda d, c: ["export", "--sets", d / "sets.json", "--config", c, "--out", d / "controller.json"], True),
    "replay": (("validation.mcap", "controller.json"), "replay.json",
               lambda d, c: ["replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", c,
                             "--out", d / "replay.json"], False),
}

CASES = [(cmd, bad) for cmd in COMMANDS for bad in BAD] + [(cmd, "non_schur_K") for cmd, v in COMMANDS.items() if v[3]]


def _bad(name: str) -> tuple[Callable[[Path], Any], tuple[str, ...]]:
    return NON_SCHUR if name == "non_schur_K" else BAD[name]


@pytest.mark.parametrize("command,bad", CASES, ids=["-".join(c) for c in CASES])
def test_bad_config(tmp_path: Path, command: str, bad: str) -> None:
    needs, out_name, argv, _ = COMMANDS[command]
    src = pristine_build()
    d = tmp_path / "work"
    d.mkdir()
    for n in {*needs, out_name}:
        _copy(src / n, d / n)
    cfg = tmp_path / "bad.yaml"
    make, needles = _bad(bad)
    make(cfg)
    out = d / out_name
    before = out.read_bytes()
    r = invoke(*argv(d, cfg))
    line = assert_user_error(r, *needles)
    assert str(cfg) in line or "controller.K" in line, line
    assert_untouched(out, before)


RUN_CASES = [*BAD, "non_schur_K"]


@pytest.fixture(scope="module")
def build_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One copy of the pristine build for the `tbmpc run` cases; every case must leave it as it is."""
    b = tmp_path_factory.mktemp("run") / "build"
    shutil.copytree(pristine_build(), b)
    return b


@pytest.mark.parametrize("bad", RUN_CASES)
def test_bad_config_run(tmp_path: Path, build_copy: Path, bad: str) -> None:
    """`tbmpc run`: nothing in the build folder changes (with the non-Schur K the skipped ingest
    stays skipped and the sweep refuses the config before writing)."""
    cfg = tmp_path / "bad.yaml"
    make, needles = _bad(bad)
    make(cfg)
    before = digest_tree(build_copy)
    r = invoke("run", cfg, "--build", build_copy)
    line = assert_user_error(r, *needles)
    assert str(cfg) in line or "controller.K" in line, line
    assert digest_tree(build_copy) == before
    assert not temp_leftovers(build_copy)


def test_good_config_run_touches_nothing(build_copy: Path, tmp_path: Path) -> None:
    """The control for the cases above: the same config without the damage skips every stage."""
    cfg = write_config(tmp_path / "good.yaml", _doc(lambda doc: None))
    before = digest_tree(build_copy)
    r = invoke("run", cfg, "--build", build_copy)
    assert r.exit_code == 0, (r.stdout, r.stderr)
    assert r.stderr.count("skipped (inputs unchanged)") == 8, r.stderr
    assert digest_tree(build_copy) == before


def test_alias_bomb_is_refused_before_expansion(tmp_path: Path) -> None:
    """The bomb expands to ~3.9e8 strings: refused from the event stream, so memory never grows."""
    import resource

    from tbmpc_cli.core.config import load_config
    from tbmpc_cli.core.errors import ConfigError

    cfg = tmp_path / "bomb.yaml"
    cfg.write_text(ALIAS_BOMB)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ConfigError, match="aliases"):
        load_config(cfg)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss < 50_000  # KiB: far below 3.9e8 list slots


# --------------------------------------------------------------------------- random damage


def _leaves(doc: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in _leaves(v, (*path, k))] + [path] * bool(path)
    if isinstance(doc, list):
        return [p for i, v in enumerate(doc) for p in _leaves(v, (*path, i))] + [path]
    return [path]


def test_random_values_anywhere_give_config_error_or_a_config() -> None:
    """Any key of the paper's config (or a new one) set to a random YAML value: parse_config either
    returns a Config or raises ConfigError naming a key — never another exception."""
    import math

    import yaml
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from tbmpc_cli.core.config import Config, parse_config
    from tbmpc_cli.core.errors import ConfigError

    base = config_doc()
    paths = sorted(set(_leaves(base)), key=str)
    scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.text(max_size=8),
                        st.floats(allow_nan=True, allow_infinity=True))
    values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner,
                                                                                              max_size=3), max_leaves=6)

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(st.sampled_from(paths), values, st.booleans())
    def check(path: tuple, value: Any, new_key: bool) -> None:
        doc = config_doc()
        holder = doc
        for k in path[:-1]:
            holder = holder[k]
        if new_key and isinstance(holder, dict):
            holder["x_" + str(path[-1])] = value
        else:
            holder[path[-1]] = value
        try:
            text = yaml.safe_dump(doc)
        except yaml.YAMLError:
            return
        try:
            cfg = parse_config(text, source="fuzz.yaml")
        except ConfigError as err:
            assert str(err).startswith("fuzz.yaml: ") and "\n" not in str(err), str(err)
        else:
            assert isinstance(cfg, Config) and math.isfinite(cfg.tau) and cfg.tau > 0

    check()
