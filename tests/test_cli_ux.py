"""The command line's UX: help that reads well (commands in pipeline order, a quick start, units in
brackets kept, paragraphs wrapped to the terminal, examples on real files, one meaning per short flag),
--json summaries, --quiet and --verbose before or after the command, --version, and the time of each
stage in `tbmpc run`.

The commands run in-process on the artifacts of the real stages
(:func:`robustness_helpers.pristine_build`), each writing into a fresh folder.
(Progress bars — ingest, sweep-alpha-beta, simulate — draw only on a TTY
(``Output.progress``); here only the bar itself is checked: the fraction done fills it.)
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any, Callable

import pytest

from robustness_helpers import (
    ARTIFACTS,
    CONFIG,
    LOGS,
    build_config_doc,
    invoke,
    pristine_build,
    write_config,
)
from typer.main import get_command
from typer.testing import CliRunner

from tbmpc_cli import __version__
from tbmpc_cli.core.artifacts import load_json_artifact
from tbmpc_cli.cli import PIPELINE, app
from tbmpc_cli.cli.app import GLOBAL_FLAGS, hoist_global_options

COMMANDS = sorted(c.name or c.callback.__name__ for c in app.registered_commands)
ROOT = Path(__file__).resolve().parents[1]
#: docs/design.md §1 in the order a user's logs go through the stages; run does them all
PIPELINE_ORDER = ["inspect", "ingest", "identify", "sweep-alpha-beta", "hull", "sets", "export", "simulate", "fly",
                  "replay", "report", "run"]
#: options that name what a command writes (their values need not exist)
OUTPUT_OPTIONS = {"-o", "--out", "--build", "--model-out", "--plot", "--figures", "--c-code", "--write-config", "-w",
                  "--html"}


def test_the_commands_of_design_md_are_all_there() -> None:
    assert set(COMMANDS) == {"simulate", "ingest", "identify", "sweep-alpha-beta", "hull", "sets", "export",
                             "fly", "replay", "report", "run", "inspect"}


@pytest.mark.parametrize("command", COMMANDS)
def test_help_has_an_example_that_names_the_command(command: str) -> None:
    r = invoke(command, "--help")
    assert r.exit_code == 0, r.stderr
    text = " ".join(r.stdout.split())  # the help is wrapped to the terminal width
    assert "Example" in text
    example = text[text.index("Example"):]
    assert f"tbmpc {command} " in example, example[:200]
    assert "--json" in text


def test_top_level_help_lists_every_command() -> None:
    r = invoke("--help")
    assert r.exit_code == 0
    for command in COMMANDS:
        assert command in r.stdout


def _help(*argv: str, columns: int = 80) -> str:
    r = CliRunner(env={"COLUMNS": str(columns)}).invoke(app, [*argv, "--help"])
    assert r.exit_code == 0, r.output
    return r.stdout


def test_help_lists_the_commands_in_pipeline_order_each_on_one_uncut_line() -> None:
    text = _help()
    listed = text[text.index("\nCommands:\n") + 1:].splitlines()[1:]
    assert [ln.split()[0] for ln in listed if ln.strip()] == PIPELINE_ORDER == list(PIPELINE)
    assert not [ln for ln in listed if ln.rstrip().endswith("...")], listed  # no summary cut short
    assert text.index("Quick start") < text.index("Commands:")  # the quick start comes first


def _commands() -> list[tuple[str, Any]]:
    group = get_command(app)
    return [(name, group.commands[name]) for name in PIPELINE_ORDER]


def test_units_in_brackets_survive_in_every_help() -> None:
    """Help is plain text: "[s]", "[rad]", "[lower, upper]" are not eaten as markup."""
    assert "Flight time after the lead-in [s]." in " ".join(_help("simulate").split())
    assert "Initial heading [rad]" in " ".join(_help("simulate").split())
    for name, cmd in _commands():
        text = " ".join(_help(name).split())
        for param in cmd.params:
            for unit in re.findall(r"\[[^\]]+\]", param.help or ""):
                assert " ".join(unit.split()) in text, (name, param.name, unit)


def _prose(text: str) -> list[list[str]]:
    """The paragraphs of a help's description (after the usage line, before Arguments/Options/Commands),
    without the examples and the quick start (blocks kept as written)."""
    body = re.split(r"\n(?:Arguments|Options|Commands):\n", text)[0].split("\n\n")[1:]
    return [p.splitlines() for p in body if p.strip() and not re.match(r"\s*(Example|Quick start)", p)]


@pytest.mark.parametrize("argv", [[], *[[c] for c in PIPELINE_ORDER]], ids=["tbmpc", *PIPELINE_ORDER])
def test_help_paragraphs_are_filled_to_the_terminal_not_hard_wrapped(argv: list[str]) -> None:
    """A line of a paragraph ends only where the next word would not fit: no docstring line break
    left in mid-sentence."""
    width = 78  # click: min(COLUMNS, 80) - 2
    for para in _prose(_help(*argv, columns=120)):
        for line, nxt in zip(para, para[1:]):
            assert len(line) + 1 + len(nxt.split()[0]) > width, (argv, line, nxt)


def _example_lines(text: str) -> list[str]:
    return [ln.strip() for ln in text.splitlines() if ln.strip().startswith("tbmpc ")]


def test_examples_read_files_that_exist() -> None:
    """Every data/ or pipelines/ file an example reads exists in the repository (globs match)."""
    seen = 0
    for argv in [[], *[[c] for c in PIPELINE_ORDER]]:
        for line in _example_lines(_help(*argv, columns=200)):
            words = line.split("#")[0].split()
            for before, word in zip(words, words[1:]):
                if before in OUTPUT_OPTIONS or not word.startswith(("data/", "pipelines/")):
                    continue
                seen += 1
                assert sorted(ROOT.glob(word)), (argv, line, word)
    assert seen >= 10


def test_a_short_flag_means_one_thing_on_every_command() -> None:
    longs: dict[str, list[set[str]]] = {}
    for name, cmd in _commands():
        for param in cmd.params:
            opts = set(param.opts) | set(param.secondary_opts)
            if "--config" in opts:
                assert "-c" in opts, name
            if "--out" in opts:
                assert "-o" in opts, name
            assert not opts & GLOBAL_FLAGS, (name, opts)  # the global flags may follow any command
            for short in (o for o in opts if re.fullmatch(r"-\w", o)):
                longs.setdefault(short, []).append({o for o in opts if o.startswith("--")})
    for short, names in longs.items():
        assert set.intersection(*names), (short, names)
    assert {"-c", "-o"} <= set(longs)
    run_out = next(p for p in get_command(app).commands["run"].params if "--out" in p.opts)
    assert {"--out", "-o", "--build"} <= set(run_out.opts)  # --build stays an alias


def test_global_options_are_moved_before_the_command() -> None:
    cmds = set(PIPELINE_ORDER)
    assert hoist_global_options(["run", "c.yaml", "-q"], cmds) == ["-q", "run", "c.yaml"]
    assert hoist_global_options(["-v", "sets", "-o", "z.json", "--debug"], cmds) == ["-v", "--debug", "sets", "-o", "z.json"]
    assert hoist_global_options(["run", "c.yaml", "--", "-q"], cmds) == ["run", "c.yaml", "--", "-q"]
    assert hoist_global_options(["--version"], cmds) == ["--version"]


def test_version() -> None:
    r = invoke("--version")
    assert r.exit_code == 0 and r.stdout.strip() == f"tbmpc {__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+\S*", __version__)


# --------------------------------------------------------------------------- --json on every writer


def _copy(names: tuple[str, ...], d: Path) -> Path:
    src = pristine_build()
    for n in names:
        (shutil.copytree if (src / n).is_dir() else shutil.copy2)(src / n, d / n)
    return d


#: command -> (inputs from the pristine build, argv in folder d, the artifact written and its schema or None)
WRITERS: dict[str, tuple[tuple[str, ...], Callable[[Path], list[Any]], str, str | None]] = {
    "simulate": ((), lambda d: ["simulate", "--config", CONFIG, "--duration", "2", "--out", d / "f.mcap"], "f.mcap", None),
    "ingest": ((), lambda d: ["ingest", LOGS[0], "--config", CONFIG, "--out", d / "dataset.npz"], "dataset.json",
               "tbmpc.dataset/1"),
    "identify": (("dataset.npz", "dataset.json"),
                 lambda d: ["identify", d / "dataset.npz", "--config", CONFIG, "--out", d / "m.json"], "m.json",
                 "tbmpc.model/1"),
    "sweep-alpha-beta": (("dataset.npz", "dataset.json"),
                         lambda d: ["sweep-alpha-beta", d / "dataset.npz", "--config", CONFIG, "--out", d / "s.json",
                                    "--alpha-grid", "0.93,0.95,3", "--beta-grid", "0.9,0.92,3"], "s.json",
                         "tbmpc.sweep/1"),
    "hull": (("dataset.npz", "dataset.json", "model.json"),
             lambda d: ["hull", d / "dataset.npz", "--model", d / "model.json", "--config", CONFIG, "--out", d / "w.json"],
             "w.json", "tbmpc.disturbance/1"),
    "sets": (("model.json", "disturbance.json"),
             lambda d: ["sets", "--model", d / "model.json", "--disturbance", d / "disturbance.json", "--config", CONFIG,
                        "--out", d / "z.json"], "z.json", "tbmpc.sets/2"),
    "export": (("sets.json",), lambda d: ["export", "--sets", d / "sets.json", "--config", CONFIG, "--out", d / "c.json"],
               "c.json", "tbmpc.controller/3"),
    "replay": (("validation.mcap", "controller.json"),
               lambda d: ["replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
                          "--out", d / "r.json"], "r.json", "tbmpc.replay/1"),
    "report": (("model.json", "sweep.json", "heatmap.png", "disturbance.json", "sets.json", "controller.json",
                "replay.json", "figures"), lambda d: ["report", d, "--out", d / "rep.md"], "rep.md", None),
    "inspect": ((), lambda d: ["inspect", LOGS[0], "--write-config", d / "starter.yaml"], "starter.yaml", None),
}


@pytest.fixture(scope="module")
def json_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Any, Path]]:
    """Every artifact-writing command run once with --json: command -> (result, its folder)."""
    runs = {}
    for command, (needs, argv, _, _) in WRITERS.items():
        d = _copy(needs, tmp_path_factory.mktemp(command.replace("-", "_")))
        runs[command] = (invoke(*argv(d), "--json"), d)
    return runs


@pytest.mark.parametrize("command", sorted(WRITERS))
def test_json_summary_is_the_whole_stdout(json_runs: dict[str, tuple[Any, Path]], command: str) -> None:
    r, d = json_runs[command]
    assert r.exit_code == 0, (r.stdout, r.stderr)
    summary = json.loads(r.stdout)  # nothing but one JSON document on stdout
    assert isinstance(summary, dict) and summary
    _, _, written, schema = WRITERS[command]
    assert (d / written).is_file()
    if schema is not None:
        load_json_artifact(d / written, schema)
    assert str(d / written) in json.dumps(summary)  # the summary names the file it wrote
    assert "running" not in r.stderr and "wrote" not in r.stderr  # --json silences the human progress lines


def test_json_summary_numbers_match_the_artifact(json_runs: dict[str, tuple[Any, Path]]) -> None:
    """The summary is the artifact's numbers, not a paraphrase: sets and identify as examples."""
    r, d = json_runs["sets"]
    s, doc = json.loads(r.stdout), load_json_artifact(d / "z.json", "tbmpc.sets/2")
    assert s["mrpi"]["s"] == doc["mrpi"]["s"] and s["mrpi"]["alpha"] == doc["mrpi"]["alpha"]
    r, d = json_runs["identify"]
    s, doc = json.loads(r.stdout), load_json_artifact(d / "m.json", "tbmpc.model/1")
    assert s["alpha"] == doc["alpha"] and s["n_samples"] == doc["n_samples"]


