"""`tbmpc inspect`: topics, roles, frame and command signs from the motion, and a starter config
that ingests without edits — on the sample logs, a PX4 ULog, a px4_msgs ROS 2 bag and a Y-up rig."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs.flags import GROUND, TAKEOFF_LANDING
from tbmpc_cli.stages.ingest import load_dataset
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.sim.topics import _world_velocity

sys.path.insert(0, str(Path(__file__).parent))
from logs_field import px4_topics  # noqa: E402
from ulog_writer import write_ulog  # noqa: E402

CFG = "pipelines/ardrone2.yaml"
SAMPLES = sorted(str(p) for p in Path("data").glob("*.mcap"))
runner = CliRunner()


def inspect(*args: str):
    res = runner.invoke(app, ["inspect", *args, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def ingest(logs: list[str], cfg: str | Path, out: Path) -> dict:
    res = runner.invoke(app, ["ingest", *logs, "--config", str(cfg), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def with_log_section(tmp: Path, section: str, name: str = "rig.yaml") -> Path:
    """The shipped config with its log: section replaced by ``section``."""
    lines = Path(CFG).read_text().splitlines()
    start = lines.index("log:")
    end = next(i for i in range(start + 1, len(lines)) if lines[i][:1].isalpha())
    p = tmp / name
    p.write_text("\n".join(lines[:start] + section.strip("\n").splitlines() + [""] + lines[end:]) + "\n")
    return p


PX4_ROS2 = """
log:
  frame: ned
  position: {topic: /fmu/out/vehicle_local_position, x: x, y: y, z: z}
  velocity: {topic: /fmu/out/vehicle_local_position, x: vx, y: vy, z: vz}
  attitude: {topic: /fmu/out/vehicle_attitude, q: q}
  command: {topic: /fmu/out/vehicle_attitude_setpoint, x: -pitch_body, y: -roll_body, scale: 1.0}
