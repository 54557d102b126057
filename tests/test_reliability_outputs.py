"""The output guard on the real CLI: no command ever destroys one of its inputs or a non-file.

Every writer's ``--out`` (and ``--model-out``, ``--plot``, ``--c-code``,
``--figures``, ``--html``, ``simulate --format rosbag2``, ``tbmpc run``'s build
outputs) is pointed at one of the command's inputs — by the same path, through a
symbolic link, through a hard link, at a folder holding it — at a FIFO, at a
device node (through a link to ``/dev/null``), at a folder where a file is
written, or at a name whose suffix is not what is written. Each must exit 2
with one ``error:`` line naming the option and the path, before anything is
computed, and leave the work folder byte-identical with no temporary file
(:func:`tbmpc_cli.core.artifacts.guard_outputs`).
"""

from __future__ import annotations

import os
import shutil
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pytest

from robustness_helpers import (
    CONFIG,
    LOGS,
    assert_user_error,
    build_config_doc,
    digest_tree,
    invoke,
    pristine_build,
    temp_leftovers,
    write_config,
)


@dataclass(frozen=True)
class Case:
    """Inputs copied from the pristine build into the work folder ``d``, a set-up step, the argv, and
    what the error line must contain."""

    needs: tuple[str, ...]
    argv: Callable[[Path], list[Any]]
    needles: Callable[[Path], tuple[str, ...]]
    setup: Callable[[Path], None] = lambda d: None


def _link(src: str, dst: str, hard: bool = False) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        (os.link if hard else os.symlink)(d / src, d / dst)
    return make


def _cfg(d: Path) -> Path:
    return d / "pipeline.yaml"


def _copy_config(d: Path) -> None:
    shutil.copy2(CONFIG, _cfg(d))


def _log(d: Path) -> Path:
    return d / "flight.mcap"


def _copy_log(extra: Callable[[Path], None] | None = None) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        shutil.copy2(LOGS[0], _log(d))
        _copy_config(d)
        if extra:
            extra(d)
    return make


def _foreign_folder(d: Path) -> None:
    (d / "mine").mkdir()
    (d / "mine" / "notes.txt").write_text("not written by tbmpc")


def _c_with_sets(d: Path) -> None:
    (d / "c").mkdir()
    shutil.move(str(d / "sets.json"), d / "c" / "sets.json")


DS = ("dataset.npz", "dataset.json")
REPLAY_IN = ("validation.mcap", "controller.json")
REPORT_IN = ("model.json", "sweep.json", "heatmap.png", "disturbance.json", "sets.json", "controller.json",
             "replay.json", "figures", "report.md", "report.html")
SWEEP_GRID = ["--alpha-grid", "0.94,0.95,2", "--beta-grid", "0.9,0.91,2"]

