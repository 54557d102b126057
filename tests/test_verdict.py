"""The replay's verdict (docs/design.md §2, ``replay.json`` ``verdict``): the guarantee (X, U, the tube:
any sample outside fails) apart from W's coverage (a one-sided binomial test of the runs of residuals
outside W against the stated coverage), what a simulated validation flight records, and that the CLI,
replay.json and the report say the same."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

import replay_helpers as rh
import report_helpers as rhp
from tbmpc_cli.cli import app
from tbmpc_cli.core.artifacts import write_json_artifact
from tbmpc_cli.core.config import load_config
from tbmpc_cli.replay.checks import coverage_test, flight_sentence, judge, outside_runs
from tbmpc_cli.replay.data import Section
from tbmpc_cli.stages import replay as replay_stage
from tbmpc_cli.stages.replay import flight_record, load_replay
from tbmpc_cli.stages.report import write_report

from paper import CONFIG


def tail(k: int, n: int, p: float) -> float:
    """P(Bin(n, p) ≥ k), summed here exactly."""
    return 1.0 - sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k))


def section(total: int, events: list[tuple[str, int]]) -> Section:
    return Section(total=total, inside=total - len(events), max_excess=0.01 if events else 0.0,
                   events=[{"axis": a, "k": k, "t": 0.05 * k, "excess": 0.01} for a, k in events])


def clean(total: int = 2386) -> dict[str, Section]:
    return {name: section(total, []) for name in ("disturbance", "tube", "state_constraints", "input_constraints")}


def test_runs_of_consecutive_outside_residuals_count_once_per_axis():
    ev = [{"axis": "x", "k": k} for k in (5, 6, 7, 20, 22)] + [{"axis": "y", "k": 6}, {"axis": "y", "k": 7}]
    assert outside_runs(ev) == 3 + 1  # x: 5–7, 20, 22; y: 6–7 (the same steps on another axis are another run)
    assert outside_runs([]) == 0


def test_one_residual_outside_W_at_coverage_0999_is_consistent():
    """The flight of the brief: 1 of 2386 outside W, W stated at 0.999 (predicted 0.098 %)."""
    secs = clean()
    secs["disturbance"] = section(2386, [("x", 917)])
    v = judge(secs, {"target": 0.999, "predicted_outside": 0.00098})
    c = v.coverage
    assert (c.n, c.outside, c.runs, c.allowed) == (2386, 1, 1, pytest.approx(0.001))
    assert c.p_value == pytest.approx(1 - 0.999**2386, rel=1e-9) == pytest.approx(0.9081, abs=1e-4)
    assert c.consistent and v.guarantee_ok and v.ok and v.reasons() == []
    assert not secs["disturbance"].ok  # the section alone would have failed the flight
    assert "consistent with it" in c.sentence() and "1 of 2386 residuals outside W in 1 run" in c.sentence()


def test_many_separate_excursions_fail_the_coverage_and_a_burst_counts_once():
    secs = clean()
    secs["disturbance"] = section(2386, [("x", 100 * i) for i in range(1, 13)])  # 12 separate steps
    v = judge(secs, {"target": 0.999})
    assert v.coverage.runs == 12
    assert v.coverage.p_value == pytest.approx(tail(12, 2386, 0.001), rel=1e-6)
    assert v.coverage.p_value < 1e-4 and not v.coverage.consistent
    assert v.guarantee_ok and not v.ok
    assert v.reasons() == [f"more residuals outside W than its coverage allows (12 run(s), p = {v.coverage.p_value:.3g} < 0.01)"]
    # the same 12 residuals in one run of consecutive steps (one held-back command): one event
    secs["disturbance"] = section(2386, [("x", k) for k in range(500, 512)])
    v = judge(secs, {"target": 0.999})
    assert (v.coverage.outside, v.coverage.runs) == (12, 1)
    assert v.coverage.consistent and v.ok
    assert v.coverage.p_value_residuals == pytest.approx(tail(12, 2386, 0.001), rel=1e-6)  # the raw count would fail


def test_the_guarantee_fails_on_any_excess_whatever_the_coverage():
    secs = clean()
    secs["tube"] = section(2386, [("y", 40)])
    v = judge(secs, {"target": 0.999})
    assert v.coverage.consistent and not v.guarantee_ok and not v.ok
    assert v.guarantee_failed == ["tube"] and v.reasons() == ["the guarantee fails in tube"]
    assert v.guarantee_sentence().startswith("FAILS: samples outside in tube (1 of 2386")


def test_without_a_stated_coverage_W_claims_every_residual():
    secs = clean(800)
    assert judge(secs, None).ok  # nothing outside: nothing to test
    secs["disturbance"] = section(800, [("x", 3)])
    c = judge(secs, None).coverage
    assert (c.allowed, c.p_value, c.consistent) == (0.0, 0.0, False)
    # the predicted fraction stands in when no coverage is stated
    c = coverage_test(secs["disturbance"], None, 0.002)
    assert c.allowed == 0.002 and c.p_value == pytest.approx(tail(1, 800, 0.002))


def _raw_and_ds(metadata: dict[str, str], topics: tuple[str, ...] = ("/cmd_vel",)):
    raw = SimpleNamespace(topics={t: "x" for t in topics}, format="MCAP (cdr)")
    src = {"format": "MCAP (cdr)", "metadata": metadata,
           "topics": {"command": {"topic": "/cmd_vel", "type": "geometry_msgs/msg/Twist"}}}
    return raw, SimpleNamespace(meta={"sources": [src]})


def test_a_simulated_log_records_the_plant_of_its_config(tmp_path):
    cfg = load_config(CONFIG)
    digest = cfg.section_digest("tau", "controller", "simulate")
    meta = {"tbmpc.simulator": "tbmpc 0.1.0", "tbmpc.scenario": "validation", "tbmpc.seed": "7",
            "tbmpc.config": str(CONFIG), "tbmpc.config_sha256": digest}
    fl = flight_record(*_raw_and_ds(meta), cfg)
    assert fl["simulated"] and fl["evidence"] == "metadata tbmpc.simulator"
    assert fl["plant"]["parameters"]["euler_angle_max"] == 0.52 and fl["plant"]["non_default"] == {}
    text = flight_sentence(fl)
    assert text.startswith("SIMULATED by tbmpc 0.1.0 (scenario validation, seed 7")
    assert "every parameter at the simulator's default" in text and "drag_linear = 0.6 1/s" in text
    # another simulate section: named as not at the defaults
    other = tmp_path / "c.yaml"
    other.write_text(Path(CONFIG).read_text() + "\nsimulate:\n  drag_linear: 0.8\n  delay: [0.0, 0.01]\n")
    cfg2 = load_config(other)
    meta2 = {**meta, "tbmpc.config_sha256": cfg2.section_digest("tau", "controller", "simulate")}
    fl2 = flight_record(*_raw_and_ds(meta2), cfg2)
    assert fl2["plant"]["non_default"] == {"drag_linear": 0.8, "delay": [0.0, 0.01]}
    assert "not at the defaults: drag_linear = 0.8, delay = [0, 0.01]" in flight_sentence(fl2)
    # the log was simulated from a config that is not this one: parameters unknown, said so
    fl3 = flight_record(*_raw_and_ds(meta), cfg2)
    assert fl3["plant"]["parameters"] is None and "sha256 differs" in fl3["plant"]["note"]
    # a format without metadata: the simulator's truth topic gives it away; a recorded log is not simulated
    assert flight_record(*_raw_and_ds({}, ("/cmd_vel", "/sim/truth")), cfg)["evidence"] == "topic /sim/truth"
    rec = flight_record(*_raw_and_ds({}), cfg)
    assert rec["simulated"] is False and flight_sentence(rec).startswith("a recorded log (MCAP (cdr)")


# --------------------------------------------------------------------------- the replay on real log files


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Flights of the paper's model under the TBMPC with small velocity kicks just outside W (the tube
    absorbs them): one kick, and twelve separate ones, each on both axes at once (tests/replay_helpers.py)."""
    tmp = tmp_path_factory.mktemp("verdict")
    cfg_path = rh.replay_config(tmp)
    art, ctl = rh.controller_for(load_config(cfg_path), tmp)
    kick = np.array([0.0, 0.03, 0.0])
    rh.write(rh.fly(art, n=400, seed=3, kicks={200: kick})[1], tmp / "one.mcap")
    rh.write(rh.fly(art, n=400, seed=3, kicks={25 * i: kick for i in range(2, 14)})[1], tmp / "twelve.mcap")
    return {"tmp": tmp, "cfg": cfg_path, "ctl": ctl}


