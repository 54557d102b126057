"""Real flights in, a controller out: the traps of real PX4 flights, reproduced by the simulator, end to end.

* a yawing flight (ψ̇ up to 1 rad/s) identifies as well as the same flight at a constant heading (the
  control frame: both states of a pair in one frame), and its model is the simulator's;
* a PX4 flight with every trap — yawing while it moves, a drifting EKF height with a tilted vehicle on
  the ground, takeoff and landing, a mid-flight climb, a hover tilt bias, a steady wind and an
  attitude-loop lag — goes through ``tbmpc inspect --write-config`` then ``tbmpc run`` with no hand
  edit to a controller and a report; ground and takeoff/landing are flagged within 0.5 s of the truth;
* a flight that turns 90° during a waypoint sequence keeps X, U and the tube, and replay says so.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import parse_config
from tbmpc_cli.ident.identify import identify
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.sim.topics import BOOT_OFFSET_S
from tbmpc_cli.sim.vehicle import AxisParams, continuous_linearization, discretize
from tbmpc_cli.stages.ingest import ingest_logs, load_dataset
from tbmpc_cli.stages.simulate import simulate_to_log

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

#: the traps of the real PX4 flights (simulate section keys, tbmpc_cli.core.config.SimulateConfig)
TRAPS = {
    "yaw_rate": 0.8, "yaw_period": 15.0,  # the heading swings through 3.8 rad at up to 0.8 rad/s
    "ground": {"enabled": True, "before": 4.0, "after": 4.0, "tilt": [0.22, 0.0]},
    "height_drift": [0.6, 0.02], "altitude_steps": [[30.0, 2.0], [50.0, 1.2]],  # climbs at 0.5 m/s mid-flight
    "tilt_bias": [0.0105, -0.0100], "wind": [0.02, -0.01],
    "attitude_lag": 0.03, "delay": [0.04, 0.04],  # 60-80 ms from set-point to tilt
}


def _config(base: str, simulate: dict, **top) -> dict:
    doc = yaml.safe_load((ROOT / "pipelines" / base).read_text())
    doc.setdefault("simulate", {}).update(simulate)
    doc.update(top)
    return doc


# --------------------------------------------------------------------------- yaw: same-frame pairs


def test_a_yawing_flight_identifies_as_a_constant_heading_one(tmp_path):
    """ψ̇ = 1 rad/s · sin(2π t / 12 s) against ψ constant, same seed: the position residual RMS within
    1.5× of the constant heading's, and the model within 10 % of the simulator's zero-order-hold
    discretisation (entry by entry, and its 20-step position response to a unit input)."""
    out = {}
    for label, rate in (("constant", 0.0), ("yawing", 1.0)):
        cfg = parse_config(yaml.safe_dump(_config("ardrone2.yaml", {"delay": [0.0, 0.0], "yaw_rate": rate,
                                                                     "yaw_period": 12.0})))
        log = tmp_path / f"{label}.mcap"
        simulate_to_log(cfg, "identification", 1, 90.0, log)
        ds = ingest_logs([log], cfg)
        out[label] = (identify(ds, alpha=1.0, beta=1.0), cfg)
    (const, cfg), (yawing, _) = out["constant"], out["yawing"]
    assert yawing.model.residual_rms[0] <= 1.5 * const.model.residual_rms[0]
    Ac, Bc = continuous_linearization(AxisParams.from_config(cfg.simulate))
    A, B = discretize(Ac, Bc, cfg.tau)
    for r in (const, yawing):
        Ai, Bi = r.model.A, r.model.B
        for (i, j) in ((0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
            assert Ai[i, j] == pytest.approx(A[i, j], rel=0.10), (i, j, Ai[i, j], A[i, j])
        assert Bi[2, 0] == pytest.approx(B[2, 0], rel=0.10)

        def step(A_: np.ndarray, B_: np.ndarray) -> float:
            x = np.zeros(A_.shape[0])
            for _ in range(20):
                x = A_ @ x + B_[:, 0]
            return float(x[0])

        assert step(Ai, Bi) == pytest.approx(step(A, B), rel=0.10)


# --------------------------------------------------------------------------- a PX4 flight with every trap


@pytest.fixture(scope="module")
def trap_run(tmp_path_factory):
    """Two PX4 identification flights with every trap (px4_msgs MCAP, ULog topic names), then what a new
    user does: ``tbmpc inspect LOGS --write-config my.yaml``, ``tbmpc run my.yaml``."""
    tmp = tmp_path_factory.mktemp("traps")
    doc = _config("px4.yaml", TRAPS, name="px4traps")
    sim_cfg = tmp / "sim.yaml"
    sim_cfg.write_text(yaml.safe_dump(doc, sort_keys=False))
    logs = []
    for seed in (1, 2):
        log = tmp / f"flight{seed}.mcap"
        res = CliRunner().invoke(app, ["-q", "simulate", "--config", str(sim_cfg), "--seed", str(seed),
                                       "--duration", "75", "--out", str(log)])
        assert res.exit_code == 0, res.output
        logs.append(log)
    my = tmp / "my.yaml"
    ins = CliRunner().invoke(app, ["inspect", *map(str, logs), "--write-config", str(my)])
    assert ins.exit_code == 0, ins.output
    written = yaml.safe_load(my.read_text())  # used as written: tbmpc run flies its validation on the template's plant
    build = tmp / "build"
    run = CliRunner().invoke(app, ["run", str(my), "--build", str(build)])
    return {"tmp": tmp, "logs": logs, "my": my, "written": written, "build": build, "run": run, "sim_doc": doc}


def test_inspect_then_run_on_a_px4_flight_with_every_trap_gives_a_controller(trap_run):
    run, build, written = trap_run["run"], trap_run["build"], trap_run["written"]
    assert run.exit_code == 0, run.output
    assert (build / "controller.json").is_file() and (build / "report.md").is_file()
    # the starter config fits the vehicle: U in radians, the landed topic, no AR.Drone wording
    text = trap_run["my"].read_text()
    assert written["log"]["airborne"]["landed_topic"] == "vehicle_land_detected"
    assert written["log"]["command"]["x"] == "-pitch_body" and written["log"]["command"]["y"] == "-roll_body"
    assert "AR.Drone" not in text.split("constraints:")[0] and "WiFi" not in text
    # the validation flight held X, U and the tube on every step
    rep = json.loads((build / "replay.json").read_text())
    for section in ("tube", "state_constraints", "input_constraints"):
        assert rep[section]["total"] > 1000 and rep[section]["inside"] == rep[section]["total"], section
    # the trim is identified per axis and reported (a body-frame bias turns with the heading, so in the
    # control frame of a yawing flight it is no constant: only its share of W is stated)
    model = json.loads((build / "model.json").read_text())
    assert set(model["trim"]["per_axis"]) == {"x", "y"} and model["trim"]["kept_in_W"]


@pytest.mark.parametrize("method", ["landed topic", "per-end levels"])
def test_ground_and_takeoff_landing_flagged_within_half_a_second(trap_run, method):
    """The drifting height (+0.6 m before takeoff, +0.02 m after landing) with the vehicle tilted 0.22 rad
    on the ground: ground samples are those before the true takeoff and after the true landing (to 0.5 s),
    and no mid-flight sample — the two climbs between waypoints among them — is takeoff/landing; from the
    log's landed flag (the starter config's) and, without it, from one ground level per end."""
    if method == "landed topic":
        ds = load_dataset(trap_run["build"] / "dataset.npz")
    else:
        doc = yaml.safe_load(trap_run["my"].read_text())
        del doc["log"]["airborne"]["landed_topic"]
        ds = ingest_logs(trap_run["logs"], parse_config(yaml.safe_dump(doc)))
    assert all(s["airborne"]["method"] == method for s in ds.meta["sources"])
    margin = trap_run["written"]["log"].get("airborne", {}).get("margin", 1.0)
    # the PX4 topics' clock is the simulated boot time: ROS time − simulate.start_time + BOOT_OFFSET_S
    start_time = trap_run["sim_doc"]["simulate"].get("start_time", 1.7e9)
    starts = [s["grid_start_unix"] - s["t_offset"] - BOOT_OFFSET_S + start_time for s in ds.meta["sources"]]
    for i, log in enumerate(trap_run["logs"]):
        md = read_log(log, set()).metadata
        t_to, t_air = float(md["tbmpc.takeoff_time"]), float(md["tbmpc.airborne_time"])
        t_desc, t_land = float(md["tbmpc.descent_time"]), float(md["tbmpc.landing_time"])
        seg = np.isin(ds.segment, [s["id"] for s in ds.meta["segments"] if s["source"] == i])
        t = starts[i] + ds.t[seg]
        fl = ds.extra["flags"][seg]
        ground = (fl & F.GROUND) != 0
        truth_ground = (t < t_to) | (t > t_land)
        far = (np.abs(t - t_to) > 0.5) & (np.abs(t - t_land) > 0.5)
        assert np.array_equal(ground[far], truth_ground[far])
        assert ground.any() and truth_ground.any()
        mid = (t > t_air + margin + 0.5) & (t < t_desc - margin - 0.5)
        assert mid.sum() > 500
        assert not np.any(fl[mid] & F.TAKEOFF_LANDING)  # the climbs at 30 s and 50 s are mid-flight


def test_a_flight_that_turns_90_degrees_keeps_the_tube_and_replay_says_so(trap_run, tmp_path):
    """The controller of the trap run flies a waypoint sequence while the vehicle turns a quarter turn
    (and back, later): X, U and the tube hold on every step and tbmpc replay exits 0."""
    doc = dict(trap_run["written"])
    sim = dict(doc.get("simulate", {}))
    sim.update({"yaw_rate": 0.0, "yaw_turns": [[8.0, math.pi / 2], [30.0, -math.pi / 2]], "yaw_turn_rate": 0.5})
    doc["simulate"] = sim
    cfg_path = tmp_path / "turn.yaml"
    cfg_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    log = tmp_path / "turn.mcap"
    build = trap_run["build"]
    summary = simulate_to_log(parse_config(cfg_path.read_text(), str(cfg_path)), "validation", 11, 45.0, log,
                              controller=build / "controller.json")
    lo, hi = summary["yaw_range"]
    assert hi - lo == pytest.approx(math.pi / 2, abs=0.05)  # the heading turned a quarter turn
    out = tmp_path / "replay.json"
    rep = CliRunner().invoke(app, ["replay", str(log), "--controller", str(build / "controller.json"),
                                   "--config", str(cfg_path), "--out", str(out), "--json"])
    assert rep.exit_code == 0, rep.output
    r = json.loads(out.read_text())
    for section in ("tube", "state_constraints", "input_constraints"):
        assert r[section]["total"] > 700 and r[section]["inside"] == r[section]["total"], section
