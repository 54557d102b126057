"""Round trips: a record with known truth -> a real log (every format) -> ingest -> the truth on the τ grid.

Tolerances (the round-trip contract of ingest): RMS position < 2 mm, velocity < 2 cm/s,
tilt < 5 mrad over the valid samples, here with 0.5 mm mocap noise, stamp jitter,
receive latency and header stamps; the same at yaw = 1.2 rad (heading frame).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from logs_helpers import assert_recovers, cfg_with, rms_errors
from logs_synth import T0, synth_record, truth_at, truth_in_control
from tbmpc_cli.stages.ingest import ingest_logs
from tbmpc_cli.logs.record import TimedArray
from tbmpc_cli.logs.writer import ExtraTopic, write_flight

FORMATS = [("mcap", "sqlite3", "f.mcap"), ("mcap-ros1", "sqlite3", "f.mcap"), ("bag", "sqlite3", "f.bag"),
           ("rosbag2", "sqlite3", "f_bag"), ("rosbag2", "mcap", "f_bag")]


@pytest.fixture(scope="module")
def noisy():
    return synth_record(duration=20.0, seed=1, noise=5e-4)


@pytest.fixture(scope="module")
def yawed():
    return synth_record(duration=20.0, yaw=1.2, seed=2, noise=5e-4)


@pytest.mark.parametrize("fmt,storage,name", FORMATS)
def test_round_trip_every_format(tmp_path, noisy, fmt, storage, name):
    path = tmp_path / name
    write_flight(noisy, path, fmt, storage)
    ds = ingest_logs([path], cfg_with())
    assert_recovers(ds)
    src = ds.meta["sources"][0]
    assert src["topics"]["pose"]["messages"] == len(noisy.pose.stamp) == src["topics"]["pose"]["declared"]
    assert src["topics"]["pose"]["time_source"] == "header" and src["topics"]["command"]["time_source"] == "log"
    assert src["topics"]["pose"]["rate_hz"] == pytest.approx(120, rel=0.01)
    assert src["topics"]["command"]["rate_hz"] == pytest.approx(20, rel=1e-6)


@pytest.mark.parametrize("fmt,storage,name", [FORMATS[0], FORMATS[2], FORMATS[3]])
def test_round_trip_yaw_control_frame(tmp_path, yawed, fmt, storage, name):
    """At yaw 1.2 the states come back in the control frame: the world axes by default (the truth
    turned by 1.2 rad), the heading's axes with log.control_yaw = 1.2."""
    path = tmp_path / name
    write_flight(yawed, path, fmt, storage)
    ds = ingest_logs([path], cfg_with())
    assert_recovers(ds, truth_fn=truth_in_control(1.2, 0.0))
    assert ds.meta["sources"][0]["yaw"] == pytest.approx(1.2, abs=1e-9)
    aligned = ingest_logs([path], cfg_with(control_yaw=1.2))
    assert_recovers(aligned)  # the heading-frame truth of logs_synth
    assert_recovers(aligned, truth_fn=truth_in_control(1.2, 1.2))


def test_commands_zero_order_hold_exact(tmp_path, noisy):
    """Commands are stamped on the 50 ms lattice: on the grid they must come back exactly (to the
    rotation into the control frame by the measured heading, |ψ| < 1e-16 rad here)."""
    path = tmp_path / "f.mcap"
    write_flight(noisy, path)
    ds = ingest_logs([path], cfg_with())
    t_abs = ds.meta["sources"][0]["grid_start_unix"] + ds.t
    k = np.rint((t_abs - noisy.cmd.log_time[0]) / 0.05).astype(int)
    assert np.all(k >= 0)
    np.testing.assert_allclose(ds.U["x"], noisy.cmd.data[k, 0], rtol=0, atol=1e-16)
    np.testing.assert_allclose(ds.U["y"], noisy.cmd.data[k, 1], rtol=0, atol=1e-16)


def test_hold_between_commands(tmp_path, noisy):
    """Commands at 7 Hz off the grid: U(t) is the last command with time <= t."""
    rec = dataclasses.replace(noisy)
    tc = T0 + 0.013 + np.arange(140) / 7.0
    rec.cmd = TimedArray(tc, tc, np.column_stack([np.arange(140) * 0.01, -np.arange(140) * 0.01, np.zeros((140, 2)),
                                                  np.full(140, 0.1), np.zeros(140)]))
    path = tmp_path / "f.mcap"
    write_flight(rec, path)
    ds = ingest_logs([path], cfg_with())
    t_abs = ds.meta["sources"][0]["grid_start_unix"] + ds.t
    j = np.searchsorted(tc, t_abs, side="right") - 1
    np.testing.assert_allclose(ds.U["x"], j * 0.01, atol=1e-15)
    np.testing.assert_allclose(ds.U["y"], -j * 0.01, atol=1e-15)


def test_pose_types_and_log_time(tmp_path, noisy):
    for pose_type in ("TransformStamped", "Odometry"):
        path = tmp_path / f"{pose_type}.mcap"
        write_flight(noisy, path, pose_type=pose_type)
        ds = ingest_logs([path], cfg_with())
        assert_recovers(ds)
        assert ds.meta["sources"][0]["topics"]["pose"]["type"].endswith(pose_type)
    # log time: the 1–4 ms receive latency biases the position by at most v·4 ms
    ds = ingest_logs([tmp_path / "Odometry.mcap"], cfg_with(time="log"))
    assert ds.meta["sources"][0]["topics"]["pose"]["time_source"] == "log"
    assert_recovers(ds, pos=3e-3)


