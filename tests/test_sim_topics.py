"""`tbmpc simulate` writes the config's topics, message types, frames and command signs, so that
ingest and replay with the same config read back the flight that was flown."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.ingest import load_dataset
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.logs.states import quat_to_matrix
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.sim.topics import config_layout, matrix_to_quat_wxyz

CFG = "pipelines/ardrone2.yaml"
runner = CliRunner()


def rig_config(tmp: Path, *, pose: str = "/mocap/rig7/pose", up: str = "y", signs: str = "[1, -1, 1]",
               cmd: str = "/rig7/setpoint", x: str = "-attitude.pitch", y: str = "attitude.roll",
               scale: str = "0.5", extra: str = "") -> Path:
    """The shipped config with another rig's log section: every key of log.pose and log.command changed."""
    text = Path(CFG).read_text()
    text = text.replace("topic: /vrpn_client_node/ardrone/pose\n    up_axis: z",
                        f"topic: {pose}\n    up_axis: {up}\n    signs: {signs}")
    text = text.replace("topic: /cmd_vel\n    x: linear.x ", f"topic: {cmd}\n    x: {x} ")
    text = text.replace("y: linear.y ", f"y: {y} ").replace("scale: 1.0 ", f"scale: {scale}{extra} ")
    p = tmp / "rig.yaml"
    p.write_text(text)
    assert load_config(p).log.command.topic == cmd
    return p