def test_json_on_failure_prints_no_json(tmp_path: Path) -> None:
    r = invoke("sets", "--model", tmp_path / "none.json", "--disturbance", tmp_path / "none.json", "--config", CONFIG,
               "--out", tmp_path / "z.json", "--json")
    assert r.exit_code == 2 and r.stdout == ""
    assert r.stderr.startswith("error: ") and "none.json" in r.stderr


# --------------------------------------------------------------------------- --quiet, --verbose


def _sets_argv(d: Path) -> list[Any]:
    return WRITERS["sets"][1](_copy(WRITERS["sets"][0], d))


def test_quiet_prints_nothing_on_success(tmp_path: Path) -> None:
    r = invoke("--quiet", *_sets_argv(tmp_path))
    assert r.exit_code == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""
    load_json_artifact(tmp_path / "z.json", "tbmpc.sets/2")


def test_quiet_still_prints_the_error(tmp_path: Path) -> None:
    r = invoke("-q", "sets", "--model", tmp_path / "none.json", "--disturbance", tmp_path / "none.json",
               "--config", CONFIG, "--out", tmp_path / "z.json")
    assert r.exit_code == 2 and r.stdout == "" and r.stderr.startswith("error: ")


def test_quiet_after_the_command(tmp_path: Path) -> None:
    r = invoke(*_sets_argv(tmp_path), "-q")
    assert r.exit_code == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""


