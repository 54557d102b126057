"""Field logs: PX4 ULog and px4_msgs (NED, split topics), per-sample heading, bursty mocap stamps, spikes,
holes, airborne detection and windows, input delay and its estimate, clock offsets.

The same flight written as today's MCAP (one PoseStamped, ENU), as a ULog and as a px4_msgs
ROS 2 bag (mcap storage) must ingest to the same states, at a constant and at a changing
heading; each within the round-trip tolerances of the truth (RMS position < 2 mm, velocity
< 2 cm/s, tilt < 5 mrad).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from pyulog import ULog

from logs_field import (BOOT_S, ROS2_TOPICS, Motion, bursty_stamps, px4_log_yaml, px4_ros2_extra, px4_topics,
                        record)
from logs_helpers import assert_recovers, cfg_with
from logs_synth import T0, synth_record
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.core.config import parse_config
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.stages.ingest import ingest_logs
from tbmpc_cli.logs.record import TimedArray
from tbmpc_cli.logs.writer import write_flight
from ulog_writer import write_ulog

ULOG_NAMES = ("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint")


def truth_rms(ds, motion: Motion, clock: str):
    """RMS error per axis of the valid samples against the analytic truth (clock: "unix" or "px4")."""
    start = ds.meta["sources"][0]["grid_start_unix"]
    t = start - (T0 if clock == "unix" else BOOT_S) + ds.t
    tr = motion.truth(t)
    v = ds.valid
    return {a: np.sqrt(np.mean((ds.X[a][v] - tr[v, o:o + 3]) ** 2, axis=0)) for a, o in (("x", 0), ("y", 3))}


def within(e):
    return all(r[0] < 2e-3 and r[1] < 2e-2 and r[2] < 5e-3 for r in e.values())


def test_ulog_writer_reads_back_with_pyulog(tmp_path):
    t = (10_000_000 + np.arange(30) * 4000).astype(np.uint64)
    q = np.tile(np.array([0.5, 0.5, -0.5, 0.5], np.float32), (15, 1))
    path = write_ulog(tmp_path / "a.ulg", {"vehicle_local_position": {"timestamp": t, "x": np.arange(30, dtype=np.float32),
                                                                      "ok": np.ones(30, np.bool_)},
                                           "vehicle_attitude": {"timestamp": t[::2] + 7, "q": q}}, info={"ver_hw": "SITL"})
    u = ULog(str(path))
    lp, at = u.get_dataset("vehicle_local_position"), u.get_dataset("vehicle_attitude")
    np.testing.assert_array_equal(lp.data["timestamp"], t)
    np.testing.assert_array_equal(lp.data["x"], np.arange(30, dtype=np.float32))
    np.testing.assert_array_equal(np.column_stack([at.data[f"q[{i}]"] for i in range(4)]), q)
    assert u.msg_info_dict["ver_hw"] == "SITL" and not u.file_corruption and u.start_timestamp == 10_000_000


@pytest.mark.parametrize("amp", [0.0, 0.8])
def test_ulog_and_px4_msgs_ingest_like_todays_mcap(tmp_path, amp):
    """ψ = 0.4 rad, or ψ(t) = 0.4 + 0.8 sin(0.3 t) (up to 0.24 rad/s): the three logs agree to float32."""
    motion = Motion(yaw0=0.4, amp=amp)
    rec, vel = record(motion, 20.0, seed=1)
    write_flight(rec, tmp_path / "f.mcap")
    ref = ingest_logs([tmp_path / "f.mcap"], cfg_with())
    topics = px4_topics(rec, vel)
    write_ulog(tmp_path / "f.ulg", topics)
    ulog = ingest_logs([tmp_path / "f.ulg"], parse_config(px4_log_yaml(*ULOG_NAMES)))
    bag = tmp_path / "px4_bag"
    write_flight(rec, bag, "rosbag2", "mcap", extra=px4_ros2_extra(rec, topics), skip=["pose", "cmd"])
    ros2 = ingest_logs([bag], parse_config(px4_log_yaml(*ROS2_TOPICS.values())))
    assert within(truth_rms(ref, motion, "unix")), truth_rms(ref, motion, "unix")
    for ds in (ulog, ros2):
        assert within(truth_rms(ds, motion, "px4")), truth_rms(ds, motion, "px4")
        assert len(ds.t) == len(ref.t) and np.array_equal(ds.valid, ref.valid)
        for a in ("x", "y"):
            d = np.abs(ds.X[a] - ref.X[a]).max(axis=0)
            assert d[0] < 1e-5 and d[1] < 1e-4 and d[2] < 1e-5, (a, d)  # float32 fields, µs stamps
            np.testing.assert_allclose(ds.U[a], ref.U[a], atol=1e-7)  # -pitch_body, -roll_body
    src = ulog.meta["sources"][0]
    assert src["format"] == "PX4 ULog" and src["frame"] == "ned"
    assert set(src["topics"]) == {"position", "attitude", "command"}
    assert src["topics"]["position"]["time_source"] == "ulog timestamp"
    assert ros2.meta["sources"][0]["topics"]["attitude"]["time_source"] == "px4 timestamp"
    assert ros2.meta["sources"][0]["topics"]["attitude"]["type"] == "px4_msgs/msg/VehicleAttitude"
    rate = src["heading"]["yaw_rate_max"]
    assert rate == pytest.approx(0.24 if amp else 0.0, abs=0.01)


def test_ulog_velocity_fields_and_topic_listing(tmp_path):
    motion = Motion(yaw0=-1.0, amp=0.5)
    rec, vel = record(motion, 12.0, seed=2)
    write_ulog(tmp_path / "f.ulg", px4_topics(rec, vel))
    ds = ingest_logs([tmp_path / "f.ulg"], parse_config(px4_log_yaml(*ULOG_NAMES, velocity=True)))
    e = truth_rms(ds, motion, "px4")
    assert within(e) and max(e["x"][1], e["y"][1]) < 2e-3, e  # the logged velocity, interpolated
    assert ds.meta["velocity"]["method"] == "topic"
    with pytest.raises(LogError, match=r"'vehicle_gps_position' \(log.position.topic\) is not in the log.*vehicle_attitude"):
        ingest_logs([tmp_path / "f.ulg"], parse_config(px4_log_yaml("vehicle_gps_position", *ULOG_NAMES[1:])))
    bad = px4_log_yaml(*ULOG_NAMES).replace("q: q}", "q: timestamp}")
    with pytest.raises(LogError, match=r"log.attitude.q = 'timestamp' has 1 value\(s\) per message"):
        ingest_logs([tmp_path / "f.ulg"], parse_config(bad))


def test_truncated_ulog(tmp_path):
    motion = Motion()
    rec, vel = record(motion, 10.0, seed=3)
    good = write_ulog(tmp_path / "f.ulg", px4_topics(rec, vel))
    data = good.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(0.7 * len(data)) + 1])
    cfg = parse_config(px4_log_yaml(*ULOG_NAMES))
    with pytest.raises(LogError, match="truncated ULog") as err:
        ingest_logs([cut], cfg)
    assert err.value.remedy == "recover"  # the command line adds: rerun with --recover
    ds = ingest_logs([cut], cfg, recover=True)
    assert any("truncated ULog" in w and "lost" in w for w in ds.meta["warnings"])
    assert 0.6 < len(ds.t) / len(ingest_logs([good], cfg).t) < 0.75
    (tmp_path / "head.ulg").write_bytes(data[:16])
    with pytest.raises(LogError, match="ULog header and nothing else"):
        ingest_logs([tmp_path / "head.ulg"], cfg)


def test_control_frame_under_fast_yaw_and_yaw_rate_flag(tmp_path):
    """A heading that swings ±2 rad at up to 1.2 rad/s: every sample keeps the truth in the fixed control
    frame (nothing is flagged by default); with log.max_yaw_rate 0.5 the fast part is flagged; with
    log.control_yaw the frame is the world turned by it; the commands are the body set-points turned
    by each sample's heading."""
    from tbmpc_cli.core.frames import to_control

    motion = Motion(yaw0=0.0, amp=2.0, w=0.6)
    rec, _ = record(motion, 20.0, seed=4)
    write_flight(rec, tmp_path / "f.mcap")
    ds = ingest_logs([tmp_path / "f.mcap"], cfg_with())
    assert not np.any(ds.extra["flags"] & F.YAW_RATE)
    assert within(truth_rms(ds, motion, "unix"))
    t = ds.meta["sources"][0]["grid_start_unix"] - T0 + ds.t
    k = np.rint((ds.meta["sources"][0]["grid_start_unix"] + ds.t - rec.cmd.log_time[0]) / 0.05).astype(int)
    u = to_control(rec.cmd.data[k, :2], motion.yaw(t), 0.0)
    v = ds.valid
    # the heading is the local quadratic fit of the yaw (half-width 0.5 s): off the analytic one by O(h^3)
    assert np.abs(ds.U["x"][v] - u[v, 0]).max() < 5e-3 and np.abs(ds.U["y"][v] - u[v, 1]).max() < 5e-3
    turned = ingest_logs([tmp_path / "f.mcap"], cfg_with(control_yaw=0.7))
    tr = motion.truth(t, 0.7)
    for a, o in (("x", 0), ("y", 3)):
        e = np.sqrt(np.mean((turned.X[a][turned.valid] - tr[turned.valid, o:o + 3]) ** 2, axis=0))
        assert e[0] < 2e-3 and e[1] < 2e-2 and e[2] < 5e-3, (a, e)
    flagged_ds = ingest_logs([tmp_path / "f.mcap"], cfg_with(max_yaw_rate=0.5))
    fast = np.abs(motion.yaw_rate(t)) > 0.5
    flagged = (flagged_ds.extra["flags"] & F.YAW_RATE) != 0
    assert np.mean(flagged == fast) > 0.98 and flagged.any() and not flagged.all()
    assert any("log.max_yaw_rate" in w for w in flagged_ds.meta["warnings"])