def _ingest(log: Path, cfg: Path, out: Path):
    res = runner.invoke(app, ["ingest", str(log), "--config", str(cfg), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return load_dataset(out)


def test_matrix_to_quaternion_inverts_quat_to_matrix() -> None:
    rng = np.random.default_rng(3)
    q = rng.standard_normal((500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:4] = [[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]  # the four branches at their extremes
    R = quat_to_matrix(q)  # x, y, z, w
    wxyz = matrix_to_quat_wxyz(R)
    assert np.all(wxyz[:, 0] >= 0)
    np.testing.assert_allclose(quat_to_matrix(np.column_stack([wxyz[:, 1:], wxyz[:, :1]])), R, atol=1e-14)


def test_the_shipped_config_writes_the_record_unchanged() -> None:
    rec = fly(load_config(CFG), "identification", 1, 2.0)
    lay = config_layout(rec, load_config(CFG).log)
    assert lay.skip == () and lay.extra == [] and lay.record.pose is rec.pose and lay.record.cmd is rec.cmd
    assert lay.topics == {"pose": {"topic": "/vrpn_client_node/ardrone/pose", "type": "geometry_msgs/msg/PoseStamped"},
                          "command": {"topic": "/cmd_vel", "type": "geometry_msgs/msg/Twist"}}


@pytest.mark.parametrize("yaw", ["0", "0.7"])
def test_another_rigs_topics_frame_and_command_type_ingest_to_the_same_states(tmp_path: Path, yaw: str) -> None:
    rig = rig_config(tmp_path)
    a, b = tmp_path / "rig.mcap", tmp_path / "default.mcap"
    res = runner.invoke(app, ["simulate", "--config", str(rig), "--seed", "3", "--duration", "12", "--yaw", yaw,
                              "--out", str(a), "--json"])
    assert res.exit_code == 0, res.output
    topics = json.loads(res.stdout)["topics"]
    assert topics["pose"] == {"topic": "/mocap/rig7/pose", "type": "geometry_msgs/msg/PoseStamped"}
    assert topics["command"] == {"topic": "/rig7/setpoint", "type": "tbmpc_sim/msg/Rig7Setpoint"}
    log = read_log(a, {"/mocap/rig7/pose", "/rig7/setpoint"})
    assert "/cmd_vel" not in log.topics and "/vrpn_client_node/ardrone/pose" not in log.topics
    assert log.topics["/rig7/setpoint"] == "tbmpc_sim/msg/Rig7Setpoint"
    # the pose really is in the rig's Y-up coordinates: raw y is the height (1 m), raw z the world x
    # (up y: world (x, y, z) = (z, -x, y) of the rig with signs [1, -1, 1])
    msg = log.messages["/mocap/rig7/pose"].decode(log.messages["/mocap/rig7/pose"].data[0])
    rec = fly(load_config(rig), "identification", 3, 12.0, yaw=float(yaw))
    p = msg.pose.position
    np.testing.assert_allclose([p.z, -p.x, p.y], rec.pose.data[0, :3], atol=1e-12)
    assert p.y == pytest.approx(1.0, abs=1e-3)
    assert runner.invoke(app, ["simulate", "--config", CFG, "--seed", "3", "--duration", "12", "--yaw", yaw,
                               "--out", str(b)]).exit_code == 0
    ra = _ingest(a, rig, tmp_path / "a.npz")
    rb = _ingest(b, Path(CFG), tmp_path / "b.npz")
    np.testing.assert_array_equal(ra.t, rb.t)
    for axis in ("x", "y"):
        np.testing.assert_allclose(ra.X[axis], rb.X[axis], atol=1e-12)
        np.testing.assert_allclose(ra.U[axis], rb.U[axis], atol=1e-12)
        assert np.abs(ra.U[axis]).max() > 0.01
    # the default config does not find the rig's topics: the layouts really differ
    res = runner.invoke(app, ["ingest", str(a), "--config", CFG, "--out", str(tmp_path / "c.npz")])
    assert res.exit_code == 2 and "'/vrpn_client_node/ardrone/pose' (log.pose.topic) is not in the log" in res.output


def test_negated_twist_with_a_scale_stays_a_twist_in_a_ros1_bag(tmp_path: Path) -> None:
    rig = rig_config(tmp_path, up="z", signs="[1, 1, 1]", cmd="/ardrone/cmd_vel", x="-linear.x", y="linear.y",
                     scale="2.0")
    out = tmp_path / "rig.bag"
    res = runner.invoke(app, ["simulate", "--config", str(rig), "--seed", "2", "--duration", "6", "--format", "bag",
                              "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["topics"]["command"]["type"] == "geometry_msgs/msg/Twist"
    log = read_log(out, {"/ardrone/cmd_vel"})
    tm = log.messages["/ardrone/cmd_vel"]
    lin = np.array([(m.linear.x, m.linear.y) for m in map(tm.decode, tm.data)])
    rec = fly(load_config(rig), "identification", 2, 6.0)
    np.testing.assert_allclose(lin[:, 0], -rec.cmd.data[:, 0] / 2.0, atol=1e-15)
    np.testing.assert_allclose(lin[:, 1], rec.cmd.data[:, 1] / 2.0, atol=1e-15)
    ds = _ingest(out, rig, tmp_path / "d.npz")
    assert ds.meta["counts"]["flagged"]["auto_hover"] > 0  # an all-zero Twist is still an all-zero Twist


def test_a_command_topic_shared_with_the_pose_is_refused(tmp_path: Path) -> None:
    rig = rig_config(tmp_path, cmd="/mocap/rig7/pose")
    res = runner.invoke(app, ["simulate", "--config", str(rig), "--duration", "2", "--out", str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and "log.command" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x.mcap").exists()


def test_replay_of_a_validation_flight_with_another_rigs_config(tmp_path: Path) -> None:
    """The same validation flight written for two rigs replays to the same four checks."""
    import replay_helpers as rh

    rig = rig_config(tmp_path, extra="\n    # rig")
    _, ctl = rh.controller_for(load_config(rig), tmp_path)
    results = {}
    for name, cfg in (("rig", rig), ("default", Path(CFG))):
        log, rep = tmp_path / f"{name}.mcap", tmp_path / f"{name}.json"
        res = runner.invoke(app, ["simulate", "--config", str(cfg), "--scenario", "validation", "--controller", str(ctl),
                                  "--seed", "7", "--duration", "8", "--out", str(log)])
        assert res.exit_code == 0, res.output
        res = runner.invoke(app, ["replay", str(log), "--controller", str(ctl), "--config", str(cfg), "--out", str(rep)])
        assert res.exit_code in (0, 1), res.output  # a verdict, not a refusal of the log
        results[name] = json.loads(rep.read_text())
    for sec in ("disturbance", "tube", "state_constraints", "input_constraints"):
        a, b = results["rig"][sec], results["default"][sec]
        assert a["total"] > 100 and (a["total"], a["inside"]) == (b["total"], b["inside"])
        assert a["max_excess"] == pytest.approx(b["max_excess"], abs=1e-9)
    assert results["rig"]["nominal"]["source"] == results["default"]["nominal"]["source"]


PX4_SECTION = """
log:
  frame: ned
  position: {topic: /fmu/out/vehicle_local_position, x: x, y: y, z: z}
  attitude: {topic: /fmu/out/vehicle_attitude, q: q}
  command: {topic: /fmu/out/vehicle_attitude_setpoint, x: -pitch_body, y: -roll_body, scale: 1.0}
"""


def _with_section(tmp: Path, section: str) -> Path:
    lines = Path(CFG).read_text().splitlines()
    start = lines.index("log:")
    end = next(i for i in range(start + 1, len(lines)) if lines[i][:1].isalpha())
    p = tmp / "section.yaml"
    p.write_text("\n".join(lines[:start] + section.strip("\n").splitlines() + [""] + lines[end:]) + "\n")
    return p


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
def test_px4_split_topics_in_ned_ingest_to_the_same_states(tmp_path: Path, fmt: str) -> None:
    cfg = _with_section(tmp_path, PX4_SECTION)
    a, b = tmp_path / ("px4.mcap" if fmt == "mcap" else "px4"), tmp_path / "default.mcap"
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--seed", "3", "--duration", "12", "--yaw", "0.7",
                              "--format", fmt, "--storage", "mcap", "--out", str(a), "--json"])
    assert res.exit_code == 0, res.output
    topics = json.loads(res.stdout)["topics"]
    assert topics == {"position": {"topic": "/fmu/out/vehicle_local_position", "type": "px4_msgs/msg/VehicleLocalPosition"},
                      "attitude": {"topic": "/fmu/out/vehicle_attitude", "type": "px4_msgs/msg/VehicleAttitude"},
                      "command": {"topic": "/fmu/out/vehicle_attitude_setpoint",
                                  "type": "px4_msgs/msg/VehicleAttitudeSetpoint"},
                      "landed": {"topic": "/fmu/out/vehicle_land_detected",
                                 "type": "px4_msgs/msg/VehicleLandDetected"}}
    log = read_log(a, {"/fmu/out/vehicle_local_position", "/fmu/out/vehicle_attitude"})
    lp = log.messages["/fmu/out/vehicle_local_position"]
    m = lp.decode(lp.data[0])
    rec = fly(load_config(cfg), "identification", 3, 12.0, yaw=0.7)
    p = rec.pose.data[0, :3]
    np.testing.assert_allclose([m.x, m.y, m.z], [p[1], p[0], -p[2]], atol=1e-6)  # NED: north, east, down
    assert m.timestamp == 10_000_000 and m.xy_valid  # µs since the simulated boot
    assert runner.invoke(app, ["simulate", "--config", CFG, "--seed", "3", "--duration", "12", "--yaw", "0.7",
                               "--out", str(b)]).exit_code == 0
    ra = _ingest(a, cfg, tmp_path / "a.npz")
    rb = _ingest(b, Path(CFG), tmp_path / "b.npz")
    np.testing.assert_array_equal(ra.t, rb.t)
    for axis in ("x", "y"):  # float32 fields and µs stamps: agreement to their resolution
        np.testing.assert_allclose(ra.X[axis][:, 0], rb.X[axis][:, 0], atol=5e-5)
        np.testing.assert_allclose(ra.X[axis][:, 1], rb.X[axis][:, 1], atol=2e-5)
        np.testing.assert_allclose(ra.X[axis][:, 2], rb.X[axis][:, 2], atol=1e-6)
        # U in the control frame is turned by each sample's heading estimate, a fit over a window whose edge
        # moves with the µs stamps: ~1e-5 rad of heading, ~1e-6 of U
        np.testing.assert_allclose(ra.U[axis], rb.U[axis], atol=1e-5)


def test_types_are_chosen_by_the_field_paths(tmp_path: Path) -> None:
    from tbmpc_cli.logs.writer import write_flight

    rec = fly(load_config(CFG), "identification", 1, 2.0)
    write_flight(rec, tmp_path / "default.mcap")
    ref = _ingest(tmp_path / "default.mcap", Path(CFG), tmp_path / "default.npz")
    cases = {("data[0]", "data[1]"): "std_msgs/msg/Float64MultiArray",
             ("twist.linear.x", "-twist.linear.y"): "geometry_msgs/msg/TwistStamped",
             ("ctrl.tilt[0]", "ctrl.tilt[1]"): "tbmpc_sim/msg/RigCmd"}
    for (x, y), expected in cases.items():
        cfg = load_config(rig_config(tmp_path, cmd="/rig/cmd", x=x, y=y, up="z", signs="[1, 1, 1]"))
        lay = config_layout(rec, cfg.log)
        assert lay.topics["command"]["type"] == expected and lay.skip == ("cmd",)
        out = tmp_path / "t.mcap"
        write_flight(lay.record, out, extra=lay.extra, skip=lay.skip)
        ds = _ingest(out, tmp_path / "rig.yaml", tmp_path / "t.npz")
        for axis in ("x", "y"):  # U = sign * 0.5 * field comes back exactly
            np.testing.assert_allclose(ds.U[axis], ref.U[axis], atol=1e-15)
            np.testing.assert_allclose(ds.X[axis], ref.X[axis], atol=1e-12)
        assert np.abs(ds.U["x"]).max() > 0.01
