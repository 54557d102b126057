"""tbmpc replay on real log files.

The flights are the paper's linear model under the TBMPC, logged with pose,
velocity, commands, /tbmpc/reference and /tbmpc/nominal on the τ grid
(tests/replay_helpers.py), so the disturbance realisations the replay computes
must equal the injected ones and every event is known in advance.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.replay import load_replay, run_replay

import replay_helpers as rh

N_STEPS = 400
KICK_STEPS = (150, 151, 260)
KICK = np.array([0.0, 0.8, 0.0])  # a velocity kick [m/s] far outside W


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replay")
    cfg_path = rh.replay_config(tmp)
    cfg = load_config(cfg_path)
    art, ctl = rh.controller_for(cfg, tmp)
    clean, rec = rh.fly(art, n=N_STEPS, seed=1)
    rh.write(rec, tmp / "clean.mcap")
    rh.write(rec, tmp / "no-nominal.mcap", skip=["nominal"])
    kicked, krec = rh.fly(art, n=N_STEPS, seed=1, kicks={k: KICK for k in KICK_STEPS})
    rh.write(krec, tmp / "kicked.mcap")
    return {"tmp": tmp, "cfg_path": cfg_path, "cfg": cfg, "art": art, "ctl": ctl, "clean": clean, "kicked": kicked}


def _cli(env, log: str, out: str, *extra: str):
    args = ["replay", str(env["tmp"] / log), "--controller", str(env["ctl"]), "--config", str(env["cfg_path"]),
            "--out", str(env["tmp"] / out), *extra]
    return CliRunner().invoke(app, args)


def test_a_flight_inside_W_holds_every_section_and_exits_0(env):
    res = _cli(env, "clean.mcap", "clean.json", "--json")
    assert res.exit_code == 0, res.output
    doc = load_replay(env["tmp"] / "clean.json")
    for name in ("disturbance", "tube", "state_constraints", "input_constraints"):
        sec = doc.sections[name]
        assert sec.total > 0.9 * 2 * N_STEPS and sec.inside == sec.total and sec.events == []
    assert doc.nominal_source == "logged" and doc.ok
    # the replay's W_k^m are the disturbances the flight injected (exact states in the log, up to
    # ROS time: stamps near 1.7e9 s round to whole nanoseconds, and interpolating at the grid
    # times then moves a state by its rate times ~100 ns)
    for axis in ("x", "y"):
        s = doc.traces[axis]
        np.testing.assert_allclose(s.W_meas, env["clean"].w[axis][s.W_k], atol=1e-7, rtol=0)
        np.testing.assert_allclose(s.X, env["clean"].X[axis][: len(s.t)], atol=1e-7, rtol=0)


def test_the_rebuilt_nominal_equals_the_logged_one(env, tmp_path):
    logged = run_replay(env["tmp"] / "clean.mcap", env["ctl"], env["cfg"], tmp_path / "a.json")
    assert logged.nominal_source == "logged" and logged.rebuild_max_diff is not None
    assert logged.rebuild_max_diff <= 1e-9
    rebuilt = run_replay(env["tmp"] / "no-nominal.mcap", env["ctl"], env["cfg"], tmp_path / "b.json")
    assert rebuilt.nominal_source == "rebuilt"
    for axis in ("x", "y"):
        a, b = logged.traces[axis], rebuilt.traces[axis]
        np.testing.assert_array_equal(a.controlled, b.controlled)
        c = a.controlled
        np.testing.assert_allclose(b.Xbar[c], a.Xbar[c], atol=1e-9, rtol=0)
        np.testing.assert_allclose(b.Ubar[c], a.Ubar[c], atol=1e-9, rtol=0)
    assert {k: s.to_dict() for k, s in rebuilt.sections.items()} == {k: s.to_dict() for k, s in logged.sections.items()}


def test_a_kick_outside_W_is_found_at_exactly_its_steps_and_exits_1(env):
    res = _cli(env, "kicked.mcap", "kicked.json")
    assert res.exit_code == 1, res.output
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.output
    assert "the guarantee fails in tube" in res.stderr and "more residuals outside W than its coverage allows" in res.stderr
    doc = json.loads((env["tmp"] / "kicked.json").read_text())
    events = doc["disturbance"]["events"]
    assert sorted((e["axis"], e["k"]) for e in events) == sorted((a, k) for a in ("x", "y") for k in KICK_STEPS)
    assert all(e["t"] == pytest.approx(e["k"] * 0.05) for e in events)
    assert doc["disturbance"]["max_excess"] > 0.5
    # never before the kicks; the error leaves Z once the burst of two kicks (1.6 m/s, more than
    # Z's velocity extent) has entered it: at the step after the second kick
    tube = doc["tube"]["events"]
    assert tube and min(e["k"] for e in tube) == KICK_STEPS[1] + 1
    assert doc["tube"]["inside"] < doc["tube"]["total"]


def test_bad_inputs_are_one_line_exit_2_and_write_nothing(env, tmp_path):
    rh.write(rh.fly(env["art"], n=20, seed=2)[1], tmp_path / "noref.mcap", skip=["reference", "nominal"])
    cfg_path = env["cfg_path"]
    cases = {
        "noref": ["replay", str(tmp_path / "noref.mcap"), "--controller", str(env["ctl"])],
        "missing log": ["replay", str(tmp_path / "nope.mcap"), "--controller", str(env["ctl"])],
        "tampered controller": ["replay", str(env["tmp"] / "clean.mcap"), "--controller", str(tmp_path / "c.json")],
    }
    doc = json.loads(Path(env["ctl"]).read_text())
    doc["K"][0][0] = -0.6
    (tmp_path / "c.json").write_text(json.dumps(doc))
    expect = {"noref": "/tbmpc/reference", "missing log": "nope.mcap", "tampered controller": "checksum"}
    for name, args in cases.items():
        res = CliRunner().invoke(app, [*args, "--config", str(cfg_path), "--out", str(tmp_path / "r.json")])
        assert res.exit_code == 2, (name, res.output)
        err = [line for line in res.stderr.splitlines() if not line.startswith("warning:")]
        assert len(err) == 1 and expect[name] in err[0] and "Traceback" not in res.output, (name, err)
        assert not (tmp_path / "r.json").exists()


def test_topic_times_meet_the_grid_through_the_receive_clock():
    """t + median(log − t) − m_g: a boot clock (grid) and header stamps (topic) of one flight, each with
    its own receive latency; one time source shared: unchanged but for the command's clock_offset."""
    from tbmpc_cli.replay.nominal import GridClock, onto_grid_clock

    boot, ros = 10_000_000_000, 1_700_000_000_000_000_000  # the same instant on both clocks, ns
    src = {"grid_start_ns": boot, "clock": {"command": {"topic": "/sp", "time_source": "px4 timestamp",
                                                      "clock_offset_s": 0.0, "receive_minus_stamp_s": (ros - boot) * 1e-9}}}
    grid = GridClock.from_source(src, 5.0)
    assert (grid.time_source, grid.end_ns) == ("px4 timestamp", boot + 5_000_000_000)
    t = ros + np.arange(0, 100) * 50_000_000  # header stamps every τ
    log = t + 3_000_000 + (np.arange(100) % 3) * 1_000_000  # received 3..5 ms later (median 4 ms)
    on_grid, c = onto_grid_clock("/ref", t, log, "header", grid)
    assert c.receive_minus_time_s == pytest.approx(0.004, abs=1e-9)
    np.testing.assert_allclose((on_grid - boot) * 1e-9, np.arange(100) * 0.05 + 0.004, atol=1e-6)
    assert c.log_range_s == pytest.approx(((ros + 3_000_000) * 1e-9, float(log.max()) * 1e-9))
    # the grid on log time with a clock_offset of 0.2 s: a log-time topic is shifted by it, nothing else
    grid = GridClock.from_source({"grid_start_ns": ros, "clock": {"command": {
        "topic": "/cmd_vel", "time_source": "log", "clock_offset_s": 0.2, "receive_minus_stamp_s": None}}}, 5.0)
    assert grid.receive_minus_time_s == pytest.approx(-0.2)
    on_grid, c = onto_grid_clock("/nominal", log, log, "log", grid)
    np.testing.assert_array_equal(on_grid, log + 200_000_000)
    assert c.shift_ns == 200_000_000 and "same time source" in c.rule
    # no clock entry (an older dataset): the grid is taken to run on the receive time
    assert GridClock.from_source({"grid_start_ns": ros}, 1.0).time_source == "log"


def test_waypoints_are_read_into_the_control_frame():
    from tbmpc_cli.replay.nominal import waypoints_in_control_frame

    xy = np.array([[1.0, 0.0]] * 3)
    out = waypoints_in_control_frame(xy, ["control", "heading", "world"], yaw=0.5, control_yaw=0.2)
    np.testing.assert_allclose(out[0], [1.0, 0.0])  # per control axis: as logged
    np.testing.assert_allclose(out[1], [np.cos(0.3), np.sin(0.3)])  # heading ψ = 0.5 -> control ψ_c = 0.2
    np.testing.assert_allclose(out[2], [np.cos(-0.2), np.sin(-0.2)])  # world -> control: Rz(−ψ_c)
