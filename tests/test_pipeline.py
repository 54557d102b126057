"""tbmpc run on the bundled sample logs: the full pipeline, its stage cache and its exit code."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from tbmpc_cli.core.config import load_config, parse_config
from tbmpc_cli.core.errors import CheckFailed
from tbmpc_cli.stages.pipeline import STAGE_NAMES, run_pipeline

from paper import CONFIG

SECTIONS = ("disturbance", "tube", "state_constraints", "input_constraints")


def _run(cfg, build, **kw):
    lines: list[str] = []
    result = run_pipeline(cfg, build, say=lines.append, warn=lambda _m: None, **kw)
    return result, {s.name: s.status for s in result.stages}, lines


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One full run into a module build folder, with the sample logs copied (so touching them is local)."""
    tmp = tmp_path_factory.mktemp("run")
    logs = tmp / "logs"
    shutil.copytree("data", logs, ignore=shutil.ignore_patterns("*.md"))
    text = Path(CONFIG).read_text().replace("[0.90, 0.99, 10]", "[0.90, 0.98, 5]")  # a 5 × 5 sweep grid
    text += f"\nrun:\n  logs: ['{logs}/*.mcap']\n  jobs: 1\n  validation: {{seed: 7, duration: 30.0}}\n"
    cfg_path = tmp / "cfg.yaml"
    cfg_path.write_text(text)
    cfg = load_config(cfg_path)
    result, status, lines = _run(cfg, tmp / "build")
    return {"tmp": tmp, "cfg": cfg, "cfg_text": text, "build": tmp / "build", "logs": logs,
            "status": status, "lines": lines, "result": result}


def test_the_full_pipeline_validates_its_own_controller(built):
    assert built["status"] == {name: "ran" for name in STAGE_NAMES}
    b = built["build"]
    replay = json.loads((b / "replay.json").read_text())
    for name in SECTIONS:
        assert replay[name]["total"] > 1000 and replay[name]["inside"] == replay[name]["total"], name
    assert replay["nominal"] == {"source": "logged", "rebuild_max_diff": 0.0}
    sets = json.loads((b / "sets.json").read_text())
    assert sets["feasible"] is True and all(r["slack"] > 0 for r in sets["condition8"])
    for f in ("report.md", "report.html", "heatmap.png", "figures/fig1_disturbance.png", "figures/fig4_x.png",
              "c/Makefile"):
        assert (b / f).exists(), f
    assert any(line.startswith("report: ") for line in built["lines"])
    assert all(" done in " in line for line in built["lines"] if line.split()[0] in STAGE_NAMES and "running" not in line)


def test_a_second_run_skips_every_stage(built):
    _, status, lines = _run(built["cfg"], built["build"])
    assert status == {name: "skipped" for name in STAGE_NAMES}
    assert sum("skipped (inputs unchanged)" in line for line in lines) == len(STAGE_NAMES)


def test_touching_a_log_reruns_from_ingest_on(built):
    log = sorted(built["logs"].glob("*.mcap"))[0]
    st = log.stat()
    os.utime(log, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    _, status, _ = _run(built["cfg"], built["build"])
    assert status == {name: "ran" for name in STAGE_NAMES}


def test_a_config_change_reruns_the_stages_that_read_it_and_after(built):
    text = built["cfg_text"].replace("epsilon: 1.0e-4", "epsilon: 2.0e-4")
    assert text != built["cfg_text"]
    cfg = parse_config(text, str(built["tmp"] / "cfg.yaml"))
    _, status, _ = _run(cfg, built["build"])
    assert status["ingest"] == "skipped"
    assert all(status[n] == "ran" for n in STAGE_NAMES[STAGE_NAMES.index("sweep"):])
    # --from forces a stage and everything after it
    _, status, _ = _run(cfg, built["build"], start="replay")
    assert [status[n] for n in STAGE_NAMES] == ["skipped"] * STAGE_NAMES.index("replay") + ["ran", "ran"]


def test_each_stage_is_keyed_on_the_sections_it_read(built):
    """The sections come from what each stage read while it ran, not from a hand-kept list: the
    simulator lays the log out by the ``log`` section and states the flight zone of
    ``constraints``, and a change there re-runs it (and replay, which reads ``log`` too)."""
    _run(built["cfg"], built["build"])  # up to date with this config (other tests change it)
    read = {n: json.loads((built["build"] / ".run" / f"{n}.json").read_text())["sections"] for n in STAGE_NAMES}
    assert {"log", "constraints", "simulate", "controller", "tau"} <= set(read["simulate"])
    assert set(read["sets"]) == {"tau", "controller", "constraints", "sets"}
    assert "log" in read["ingest"] and "simulate" not in read["ingest"] and read["report"] == []
    text = built["cfg_text"] + "simulate:\n  gust_sigma: 0.031\n"  # the default is 0.03
    _, status, _ = _run(parse_config(text, str(built["tmp"] / "cfg.yaml")), built["build"])
    first = STAGE_NAMES.index("simulate")
    assert [status[n] for n in STAGE_NAMES[:first]] == ["skipped"] * first  # none of them reads `simulate`
    assert all(status[n] == "ran" for n in STAGE_NAMES[first:])


def test_a_copied_build_folder_keeps_its_cache(built, tmp_path):
    _run(built["cfg"], built["build"])  # up to date with this config (other tests change it)
    b = tmp_path / "moved"
    shutil.copytree(built["build"], b)
    _, status, _ = _run(built["cfg"], b)
    assert status == {name: "skipped" for name in STAGE_NAMES}


def test_a_failed_validation_gates_every_run(built, tmp_path):
    """Strong gusts in the validation flight only (the identification logs are files): W no longer
    covers the flight, the run still writes the report, then exits 1 — and so does a rerun."""
    b = tmp_path / "gusty"
    shutil.copytree(built["build"], b)
    gusty = tmp_path / "gusty.yaml"
    gusty.write_text(built["cfg_text"] + "simulate:\n  gust_sigma: 0.3\n  gust_max: 0.9\n")
    cfg = load_config(gusty)
    with pytest.raises(CheckFailed, match="more residuals outside W than its coverage allows"):
        _run(cfg, b)
    replay = json.loads((b / "replay.json").read_text())
    assert replay["disturbance"]["events"] and (b / "report.md").stat().st_mtime_ns >= (b / "replay.json").stat().st_mtime_ns
    with pytest.raises(CheckFailed, match="more residuals outside W than its coverage allows"):
        _, status, _ = _run(cfg, b)


def test_the_paper_law_on_osqp_runs_without_c_code(built, tmp_path):
    """controller.law and controller.solver are read by export and after; the C code exists for DAQP
    only, so with osqp run.c_code is skipped (not an error) and the stale c/ folder is not an output."""
    b = tmp_path / "osqp"
    shutil.copytree(built["build"], b)
    shutil.rmtree(b / "c")
    text = built["cfg_text"].replace("  R: 5.0 ", "  law: paper\n  solver: osqp\n  R: 5.0 ", 1)
    assert text != built["cfg_text"]
    cfg = parse_config(text, str(built["tmp"] / "cfg.yaml"))
    lines: list[str] = []
    try:  # the flight differs under the other law: W's stated coverage may let a residual out (exit 1)
        run_pipeline(cfg, b, say=lines.append, warn=lambda _m: None)
    except CheckFailed:
        pass
    export = [ln for ln in lines if ln.startswith("export") and "done" in ln]
    assert export and "C code" not in export[0], lines
    ctl = json.loads((b / "controller.json").read_text())
    assert ctl["law"] == "paper" and ctl["solver"]["name"] == "osqp" and not (b / "c").exists()
