"""Airborne detection (tbmpc_cli.logs.flags.airborne) on a PX4-like flight whose EKF height drifts.

The flight (known truth, s from the log's start): on the ground until LIFTOFF, tilted 0.22 rad;
a takeoff climb at 0.6 m/s to 1.5 m; a mid-flight climb at 0.5 m/s to 2.5 m; a descent at
0.6 m/s to the ground at TOUCHDOWN; on the ground, level, to the end. The height the log holds
is the true height plus an EKF offset of +0.6 m before takeoff that drifts to +0.02 m at the
landing (a single ground level, the lower of both ends, left the 4 s before takeoff airborne,
and a vertical speed above max_climb flagged the mid-flight climb). PX4's land detector says
landed until LIFTOFF + 0.1 s and again from TOUCHDOWN + 0.4 s.

Each flagged or unflagged grid sample must match the truth (ground; takeoff/landing = the
takeoff climb and the landing descent; else airborne) except within 0.5 s of a boundary, with
the per-end levels and with the landed flag, on arrays and through ingest of a ULog and of a
px4_msgs ROS 2 bag.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from logs_field import BOOT_S, ROS2_TOPICS, px4_log_yaml, px4_ros2_extra, px4_topics
from logs_synth import T0, quat_zyx
from tbmpc_cli.core.config import load_config, parse_config
from tbmpc_cli.core.errors import ConfigError
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.extract import extract_flag
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.logs.record import FlightRecord, TimedArray
from tbmpc_cli.logs.writer import ExtraTopic, write_flight
from tbmpc_cli.stages.ingest import load_dataset, run_ingest
from ulog_writer import write_ulog

LIFTOFF, CLIMB_END = 4.0, 6.5            # 0.6 m/s from 0 to 1.5 m
MID = (11.0, 13.0)                       # 0.5 m/s from 1.5 to 2.5 m
DESCENT = 17.0                           # 0.6 m/s from 2.5 m to the ground
TOUCHDOWN = DESCENT + 2.5 / 0.6
END = 25.0
OFFSET = (0.6, 0.02)                     # EKF height offset before takeoff, after landing
GROUND_TILT = 0.22
LANDED = (LIFTOFF + 0.1, TOUCHDOWN + 0.4)  # PX4's land detector: not landed in between
BOUNDARIES = (LIFTOFF, CLIMB_END, DESCENT, TOUCHDOWN)
TOL = 0.5
AB = dict(ground=None, min_height=0.15, margin=1.0, max_climb=0.3)

LAND_DETECTED = """\
uint64 timestamp          # time since system start (microseconds)
float32 alt_max
bool freefall
bool ground_contact
bool maybe_landed
bool landed
bool in_ground_effect
bool in_descend
bool has_low_throttle
bool vertical_movement
bool horizontal_movement
bool rotational_movement
bool close_to_ground_or_skipped_check
bool at_rest
"""


def true_height(t: np.ndarray) -> np.ndarray:
    return np.interp(t, [0, LIFTOFF, CLIMB_END, MID[0], MID[1], DESCENT, TOUCHDOWN, END],
                     [0, 0, 1.5, 1.5, 2.5, 2.5, 0, 0])


def logged_height(t: np.ndarray) -> np.ndarray:
    """The EKF's height: the truth plus an offset drifting from OFFSET[0] at liftoff to OFFSET[1] at touchdown."""
    return true_height(t) + np.interp(t, [LIFTOFF, TOUCHDOWN], OFFSET)


def truth_labels(t: np.ndarray) -> np.ndarray:
    """0 airborne, 1 ground, 2 takeoff/landing."""
    lab = np.zeros(len(t), dtype=int)
    lab[(t < LIFTOFF) | (t > TOUCHDOWN)] = 1
    lab[((t >= LIFTOFF) & (t <= CLIMB_END)) | ((t >= DESCENT) & (t <= TOUCHDOWN))] = 2
    return lab


