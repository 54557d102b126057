"""The log writer: every format opens with a second, independent reader and holds what was written.

* bare MCAP (ros2): mcap + mcap-ros2-support's decoder (its own CDR parser);
* bare MCAP (ros1): mcap + mcap-ros1-support's decoder;
* ROS 1 bag: rosbags' AnyReader (the writer is rosbags' too; the test decodes independently);
* ROS 2 bag, sqlite3: the stdlib sqlite3 module + mcap-ros2-support's CDR decoder on the rows;
* ROS 2 bag, mcap storage: mcap + mcap-ros2-support.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros1.decoder import DecoderFactory as Ros1Decoder
from mcap_ros2.decoder import DecoderFactory as Ros2Decoder
from rosbags.highlevel import AnyReader

from logs_synth import synth_record
from tbmpc_cli.logs.writer import ExtraTopic, write_flight

CUSTOM = "tbmpc_test/msg/RollPitchYawrateThrust"
CUSTOM_DEF = "std_msgs/Header header\nfloat64 roll\nfloat64 pitch\nfloat64 yaw_rate\nfloat64 thrust\n"


@pytest.fixture(scope="module")
def record():
    return synth_record(duration=3.0, yaw=0.4, seed=3, noise=1e-3)


def _custom(rec) -> ExtraTopic:
    t = rec.cmd.log_time
    return ExtraTopic("/rpyt", CUSTOM, t, ({"header": {"stamp": float(s)}, "roll": -0.1 * i, "pitch": 0.2 * i,
                                             "thrust": 0.5} for i, s in enumerate(t)), msgdef=CUSTOM_DEF)


def _ns(t: np.ndarray) -> np.ndarray:
    return np.floor(t).astype(np.int64) * 10**9 + np.round((t % 1) * 1e9).astype(np.int64)


def _check_pose(rec, stamps_ns, positions, quats):
    assert len(stamps_ns) == len(rec.pose.stamp)
    want_ns = _ns(rec.pose.stamp)
    assert np.all(np.abs(np.asarray(stamps_ns, dtype=np.int64) - want_ns) <= 1)
    np.testing.assert_array_equal(np.asarray(positions), rec.pose.data[:, :3])
    np.testing.assert_array_equal(np.asarray(quats), rec.pose.data[:, 3:])


def _read_mcap(path: Path, factory) -> dict[str, list]:
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[factory()], validate_crcs=True)
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


@pytest.mark.parametrize("fmt,factory", [("mcap", Ros2Decoder), ("mcap-ros1", Ros1Decoder)])
def test_bare_mcap_opens_with_mcap_decoders(tmp_path, record, fmt, factory):
    path = tmp_path / "flight.mcap"
    write_flight(record, path, fmt, extra=[_custom(record)])
    msgs = _read_mcap(path, factory)
    pose = [m for _, m in msgs[record.topics["pose"]]]
    stamp = [(p.header.stamp.sec * 10**9 + p.header.stamp.nanosec) if fmt == "mcap" else p.header.stamp.to_nsec() for p in pose]
    _check_pose(record, stamp, [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in pose],
                [[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in pose])
    cmd = msgs[record.topics["cmd"]]
    assert [t for t, _ in cmd] == list(_ns(record.cmd.log_time))
    np.testing.assert_array_equal([[m.linear.x, m.linear.y, m.angular.x] for _, m in cmd], record.cmd.data[:, [0, 1, 3]])
    truth = msgs[record.topics["truth"]]
    np.testing.assert_array_equal(np.array([list(m.data) for _, m in truth]), record.truth.data)
    custom = [m for _, m in msgs["/rpyt"]]
    assert [m.pitch for m in custom] == pytest.approx([0.2 * i for i in range(len(custom))])
    assert custom[3].roll == pytest.approx(-0.3) and custom[0].thrust == 0.5


def test_ros1_bag_opens_with_anyreader(tmp_path, record):
    path = tmp_path / "flight.bag"
    write_flight(record, path, "bag", extra=[_custom(record)])
    with AnyReader([path]) as r:
        topics = r.topics
        assert topics[record.topics["pose"]].msgtype == "geometry_msgs/msg/PoseStamped"
        assert topics["/rpyt"].msgcount == len(record.cmd.log_time)
        conns = [c for c in r.connections if c.topic == record.topics["pose"]]
        pose = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    stamp = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in pose]
    _check_pose(record, stamp, [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in pose],
                [[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in pose])
    assert [p.header.seq for p in pose[:3]] == [0, 1, 2]


def test_rosbag2_sqlite3_opens_with_sqlite_and_mcap_ros2_decoder(tmp_path, record):
    path = tmp_path / "flight_bag"
    write_flight(record, path, "rosbag2", "sqlite3", extra=[_custom(record)])
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "sqlite3" and meta["relative_file_paths"] == ["flight_bag_0.db3"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts[record.topics["pose"]] == len(record.pose.stamp)
    db = sqlite3.connect(path / "flight_bag_0.db3")
    (tid, tname, defn), = db.execute(
        "select t.id, t.type, d.encoded_message_definition from topics t join message_definitions d on d.topic_type=t.type"
        " where t.name=?", (record.topics["pose"],)).fetchall()
    decode = Ros2Decoder().decoder_for("cdr", Schema(id=1, name=tname, encoding="ros2msg", data=defn if isinstance(defn, bytes) else defn.encode()))
    rows = db.execute("select timestamp, data from messages where topic_id=? order by timestamp", (tid,)).fetchall()
    pose = [decode(data) for _, data in rows]
    stamp = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in pose]
    _check_pose(record, stamp, [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in pose],
                [[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in pose])


def test_rosbag2_mcap_opens_with_mcap_ros2(tmp_path, record):
    path = tmp_path / "flight_bag"
    write_flight(record, path, "rosbag2", "mcap", pose_type="Odometry")
    msgs = _read_mcap(path / "flight_bag_0.mcap", Ros2Decoder)
    pose = [m for _, m in msgs[record.topics["pose"]]]
    stamp = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in pose]
    _check_pose(record, stamp, [[p.pose.pose.position.x, p.pose.pose.position.y, p.pose.pose.position.z] for p in pose],
                [[p.pose.pose.orientation.x, p.pose.pose.orientation.y, p.pose.pose.orientation.z,
                  p.pose.pose.orientation.w] for p in pose])


def test_failed_write_leaves_nothing(tmp_path, record):
    path = tmp_path / "flight.mcap"
    bad = ExtraTopic("/x", "no_such/msg/Type", [1.0], [{}])
    with pytest.raises(Exception):
        write_flight(record, path, "mcap", extra=[bad])
    assert list(tmp_path.iterdir()) == []