def test_verbose_prints_the_time_taken(tmp_path: Path) -> None:
    r = invoke("--verbose", *_sets_argv(tmp_path))
    assert r.exit_code == 0, r.stderr
    m = re.search(r"^tbmpc sets took (\d+\.\d+) s$", r.stderr, re.M)  # the command's name, not its function's
    assert m and 0 < float(m.group(1)) < 60, r.stderr
    assert "_cmd" not in r.stderr
    (tmp_path / "after").mkdir()
    after = invoke(*_sets_argv(tmp_path / "after"), "-v")
    assert after.exit_code == 0 and re.search(r"^tbmpc sets took \d+\.\d+ s$", after.stderr, re.M), after.stderr
    (tmp_path / "plain").mkdir()
    plain = invoke(*_sets_argv(tmp_path / "plain"))
    assert plain.exit_code == 0 and "took" not in plain.stderr


# --------------------------------------------------------------------------- tbmpc run


def test_run_prints_each_stage_and_its_time(tmp_path: Path, fresh_build: Path) -> None:
    """On an up-to-date build every stage says it was skipped; --from re-runs from a stage and prints
    its time ("done in X s") for every stage that ran; --json gives seconds per stage."""
    b = fresh_build
    cfg = write_config(tmp_path / "p.yaml", build_config_doc())
    r = invoke("run", cfg, "--build", b, "--from", "replay")
    assert r.exit_code == 0, r.stderr
    lines = r.stderr.splitlines()
    for stage in ("ingest", "sweep", "hull", "sets", "export", "simulate"):
        assert any(re.fullmatch(rf"{stage}\s+skipped \(inputs unchanged\)", ln) for ln in lines), (stage, r.stderr)
    for stage in ("replay", "report"):
        assert any(re.match(rf"{stage}\s+done in \d+\.\d s: ", ln) for ln in lines), (stage, r.stderr)
    r = invoke("run", cfg, "-o", b, "--json")  # --out is --build
    assert r.exit_code == 0, r.stderr
    s = json.loads(r.stdout)
    assert [st["name"] for st in s["stages"]] == ["ingest", "sweep", "hull", "sets", "export", "simulate", "replay", "report"]
    assert all(st["status"] == "skipped" and st["seconds"] >= 0 for st in s["stages"])
    assert s["report"] == str(b / "report.md")
    for name in ARTIFACTS:
        assert (b / name).is_file()