def test_y_up_mocap_with_signs(tmp_path, noisy):
    """Raw Y-up coordinates (x_raw = y_w, y_raw = z_w, z_raw = x_w) and a flipped axis, undone by the config."""
    rec = dataclasses.replace(noisy)
    d = noisy.pose.data.copy()
    # world (x, y, z) = M p_raw with M = diag(1, -1, 1) Π(y): p_raw = (y_w' , z_w, x_w) with y_w' = -y_w
    raw = np.column_stack([-d[:, 1], d[:, 2], d[:, 0]])
    q = d[:, 3:]
    # R_raw = Mᵀ R M = Mpᵀ R Mp with the proper Mp = −M (det M = −1): the vector part maps as v_raw = −Mᵀ v
    qraw = np.column_stack([q[:, 1], -q[:, 2], -q[:, 0], q[:, 3]])
    rec.pose = TimedArray(noisy.pose.stamp, noisy.pose.log_time, np.hstack([raw, qraw]))
    path = tmp_path / "f.mcap"
    write_flight(rec, path)
    ds = ingest_logs([path], cfg_with(pose="{topic: /vrpn_client_node/ardrone/pose, up_axis: y, signs: [1, -1, 1]}"))
    assert_recovers(ds)


def test_velocity_topic(tmp_path, noisy):
    tv = noisy.pose.stamp[::2]
    tr = truth_at(tv - T0)
    vel = [{"header": {"stamp": float(s)}, "twist": {"linear": {"x": a, "y": b}}} for s, a, b in zip(tv, tr[:, 1], tr[:, 4])]
    path = tmp_path / "f.bag"
    write_flight(noisy, path, "bag", extra=[ExtraTopic("/twist", "geometry_msgs/msg/TwistStamped", tv, vel)])
    ds = ingest_logs([path], cfg_with(velocity="{topic: /twist}"))
    e = rms_errors(ds)
    assert e["x"][1] < 2e-3 and e["y"][1] < 2e-3  # linear interpolation of the exact velocity at 60 Hz
    assert ds.meta["velocity"]["method"] == "topic"


def test_custom_command_type_with_negated_field(tmp_path, noisy):
    """A roll/pitch/yaw-rate/thrust message by field path; y = -roll (roll right-positive here)."""
    msgdef = "std_msgs/Header header\nfloat64 roll\nfloat64 pitch\nfloat64 yaw_rate\nfloat64 thrust\n"
    tc = noisy.cmd.log_time
    msgs = ({"header": {"stamp": float(s)}, "roll": -float(c[1]), "pitch": float(c[0]), "thrust": 0.6}
            for s, c in zip(tc, noisy.cmd.data))
    extra = ExtraTopic("/rpyt", "my_rig/msg/RollPitchYawrateThrust", tc, msgs, msgdef=msgdef)
    for fmt, storage, name in FORMATS:
        path = tmp_path / name
        write_flight(noisy, path, fmt, storage, extra=[dataclasses.replace(extra, messages=list(
            {"header": {"stamp": float(s)}, "roll": -float(c[1]), "pitch": float(c[0]), "thrust": 0.6}
            for s, c in zip(tc, noisy.cmd.data)))], skip=["cmd"])
        ds = ingest_logs([path], cfg_with(command="{topic: /rpyt, x: pitch, y: -roll, scale: 2.0}"))
        t_abs = ds.meta["sources"][0]["grid_start_unix"] + ds.t
        k = np.rint((t_abs - tc[0]) / 0.05).astype(int)
        np.testing.assert_allclose(ds.U["x"], 2.0 * noisy.cmd.data[k, 0], rtol=0, atol=1e-16)
        np.testing.assert_allclose(ds.U["y"], 2.0 * noisy.cmd.data[k, 1], rtol=0, atol=1e-16)
        assert ds.meta["sources"][0]["topics"]["command"]["type"] == "my_rig/msg/RollPitchYawrateThrust"
        assert ds.meta["sources"][0]["topics"]["command"]["time_source"] == "header"
        path.unlink() if path.is_file() else None


def test_several_logs_are_separate_segments(tmp_path, noisy, yawed):
    write_flight(noisy, tmp_path / "a.mcap")
    write_flight(yawed, tmp_path / "b.bag", "bag")
    ds = ingest_logs([tmp_path / "a.mcap", tmp_path / "b.bag"], cfg_with())
    assert [s["source"] for s in ds.meta["segments"]] == [0, 1]
    assert len(np.unique(ds.segment)) == 2 and np.all(np.diff(ds.t) > 0)
    assert ds.meta["sources"][1]["yaw"] == pytest.approx(1.2, abs=1e-9)
    one = ingest_logs([tmp_path / "a.mcap"], cfg_with())
    n = len(one.t)
    np.testing.assert_array_equal(ds.X["x"][:n], one.X["x"])
    assert ds.pair_mask()[n - 1] == False  # noqa: E712  no residual across logs