def test_bursty_clean_stream_is_not_a_glitch_and_spikes_still_are(tmp_path):
    """Frames captured at 120 Hz, stamped in bursts of 2-8 stamps 15 µs-2 ms apart: < 2 % flagged."""
    rec = synth_record(duration=30.0, seed=5, noise=5e-4)
    rng = np.random.default_rng(5)
    t_cap = rec.pose.stamp
    st = bursty_stamps(t_cap, rng)
    assert np.median(np.diff(st)) < 2e-3
    bursty = dataclasses.replace(rec, pose=TimedArray(st, st + 1e-3, rec.pose.data))
    write_flight(bursty, tmp_path / "b.mcap")
    ds = ingest_logs([tmp_path / "b.mcap"], cfg_with())
    flagged = np.mean(ds.extra["flags"] != 0)
    assert flagged < 0.02, ds.meta["counts"]["flagged"]
    assert ds.meta["counts"]["flagged"]["mocap_glitch"] == 0
    d = rec.pose.data.copy()
    d[[700, 1900, 3100], 1] += 0.3
    spiky = dataclasses.replace(bursty, pose=TimedArray(st, st + 1e-3, d))
    write_flight(spiky, tmp_path / "s.mcap")
    ds = ingest_logs([tmp_path / "s.mcap"], cfg_with())
    assert ds.meta["sources"][0]["counts"]["mocap_glitch_raw"] == 3
    assert ds.meta["counts"]["flagged"]["mocap_glitch"] >= 3