CASES: dict[str, Case] = {
    # ingest
    "ingest-out-is-the-log": Case((), lambda d: ["ingest", _log(d), "--config", _cfg(d), "--out", _log(d)],
                                  lambda d: ("--out", str(_log(d)), ".npz"), _copy_log()),
    "ingest-out-hard-link-to-the-log": Case(
        (), lambda d: ["ingest", _log(d), "--config", _cfg(d), "--out", d / "flight.npz"],
        lambda d: ("--out", str(d / "flight.npz"), "is the input", str(_log(d))),
        _copy_log(lambda d: os.link(_log(d), d / "flight.npz"))),
    "ingest-out-json": Case((), lambda d: ["ingest", _log(d), "--config", _cfg(d), "--out", d / "X.json"],
                            lambda d: ("--out", str(d / "X.json"), "the dataset", ".npz"), _copy_log()),
    "ingest-description-is-the-config": Case(
        (), lambda d: ["ingest", _log(d), "--config", d / "ds.json", "--out", d / "ds.npz"],
        lambda d: (str(d / "ds.json"), "is the input"),
        _copy_log(lambda d: shutil.copy2(CONFIG, d / "ds.json"))),  # YAML reads the file, JSON is its subset
    # inspect --write-config
    "inspect-write-config-is-the-template": Case(
        (), lambda d: ["inspect", _log(d), "--template", _cfg(d), "--write-config", _cfg(d), "--force"],
        lambda d: ("--write-config", str(_cfg(d)), "is the input"), _copy_log()),
    "inspect-write-config-is-the-log": Case(
        (), lambda d: ["inspect", _log(d), "--write-config", _log(d), "--force"],
        lambda d: ("--write-config", str(_log(d)), ".yaml"), _copy_log()),
    # identify / sweep / hull / sets
    "identify-out-is-the-dataset-description": Case(
        DS, lambda d: ["identify", d / "dataset.npz", "--config", CONFIG, "--out", d / "dataset.json"],
        lambda d: ("--out", str(d / "dataset.json"), "is the input")),
    "identify-out-symlink-to-the-config": Case(
        DS, lambda d: ["identify", d / "dataset.npz", "--config", _cfg(d), "--out", d / "model.json"],
        lambda d: ("--out", str(d / "model.json"), "is the input", str(_cfg(d))),
        lambda d: (_copy_config(d), os.symlink(_cfg(d), d / "model.json"))),
    "sweep-model-out-is-out": Case(
        DS, lambda d: ["sweep-alpha-beta", d / "dataset.npz", "--config", CONFIG, "--out", d / "s.json",
                       "--model-out", d / "s.json", *SWEEP_GRID],
        lambda d: ("--model-out", "--out", "the same file")),
    "sweep-out-is-the-dataset": Case(
        DS, lambda d: ["sweep-alpha-beta", d / "dataset.npz", "--config", CONFIG, "--out", d / "dataset.npz", *SWEEP_GRID],
        lambda d: ("--out", str(d / "dataset.npz"), ".json")),
    "sweep-plot-is-the-model": Case(
        DS + ("model.json",), lambda d: ["sweep-alpha-beta", d / "dataset.npz", "--config", CONFIG,
                                         "--out", d / "sweep.json", "--plot", d / "model.json", *SWEEP_GRID],
        lambda d: ("--plot", str(d / "model.json"), ".png")),
    "hull-out-is-the-model": Case(
        DS + ("model.json",), lambda d: ["hull", d / "dataset.npz", "--model", d / "model.json", "--config", CONFIG,
                                         "--out", d / "model.json"],
        lambda d: ("--out", str(d / "model.json"), "is the input")),
    "sets-out-hard-link-to-the-disturbance": Case(
        ("model.json", "disturbance.json"),
        lambda d: ["sets", "--model", d / "model.json", "--disturbance", d / "disturbance.json", "--config", CONFIG,
                   "--out", d / "new-sets.json"],
        lambda d: ("--out", str(d / "new-sets.json"), "is the input", str(d / "disturbance.json")),
        _link("disturbance.json", "new-sets.json", hard=True)),
    # export
    "export-out-is-the-config": Case(
        ("sets.json",), lambda d: ["export", "--sets", d / "sets.json", "--config", _cfg(d), "--out", _cfg(d)],
        lambda d: ("--out", str(_cfg(d)), "controller.json", ".json"), _copy_config),
    "export-out-is-the-sets": Case(
        ("sets.json",), lambda d: ["export", "--sets", d / "sets.json", "--config", CONFIG, "--out", d / "sets.json"],
        lambda d: ("--out", str(d / "sets.json"), "is the input")),
    "export-c-code-holds-the-sets": Case(
        ("sets.json",), lambda d: ["export", "--sets", d / "c" / "sets.json", "--config", CONFIG,
                                   "--out", d / "controller.json", "--c-code", d / "c"],
        lambda d: ("--c-code", str(d / "c"), "holds the input"), _c_with_sets),
    "export-c-code-is-a-foreign-folder": Case(
        ("sets.json",), lambda d: ["export", "--sets", d / "sets.json", "--config", CONFIG,
                                   "--out", d / "controller.json", "--c-code", d / "mine"],
        lambda d: ("--c-code", str(d / "mine"), "did not write"), _foreign_folder),
    "export-c-code-is-a-file": Case(
        ("sets.json",), lambda d: ["export", "--sets", d / "sets.json", "--config", CONFIG,
                                   "--out", d / "controller.json", "--c-code", d / "sets.json"],
        lambda d: ("--c-code", str(d / "sets.json"), "is a file")),
    # simulate
    "simulate-out-is-the-controller": Case(
        ("controller.json",), lambda d: ["simulate", "--config", CONFIG, "--scenario", "validation", "--duration", "2",
                                         "--controller", d / "controller.json", "--out", d / "controller.json"],
        lambda d: ("--out", str(d / "controller.json"), ".mcap")),
    "simulate-rosbag2-out-holds-the-controller": Case(
        ("controller.json",), lambda d: ["simulate", "--config", CONFIG, "--scenario", "validation", "--duration", "2",
                                         "--controller", d / "controller.json", "--format", "rosbag2", "--out", d],
        lambda d: ("--out", str(d), "holds the input")),
    # replay
    "replay-out-is-the-log": Case(
        REPLAY_IN, lambda d: ["replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
                              "--out", d / "validation.mcap"],
        lambda d: ("--out", str(d / "validation.mcap"), ".json")),
    "replay-out-is-the-controller": Case(
        REPLAY_IN, lambda d: ["replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
                              "--out", d / "controller.json"],
        lambda d: ("--out", str(d / "controller.json"), "is the input")),
    "replay-figures-is-a-file": Case(
        REPLAY_IN, lambda d: ["replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
                              "--out", d / "replay.json", "--figures", d / "controller.json"],
        lambda d: ("--figures", str(d / "controller.json"), "is a file")),
    # report
    "report-out-is-the-sets": Case(REPORT_IN, lambda d: ["report", d, "--out", d / "sets.json"],
                                   lambda d: ("--out", str(d / "sets.json"), ".md")),
    "report-html-is-the-replay": Case(REPORT_IN, lambda d: ["report", d, "--html", d / "replay.json"],
                                      lambda d: ("--html", str(d / "replay.json"), ".html")),
    "report-out-symlink-to-the-sets": Case(
        REPORT_IN, lambda d: ["report", d, "--out", d / "r.md"],
        lambda d: ("--out", str(d / "r.md"), "is the input", str(d / "sets.json")), _link("sets.json", "r.md")),
}


