"""The container reader: unused topics are never decoded; the mcap 1.6 traps are handled."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from logs_helpers import assert_recovers, cfg_with
from logs_synth import synth_record
from tbmpc_cli.stages.ingest import ingest_logs
from tbmpc_cli.logs.messages import typestore
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.logs.writer import write_flight

POSE, CMD = "/vrpn_client_node/ardrone/pose", "/cmd_vel"


def _write_with_camera(path, rec, **options):
    """A bare MCAP by hand: pose and cmd as usual, plus a camera channel whose schema and payloads are
    garbage — any attempt to parse or decode it fails."""
    ts = typestore(2)
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=32 << 10, **options)
        w.start(profile="ros2", library="test")
        ids = {}
        for topic, typ in ((POSE, "geometry_msgs/msg/PoseStamped"), (CMD, "geometry_msgs/msg/Twist")):
            sid = w.register_schema(typ, "ros2msg", ts.generate_msgdef(typ, ros_version=2)[0].encode())
            ids[topic] = w.register_channel(topic, "cdr", sid)
        bad = w.register_schema("broken/msg/Camera", "ros2msg", b"%%% not a message definition ((( \x00")
        cam = w.register_channel("/camera", "cdr", bad)
        T = ts.types
        events = [(int(t * 1e9), 0, i) for i, t in enumerate(rec.pose.log_time)]
        events += [(int(t * 1e9), 1, i) for i, t in enumerate(rec.cmd.log_time)]
        events += [(int((rec.pose.log_time[0] + k / 10) * 1e9), 2, k) for k in range(int(10 * (rec.pose.log_time[-1] - rec.pose.log_time[0])))]
        rng = np.random.default_rng(0)
        for ns, kind, i in sorted(events):
            if kind == 0:
                d = rec.pose.data[i]
                st = rec.pose.stamp[i]
                msg = T["geometry_msgs/msg/PoseStamped"](
                    header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(st), nanosec=int((st % 1) * 1e9)), frame_id="w"),
                    pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=d[0], y=d[1], z=d[2]),
                                                     orientation=T["geometry_msgs/msg/Quaternion"](x=d[3], y=d[4], z=d[5], w=d[6])))
                w.add_message(ids[POSE], log_time=ns, publish_time=ns, data=bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")))
            elif kind == 1:
                c = rec.cmd.data[i]
                V = T["geometry_msgs/msg/Vector3"]
                msg = T["geometry_msgs/msg/Twist"](linear=V(x=c[0], y=c[1], z=c[2]), angular=V(x=c[3], y=c[4], z=c[5]))
                w.add_message(ids[CMD], log_time=ns, publish_time=ns, data=bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/Twist")))
            else:
                w.add_message(cam, log_time=ns, publish_time=ns, data=rng.bytes(20000))
        w.finish()


@pytest.fixture(scope="module")
def rec():
    return synth_record(duration=10.0, seed=4, noise=5e-4)


@pytest.mark.parametrize("options", [{}, {"repeat_channels": False}, {"use_statistics": False}])
def test_unused_topic_never_parsed_or_decoded(tmp_path, rec, options):
    path = tmp_path / "cam.mcap"
    _write_with_camera(path, rec, **options)
    raw = read_log(path, {POSE, CMD})
    assert set(raw.messages) == {POSE, CMD}
    assert raw.topics["/camera"] == "broken/msg/Camera"
    assert len(raw.messages[POSE].data) == len(rec.pose.stamp) == raw.messages[POSE].declared
    ds = ingest_logs([path], cfg_with())
    assert_recovers(ds)


def test_mcap_library_trap_reproduced(tmp_path, rec):
    """The trap this reader exists for: mcap's own reader fails on repeat_channels=False files."""
    path = tmp_path / "cam.mcap"
    _write_with_camera(path, rec, repeat_channels=False)
    with open(path, "rb") as fh, pytest.raises(KeyError):
        list(make_reader(fh).iter_messages(topics=[CMD]))
    assert len(read_log(path, {CMD}).messages[CMD].data) == len(rec.cmd.log_time)


def test_split_rosbag2_mcap(tmp_path, rec):
    """A ROS 2 bag split into two mcap files (ros2 bag record --max-bag-duration) reads as one log."""
    import dataclasses

    import yaml

    from tbmpc_cli.logs.record import TimedArray

    def part(lo, hi):
        def cut(ta, key="log_time"):
            m = (getattr(ta, key) >= lo) & (getattr(ta, key) < hi)
            return TimedArray(ta.stamp[m], ta.log_time[m], ta.data[m])
        return dataclasses.replace(rec, pose=cut(rec.pose), cmd=cut(rec.cmd), truth=cut(rec.truth))

    mid = rec.pose.log_time[0] + 5.0
    write_flight(part(0, mid), tmp_path / "bag", "rosbag2", "mcap")
    write_flight(part(mid, 1e12), tmp_path / "b2", "rosbag2", "mcap")
    (tmp_path / "b2" / "b2_0.mcap").rename(tmp_path / "bag" / "bag_1.mcap")
    meta = tmp_path / "bag" / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    other = yaml.safe_load((tmp_path / "b2" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    info["relative_file_paths"].append("bag_1.mcap")
    more = {t["topic_metadata"]["name"]: t["message_count"] for t in other["topics_with_message_count"]}
    for t in info["topics_with_message_count"]:
        t["message_count"] += more[t["topic_metadata"]["name"]]
    meta.write_text(yaml.safe_dump(doc))
    raw = read_log(tmp_path / "bag", {POSE, CMD})
    assert len(raw.messages[POSE].data) == len(rec.pose.stamp) == raw.messages[POSE].declared
    assert np.all(np.diff(raw.messages[POSE].log_ns) > 0)
    assert_recovers(ingest_logs([tmp_path / "bag"], cfg_with()))


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_chunk_compressions(tmp_path, rec, compression):
    path = tmp_path / "f.mcap"
    write_flight(rec, path, compression=compression, chunk_size=16 << 10)
    raw = read_log(path, {POSE, CMD})
    assert len(raw.messages[CMD].data) == len(rec.cmd.log_time) == raw.messages[CMD].declared
    assert_recovers(ingest_logs([path], cfg_with()))