def assert_matches_truth(t: np.ndarray, ground: np.ndarray, tl: np.ndarray) -> None:
    """Every sample away from the truth's boundaries has the truth's label; none in mid-flight is takeoff/landing."""
    assert not np.any(ground & tl)
    got = np.where(ground, 1, np.where(tl, 2, 0))
    far = np.min(np.abs(t[:, None] - np.array(BOUNDARIES)[None, :]), axis=1) > TOL
    wrong = far & (got != truth_labels(t))
    assert not wrong.any(), f"{int(wrong.sum())} wrong labels, at t = {t[wrong][:5]}"
    mid = (t > CLIMB_END + TOL) & (t < DESCENT - TOL)
    assert mid.sum() > 150 and not tl[mid].any() and not ground[mid].any()
    assert ground[t < LIFTOFF - TOL].all() and ground[t > TOUCHDOWN + TOL].all()


def landed_messages() -> tuple[np.ndarray, np.ndarray]:
    """PX4's vehicle_land_detected: at 1 Hz and at each change, landed outside LANDED."""
    t = np.unique(np.concatenate([np.arange(0.0, END, 1.0), LANDED]))
    return t, (t < LANDED[0]) | (t >= LANDED[1])


def arrays(seed: int = 0):
    """(grid, height, vz, position times, position heights) of the flight: 20 Hz grid, 100 Hz positions, 2 mm noise."""
    rng = np.random.default_rng(seed)
    tg = np.arange(0.0, END, 0.05)
    tp = np.arange(0.0, END, 0.01)
    zp = logged_height(tp) + 0.002 * rng.standard_normal(len(tp))
    vz = np.gradient(logged_height(tg), tg)
    return tg, logged_height(tg), vz, tp, zp


# --------------------------------------------------------------------------- flags.airborne on arrays


def test_per_end_levels_survive_the_drifting_height():
    tg, h, vz, tp, zp = arrays()
    ground, tl, desc = F.airborne(tg, h, vz, tp, zp, **AB)
    assert_matches_truth(tg, ground, tl)
    assert desc["method"] == "per-end levels"
    assert desc["ground_levels_m"] == pytest.approx(list(OFFSET), abs=2e-3)
    # the takeoff: the height 0.15 m above g0, climbing 0.6 m/s less the drift of the offset
    rate = 0.6 - (OFFSET[0] - OFFSET[1]) / (TOUCHDOWN - LIFTOFF)
    assert desc["takeoff_s"] == pytest.approx(LIFTOFF + 0.15 / rate, abs=0.06)
    assert desc["landing_s"] == pytest.approx(TOUCHDOWN - 0.15 / 0.6, abs=0.06)
    assert desc["ground_samples"] == int(ground.sum()) and desc["takeoff_landing_samples"] == int(tl.sum())
    # the old single level (the lower end's, 0.02 m) put the 4 s before takeoff in the air at 0.6 m
    assert ground[tg < LIFTOFF].all() and h[tg < LIFTOFF].min() - OFFSET[1] > 0.5


def test_the_landed_flag_decides_the_ground():
    tg, h, vz, tp, zp = arrays()
    t_l, landed = landed_messages()
    ground, tl, desc = F.airborne(tg, h, vz, tp, zp, **AB, landed=(t_l, landed))
    assert_matches_truth(tg, ground, tl)
    assert desc["method"] == "landed topic"
    assert desc["takeoff_s"] == pytest.approx(LANDED[0], abs=0.05 + 1e-9)
    assert desc["landing_s"] == pytest.approx(LANDED[1] - 0.05, abs=0.05 + 1e-9)
    assert ground[(tg >= LANDED[1])].all() and not ground[(tg >= LANDED[0]) & (tg < LANDED[1])].any()
    # the levels are the median heights of the ground before the takeoff and after the landing
    assert desc["ground_levels_m"] == pytest.approx(list(OFFSET), abs=2e-3)
    # held from each message; before the first message the first one's value
    late = (t_l[2:], landed[2:])
    g2, _, _ = F.airborne(tg, h, vz, tp, zp, **AB, landed=late)
    assert g2[tg < t_l[2]].all()


