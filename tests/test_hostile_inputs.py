"""Hostile inputs, by class: a path that is read back as a pattern, a holdout that is training data,
loose types in a config, a template the starter config edits wrongly, a failed check that still
writes, and the generated C driver's exit paths (docs/design.md §2, *Exit codes*: exit 2, one line
naming the file, key or line, nothing written).

Each case runs the command as a user would and asserts the code, the words and that no file
appeared; the sample logs (data/*.mcap) are copied under hostile names.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from ident_helpers import PAPER_A, PAPER_B, simulate_dataset
from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config, parse_config
from tbmpc_cli.core.errors import ConfigError
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.stages.identify import save_model
from tbmpc_cli.stages.ingest import save_dataset
from tbmpc_cli.stages.inspect import InspectError, starter_config
from tbmpc_cli.stages.pipeline import resolve_logs

sys.path.insert(0, str(Path(__file__).parent))

CFG = Path("pipelines/ardrone2.yaml")
SEED1, SEED2 = Path("data/ident-seed1.mcap"), Path("data/ident-seed2.mcap")
runner = CliRunner()


def run(*args: object):
    t = time.perf_counter()
    r = runner.invoke(app, [str(a) for a in args])
    assert time.perf_counter() - t < 10.0, f"{args}: took {time.perf_counter() - t:.1f} s"
    return r


def refused(r, *words: str) -> None:
    """Exit 2, one line (warnings aside), no traceback, naming ``words``."""
    errors = [ln for ln in r.output.splitlines() if not ln.startswith("warning:")]
    assert r.exit_code == 2 and len(errors) == 1 and "Traceback" not in r.output, r.output
    for w in words:
        assert w in errors[0], (w, errors[0])


def files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


# --------------------------------------------------------------------------- paths read back as patterns


@pytest.fixture(scope="module")
def bracket_logs(tmp_path_factory) -> Path:
    """flight[1].mcap (seed 1) beside flight1.mcap (seed 2): as a glob pattern the first name matches
    the second file."""
    d = tmp_path_factory.mktemp("brackets")
    shutil.copy(SEED1, d / "flight[1].mcap")
    shutil.copy(SEED2, d / "flight1.mcap")
    return d


def test_run_logs_entry_that_exists_is_that_file(bracket_logs: Path) -> None:
    literal, other = bracket_logs / "flight[1].mcap", bracket_logs / "flight1.mcap"
    assert glob.glob(str(literal)) == [str(other)]  # the trap: as a pattern it names the other flight
    assert resolve_logs((str(literal),)) == [literal]
    assert resolve_logs((glob.escape(str(literal)),)) == [literal]
    assert resolve_logs((str(bracket_logs / "flight?.mcap"),)) == [other]  # a pattern is still a pattern
    with pytest.raises(ConfigError, match=r"run\.logs\[1\].*names .*flight1\.mcap.*run\.logs\[0\].*each log once"):
        resolve_logs((str(other), str(bracket_logs / "*.mcap")))
    with pytest.raises(ConfigError, match=r"run\.logs\[0\].*no log matches the pattern"):
        resolve_logs((str(bracket_logs / "nothing*.mcap"),))
    with pytest.raises(ConfigError, match=r"run\.logs\[0\].*does not exist"):
        resolve_logs((str(bracket_logs / "flight2.mcap"),))


def test_inspect_writes_run_logs_that_read_back_as_the_file(bracket_logs: Path, tmp_path: Path) -> None:
    literal = bracket_logs / "flight[1].mcap"
    out = tmp_path / "starter.yaml"
    r = run("inspect", literal, "--write-config", out)
    assert r.exit_code == 0, r.output
    cfg = load_config(out)
    assert cfg.run.logs == (glob.escape(str(literal)),)
    (log,) = resolve_logs(cfg.run.logs)
    assert log == literal and sha(log) == sha(SEED1)
    # the file gone: its entry matches nothing (never the other flight) and tbmpc run writes nothing
    hidden = bracket_logs / "moved.mcap"
    literal.rename(hidden)
    try:
        build = tmp_path / "build"
        refused(run("run", out, "--build", build), "run.logs[0]", "no log matches")
        assert not build.exists()
    finally:
        hidden.rename(literal)


def test_run_refuses_a_validation_log_that_is_an_identification_log(bracket_logs: Path, tmp_path: Path) -> None:
    copy = tmp_path / "validation.mcap"
    shutil.copy(bracket_logs / "flight1.mcap", copy)  # another name, the same bytes
    text = CFG.read_text() + f"\nrun:\n  logs: [{json.dumps(str(bracket_logs / 'flight1.mcap'))}]\n" \
                             f"  validation: {{log: {json.dumps(str(copy))}}}\n"
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(text)
    build = tmp_path / "build"
    refused(run("run", cfg, "--build", build), "run.validation.log", "flight1.mcap", "another flight")
    assert not build.exists()


# --------------------------------------------------------------------------- holdouts that are training data


@pytest.fixture(scope="module")
def ident_build(tmp_path_factory) -> Path:
    """dataset.npz ingested from seed 1, both seeds as one dataset, a simulated two-axis dataset and
    the paper's model."""
    d = tmp_path_factory.mktemp("holdout")
    assert run("ingest", SEED1, "--config", CFG, "--out", d / "dataset.npz").exit_code == 0
    assert run("ingest", SEED2, SEED1, "--config", CFG, "--out", d / "both.npz").exit_code == 0
    save_dataset(d / "sim.npz", simulate_dataset(n=1200, segments=4, seed=3))
    save_dataset(d / "sim2.npz", simulate_dataset(n=900, segments=3, seed=4))
    save_model(d / "model.json", LinearModel(tau=0.05, A=PAPER_A, B=PAPER_B))
    return d


