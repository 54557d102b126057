"""`tbmpc inspect --write-config`: a starter config that fits the vehicle — constraints from the
airborne flight with the stated margin, U's unit and comments that fit the log's format, an
(alpha, beta) grid that contains the unconstrained fit — on a PX4 ULog and on AR.Drone MCAPs."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.inspect_motion import Envelope, grid_around, nice_up, round_out, starter_bounds
from tbmpc_cli.stages.ingest import ingest_logs
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.sim.topics import _world_velocity

sys.path.insert(0, str(Path(__file__).parent))
from logs_field import px4_topics  # noqa: E402
from test_inspect import with_ground, with_log_section  # noqa: E402
from ulog_writer import write_ulog  # noqa: E402

runner = CliRunner()
SAMPLE = sorted(str(p) for p in Path("data").glob("*.mcap"))[0]
FOREIGN = re.compile(r"(ar\.?drone|wifi|fraction of (the|a) tilt|fraction of euler)", re.I)


def inspect_json(*args: str) -> dict:
    res = runner.invoke(app, ["inspect", *args, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    """A PX4 ULog of a flight simulated with pipelines/px4.yaml's simulator (U the tilt set-point in
    radians, euler_angle_max 1), heading 0 (the world, heading and control frames agree), 6 s on
    the ground first; its starter config as written by inspect."""
    tmp = tmp_path_factory.mktemp("px4starter")
    rec = fly(load_config("pipelines/px4.yaml"), "identification", 3, 30.0, yaw=0.0)
    topics = with_ground(px4_topics(rec, _world_velocity(rec)))
    ulg = write_ulog(tmp / "flight.ulg", topics)
    starter = tmp / "starter.yaml"
    return topics, ulg, starter, inspect_json(str(ulg), "--write-config", str(starter))


def test_px4_starter_has_radian_input_and_no_ardrone_words(px4) -> None:
    _, _, starter, s = px4
    text = starter.read_text()
    assert s["template"].endswith("pipelines/px4.yaml") and s["logs"][0]["input_unit"] == "rad"
    assert FOREIGN.search(text) is None, FOREIGN.search(text)
    assert re.search(r"^  input: [0-9.]+ +# \[rad: the tilt set-point\]", text, re.M)
    assert "scale: 1.0                    # U = sign * scale * field: the tilt set-point [rad]" in text
    cfg = load_config(starter)  # valid for tbmpc run
    assert cfg.log.command.scale == 1.0 and cfg.simulate.euler_angle_max == 1.0
    assert s["starter"]["source"] == "log" and s["starter"]["constraints"]["input"] == cfg.constraints.input


def test_px4_constraints_contain_the_airborne_flight_with_the_margin(px4) -> None:
    topics, ulg, starter, s = px4
    cfg = load_config(starter)
    c = cfg.constraints
    # the airborne flight from the log itself: NED -> ENU, above the ground level by log.airborne.min_height
    lp = topics["vehicle_local_position"]
    enu = np.column_stack([lp["y"], lp["x"], -lp["z"]]).astype(float)
    flying = enu[:, 2] > enu[0, 2] + cfg.log.airborne.min_height
    lo, hi = enu[flying, :2].min(), enu[flying, :2].max()
    margin = 0.25 * (hi - lo) + 0.5
    assert c.position[0] <= lo - margin + 0.01 and c.position[1] >= hi + margin - 0.01
    assert c.position[0] > lo - margin - 0.06 and c.position[1] < hi + margin + 0.06  # rounded out to 0.05 m
    # velocity, tilt and input: 1.5 x the 99th percentile per axis (at least the largest), from the dataset
    ds = ingest_logs([str(ulg)], cfg)
    air = (ds.extra["flags"] & (F.GROUND | F.TAKEOFF_LANDING)) == 0
    assert 0.6 * len(air) < air.sum() < 0.95 * len(air)  # the ground time is not in it
    for key, get in (("velocity", lambda a: ds.X[a][air, 1]), ("angle", lambda a: ds.X[a][air, 2]),
                     ("input", lambda a: ds.U[a][air])):
        want = max(1.5 * max(np.percentile(np.abs(get(a)), 99) for a in "xy"), max(np.abs(get(a)).max() for a in "xy"))
        assert want <= getattr(c, key) <= want * 1.1 + 1e-3, key
    for a in "xy":  # every airborne state and input of the identification flight is in X and U
        X = ds.X[a][air]
        assert c.position[0] < X[:, 0].min() and X[:, 0].max() < c.position[1]
        assert np.abs(X[:, 1]).max() <= c.velocity and np.abs(X[:, 2]).max() <= c.angle
        assert np.abs(ds.U[a][air]).max() <= c.input
    # the tilt set-point is radians: the truth's tilt follows it with unit gain (euler_angle_max 1)
    assert 0.5 < c.input / c.angle < 2.5


def test_px4_grid_contains_the_unconstrained_fit(px4) -> None:
    _, ulg, starter, s = px4
    cfg = load_config(starter)
    ds = ingest_logs([str(ulg)], cfg)
    m = ds.pair_mask()
    rows = {"v": [], "phi": []}
    for i, a in enumerate("xy"):
        X, U, Xn = ds.X[a][:-1][m], ds.U[a][:-1][m], ds.X[a][1:][m]
        one = np.zeros((len(U), 2))
        one[:, i] = 1
        rows["v"].append((np.column_stack([X[:, 1], X[:, 2], U, one]), Xn[:, 1]))
        rows["phi"].append((np.column_stack([X[:, 2], U, one]), Xn[:, 2]))
    fit = {k: np.linalg.lstsq(np.vstack([p for p, _ in r]), np.concatenate([y for _, y in r]), rcond=None)[0][0]
           for k, r in rows.items()}
    assert s["starter"]["unconstrained_fit"]["a_v"] == pytest.approx(fit["v"], abs=1e-9)
    assert s["starter"]["unconstrained_fit"]["a_phi"] == pytest.approx(fit["phi"], abs=1e-9)
    sw = cfg.identification.sweep
    for key, value in (("alpha", fit["v"]), ("beta", fit["phi"])):
        lo, hi, n = getattr(sw, key)
        step = (hi - lo) / (n - 1)
        assert lo + step <= value <= hi - step, (key, value, lo, hi)  # inside, not at the edge
    # the simulated tilt loop (6 /s at tau 0.05 s: 0.74, slowed by the delay) is far below the template's
    # beta grid [0.81, 0.99]: a new grid of its step; alpha's template grid already contains a_v
    assert s["starter"]["grid_kept"] == {"alpha": True, "beta": False}
    assert 0.7 < fit["phi"] < 0.8 and sw.beta[2] == 10 and sw.beta[1] - sw.beta[0] == pytest.approx(0.18)
    assert sw.beta[0] <= cfg.identification.beta <= sw.beta[1] and cfg.identification.beta >= fit["phi"]


def test_ardrone_mcap_keeps_the_paper_constraints_and_the_fraction_unit(tmp_path: Path) -> None:
    starter = tmp_path / "a.yaml"
    s = inspect_json(SAMPLE, "--write-config", str(starter))
    text = starter.read_text()
    assert s["template"].endswith("pipelines/ardrone2.yaml") and s["logs"][0]["input_unit"] == "fraction"
    assert s["starter"]["source"] == "paper"
    c = load_config(starter).constraints
    assert (c.position, c.velocity, c.angle, c.input) == ((-0.6, 1.8), 1.0, 0.3, 0.56)
    assert re.search(r"^  input: 0\.56 +# \[fraction of euler_angle_max\] the paper's", text, re.M)
    assert "a fraction of euler_angle_max in [-1, 1]" in text and "[rad: the tilt set-point]" not in text


def test_ardrone_flight_beyond_the_paper_zone_widens_only_what_it_leaves(tmp_path: Path) -> None:
    cfg = with_log_section(tmp_path, "log:\n  pose: {topic: /vrpn_client_node/ardrone/pose}\n  command: {topic: /cmd_vel}\n")
    far = ", ".join(f"[{0.3 * i:.1f}, {0.3 * i:.1f}]" for i in range(8))  # out to (2.1, 2.1), 0.3 m steps, once
    cfg.write_text(cfg.read_text() + f"simulate:\n  waypoints: [{far}]\n  waypoint_hold: 3.0\n")
    log = tmp_path / "far.mcap"
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--seed", "1", "--duration", "22", "--out", str(log)])
    assert res.exit_code == 0, res.output
    starter = tmp_path / "s.yaml"
    s = inspect_json(str(log), "--write-config", str(starter))
    st = s["starter"]
    assert st["source"] == "paper, widened" and st["origin"] == {"position": "widened", "velocity": "paper",
                                                                 "angle": "paper", "input": "paper"}
    hi = st["envelope"]["position"][1]
    assert hi > 1.8
    c = load_config(starter).constraints
    assert c.position[0] == -0.6 and c.position[1] >= hi + 0.5 and (c.velocity, c.angle, c.input) == (1.0, 0.3, 0.56)
    assert any("leaves the paper's constraints" in n for n in s["notes"])


def test_a_flow_style_template_without_identification_gets_a_grid(tmp_path: Path) -> None:
    """A template with flow-style constraints and no identification section (the paper's values): the
    starter config loads, with the paper's constraints and the grid of the defaults around the fit."""
    template = tmp_path / "t.yaml"
    template.write_text("name: t\ntau: 0.05\ncontroller: {K: [-0.5, -0.4, -1.0], N: 30, Q: [0.8, 1.2, 1.0], R: 5.0}\n"
                        "constraints: {position: [-0.6, 1.8], velocity: 1.0, angle: 0.3, input: 0.56}\n"
                        "log:\n  pose: {topic: /x}\n  command: {topic: /cmd_vel}\n"
                        "sets: {epsilon: 1.0e-4}\n")
    starter = tmp_path / "s.yaml"
    s = inspect_json(SAMPLE, "--template", str(template), "--write-config", str(starter))
    cfg = load_config(starter)
    assert s["starter"]["source"] == "paper" and cfg.constraints.position == (-0.6, 1.8)
    assert cfg.identification.sweep.alpha == (0.9, 0.99, 10) and cfg.sets.epsilon == 1e-4
    assert starter.read_text().count("constraints:") == 1


def test_the_rules_in_numbers() -> None:
    assert [nice_up(x) for x in (0.3749, 0.0603, 7.23, 1.0, 0.56)] == [0.38, 0.061, 7.3, 1.0, 0.56]
    assert round_out(-0.977, 1.85) == (-1.0, 1.85) and round_out(-57.3, 80.2) == (-60.0, 85.0)
    env = Envelope(100, True, (-0.2, 1.0), {"velocity": {"x": (0.2, 0.25), "y": (0.3, 0.31)},
                                            "angle": {"x": (0.05, 0.2), "y": (0.04, 0.05)},
                                            "input": {"x": (0.8, 0.9), "y": (0.1, 0.2)}})
    b = starter_bounds(env, capped_input=True)
    # margin 0.25 * 1.2 + 0.5 = 0.8: [-1.0, 1.8]; 1.5 * 0.3 = 0.45; max(0.075, 0.2) = 0.2; 1.2 capped at 1
    assert b == {"position": (-1.0, 1.8), "velocity": 0.45, "angle": 0.2, "input": 1.0}
    assert starter_bounds(env, capped_input=False)["input"] == 1.2
    assert grid_around(0.972, (0.9, 0.99, 10)) == ((0.9, 0.99, 10), True)
    assert grid_around(0.7652, (0.81, 0.99, 10)) == ((0.64, 0.82, 10), False)
    assert grid_around(0.995, (0.9, 0.99, 10)) == ((0.91, 1.0, 10), False)  # at most 1
    assert grid_around(0.03, (0.9, 0.99, 10)) == ((0.0, 0.09, 10), False)  # at least 0