def test_a_mid_flight_climb_is_not_takeoff_but_a_slow_takeoff_keeps_its_margin():
    tg, h, vz, tp, zp = arrays()
    _, tl, _ = F.airborne(tg, h, vz, tp, zp, **AB)
    climb = (tg > MID[0]) & (tg < MID[1])
    assert np.all(np.abs(vz[climb]) > 0.45) and not tl[climb].any()
    # a takeoff at 0.2 m/s (below max_climb): only the margin after it is takeoff/landing
    slow = np.interp(tg, [0, 4, 11.5, 25], [0.05, 0.05, 1.55, 1.55])
    g, tl, desc = F.airborne(tg, slow, np.gradient(slow, tg), tg, slow, **AB)
    t_to = desc["takeoff_s"]
    assert t_to == pytest.approx(4.0 + 0.15 / 0.2, abs=0.06) and desc["landing_s"] is None
    i_to = int(round(t_to / 0.05))
    idx = np.flatnonzero(tl)
    assert idx[0] == i_to and np.all(np.diff(idx) == 1) and 19 <= len(idx) <= 21  # 1 s of 0.05 s samples
    assert g.sum() == i_to and not g[i_to:].any()


def test_no_takeoff_means_no_ground_and_a_given_ground_is_one_level():
    tg = np.arange(0.0, 10.0, 0.05)
    h = 1.0 + 0.01 * np.sin(tg)
    g, tl, desc = F.airborne(tg, h, np.gradient(h, tg), tg, h, **AB)
    assert not g.any() and not tl.any() and "airborne throughout" in desc["ground_from"]
    assert desc["takeoff_s"] is None and desc["landing_s"] is None
    # starts in flight and lands: ground after the landing only
    land = np.interp(tg, [0, 5, 7, 10], [1.0, 1.0, 0.0, 0.0])
    g, tl, desc = F.airborne(tg, land, np.gradient(land, tg), tg, land, **AB)
    assert desc["takeoff_s"] is None and desc["landing_s"] == pytest.approx(7 - 0.15 / 0.5, abs=0.06)
    assert not g[tg < 6.6].any() and g[tg > 6.8].all()
    assert tl[(tg > 5.1) & (tg < 6.6)].all() and not tl[tg < 4.9].any()
    # a given level: the same at both ends; a log that never rises above it lies on the ground
    tg2, h2, vz2, tp2, zp2 = arrays()
    g, tl, desc = F.airborne(tg2, h2, vz2, tp2, zp2, **{**AB, "ground": 0.0})
    assert desc["method"] == "log.airborne.ground" and desc["ground_levels_m"] == [0.0, 0.0]
    # the drifted 0.6 m before takeoff reads as flight (no takeoff seen): why the levels are per end
    assert desc["takeoff_s"] is None and not g[tg2 < LIFTOFF].any() and g[tg2 > TOUCHDOWN].all()
    g, _, _ = F.airborne(tg, h, np.gradient(h, tg), tg, h, **{**AB, "ground": 0.95})
    assert g.all()


def test_margin_zero_and_a_log_that_is_all_ground():
    tg, h, vz, tp, zp = arrays()
    g, tl, _ = F.airborne(tg, h, vz, tp, zp, **{**AB, "margin": 0.0})
    assert_matches_truth(tg, g, tl)  # the climb and descent runs start at the takeoff and landing samples
    t_l = np.array([0.0])
    g, tl, desc = F.airborne(tg, h, vz, tp, zp, **AB, landed=(t_l, np.array([True])))
    assert g.all() and not tl.any() and desc["takeoff_s"] is None and desc["ground_levels_m"][1] is None


# --------------------------------------------------------------------------- config and the flag extractor


def test_config_keys():
    base = px4_log_yaml("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint")
    cfg = parse_config(base + "  airborne: {landed_topic: vehicle_land_detected, rest: 2.0}\n")
    assert cfg.log.airborne.landed_topic == "vehicle_land_detected" and cfg.log.airborne.landed_field == "landed"
    assert cfg.log.airborne.rest == 2.0
    with pytest.raises(ConfigError, match=r"log\.airborne\.ground.*not both"):
        parse_config(base + "  airborne: {landed_topic: vehicle_land_detected, ground: 0.0}\n")
    with pytest.raises(ConfigError, match=r"log\.airborne\.rest"):
        parse_config(base + "  airborne: {rest: 0}\n")
    with pytest.raises(ConfigError, match=r"log\.airborne\.landed_field.*negated"):
        parse_config(base + "  airborne: {landed_topic: x, landed_field: -landed}\n")