@pytest.mark.parametrize("holdout, words", [
    ("dataset.npz", ["holdout", "dataset.npz", "the log data/ident-seed1.mcap"]),  # the training set itself
    (str(SEED1), ["holdout data/ident-seed1.mcap", "the log data/ident-seed1.mcap"]),  # the log it was made from
    ("both.npz", ["holdout", "both.npz", "ident-seed1.mcap"]),  # one of its two logs
    ("copy.npz", ["holdout", "copy.npz", "dataset.npz"]),  # a renamed copy, without dataset.json
    ("resaved.npz", ["holdout", "resaved.npz", "the arrays of"]),  # the arrays re-saved
])
def test_hull_refuses_a_holdout_that_shares_a_source(ident_build: Path, tmp_path: Path, holdout: str,
                                                     words: list[str]) -> None:
    d = ident_build
    if holdout == "copy.npz":
        shutil.copy(d / "dataset.npz", tmp_path / "copy.npz")
    if holdout == "resaved.npz":
        z = np.load(d / "dataset.npz")
        np.savez(tmp_path / "resaved.npz", **{k: z[k] for k in z.files}, note=np.zeros(1))
    held = tmp_path / holdout if holdout in ("copy.npz", "resaved.npz") else (
        Path(holdout) if holdout.endswith(".mcap") else d / holdout)
    out = tmp_path / "disturbance.json"
    r = run("hull", d / "dataset.npz", "--model", d / "model.json", "--config", CFG, "--out", out,
            "--holdout", held)
    refused(r, *words, "a holdout must be a flight W is not made from")
    assert not out.exists() and files(tmp_path) <= {"copy.npz", "resaved.npz"}


def test_hull_refuses_one_log_given_twice(ident_build: Path, tmp_path: Path) -> None:
    d = ident_build
    out = tmp_path / "disturbance.json"
    refused(run("hull", d / "dataset.npz", d / "both.npz", "--model", d / "model.json", "--out", out,
                "--inflate", "1e-4"), "both.npz", "ident-seed1.mcap", "give each flight once")
    assert not out.exists()