def test_one_sided_window_after_a_short_hole(tmp_path):
    rec = synth_record(duration=20.0, seed=6, noise=5e-4)
    s = rec.pose.stamp - rec.pose.stamp[0]
    keep = (s < 8.0) | (s > 8.15)  # 150 ms: shorter than log.gap, longer than the smoothing half-width
    r = dataclasses.replace(rec, pose=TimedArray(rec.pose.stamp[keep], rec.pose.log_time[keep], rec.pose.data[keep]))
    write_flight(r, tmp_path / "f.mcap")
    ds = ingest_logs([tmp_path / "f.mcap"], cfg_with())
    one = (ds.extra["flags"] & F.ONE_SIDED) != 0
    t = ds.meta["sources"][0]["grid_start_unix"] - rec.pose.stamp[0] + ds.t
    assert one.sum() >= 5 and np.all((t[one] > 8.0 - 0.061) & (t[one] < 8.15 + 0.061))
    assert len(ds.meta["segments"]) == 1
    write_flight(rec, tmp_path / "g.mcap")
    assert ingest_logs([tmp_path / "g.mcap"], cfg_with()).meta["counts"]["flagged"]["one_sided"] == 0


def _with_ground(rec, t_up=(3.0, 5.0), t_down=(25.0, 27.0), ground=0.05):
    """The record's flight between a takeoff and a landing: smooth climbs to 1 m, ground before and after."""
    s = rec.pose.stamp - T0
    env = np.clip(np.minimum((s - t_up[0]) / (t_up[1] - t_up[0]), (t_down[1] - s) / (t_down[1] - t_down[0])), 0, 1)
    lift = 0.5 - 0.5 * np.cos(np.pi * env)
    d = rec.pose.data.copy()
    d[:, 0] *= lift
    d[:, 1] *= lift
    d[:, 2] = ground + (1.0 - ground) * lift
    return dataclasses.replace(rec, pose=TimedArray(rec.pose.stamp, rec.pose.log_time, d))