# --------------------------------------------------------------------------- usage errors, interrupts


@pytest.mark.parametrize("argv", [["sets", "--bogus"], ["sets", "--model", "m.json"], ["no-such-command"],
                                  ["simulate", "--config", str(CONFIG), "--seed", "-1", "--out", "x.mcap"]],
                         ids=["unknown-option", "missing-option", "unknown-command", "out-of-range"])
def test_usage_errors_exit_2_without_traceback(argv: list[str]) -> None:
    r = invoke(*argv)
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert r.stdout == "" and "Traceback" not in r.stderr and "Try 'tbmpc" in r.stderr


def test_interrupt_while_writing_keeps_the_old_artifact(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C after the temporary file is written and before it is renamed: exit 130, one line,
    the old sets.json byte-identical and the temporary file removed."""
    import os

    argv = _sets_argv(tmp_path)
    out = tmp_path / "z.json"
    out.write_bytes((pristine_build() / "sets.json").read_bytes())
    before = out.read_bytes()

    def interrupted(fd: int) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    r = invoke(*argv)
    monkeypatch.undo()
    assert r.exit_code == 130, (r.stdout, r.stderr)
    assert r.stderr.strip().splitlines() == ["interrupted; earlier artifacts are untouched"]
    assert out.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_progress_bar_is_full_when_the_fraction_done_reaches_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bar takes the progress protocol's fraction (0..1, as the sweep reports its rows) and is
    full at 1.0; disabled, it gives no callback."""
    import rich.progress

    from tbmpc_cli.stages.progress import progress_bar

    seen: list[list[float]] = []
    stop = rich.progress.Progress.stop
    monkeypatch.setattr(rich.progress.Progress, "stop",
                        lambda self: (seen.append([t.percentage for t in self.tasks]), stop(self))[1])
    with progress_bar("sweep", False) as none:
        assert none is None
    with progress_bar("sweep", True) as progress:
        assert progress is not None
        for done in (1 / 3, 2 / 3):
            progress(done)
    assert seen[-1] == [pytest.approx(200 / 3)]
    with progress_bar("sweep", True) as progress:
        for done in (1 / 3, 2 / 3, 1.0):
            progress(done)
    assert seen[-1] == [100.0]


def test_a_warning_is_printed_above_a_live_bar(capsys) -> None:
    """While a bar is on screen a warning goes through its console (above it), never glued to it."""
    from tbmpc_cli.stages.progress import echo_above, progress_bar

    assert not echo_above("no bar")
    with progress_bar("bar", True) as p:
        assert p is not None
        p(0.5)
        assert echo_above("warning: above the bar")
    assert not echo_above("no bar again")
    assert "warning: above the bar" in capsys.readouterr().err


@pytest.mark.slow
def test_tmux_capture_of_run_shows_no_warning_glued_to_a_bar(tmp_path) -> None:
    """``tbmpc run`` on a terminal (tmux) with logs that warn: every warning starts its own line."""
    import shutil
    import subprocess
    import time

    if shutil.which("tmux") is None:
        pytest.skip("tmux is not installed (apt-get install tmux)")
    root = Path(__file__).resolve().parents[1]
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text((root / "pipelines" / "ardrone2.yaml").read_text()
                   + f"\nrun:\n  logs: ['{root / 'data' / 'ident-seed2.mcap'}']\n  c_code: false\n"
                     "  validation: {seed: 7, duration: 10.0}\n")
    done = tmp_path / "done"
    session = f"tbmpc{int(time.time() * 1000) % 10**9}"
    cmd = f"{root / '.venv' / 'bin' / 'tbmpc'} run {cfg} --build {tmp_path / 'b'}; touch {done}; sleep 60"
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "200", "-y", "60", cmd], check=True)
    try:
        deadline = time.monotonic() + 120
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.5)
        assert done.exists(), "tbmpc run did not finish within 120 s"
        pane = subprocess.run(["tmux", "capture-pane", "-p", "-t", session, "-S", "-500"], capture_output=True,
                              text=True, check=True).stdout
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)
    lines = pane.splitlines()
    warnings = [ln for ln in lines if "warning:" in ln]
    assert warnings, pane  # the log's auto-hover samples warn
    assert all(ln.startswith("warning:") for ln in warnings), pane
    assert "run" in pane and "stage(s) ran" in pane