def test_hull_says_which_holdout_axes_it_counts(ident_build: Path, tmp_path: Path) -> None:
    """W of axis x only; the holdout has x and y: y is not counted, and the output says so."""
    d = ident_build
    out = tmp_path / "disturbance.json"
    r = run("hull", d / "sim.npz", "--model", d / "model.json", "--axis", "x", "--inflate", "1e-4",
            "--out", out, "--holdout", d / "sim2.npz")
    assert r.exit_code == 0, r.output
    assert "holdout (never used for W) on axis x:" in r.output
    assert "axis y of" in r.output and "not counted: W is made from axis x only" in r.output
    h = json.loads(out.read_text())["coverage"]["holdout"]
    held = simulate_dataset(n=900, segments=3, seed=4)
    assert h["axes"] == ["x"] and h["n"] == int(held.pair_mask().sum())  # one axis' pairs, not two


# --------------------------------------------------------------------------- loose types in a config


@pytest.mark.parametrize("old, new, key", [
    ("coverage: 0.999", 'coverage: "0.999"', "identification.coverage"),
    ("tau: 0.05 ", "tau: '0.05' ", "tau"),
    ("  N: 30 ", "  N: 30.0 ", "controller.N"),
    ("  N: 30 ", '  N: "30" ', "controller.N"),
    ("  R: 5.0 ", "  R: true ", "controller.R"),
    ("  epsilon: 1.0e-4", '  epsilon: "1.0e-4"', "sets.epsilon"),
    ("  position: [-0.6, 1.8]", '  position: ["-0.6", 1.8]', "constraints.position[0]"),
    ("axes: [x, y]", "axes: [x, 1]", "axes[1]"),
])
def test_config_refuses_strings_and_loose_types_for_numbers(tmp_path: Path, old: str, new: str, key: str) -> None:
    text = CFG.read_text()
    assert old in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=r"bad\.yaml: key '" + re.escape(key) + "'"):
        load_config(bad)
    build = tmp_path / "build"
    refused(run("run", bad, "--build", build), "bad.yaml", f"key '{key}'")
    assert not build.exists()


def test_config_bool_and_the_yaml12_exponent(tmp_path: Path) -> None:
    text = CFG.read_text()
    with pytest.raises(ConfigError, match=r"key 'run\.c_code': expected true or false, got 'true'; write true"):
        parse_config(text + '\nrun:\n  c_code: "true"\n')
    # 1e-4 (no dot) is a float in YAML 1.2 but a string to PyYAML: read as the number it spells
    cfg = parse_config(text.replace("epsilon: 1.0e-4", "epsilon: 2e-4"))
    assert cfg.sets.epsilon == 2e-4 and isinstance(cfg.sets.epsilon, float)
    with pytest.raises(ConfigError, match=r"key 'sets\.epsilon': expected a finite number, got the string '2e-4x'"):
        parse_config(text.replace("epsilon: 1.0e-4", "epsilon: 2e-4x"))


# --------------------------------------------------------------------------- templates with quoted keys


QUOTED = (CFG.read_text().replace("name: ardrone2 ", '"name": "log rig"', 1).replace("\nsets:", '\n"sets":', 1)
          .replace("constraints:", "'constraints':", 1).replace("identification:", '"identification":', 1)
          .replace("  alpha: 0.97", '  "alpha": 0.97', 1).replace("\naxes:", "\n'axes':", 1))


