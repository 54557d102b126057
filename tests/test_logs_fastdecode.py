"""The vectorised decoder agrees bit for bit with rosbags' message-by-message decoding."""

from __future__ import annotations

import numpy as np
import pytest

from logs_synth import synth_record
from tbmpc_cli.logs.extract import extract_command, extract_pose, extract_velocity
from tbmpc_cli.logs.fastdecode import decode_fixed
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.logs.writer import ExtraTopic, write_flight

POSE, CMD = "/vrpn_client_node/ardrone/pose", "/cmd_vel"


@pytest.fixture(scope="module")
def rec():
    return synth_record(duration=2.0, seed=9, noise=1e-3)


@pytest.mark.parametrize("fmt,name", [("mcap", "f.mcap"), ("mcap-ros1", "f.mcap"), ("bag", "f.bag")])
def test_fast_equals_generic(tmp_path, monkeypatch, rec, fmt, name):
    tv = rec.pose.stamp[::3]
    vel = [{"header": {"stamp": float(s), "frame_id": "w"}, "twist": {"linear": {"x": i * 0.1, "y": -i * 0.2, "z": 1.0}}}
           for i, s in enumerate(tv)]
    path = tmp_path / name
    write_flight(rec, path, fmt, extra=[ExtraTopic("/vel", "geometry_msgs/msg/TwistStamped", tv, vel)])
    raw = read_log(path, {POSE, CMD, "/vel"})
    for topic, k in ((POSE, 7), (CMD, 6), ("/vel", 6)):
        tm = raw.messages[topic]
        fast = decode_fixed(tm.msgtype, tm.encoding, tm.data)
        assert fast is not None and fast[0].shape == (len(tm.data), k)
    p_fast = extract_pose(path, raw.messages[POSE], "header", "log.pose")
    v_fast = extract_velocity(path, raw.messages["/vel"], "header", "log.velocity")
    c_fast = extract_command(path, raw.messages[CMD], "header", {"x": "linear.x", "y": "-angular.x"}, 2.0, "log.command")
    monkeypatch.setattr("tbmpc_cli.logs.extract.decode_fixed", lambda *a: None)  # force the generic path
    p_slow = extract_pose(path, raw.messages[POSE], "header", "log.pose")
    v_slow = extract_velocity(path, raw.messages["/vel"], "header", "log.velocity")
    c_slow = extract_command(path, raw.messages[CMD], "header", {"x": "linear.x", "y": "-angular.x"}, 2.0, "log.command")
    for a, b in ((p_fast, p_slow), (v_fast, v_slow), (c_fast, c_slow)):
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.t_ns, b.t_ns)
        assert a.time_source == b.time_source
    np.testing.assert_array_equal(c_fast.marks["auto_hover"], c_slow.marks["auto_hover"])
    np.testing.assert_array_equal(p_fast.values, rec.pose.data)
    np.testing.assert_array_equal(c_fast.values[:, 1], -2.0 * rec.cmd.data[:, 3])


def test_ragged_frame_ids_fall_back():
    raw = [b"\x00\x01\x00\x00" + bytes(60), b"\x00\x01\x00\x00" + bytes(68)]
    assert decode_fixed("geometry_msgs/msg/PoseStamped", "cdr", raw) is None
    assert decode_fixed("geometry_msgs/msg/PoseStamped", "cdr", [b"\x01\x00\x00\x00" + bytes(60)]) is None  # big-endian
    assert decode_fixed("nav_msgs/msg/Odometry", "cdr", raw) is None