def _copy_from_build(d: Path, names: tuple[str, ...]) -> None:
    src = pristine_build()
    for n in names:
        (shutil.copytree if (src / n).is_dir() else shutil.copy2)(src / n, d / n)


def _stage(d: Path, case: Case) -> None:
    _copy_from_build(d, case.needs)
    case.setup(d)


@pytest.fixture
def ds_work(tmp_path: Path) -> Path:
    """A work folder holding the pristine build's dataset.npz and dataset.json."""
    d = tmp_path / "work"
    d.mkdir()
    _copy_from_build(d, DS)
    return d


def _identify(d: Path, out: Path):
    return invoke("identify", d / "dataset.npz", "--config", CONFIG, "--out", out)


@pytest.mark.parametrize("name", CASES)
def test_output_that_would_destroy_an_input_is_refused(tmp_path: Path, name: str) -> None:
    case = CASES[name]
    d = tmp_path / "work"
    d.mkdir()
    _stage(d, case)
    links = {p.name: os.readlink(p) for p in d.iterdir() if p.is_symlink()}
    before = digest_tree(d)
    r = invoke(*case.argv(d))
    assert_user_error(r, *case.needles(d))
    assert digest_tree(d) == before
    assert {p.name: os.readlink(p) for p in d.iterdir() if p.is_symlink()} == links
    assert not temp_leftovers(d)


def test_a_fifo_is_never_replaced_nor_opened(ds_work: Path) -> None:
    """--out naming a FIFO: refused before anything is read from or written to it (no hang), still a FIFO."""
    d = ds_work
    fifo = d / "model.json"
    os.mkfifo(fifo)
    r = _identify(d, fifo)
    assert_user_error(r, "--out", str(fifo), "a FIFO", "only regular files")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert not temp_leftovers(d)


def test_a_device_node_is_never_replaced(ds_work: Path) -> None:
    """--out a link to /dev/null (as root, a rename would replace the device for the whole machine)."""
    d = ds_work
    link = d / "model.json"
    link.symlink_to("/dev/null")
    r = _identify(d, link)
    assert_user_error(r, "--out", str(link), "a device node")
    assert link.is_symlink() and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_a_broken_link_is_not_replaced(ds_work: Path) -> None:
    d = ds_work
    link = d / "model.json"
    link.symlink_to(d / "nowhere.json")
    r = _identify(d, link)
    assert_user_error(r, "--out", str(link), "broken symbolic link")
    assert link.is_symlink()


def test_an_ordinary_output_is_still_replaced(ds_work: Path) -> None:
    """The control: an existing regular --out that is no input is replaced (atomically), and a symbolic
    link to a regular file that is no input is replaced by the new file (its target kept)."""
    d = ds_work
    (d / "model.json").write_text("old")
    keep = d / "elsewhere.json"
    keep.write_text("target")
    (d / "m2.json").symlink_to(keep)
    for out in (d / "model.json", d / "m2.json"):
        r = _identify(d, out)
        assert r.exit_code == 0, r.stderr
        assert out.is_file() and not out.is_symlink() and out.read_text().startswith("{")
    assert keep.read_text() == "target"


def test_run_refuses_a_validation_log_that_is_a_build_output(tmp_path: Path, fresh_build: Path) -> None:
    """run.validation.log naming BUILD/replay.json: the replay stage would overwrite the log it reads."""
    build = fresh_build
    doc = build_config_doc()
    doc["run"]["validation"] = {"log": str(build / "replay.json")}
    cfg = write_config(tmp_path / "p.yaml", doc)
    before = digest_tree(build)
    r = invoke("run", cfg, "--build", build)
    assert_user_error(r, str(build / "replay.json"), "is the input")
    assert digest_tree(build) == before


def test_run_refuses_a_name_that_leaves_build(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`tbmpc run` without --build writes build/NAME: a name with '..' or '/' is refused and nothing is made."""
    monkeypatch.chdir(tmp_path)
    for name in ("../escape", "a/b", ".."):
        doc = build_config_doc()
        doc["name"] = name
        cfg = write_config(tmp_path / "p.yaml", doc)
        r = invoke("run", cfg)
        assert_user_error(r, str(cfg), "'name'", "build/")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml"]
    assert not (tmp_path.parent / "escape").exists()


def test_ingest_twice_into_the_same_dataset(tmp_path: Path) -> None:
    """The second ingest replaces dataset.npz and its dataset.json (which records the .npz as its input:
    the writer's own output is not an input of the command)."""
    out = tmp_path / "dataset.npz"
    for _ in range(2):
        r = invoke("ingest", LOGS[0], "--config", CONFIG, "--out", out)
        assert r.exit_code == 0, r.stderr
    r = invoke("identify", out, "--config", CONFIG, "--out", tmp_path / "model.json")
    assert r.exit_code == 0, r.stderr