def _land_topic(t: np.ndarray, landed: np.ndarray) -> dict[str, np.ndarray]:
    n = len(t)
    return {"timestamp": np.round((t + BOOT_S) * 1e6).astype(np.uint64), "alt_max": np.full(n, 0.5, np.float32),
            "landed": landed.astype(np.bool_), "maybe_landed": landed.astype(np.bool_)}


def test_extract_flag_from_ulog_columns_and_its_errors(tmp_path):
    t, landed = landed_messages()
    path = write_ulog(tmp_path / "l.ulg", {"vehicle_land_detected": _land_topic(t, landed)})
    tm = read_log(path, {"vehicle_land_detected"}).messages["vehicle_land_detected"]
    s = extract_flag(path, tm, "header", "landed", "log.airborne.landed_field")
    assert s.values.shape == (len(t), 1) and np.array_equal(s.values[:, 0], landed.astype(float))
    assert np.array_equal(s.t_ns, np.round((t + BOOT_S) * 1e6).astype(np.int64) * 1000)
    with pytest.raises(LogError, match=r"vehicle_land_detected.*log\.airborne\.landed_field = 'alt_max'.*other than"):
        extract_flag(path, tm, "header", "alt_max", "log.airborne.landed_field")
    with pytest.raises(LogError, match=r"'landing' is not a field; fields: .*landed"):
        extract_flag(path, tm, "header", "landing", "log.airborne.landed_field")
    with pytest.raises(LogError, match=r"cannot be negated"):
        extract_flag(path, tm, "header", "-landed", "log.airborne.landed_field")


# --------------------------------------------------------------------------- end to end: ingest of PX4 logs