def test_starter_config_edits_a_template_with_quoted_keys(tmp_path: Path) -> None:
    tp = tmp_path / "quoted.yaml"
    tp.write_text(QUOTED)
    section = "log:\n  pose: {topic: /vrpn_client_node/ardrone/pose}\n  command: {topic: /cmd_vel}\n"
    text = starter_config(tp, section, [tmp_path / "a[1].mcap"], "rig")
    cfg = parse_config(text)
    assert cfg.name == "rig" and cfg.sets.epsilon == 1e-4 and cfg.axes == ("x", "y")
    assert cfg.identification.coverage == 0.999 and cfg.constraints.velocity == 1.0
    assert cfg.run.logs == (glob.escape(str(tmp_path / "a[1].mcap")),)
    assert '"name": rig           # name of the pipeline' in text  # the value replaced, the comment kept


def test_inspect_with_a_quoted_template_keeps_every_key(tmp_path: Path) -> None:
    tp, out = tmp_path / "quoted.yaml", tmp_path / "starter.yaml"
    tp.write_text(QUOTED)
    r = run("inspect", SEED1, "--template", tp, "--write-config", out)
    assert r.exit_code == 0, r.output
    doc, cfg = yaml.safe_load(out.read_text()), load_config(out)
    assert set(doc) == set(yaml.safe_load(QUOTED)) | {"run"}
    assert cfg.name == "ident-seed1" and cfg.sets.epsilon == 1e-4 and cfg.identification.coverage == 0.999
    assert cfg.identification.alpha == 0.97 and cfg.identification.sweep.alpha == (0.9, 0.99, 10)


@pytest.mark.parametrize("edit, words", [
    (lambda t: t.replace("\ntau:", '\n"run": {jobs: 1}\ntau:', 1), ["bad.yaml", "line 6", "'run:' section"]),
    (lambda t: t.replace("name: ardrone2", "  name: ardrone2", 1), ["bad.yaml", "not valid YAML at line 6"]),
    (lambda t: "".join("  " + ln if ln.strip() else ln for ln in t.splitlines(True)),
     ["bad.yaml", "line 5", "top-level key 'name' is indented"]),
    (lambda t: "{name: x, tau: 0.05, log: {}}\n", ["bad.yaml", "line 1", "not a block mapping"]),
    (lambda t: t + "\n'tau': 0.05\n", ["bad.yaml", "'tau' is given twice (lines 6 and"]),
    (lambda t: t.replace("tau: 0.05", 'tau: "0.05"', 1), ["key 'tau'", "the template", "bad.yaml"]),
])
def test_inspect_refuses_a_template_it_cannot_edit(tmp_path: Path, edit, words: list[str]) -> None:
    tp, out = tmp_path / "bad.yaml", tmp_path / "starter.yaml"
    tp.write_text(edit(CFG.read_text()))
    refused(run("inspect", SEED1, "--template", tp, "--write-config", out), *words)
    assert not out.exists()


def test_inspect_does_not_write_a_config_whose_check_failed(tmp_path: Path) -> None:
    """A PX4 ULog beside an AR.Drone MCAP: one log section cannot ingest both."""
    from logs_field import px4_topics
    from tbmpc_cli.sim.topics import _world_velocity
    from tbmpc_cli.stages.simulate import fly
    from ulog_writer import write_ulog

    rec = fly(load_config("pipelines/px4.yaml"), "identification", 3, 10.0, yaw=0.0)
    ulg = write_ulog(tmp_path / "flight.ulg", px4_topics(rec, _world_velocity(rec)))
    out = tmp_path / "pair.yaml"
    for logs in ([ulg, SEED1], [SEED1, ulg]):
        refused(run("inspect", *logs, "--write-config", out), f"--write-config {out}: not written",
                "does not ingest these logs", "is not in the log")
        assert not out.exists()
    r = run("inspect", ulg, SEED1)  # without --write-config: the failed check is reported
    assert r.exit_code == 0 and "check: FAILED" in r.output


# --------------------------------------------------------------------------- the C driver's exit paths