"""


@pytest.mark.parametrize("log", SAMPLES)
def test_each_sample_log_gives_a_config_that_ingests_like_the_shipped_one(tmp_path: Path, log: str) -> None:
    starter = tmp_path / "starter.yaml"
    s = inspect(log, "--write-config", str(starter))
    cfg = load_config(starter)  # the config loader takes it as written
    assert cfg.log.frame == "enu" and cfg.log.pose.topic == "/vrpn_client_node/ardrone/pose"
    assert cfg.log.pose.up_axis == "z"
    assert (cfg.log.command.topic, cfg.log.command.x, cfg.log.command.y, cfg.log.command.scale) == \
        ("/cmd_vel", "linear.x", "linear.y", 1.0)
    assert cfg.run.logs == (log,) and cfg.controller == load_config(CFG).controller
    mine, shipped = ingest([log], starter, tmp_path / "a.npz"), ingest([log], CFG, tmp_path / "b.npz")
    for k in ("samples", "valid", "usable_pairs", "flagged"):
        assert mine[k] == shipped[k]
    assert s["check"] == {"ok": True, **{k: shipped[k] for k in ("samples", "valid", "usable_pairs", "flagged")}}
    # what was printed is what was written
    assert s["yaml"] in starter.read_text()
    (ins,) = s["logs"]
    fr = ins["frame"]
    assert fr["frame"] == "enu" and fr["up_axis"] == "z" and min(fr["corr_x"], fr["corr_y"]) > 0.8
    ned = next(c for c in ins["frame_candidates"] if c["frame"] == "ned")
    assert max(ned["corr_x"], ned["corr_y"]) < -0.8  # up is down, the body's z points down
    assert fr["rest_tilt_rad"] < 0.02 and fr["vertical_speed_rms"] < 0.01 * fr["horizontal_speed_rms"]
    if "yaw0.5" in log:  # a level body at yaw 0.5 is tilted by 0.5 rad about any other up axis
        others = [c for c in ins["frame_candidates"] if c["up_axis"] != "z"]
        assert len(others) == 2 and all("at rest" in c["rejected"] for c in others)
    assert ins["command"]["x"]["field"] == "linear.x" and ins["command"]["x"]["corr"] > 0.6
    assert 0.0 < ins["command"]["x"]["lag_s"] <= 1.0
    topics = {t["topic"]: t for t in ins["topics"]}
    pose = topics["/vrpn_client_node/ardrone/pose"]
    assert pose["type"] == "geometry_msgs/msg/PoseStamped" and pose["time"] == "header"
    assert 110 < pose["rate_hz"] < 121 and pose["start_s"] == pytest.approx(0.0, abs=0.01)
    assert pose["roles"] == {"pose": {"topic": "/vrpn_client_node/ardrone/pose"}}
    assert topics["/cmd_vel"]["rate_hz"] == pytest.approx(20.0, rel=1e-3) and "command" in topics["/cmd_vel"]["roles"]
    assert topics["/sim/truth"]["roles"] == {} and "position" not in topics["/tbmpc/reference"]["roles"]


def test_all_sample_logs_at_once_match_the_shipped_config(tmp_path: Path) -> None:
    starter = tmp_path / "starter.yaml"
    res = runner.invoke(app, ["inspect", *SAMPLES, "--write-config", str(starter)])
    assert res.exit_code == 0, res.output
    assert "suggested log section:" in res.output and "check: these logs ingest with it: 4803 samples" in res.output
    assert load_config(starter).run.logs == tuple(SAMPLES)
    mine, shipped = ingest(SAMPLES, starter, tmp_path / "a.npz"), ingest(SAMPLES, CFG, tmp_path / "b.npz")
    assert (mine["valid"], mine["usable_pairs"]) == (shipped["valid"], shipped["usable_pairs"])
    a, b = load_dataset(tmp_path / "a.npz"), load_dataset(tmp_path / "b.npz")
    for axis in ("x", "y"):
        np.testing.assert_array_equal(a.X[axis], b.X[axis])


def with_ground(topics: dict, ground_s: float = 6.0, climb_s: float = 2.0, position_every: int = 12) -> dict:
    """PX4 topics with ``ground_s`` s on the ground before the flight (the last ``climb_s`` s a smooth
    climb from z = 0), vehicle_local_position at 1/``position_every`` of the 120 Hz attitude rate
    (10 Hz: PX4's default logging profile), zero set-points on the ground."""
    lp, at, sp = (topics[k] for k in ("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint"))
    rng = np.random.default_rng(0)
    t0, n = int(lp["timestamp"][0]), int(ground_s * 120)
    tg = t0 - np.round(np.arange(n, 0, -1) * 1e6 / 120).astype(np.uint64)
    s = np.clip((tg.astype(float) - (t0 - climb_s * 1e6)) / (climb_s * 1e6), 0.0, 1.0)
    z0 = float(lp["z"][0])
    f32 = np.float32
    noise = lambda: 1e-4 * rng.standard_normal(n)  # noqa: E731
    ground = {"timestamp": tg, "x": (lp["x"][0] + noise()).astype(f32), "y": (lp["y"][0] + noise()).astype(f32),
              "z": (z0 * (0.5 - 0.5 * np.cos(np.pi * s)) + noise()).astype(f32), "vx": np.zeros(n, f32),
              "vy": np.zeros(n, f32), "vz": (z0 * np.pi / (2 * climb_s) * np.sin(np.pi * s)).astype(f32),
              "xy_valid": np.ones(n, np.bool_)}
    m = int(ground_s * 20)
    ts = int(sp["timestamp"][0]) - np.round(np.arange(m, 0, -1) * 1e6 / 20).astype(np.uint64)
    rest = {k: ts if k == "timestamp" else np.repeat(sp[k][:1] * (k == "q_d"), m, axis=0) for k in sp}
    return {"vehicle_local_position": {k: np.concatenate([ground[k], lp[k]])[::position_every] for k in lp},
            "vehicle_attitude": {"timestamp": np.concatenate([tg, at["timestamp"]]),
                                 "q": np.concatenate([np.repeat(at["q"][:1], n, axis=0), at["q"]])},
            "vehicle_attitude_setpoint": {k: np.concatenate([rest[k], sp[k]]) for k in sp}}


@pytest.fixture(scope="module")
def px4_flight(tmp_path_factory):
    """A simulated flight at yaw 1.2 rad as a PX4 ULog (NED, FRD, pitch_body = −U_x, roll_body = −U_y),
    with ground time and a takeoff before it and the position at 10 Hz."""
    tmp = tmp_path_factory.mktemp("px4")
    rec = fly(load_config(CFG), "identification", 5, 30.0, yaw=1.2)
    ulg = write_ulog(tmp / "flight.ulg", with_ground(px4_topics(rec, _world_velocity(rec))))
    return tmp, ulg


def test_ulog_gives_ned_split_topics_and_px4_command_signs(px4_flight, tmp_path: Path) -> None:
    _, ulg = px4_flight
    starter = tmp_path / "px4.yaml"
    s = inspect(str(ulg), "--write-config", str(starter))
    assert s["log"] == {
        "frame": "ned",
        "position": {"topic": "vehicle_local_position", "x": "x", "y": "y", "z": "z"},
        "velocity": {"topic": "vehicle_local_position", "x": "vx", "y": "vy", "z": "vz"},
        "attitude": {"topic": "vehicle_attitude", "q": "q"},
        "command": {"topic": "vehicle_attitude_setpoint", "x": "-pitch_body", "y": "-roll_body", "scale": 1.0},
    }
    (ins,) = s["logs"]
    assert ins["format"] == "PX4 ULog" and ins["frame"]["corr_x"] > 0.8 and ins["frame"]["corr_y"] > 0.8
    enu = next(c for c in ins["frame_candidates"] if c["frame"] == "enu" and c["up_axis"] == "z")
    assert enu["corr_x"] == pytest.approx(-ins["frame"]["corr_x"], abs=1e-6)
    # the yaw of 1.2 rad at rest is a rotation about the true vertical only: the other up axes fail
    for c in ins["frame_candidates"]:
        if c["up_axis"] != "z":
            assert c["rejected"] or max(c["corr_x"], c["corr_y"]) < 0.5
    assert ins["frame"]["rest_samples"] > 5 * 20  # the ground time (20 Hz grid), level at yaw 1.2 rad
    topics = {t["topic"]: t for t in ins["topics"]}
    assert topics["vehicle_attitude"]["time"] == "timestamp" and topics["vehicle_attitude"]["roles"].keys() == {"attitude"}
    assert topics["vehicle_local_position"]["rate_hz"] == pytest.approx(10.0, rel=0.05)
    assert topics["vehicle_attitude"]["rate_hz"] == pytest.approx(120.0, rel=0.05)
    ds = ingest([str(ulg)], starter, tmp_path / "d.npz")
    assert ds["valid"] == s["check"]["valid"] and ds["usable_pairs"] > 500
    assert ds["flagged"]["ground"] > 0 and ds["flagged"]["takeoff_landing"] > 0  # airborne detection, by default
    # the starter fits the vehicle: PX4's template, U in radians, every airborne state of the dataset in X
    assert s["template"].endswith("px4.yaml") and ins["input_unit"] == "rad"
    assert not any(w in starter.read_text().lower() for w in ("ar.drone", "ardrone", "wifi"))
    c = load_config(starter).constraints
    d = load_dataset(Path(ds["dataset"]))
    air = (d.extra["flags"] & (GROUND | TAKEOFF_LANDING)) == 0
    for axis in ("x", "y"):
        X = d.X[axis][air]
        assert c.position[0] + 0.5 < X[:, 0].min() and X[:, 0].max() < c.position[1] - 0.5
        assert np.abs(X[:, 1]).max() <= c.velocity and np.abs(X[:, 2]).max() <= c.angle
        assert np.abs(d.U[axis][air]).max() <= c.input


def test_px4_msgs_ros2_bag_from_simulate_gives_back_its_config(tmp_path: Path) -> None:
    cfg = with_log_section(tmp_path, PX4_ROS2)
    bag = tmp_path / "bag"
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--seed", "2", "--duration", "20", "--yaw", "-0.4",
                              "--format", "rosbag2", "--storage", "mcap", "--out", str(bag)])
    assert res.exit_code == 0, res.output
    starter = tmp_path / "starter.yaml"
    s = inspect(str(bag), "--write-config", str(starter))
    # the simulator logs PX4's landed flag beside the state topics: the suggestion detects the ground by it
    landed = "  airborne: {landed_topic: /fmu/out/vehicle_land_detected}\n"
    assert s["log"] == yaml.safe_load(PX4_ROS2 + landed)["log"]
    topics = {t["topic"]: t for t in s["logs"][0]["topics"]}
    assert topics["/fmu/out/vehicle_land_detected"]["roles"] == {
        "landed": {"topic": "/fmu/out/vehicle_land_detected", "field": "landed"}}
    theirs_cfg = with_log_section(tmp_path, PX4_ROS2 + landed, "theirs.yaml")
    mine, theirs = ingest([str(bag)], starter, tmp_path / "a.npz"), ingest([str(bag)], theirs_cfg, tmp_path / "b.npz")
    assert (mine["valid"], mine["usable_pairs"]) == (theirs["valid"], theirs["usable_pairs"])