def flight_record(seed: int = 1) -> tuple[FlightRecord, np.ndarray]:
    """The flight as an ENU FlightRecord at 100 Hz (poses; commands at 50 Hz) and its world velocity."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, END, 0.01)
    fly = np.clip(np.minimum(t - LIFTOFF, TOUCHDOWN - t), 0.0, 1.0)  # horizontal motion in flight only
    x, y = 0.4 * fly * np.sin(0.8 * t), 0.3 * fly * np.cos(0.6 * t)
    vx, vy = np.gradient(x, t), np.gradient(y, t)
    z = logged_height(t) + 5e-4 * rng.standard_normal(len(t))
    tilt_x = np.where(t < LIFTOFF, GROUND_TILT, 0.05 * fly * np.sin(1.3 * t))
    tilt_y = 0.04 * fly * np.cos(1.1 * t)
    q = quat_zyx(np.full(len(t), 0.3), tilt_x, -tilt_y)
    pose = TimedArray(T0 + t, T0 + t + 2e-3, np.column_stack([x, y, z, q]))
    tc = np.arange(0.0, END, 0.02)
    cmd = np.zeros((len(tc), 6))
    cmd[:, 0], cmd[:, 1] = 0.3 * np.sin(0.9 * tc), 0.2 * np.cos(0.7 * tc)
    rec = FlightRecord(pose=pose, cmd=TimedArray(T0 + tc, T0 + tc, cmd),
                       truth=TimedArray(T0 + t, T0 + t, np.zeros((len(t), 6))), yaw=0.3)
    return rec, np.column_stack([vx, vy, np.gradient(logged_height(t), t)])


def _ingest(tmp_path: Path, log: Path, yaml_text: str, name: str):
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(yaml_text)
    run_ingest([log], load_config(cfg), tmp_path / f"{name}.npz")
    ds = load_dataset(tmp_path / f"{name}.npz")
    doc = json.loads((tmp_path / f"{name}.json").read_text())
    t = ds.meta["sources"][0]["grid_start_unix"] - BOOT_S + ds.t  # PX4 time since boot -> s from the start
    flags = ds.extra["flags"]
    return t, (flags & F.GROUND) != 0, (flags & F.TAKEOFF_LANDING) != 0, doc["sources"][0]["airborne"], ds


ULOG = ("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint")
LANDED_CFG = "  airborne: {{landed_topic: {topic}}}\n"


def test_ingest_of_a_px4_ulog_with_and_without_the_landed_topic(tmp_path):
    rec, vel = flight_record()
    topics = px4_topics(rec, vel)
    topics["vehicle_land_detected"] = _land_topic(*landed_messages())
    log = write_ulog(tmp_path / "f.ulg", topics)
    for name, extra in (("levels", ""), ("landed", LANDED_CFG.format(topic="vehicle_land_detected"))):
        t, ground, tl, ab, ds = _ingest(tmp_path, log, px4_log_yaml(*ULOG, extra=extra), name)
        assert_matches_truth(t, ground, tl)
        assert ab["method"] == ("landed topic" if extra else "per-end levels")
        assert ab["ground_levels_m"] == pytest.approx(list(OFFSET), abs=3e-3)
        to, ld = (LANDED[0], LANDED[1] - 0.05) if extra else (LIFTOFF + 0.27, TOUCHDOWN - 0.25)
        assert ab["takeoff_s"] == pytest.approx(to, abs=0.06) and ab["landing_s"] == pytest.approx(ld, abs=0.06)
        # the tilted ground time is out of the valid samples: every valid sample is airborne and level-ish
        tilt_x = ds.X["x"][:, 2]
        assert ds.valid.sum() > 150 and np.all(t[ds.valid] > CLIMB_END - TOL) and np.all(t[ds.valid] < DESCENT + TOL)
        assert np.abs(tilt_x[t < LIFTOFF - TOL]).min() > 0.15 and np.abs(tilt_x[ds.valid]).max() < 0.1
    assert ab["landed_topic"] == "vehicle_land_detected" and ab["landed_messages"] == len(landed_messages()[0])


def test_ingest_of_a_px4_msgs_ros2_bag_with_the_landed_topic(tmp_path):
    rec, vel = flight_record(seed=2)
    topics = px4_topics(rec, vel)
    t_l, landed = landed_messages()
    us = np.round((t_l + BOOT_S) * 1e6).astype(np.int64)
    land = ExtraTopic("/fmu/out/vehicle_land_detected", "px4_msgs/msg/VehicleLandDetected", T0 + t_l + 1e-3,
                      [{"timestamp": int(u), "landed": bool(v), "maybe_landed": bool(v)} for u, v in zip(us, landed)],
                      LAND_DETECTED)
    bag = tmp_path / "bag"
    write_flight(rec, bag, "rosbag2", "mcap", extra=[*px4_ros2_extra(rec, topics), land], skip=["pose", "cmd"])
    text = px4_log_yaml(*ROS2_TOPICS.values(), extra=LANDED_CFG.format(topic="/fmu/out/vehicle_land_detected"))
    t, ground, tl, ab, _ = _ingest(tmp_path, bag, text, "bag")
    assert_matches_truth(t, ground, tl)
    assert ab["method"] == "landed topic" and ab["takeoff_s"] == pytest.approx(LANDED[0], abs=0.06)
    # a landed field that is no flag, and a topic not in the log, are one line naming the key
    bad = text.replace("landed_topic: /fmu/out/vehicle_land_detected",
                       "landed_topic: /fmu/out/vehicle_land_detected, landed_field: alt_max")
    with pytest.raises(LogError, match=r"log\.airborne\.landed_field = 'alt_max' is float"):
        _ingest(tmp_path, bag, bad, "bad")
    missing = text.replace("/fmu/out/vehicle_land_detected", "/fmu/out/land")
    with pytest.raises(LogError, match=r"topic '/fmu/out/land' \(log\.airborne\.landed_topic\) is not in the log"):
        _ingest(tmp_path, bag, missing, "missing")