@pytest.fixture()
def stated(monkeypatch):
    """The design's disturbance.json states coverage 0.999 (as tbmpc hull writes it)."""
    monkeypatch.setattr(replay_stage, "stated_coverage",
                        lambda controller: ({"target": 0.999, "predicted_outside": 0.00098, "block": {"by": "log"}},
                                            Path("disturbance.json")))


def _replay(logs, name: str, *extra: str):
    out = logs["tmp"] / f"{name}.json"
    res = CliRunner().invoke(app, ["replay", str(logs["tmp"] / f"{name}.mcap"), "--controller", str(logs["ctl"]),
                                   "--config", str(logs["cfg"]), "--out", str(out), *extra])
    return res, out


def test_one_residual_outside_W_with_the_tube_intact_passes_with_exit_0(logs, stated):
    res, out = _replay(logs, "one", "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    doc = json.loads(out.read_text())
    assert [(e["axis"], e["k"]) for e in doc["disturbance"]["events"]] == [("x", 200), ("y", 200)]
    for key in ("tube", "state_constraints", "input_constraints"):
        assert doc[key]["inside"] == doc[key]["total"]
    v = doc["verdict"]
    assert v == summary["verdict"] and doc["ok"] is True and summary["ok"] is True
    assert v["guarantee"] == {"ok": True, "checks": ["tube", "state_constraints", "input_constraints"], "failed": []}
    n = doc["disturbance"]["total"]
    assert (v["coverage"]["outside"], v["coverage"]["runs"], v["coverage"]["n"]) == (2, 2, n)  # a run per axis
    assert v["coverage"]["p_value"] == pytest.approx(tail(2, n, 0.001), rel=1e-9) == pytest.approx(0.186, abs=2e-3)
    assert v["coverage"]["consistent"]
    # the log (written by the test's writer with /sim/truth) is recorded as simulated, its plant unknown
    assert doc["flight"]["simulated"] and doc["flight"]["evidence"] == "topic /sim/truth"
    assert doc["flight"]["plant"]["parameters"] is None
    res, _ = _replay(logs, "one")
    assert res.exit_code == 0
    assert f"coverage of W: 2 of {n} residuals outside W in 2 run(s)" in res.stdout and "consistent with it" in res.stdout
    assert res.stdout.strip().splitlines()[-1] == "verdict: PASS"
    assert load_replay(out, series=False).ok


def test_twelve_separate_excursions_fail_the_coverage_alone_exit_1(logs, stated):
    res, out = _replay(logs, "twelve")
    assert res.exit_code == 1, res.output
    doc = json.loads(out.read_text())
    v = doc["verdict"]
    assert v["guarantee"]["ok"] and not v["coverage"]["consistent"] and doc["ok"] is False
    n = doc["disturbance"]["total"]
    assert v["coverage"]["runs"] == 24 and v["coverage"]["p_value"] == pytest.approx(tail(24, n, 0.001), rel=1e-6)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "more residuals outside W than its coverage allows (24 run(s)" in err[0]
    assert "the guarantee" not in err[0]
    assert "verdict: FAIL" in res.stdout


def test_the_report_says_what_replay_json_says(logs, stated, tmp_path):
    """A build whose replay is the one-kick flight: the report's first line is the replay's verdict,
    and its first screen says the validation flight was simulated."""
    _replay(logs, "one")
    root = tmp_path / "b"
    rhp.write_build(root)
    doc = json.loads((logs["tmp"] / "one.json").read_text())
    secs = {k: doc[k] for k in ("disturbance", "tube", "state_constraints", "input_constraints")}
    extra = {k: doc[k] for k in ("verdict", "flight", "coverage", "tolerance", "log", "axes", "ok", "nominal")}
    write_json_artifact(root / "replay.json", "tbmpc.replay/1", {**secs, **extra})
    shutil.rmtree(root / "figures")
    res = write_report(root)
    assert res.ok is True
    md = res.markdown.read_text()
    lines = [line for line in md.splitlines() if line.strip()]
    n = doc["disturbance"]["total"]
    assert lines[1].startswith("Validation: PASS — guarantee (X, U, tube: any sample outside fails) held")
    assert f"W's coverage consistent: 2 of {n} residuals outside W (2 run(s))" in lines[1]
    assert lines[2].startswith("Validation flight: SIMULATED by tbmpc") and "not about a vehicle" in lines[2]
    assert "| validation flight | SIMULATED" in md


def test_an_all_zero_twist_is_named_by_what_the_log_says(logs, tmp_path):
    """The warning names the topic, its message type and what is done, not a vehicle, and not
    "identification" (a replay does not identify)."""
    from tbmpc_cli.stages.export import load_controller

    art = load_controller(logs["ctl"])
    _, rec = rh.fly(art, n=120, seed=4)
    rec.cmd.data[40:50] = 0.0
    rh.write(rec, tmp_path / "hover.mcap")
    warnings: list[str] = []
    replay_stage.run_replay(tmp_path / "hover.mcap", logs["ctl"], load_config(logs["cfg"]), tmp_path / "r.json",
                            on_warning=warnings.append)
    (hover,) = [w for w in warnings if "all-zero Twist" in w]
    assert "topic '/cmd_vel' (geometry_msgs/msg/Twist): 10 grid sample(s)" in hover
    assert "flagged auto_hover, so not used as data (log.exclude_auto_hover: false keeps them)" in hover
    assert "AR.Drone" not in hover and "identification" not in hover