def test_y_up_rig_with_a_custom_command_type(tmp_path: Path) -> None:
    rig = with_log_section(tmp_path, """
log:
  pose: {topic: /optitrack/quad/pose, up_axis: y}
  command: {topic: /quad/attitude_cmd, x: -attitude.pitch, y: attitude.roll, scale: 0.5}
""")
    log = tmp_path / "rig.mcap"
    res = runner.invoke(app, ["simulate", "--config", str(rig), "--seed", "4", "--duration", "20", "--yaw", "0.6",
                              "--out", str(log)])
    assert res.exit_code == 0, res.output
    starter = tmp_path / "starter.yaml"
    s = inspect(str(log), "--write-config", str(starter))
    assert s["log"]["pose"] == {"topic": "/optitrack/quad/pose", "up_axis": "y"}
    # the signs come from the correlation; the scale cannot be known (the fields stay within ±1)
    assert s["log"]["command"] == {"topic": "/quad/attitude_cmd", "x": "-attitude.pitch", "y": "attitude.roll", "scale": 1.0}
    assert s["logs"][0]["input_unit"] == "field" and "in the field's unit" in starter.read_text()
    a = load_dataset(Path(ingest([str(log)], starter, tmp_path / "a.npz")["dataset"]))
    b = load_dataset(Path(ingest([str(log)], rig, tmp_path / "b.npz")["dataset"]))
    for axis in ("x", "y"):
        np.testing.assert_allclose(a.X[axis], b.X[axis], atol=1e-12)
        np.testing.assert_allclose(a.U[axis], 2.0 * b.U[axis], atol=1e-12)  # scale 1.0 instead of 0.5