def test_airborne_detection_and_window_remove_ground_takeoff_and_landing(tmp_path):
    rec = _with_ground(synth_record(duration=30.0, seed=7, noise=5e-4))
    write_flight(rec, tmp_path / "f.mcap")
    ds = ingest_logs([tmp_path / "f.mcap"], cfg_with(window="[1.0, 29.0]"))
    t = ds.meta["sources"][0]["grid_start_unix"] - T0 + ds.t
    assert ds.valid.any() and np.all((t[ds.valid] > 4.5) & (t[ds.valid] < 25.5))
    assert np.mean(ds.valid[(t > 6.0) & (t < 24.0)]) > 0.95
    c = ds.meta["counts"]
    assert c["ground"] > 2 * 2 / 0.05 and c["takeoff_landing"] > 0 and c["outside_window"] >= 38
    ab = ds.meta["sources"][0]["airborne"]
    assert ab["ground_level_m"] == pytest.approx(0.05, abs=2e-3) and ab["ground_samples"] == c["ground"]
    assert any("airborne detection" in w for w in ds.meta["warnings"])
    off = ingest_logs([tmp_path / "f.mcap"], cfg_with(airborne="{enabled: false}"))
    assert off.meta["counts"]["ground"] == 0 and off.valid.mean() > 0.9
    # a flight without ground time (today's sample logs): airborne throughout, nothing flagged
    write_flight(synth_record(duration=10.0, seed=8), tmp_path / "g.mcap")
    g = ingest_logs([tmp_path / "g.mcap"], cfg_with())
    assert g.meta["counts"]["ground"] == 0 and "airborne throughout" in g.meta["sources"][0]["airborne"]["ground_from"]


def test_no_usable_pair_names_the_flag(tmp_path):
    write_flight(synth_record(duration=10.0, seed=9), tmp_path / "f.mcap")
    with pytest.raises(LogError, match=r"no usable pair.*flag 'outside_window' removed \d+ of \d+ .*log.window"):
        ingest_logs([tmp_path / "f.mcap"], cfg_with(window="[100, 200]"))
    slow = synth_record(duration=10.0, seed=9, pose_rate=15.0)
    write_flight(slow, tmp_path / "s.mcap")
    with pytest.raises(LogError, match=r"flag 'sparse_pose'.*log.smoothing"):
        ingest_logs([tmp_path / "s.mcap"], cfg_with())


def test_clock_offset_is_measured_warned_and_corrected(tmp_path):
    rec = synth_record(duration=15.0, seed=10, noise=5e-4)
    skewed = dataclasses.replace(rec, pose=TimedArray(rec.pose.stamp - 0.3, rec.pose.log_time, rec.pose.data))
    write_flight(skewed, tmp_path / "f.mcap")
    ds = ingest_logs([tmp_path / "f.mcap"], cfg_with())
    w = [x for x in ds.meta["warnings"] if "clock_offset" in x]
    assert len(w) == 1 and "/vrpn_client_node/ardrone/pose" in w[0] and "+0.30" in w[0] and "log.pose.clock_offset: 0.30" in w[0]
    clock = ds.meta["sources"][0]["clock"]["pose"]
    assert clock["receive_minus_stamp_s"] == pytest.approx(0.3025, abs=2e-3)
    fixed = ingest_logs([tmp_path / "f.mcap"], cfg_with(pose="{topic: /vrpn_client_node/ardrone/pose, clock_offset: 0.3}"))
    assert not [x for x in fixed.meta["warnings"] if "clock_offset" in x]
    assert_recovers(fixed)
    write_flight(rec, tmp_path / "g.mcap")
    assert not [x for x in ingest_logs([tmp_path / "g.mcap"], cfg_with()).meta["warnings"] if "clock_offset" in x]