CC = shutil.which("cc") or shutil.which("gcc")
MAKE = shutil.which("make")
VALGRIND = shutil.which("valgrind")


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> list[str]:
    """The generated driver of the tracking law, built without optimisation (quick), and how to run it
    under a leak checker: valgrind, else the driver built with AddressSanitizer's leak checker."""
    if CC is None or MAKE is None:
        pytest.skip("needs a C compiler and make")
    import controller_helpers as h
    from tbmpc_cli.stages.export import generate_c_code

    folder = tmp_path_factory.mktemp("driver")
    generate_c_code(h.law_controller("tracking"), folder)
    flags = "-O1 -g" if VALGRIND else "-O1 -g -fsanitize=address -fno-omit-frame-pointer"
    r = subprocess.run([MAKE, "-s", "-j2", f"CC={CC}", f"CFLAGS={flags}", "tbmpc_driver"], cwd=folder,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    exe = str(folder / "tbmpc_driver")
    return [VALGRIND, "--leak-check=full", "--errors-for-leak-kinds=definite,indirect", "--error-exitcode=9",
            "-q", exe] if VALGRIND else [exe]


@pytest.mark.parametrize("stdin, words", [
    (b"reset 0 0 0 0.3\nstep 0 0 0\nfly\n", ["line 3: cannot read 'fly'"]),
    (b"reset 0 0 0 0.3\nstep 0 0 0\nbody 1 2\n", ["line 3: cannot read 'body 1 2'", "body UX UY YAW YAWC"]),
    (b"reset 0 0 0 0.3\nst\0ep 0 0 0\n", ["line 2: holds a NUL byte"]),
    (b"reset 0 0 0 0.3\n" + b"1" * 511 + b"\n", ["line 2: longer than 510 characters"]),
    (b"reset 0 0 0 0.3\nstep 0 0 0\nref 0.3 extra\n", ["line 3: cannot read 'ref 0.3 extra'"]),
])
def test_driver_exit_2_names_the_line_and_frees_everything(driver: list[str], stdin: bytes, words: list[str]) -> None:
    r = subprocess.run([*driver, "x"], input=stdin, capture_output=True, timeout=60,
                       env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1:exitcode=9"})
    err = r.stderr.decode(errors="replace").strip().splitlines()
    assert r.returncode == 2, (r.returncode, err)  # 9: the leak checker found a leak
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert r.stdout.decode().splitlines()[0] == "reset 0"  # the controller was set up (and freed) first


def test_driver_takes_the_longest_line_and_a_last_line_without_newline(driver: list[str]) -> None:
    line = b"reset 0 0 0 0.3" + b" " * (510 - 15)
    r = subprocess.run([*driver, "x"], input=line + b"\nstep 0 0 0\nrange", capture_output=True, timeout=60,
                       env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1:exitcode=9"})
    assert r.returncode == 0, r.stderr
    out = r.stdout.decode().splitlines()
    assert out[0] == "reset 0" and out[1].startswith("step 0 ") and out[2].startswith("range ")


def test_one_log_given_twice_is_refused_by_ingest(tmp_path):
    """The same flight twice (by content, under another name too) would count its pairs twice: exit 2."""
    copy = tmp_path / "copy.mcap"
    shutil.copyfile(SEED1, copy)
    out = tmp_path / "ds.npz"
    for logs in ([SEED1, SEED1], [SEED1, copy]):
        refused(run("ingest", *logs, "--config", CFG, "--out", out), "the same log as", "give each flight once")
        assert not out.exists()


def test_a_quoted_exponent_is_a_string_and_the_bare_one_a_number():
    """YAML 1.2's 1e-4 is read as the float it is; "1e-4" in quotes is a string, refused like every quoted number."""
    text = CFG.read_text()
    assert "epsilon: 1.0e-4" in text
    assert parse_config(text.replace("epsilon: 1.0e-4", "epsilon: 1e-4")).sets.epsilon == 1e-4
    with pytest.raises(ConfigError, match=r"key 'sets.epsilon': expected a finite number, got the string"):
        parse_config(text.replace("epsilon: 1.0e-4", 'epsilon: "1e-4"'))