def test_write_config_refuses_to_clobber_and_bad_input_is_one_line(tmp_path: Path) -> None:
    starter = tmp_path / "mine.yaml"
    starter.write_text("hand-edited\n")
    res = runner.invoke(app, ["inspect", SAMPLES[0], "--write-config", str(starter)])
    assert res.exit_code == 2 and "--force" in res.output and starter.read_text() == "hand-edited\n"
    res = runner.invoke(app, ["inspect", SAMPLES[0], "--write-config", str(starter), "--force"])
    assert res.exit_code == 0 and load_config(starter).log.command.topic == "/cmd_vel"
    bad = tmp_path / "notes.txt"
    bad.write_text("not a log")
    (tmp_path / "folder.yaml").mkdir()
    for out, needle in ((bad, "must end in .yaml"), (tmp_path / "folder.yaml", "is a directory"),
                        (bad / "c.yaml", "is a file, not a folder")):
        res = runner.invoke(app, ["inspect", SAMPLES[0], "--write-config", str(out)])
        assert res.exit_code == 2 and needle in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert bad.read_text() == "not a log" and not any(p.name.startswith(".") for p in tmp_path.iterdir())
    for args, needle in (([str(bad)], "not a flight log"), ([str(tmp_path / "nope.mcap")], "log not found"),
                         ([SAMPLES[0], "--template", str(bad)], "no top-level 'log:' section")):
        res = runner.invoke(app, ["inspect", *args])
        assert res.exit_code == 2, res.output
        assert needle in res.output and len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_a_log_without_pose_or_command_is_refused_naming_what_is_missing(tmp_path: Path) -> None:
    from tbmpc_cli.logs.writer import write_flight

    rec = fly(load_config(CFG), "identification", 1, 3.0)
    for skip, needle in ((["pose"], "no pose topic"), (["cmd"], "no command topic found")):
        log = tmp_path / f"no-{skip[0]}.mcap"
        write_flight(rec, log, skip=skip)
        out = tmp_path / "x.yaml"
        res = runner.invoke(app, ["inspect", str(log), "--write-config", str(out)])
        assert res.exit_code == 2 and needle in res.output and not out.exists(), res.output


def test_vectorised_columns_equal_the_per_message_ones() -> None:
    from tbmpc_cli.stages import inspect as I
    from tbmpc_cli.logs.reader import read_log

    raw = read_log(Path(SAMPLES[0]), {"/vrpn_client_node/ardrone/pose", "/cmd_vel"})
    for tm in raw.messages.values():
        fast = I.topic_data(Path(SAMPLES[0]), tm, 0)
        cols, kinds = I._columns_of_messages([tm.decode(d) for d in tm.data])
        cols = {k: v for k, v in cols.items() if not k.startswith("header.")}
        assert set(cols) == set(fast.columns) and all(kinds[k] == "f" for k in cols)
        for k in cols:
            np.testing.assert_array_equal(cols[k], fast.columns[k])


def test_write_config_is_guarded_by_the_stage_itself(tmp_path: Path) -> None:
    """inspect_logs (no CLI guard in front) refuses the template it reads and a log, even with force."""
    from tbmpc_cli.core.errors import TbmpcError
    from tbmpc_cli.stages.inspect import DEFAULT_TEMPLATE, inspect_logs

    template = tmp_path / "template.yaml"
    template.write_text(Path(CFG).read_text())
    for out, kwargs in ((template, {"template": template}), (DEFAULT_TEMPLATE, {})):
        before = out.read_text()
        with pytest.raises(TbmpcError, match="is the input"):
            inspect_logs([SAMPLES[0]], write_config=out, force=True, **kwargs)
        assert out.read_text() == before