def test_delay_config_shifts_commands(tmp_path):
    rec = synth_record(duration=10.0, seed=11)
    write_flight(rec, tmp_path / "f.mcap")
    d2 = ingest_logs([tmp_path / "f.mcap"], cfg_with(command="{topic: /cmd_vel, delay: 0.1}"))
    # the delayed commands start the grid on their lattice: each step is one command, exactly
    t2 = d2.meta["sources"][0]["grid_start_unix"] + d2.t
    k = np.rint((t2 - 0.1 - rec.cmd.log_time[0]) / 0.05).astype(int)
    np.testing.assert_allclose(d2.U["x"], rec.cmd.data[k, 0], rtol=0, atol=1e-16)  # to the heading's rotation
    d1 = ingest_logs([tmp_path / "f.mcap"], cfg_with(command="{topic: /cmd_vel, delay: 0.06}"))
    t1 = d1.meta["sources"][0]["grid_start_unix"] + d1.t
    u = np.interp(t1 - 0.06 + 0.025, rec.cmd.log_time, rec.cmd.data[:, 0])  # mid-step of the delayed input
    assert np.abs(d1.U["x"] - u).max() < 0.02
    assert d1.meta["input_delay"] == {"delay_s": 0.06, "source": "log.command.delay", "configured_s": 0.06}


@pytest.fixture(scope="module")
def delayed_flight():
    sim = pytest.importorskip("tbmpc_cli.sim")
    doc = yaml.safe_load((Path(__file__).resolve().parents[1] / "pipelines" / "ardrone2.yaml").read_text())
    doc.setdefault("simulate", {})["delay"] = [0.06, 0.06]
    cfg = parse_config(yaml.safe_dump(doc))
    return cfg, fly(cfg, "identification", 21, 40.0)


def test_estimate_delay_of_a_simulated_flight(tmp_path, delayed_flight):
    cfg, rec = delayed_flight
    write_flight(rec, tmp_path / "f.mcap")
    ds = ingest_logs([tmp_path / "f.mcap"], cfg, estimate_delay=True)
    est = ds.meta["input_delay"]["estimate"]
    assert est["delay_s"] == pytest.approx(0.06, abs=0.01), est["delay_s"]
    assert ds.meta["input_delay"]["delay_s"] == est["delay_s"] and ds.meta["input_delay"]["source"] == "estimated"
    assert est["rms_at_estimate"] < 0.8 * est["rms_at_zero"]
    assert est["range_s"] == [0.0, 0.3] and len(est["curve"]) == 61


@pytest.mark.parametrize("fmt,storage,name", [("mcap", "sqlite3", "f.mcap"), ("mcap-ros1", "sqlite3", "f.mcap"),
                                              ("bag", "sqlite3", "f.bag"), ("rosbag2", "sqlite3", "f_bag")])
def test_split_topics_in_every_format(tmp_path, fmt, storage, name):
    """log.position and log.attitude by field paths of a PoseStamped (ENU, every format) equal log.pose."""
    motion = Motion(yaw0=1.0, amp=0.5)
    rec, _ = record(motion, 10.0, seed=12)
    write_flight(rec, tmp_path / name, fmt, storage)
    pose = ingest_logs([tmp_path / name], cfg_with())
    topic = "/vrpn_client_node/ardrone/pose"
    split = ingest_logs([tmp_path / name], cfg_with(
        pose=None, position=f"{{topic: {topic}, x: pose.position.x, y: pose.position.y, z: pose.position.z}}",
        attitude=f"{{topic: {topic}, q: pose.orientation}}"))
    for a in ("x", "y"):
        np.testing.assert_allclose(split.X[a], pose.X[a], atol=1e-12)
        np.testing.assert_array_equal(split.U[a], pose.U[a])
    assert within(truth_rms(split, motion, "unix"))


def test_px4_msgs_in_a_sqlite3_bag(tmp_path):
    """px4_msgs in a rosbag2 db3: decoded from the message definitions the bag stores."""
    motion = Motion(yaw0=0.2)
    rec, vel = record(motion, 8.0, seed=13)
    topics = px4_topics(rec, vel)
    bag = tmp_path / "px4_bag"
    write_flight(rec, bag, "rosbag2", "sqlite3", extra=px4_ros2_extra(rec, topics), skip=["pose", "cmd"])
    ds = ingest_logs([bag], parse_config(px4_log_yaml(*ROS2_TOPICS.values(), velocity=True)))
    assert within(truth_rms(ds, motion, "px4"))
    assert ds.meta["sources"][0]["format"].startswith("ROS 2 bag, sqlite3")
