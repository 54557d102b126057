"""A corpus of bad logs, each generated here from the writer, run through ``tbmpc ingest`` (CliRunner).

Documented outcomes (exit 2 = one line ``error: <file>: ...`` naming the topic where
there is one, no traceback, no dataset written; "dataset" = exit 0 with the bad part
flagged or recovered and a warning). The # column labels the 27 cases; the tests below follow
the table in order, each named after its outcome (case 1: ``test_an_empty_file_is_refused``):

==  =====================================================  ============================================================
 #  log                                                    outcome
==  =====================================================  ============================================================
 1  empty file (0 bytes)                                   exit 2 "empty file"
 2  random bytes                                           exit 2 "not a flight log"
 3  MCAP truncated at 30 % / 60 % / 90 %                   exit 2 "truncated MCAP ... --recover"; with --recover:
                                                           dataset + warning "truncated at byte ... lost"
 4  MCAP truncated inside the summary (data intact)        exit 2; with --recover: dataset of every message + warning
 5  MCAP cut right after the header                        exit 2 even with --recover (topic has 0 messages)
 6  bit flip inside a zstd chunk                           exit 2 "corrupt MCAP chunk at byte"; with --recover:
                                                           dataset + warnings "skipped 1 corrupt record",
                                                           "declares" (count mismatch) and "gap"
 7  bit flip inside an uncompressed chunk                  exit 2 "corrupt MCAP chunk" (CRC mismatch)
 8  truncated ROS 1 bag                                    exit 2 "unreadable ROS 1 bag"
 9  pose topic missing (ROS 2 bag, sqlite3)                exit 2 "topic '/vrpn..' (log.pose.topic) is not in the log"
10  command topic missing (ROS 1 bag)                      exit 2 naming '/cmd_vel'
11  wrong type: pose topic is a Twist                      exit 2 "has type geometry_msgs/msg/Twist"
12  command field path does not exist                      exit 2 "log.command.x = 'linear.q'"
13  NaN in 10 poses                                        dataset + warning "dropped 10 pose(s) with NaN"
14  all poses NaN                                          exit 2 "no finite pose"
15  header time going backwards                            exit 2 "time goes backwards ... log.time: log"
16  5 s mocap gap                                          dataset, 2 segments + warning "gap"
17  pose topic with 0 messages (ROS 2 bag, mcap storage)   exit 2 "has 0 messages"
18  frozen mocap for 0.2 s / 1.5 s                         dataset, mocap_frozen flags + warning "frozen"; the
                                                           1.5 s freeze is also a gap (2 segments)
19  position spikes of 0.4 m                               dataset, mocap_glitch flags + warning "glitch"; the
                                                           states stay within the round-trip tolerances
20  metadata.yaml declares more messages than stored       exit 2 "declares"
21  metadata.yaml that is not YAML                         exit 2 "not a valid ROS 2 bag metadata file"
22  a directory that is not a bag                          exit 2 "without metadata.yaml"
23  MCAP with repeat_channels=False (mcap 1.6 KeyError)    dataset (channels are read from the chunks)
24  MCAP without chunks or statistics                      dataset
25  every pose written twice (duplicates)                  dataset, duplicates counted in dataset.json
26  auto-hover: all-zero Twist for 2 s                     dataset, auto_hover flags + warning
27  bit flip in the MCAP summary (chunk index)             exit 2 "summary section fails its CRC"; with
                                                           --recover: dataset of every message + warning
==  =====================================================  ============================================================
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from logs_helpers import assert_recovers
from logs_synth import synth_record
from tbmpc_cli.cli import app
from tbmpc_cli.stages.ingest import load_dataset
from tbmpc_cli.logs.record import TimedArray
from tbmpc_cli.logs.writer import write_flight

POSE = "/vrpn_client_node/ardrone/pose"


@pytest.fixture(scope="module")
def rec():
    return synth_record(duration=20.0, seed=5, noise=5e-4)


def run(log: Path, cfg: Path, *extra: str, **log_keys):
    if log_keys:
        doc = yaml.safe_load(cfg.read_text())
        doc["log"].update({k: yaml.safe_load(v) for k, v in log_keys.items()})
        cfg.write_text(yaml.safe_dump(doc))
    out = cfg.parent / "out" / "dataset.npz"
    res = CliRunner().invoke(app, ["ingest", str(log), "--config", str(cfg), "--out", str(out), *extra])
    return res, out


def fails(log: Path, cfg: Path, *must: str, extra=(), **log_keys) -> str:
    res, out = run(log, cfg, *extra, **log_keys)
    text = res.output
    assert res.exit_code == 2, text
    assert "Traceback" not in text and "internal error" not in text, text
    errors = [line for line in text.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and errors[0].startswith(f"error: {log}"), text
    for m in must:
        assert m in errors[0], (m, errors[0])
    assert not out.exists() and not out.with_suffix(".json").exists()
    assert not (out.parent.exists() and any(out.parent.iterdir())), list(out.parent.iterdir())
    return errors[0]


def succeeds(log: Path, cfg: Path, *warnings: str, extra=(), **log_keys):
    res, out = run(log, cfg, *extra, **log_keys)
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output
    for w in warnings:
        assert any(line.startswith("warning:") and w in line for line in res.output.splitlines()), (w, res.output)
    ds = load_dataset(out)
    return ds, json.loads(out.with_suffix(".json").read_text())


def with_pose(rec, data=None, stamp=None, log_time=None):
    p = rec.pose
    new = TimedArray(p.stamp if stamp is None else stamp, p.log_time if log_time is None else log_time,
                     p.data if data is None else data)
    return dataclasses.replace(rec, pose=new)


# --------------------------------------------------------------------------- unreadable files


def test_an_empty_file_is_refused(tmp_path, cfg_file):
    (tmp_path / "e.mcap").write_bytes(b"")
    fails(tmp_path / "e.mcap", cfg_file, "empty file")


def test_random_bytes_are_not_a_flight_log(tmp_path, cfg_file):
    (tmp_path / "g.mcap").write_bytes(np.random.default_rng(0).bytes(5000))
    fails(tmp_path / "g.mcap", cfg_file, "not a flight log")


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.9])
def test_a_truncated_mcap_is_refused_and_recovers_up_to_the_cut(tmp_path, cfg_file, rec, fraction):
    good = tmp_path / "good.mcap"
    write_flight(rec, good, chunk_size=64 << 10)
    data = good.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: int(len(data) * fraction)])
    fails(bad, cfg_file, "truncated MCAP", "--recover")
    ds, meta = succeeds(bad, cfg_file, "truncated at byte", "lost", extra=["--recover"])
    full = 20.0 * fraction
    assert 0.5 * full < ds.t[-1] < full + 1.0
    assert_recovers(ds)


def test_an_mcap_truncated_in_its_summary_recovers_every_message(tmp_path, cfg_file, rec):
    good = tmp_path / "good.mcap"
    write_flight(rec, good, chunk_size=64 << 10)
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(good.read_bytes()[:-60])
    fails(bad, cfg_file, "truncated MCAP")
    ds, meta = succeeds(bad, cfg_file, "truncated", extra=["--recover"])
    assert meta["sources"][0]["topics"]["pose"]["messages"] == len(rec.pose.stamp)


def test_an_mcap_cut_after_its_header_is_refused_even_with_recover(tmp_path, cfg_file, rec):
    good = tmp_path / "good.mcap"
    write_flight(rec, good)
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(good.read_bytes()[:60])
    fails(bad, cfg_file, "--recover")
    fails(bad, cfg_file, POSE, extra=["--recover"])


def _flip_in_chunk(src: Path, dst: Path, which: int) -> None:
    from tbmpc_cli.logs.mcapfile import MAGIC, OP_CHUNK
    data = bytearray(src.read_bytes())
    pos, seen = len(MAGIC), 0
    while pos < len(data):
        op, length = data[pos], int.from_bytes(data[pos + 1: pos + 9], "little")
        if op == OP_CHUNK:
            if seen == which:
                data[pos + 9 + length // 2] ^= 0x10
                dst.write_bytes(bytes(data))
                return
            seen += 1
        pos += 9 + length
    raise AssertionError("chunk not found")


def test_a_corrupt_zstd_chunk_is_refused_and_skipped_with_recover(tmp_path, cfg_file, rec):
    good = tmp_path / "good.mcap"
    write_flight(rec, good, chunk_size=64 << 10)
    bad = tmp_path / "flip.mcap"
    _flip_in_chunk(good, bad, 3)
    fails(bad, cfg_file, "corrupt MCAP chunk at byte")
    ds, meta = succeeds(bad, cfg_file, "skipped 1 corrupt", "declares", "gap", extra=["--recover"])
    assert len(meta["segments"]) == 2


def test_a_corrupt_uncompressed_chunk_fails_its_crc(tmp_path, cfg_file, rec):
    good = tmp_path / "good.mcap"
    write_flight(rec, good, compression="none", chunk_size=64 << 10)
    bad = tmp_path / "flip.mcap"
    _flip_in_chunk(good, bad, 2)
    fails(bad, cfg_file, "corrupt MCAP chunk", "CRC")


def test_a_truncated_ros1_bag_is_refused(tmp_path, cfg_file, rec):
    good = tmp_path / "good.bag"
    write_flight(rec, good, "bag")
    bad = tmp_path / "cut.bag"
    bad.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    fails(bad, cfg_file, "unreadable ROS 1 bag")


# --------------------------------------------------------------------------- wrong content


def test_a_missing_pose_topic_is_named_with_the_topics_present(tmp_path, cfg_file, rec):
    bag = tmp_path / "bag"
    write_flight(rec, bag, "rosbag2", "sqlite3", skip=["pose"])
    fails(bag, cfg_file, f"topic '{POSE}' (log.pose.topic) is not in the log", "/cmd_vel (geometry_msgs/msg/Twist)")


def test_a_missing_command_topic_is_named(tmp_path, cfg_file, rec):
    bag = tmp_path / "f.bag"
    write_flight(rec, bag, "bag", skip=["cmd"])
    fails(bag, cfg_file, "topic '/cmd_vel' (log.command.topic)")


def test_a_pose_topic_of_the_wrong_type_is_refused(tmp_path, cfg_file, rec):
    log = tmp_path / "f.mcap"
    write_flight(rec, log)
    fails(log, cfg_file, "topic '/cmd_vel'", "has type geometry_msgs/msg/Twist",
          pose="{topic: /cmd_vel, up_axis: z}")


def test_a_command_field_path_that_does_not_exist_is_named(tmp_path, cfg_file, rec):
    log = tmp_path / "f.mcap"
    write_flight(rec, log)
    fails(log, cfg_file, "topic '/cmd_vel'", "log.command.x = 'linear.q'",
          command="{topic: /cmd_vel, x: linear.q, y: linear.y}")


def test_nan_poses_are_dropped_and_counted(tmp_path, cfg_file, rec):
    d = rec.pose.data.copy()
    d[500:510, 0] = np.nan
    log = tmp_path / "f.mcap"
    write_flight(with_pose(rec, data=d), log)
    ds, meta = succeeds(log, cfg_file, "dropped 10 pose(s) with NaN")
    assert meta["sources"][0]["counts"]["dropped_nonfinite"]["pose"] == 10
    assert_recovers(ds)


def test_a_log_without_a_finite_pose_is_refused(tmp_path, cfg_file, rec):
    log = tmp_path / "f.mcap"
    write_flight(with_pose(rec, data=np.full_like(rec.pose.data, np.nan)), log)
    fails(log, cfg_file, POSE, "no finite pose")


def test_header_time_going_backwards_is_refused(tmp_path, cfg_file, rec):
    st = rec.pose.stamp.copy()
    st[1000] -= 0.5
    log = tmp_path / "f.mcap"
    write_flight(with_pose(rec, stamp=st), log)
    fails(log, cfg_file, POSE, "time goes backwards", "log.time: log")


def test_a_five_second_mocap_gap_splits_the_dataset_into_two_segments(tmp_path, cfg_file, rec):
    keep = (rec.pose.stamp - rec.pose.stamp[0] < 8.0) | (rec.pose.stamp - rec.pose.stamp[0] > 13.0)
    r = with_pose(rec, data=rec.pose.data[keep], stamp=rec.pose.stamp[keep], log_time=rec.pose.log_time[keep])
    log = tmp_path / "f.mcap"
    write_flight(r, log)
    ds, meta = succeeds(log, cfg_file, "gap")
    assert len(meta["segments"]) == 2 and meta["sources"][0]["counts"]["gaps"] == 1
    assert meta["counts"]["flagged"]["near_gap"] > 0
    assert_recovers(ds)
    assert not ds.pair_mask()[np.flatnonzero(np.diff(ds.segment))].any()


def test_a_pose_topic_with_zero_messages_is_refused(tmp_path, cfg_file, rec):
    empty = TimedArray(np.zeros(0), np.zeros(0), np.zeros((0, 7)))
    bag = tmp_path / "bag"
    write_flight(dataclasses.replace(rec, pose=empty), bag, "rosbag2", "mcap")
    fails(bag, cfg_file, f"topic '{POSE}'", "0 messages")


@pytest.mark.parametrize("n,segments", [(24, 1), (180, 2)])
def test_frozen_mocap_is_flagged(tmp_path, cfg_file, rec, n, segments):
    d = rec.pose.data.copy()
    d[1200:1200 + n] = d[1200]
    log = tmp_path / "f.mcap"
    write_flight(with_pose(rec, data=d), log)
    ds, meta = succeeds(log, cfg_file, "frozen")
    assert meta["sources"][0]["counts"]["mocap_frozen_raw"] == n - 1
    assert len(meta["segments"]) == segments
    # flagged: every grid time within h = 60 ms of a frozen sample (beyond the dropped gap, if any)
    assert meta["counts"]["flagged"]["mocap_frozen"] >= (4 if segments == 1 else 1)
    assert_recovers(ds)


def test_position_spikes_are_flagged_as_glitches(tmp_path, cfg_file, rec):
    d = rec.pose.data.copy()
    d[[300, 301, 900, 1700], 0] += 0.4
    log = tmp_path / "f.mcap"
    write_flight(with_pose(rec, data=d), log)
    ds, meta = succeeds(log, cfg_file, "glitch")
    assert meta["sources"][0]["counts"]["mocap_glitch_raw"] == 4
    assert meta["counts"]["flagged"]["mocap_glitch"] >= 3
    assert_recovers(ds)


def _edit_metadata(bag: Path, fn) -> None:
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    fn(doc["rosbag2_bagfile_information"])
    meta.write_text(yaml.safe_dump(doc))


def test_a_declared_message_count_that_is_not_stored_is_refused(tmp_path, cfg_file, rec):
    bag = tmp_path / "bag"
    write_flight(rec, bag, "rosbag2", "sqlite3")

    def more(info):
        for t in info["topics_with_message_count"]:
            if t["topic_metadata"]["name"] == "/cmd_vel":
                t["message_count"] += 7
    _edit_metadata(bag, more)
    fails(bag, cfg_file, "topic '/cmd_vel'", "declares", "metadata.yaml")


def test_metadata_yaml_that_is_not_yaml_is_refused(tmp_path, cfg_file, rec):
    bag = tmp_path / "bag"
    write_flight(rec, bag, "rosbag2", "mcap")
    (bag / "metadata.yaml").write_text("{{{ not yaml")
    fails(bag, cfg_file, "not a valid ROS 2 bag metadata file")


def test_a_directory_that_is_not_a_bag_is_refused(tmp_path, cfg_file):
    d = tmp_path / "photos"
    d.mkdir()
    (d / "a.txt").write_text("x")
    fails(d, cfg_file, "without metadata.yaml")


# --------------------------------------------------------------------------- readable oddities


def test_an_mcap_without_repeated_channels_is_read(tmp_path, cfg_file, rec):
    log = tmp_path / "f.mcap"
    write_flight(rec, log, mcap_options={"repeat_channels": False})
    ds, meta = succeeds(log, cfg_file)
    assert_recovers(ds)


def test_an_unchunked_mcap_without_statistics_is_read(tmp_path, cfg_file, rec):
    log = tmp_path / "f.mcap"
    write_flight(rec, log, mcap_options={"use_chunking": False, "use_statistics": False})
    ds, meta = succeeds(log, cfg_file)
    assert meta["sources"][0]["declared_by"] == "none"
    assert_recovers(ds)


def test_duplicate_poses_are_counted(tmp_path, cfg_file, rec):
    p = rec.pose
    r = with_pose(rec, data=np.repeat(p.data, 2, axis=0), stamp=np.repeat(p.stamp, 2), log_time=np.repeat(p.log_time, 2))
    log = tmp_path / "f.mcap"
    write_flight(r, log)
    ds, meta = succeeds(log, cfg_file)
    assert meta["sources"][0]["counts"]["duplicates"]["pose"] == len(p.stamp)
    assert_recovers(ds)


def test_auto_hover_commands_are_flagged_invalid(tmp_path, cfg_file, rec):
    c = rec.cmd.data.copy()
    c[100:140] = 0.0
    r = dataclasses.replace(rec, cmd=TimedArray(rec.cmd.stamp, rec.cmd.log_time, c))
    log = tmp_path / "f.mcap"
    write_flight(r, log)
    ds, meta = succeeds(log, cfg_file, "flagged auto_hover")
    assert meta["counts"]["flagged"]["auto_hover"] == 40
    flags = ds.extra["flags"]
    assert np.all(ds.valid[flags & 1 != 0] == False)  # noqa: E712


def test_a_corrupt_mcap_summary_is_refused_and_ignored_with_recover(tmp_path, cfg_file, rec):
    good = tmp_path / "good.mcap"
    write_flight(rec, good, chunk_size=64 << 10)
    data = bytearray(good.read_bytes())
    data[-200] ^= 0x04  # inside the summary section (statistics / chunk indexes), before the footer
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    fails(bad, cfg_file, "summary section fails its CRC", "--recover")
    ds, meta = succeeds(bad, cfg_file, "ignored it in recovery mode", extra=["--recover"])
    assert meta["sources"][0]["topics"]["pose"]["messages"] == len(rec.pose.stamp)
    assert_recovers(ds)
