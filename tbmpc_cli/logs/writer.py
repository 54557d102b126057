"""Write a :class:`~tbmpc_cli.logs.record.FlightRecord` as a real flight log.

Formats (``fmt``):

* ``"mcap"`` — bare MCAP, profile ``ros2``, messages in ROS 2 CDR with the ROS 2
  ``.msg`` definitions embedded as ``ros2msg`` schemas (what ``ros2 bag`` and
  mcap-ros2-support write; opens in Foxglove). Chunked, zstd by default, CRCs on,
  statistics, chunk and message indexes.
* ``"mcap-ros1"`` — bare MCAP, profile ``ros1``, ROS 1 serialisation with
  ``ros1msg`` schemas (what ``mcap convert`` makes of a ROS 1 bag).
* ``"bag"`` — ROS 1 bag v2.0 (rosbags.rosbag1.Writer).
* ``"rosbag2"`` — ROS 2 bag directory with ``metadata.yaml`` (rosbags.rosbag2.Writer),
  ``storage`` ``"sqlite3"`` or ``"mcap"``.

Topics (``record.topics``) and types (docs/design.md §2, §5): ``pose`` as
geometry_msgs/PoseStamped (``header.stamp`` = ``record.pose.stamp``, log time =
``record.pose.log_time``; ``pose_type`` selects TransformStamped or
nav_msgs/Odometry instead), ``cmd`` as geometry_msgs/Twist (no header: only its
log time), ``truth`` and ``nominal`` as std_msgs/Float64MultiArray, ``reference``
as geometry_msgs/PointStamped. :class:`ExtraTopic` adds any other topic — a
custom command type with its ``.msg`` definition, a camera
(sensor_msgs/Image), a TwistStamped velocity — for tests and benchmarks.

Messages are written in log-time order; the file (or bag directory) appears
atomically (:func:`tbmpc_cli.core.artifacts.atomic_path`), so a failed write leaves
nothing behind.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Literal, Mapping, Optional, Sequence

import numpy as np
from mcap.writer import CompressionType, Writer as McapWriter
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin, Writer as Bag2Writer
from rosbags.typesys.msg import denormalize_msgtype
from rosbags.typesys.store import Typestore

from tbmpc_cli.core.artifacts import atomic_path
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.messages import build_message, seconds_to_ns, stamp_parts, typestore
from tbmpc_cli.logs.record import FlightRecord, TimedArray

Format = Literal["mcap", "mcap-ros1", "bag", "rosbag2"]
FORMATS: tuple[str, ...] = ("mcap", "mcap-ros1", "bag", "rosbag2")
POSE_TYPES = {
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "TransformStamped": "geometry_msgs/msg/TransformStamped",
    "Odometry": "nav_msgs/msg/Odometry",
}


@dataclass
class ExtraTopic:
    """A further topic to write: ``messages`` (nested mappings for
    :func:`~tbmpc_cli.logs.messages.build_message`, consumed lazily) at ``log_time``
    (float seconds, one per message). ``msgdef`` is the ROS ``.msg`` text of a type
    the standard stores lack (with ``MSG:`` sections for its own custom dependencies)."""

    topic: str
    msgtype: str
    log_time: Sequence[float] | np.ndarray
    messages: Iterable[Mapping[str, Any]]
    msgdef: Optional[str] = None


@dataclass
class _Stream:
    topic: str
    msgtype: str
    log_ns: np.ndarray
    make: Callable[[int], object] | Iterator[object]
    index: int = 0
    rank: int = 0
    extra: dict = field(default_factory=dict)


def write_flight(
    record: FlightRecord,
    path: str | Path,
    fmt: Format = "mcap",
    storage: Literal["sqlite3", "mcap"] = "sqlite3",
    *,
    extra: Sequence[ExtraTopic] = (),
    pose_type: Literal["PoseStamped", "TransformStamped", "Odometry"] = "PoseStamped",
    compression: Literal["zstd", "lz4", "none"] = "zstd",
    chunk_size: int = 1 << 20,
    skip: Sequence[str] = (),
    mcap_options: Optional[Mapping[str, Any]] = None,
) -> None:
    """Write ``record`` (plus ``extra`` topics) to ``path`` in format ``fmt``.

    ``compression`` applies to MCAP chunks (``"zstd"``, ``"lz4"``, ``"none"``) and to ROS 1
    bag chunks (``"lz4"``; ``"zstd"`` maps to lz4, the closest bag codec); ROS 2 bags are
    written uncompressed. ``skip`` names record streams (``"pose"``, ``"cmd"``, ``"truth"``, ...)
    to leave out, for tests of logs missing a topic. ``mcap_options`` are passed to
    ``mcap.writer.Writer`` (e.g. ``repeat_channels=False``, ``use_statistics=False``,
    ``use_chunking=False``) to reproduce other writers' files.
    """
    if fmt not in FORMATS:
        raise LogError(f"{path}: unknown log format '{fmt}' (use one of {', '.join(FORMATS)})")
    if storage not in ("sqlite3", "mcap"):
        raise LogError(f"{path}: unknown ROS 2 bag storage '{storage}' (use sqlite3 or mcap)")
    if pose_type not in POSE_TYPES:
        raise LogError(f"{path}: unknown pose type '{pose_type}' (use {', '.join(POSE_TYPES)})")
    ros_version = 1 if fmt in ("bag", "mcap-ros1") else 2
    ts = typestore(ros_version, {e.msgtype: e.msgdef for e in extra if e.msgdef})
    streams = [s for s in _record_streams(ts, record, POSE_TYPES[pose_type], ros_version) if s.extra["key"] not in skip]
    for e in extra:
        if e.msgtype not in ts.fielddefs:
            raise LogError(f"{path}: topic '{e.topic}': type {e.msgtype} is not a standard type; give its msgdef")
        msgs = _built(ts, e.msgtype, e.messages)  # bound now: a generator expression would see the last e
        streams.append(_Stream(e.topic, e.msgtype, seconds_to_ns(np.asarray(e.log_time, dtype=float)), msgs))
    for rank, s in enumerate(streams):
        s.rank = rank
    target = Path(path)
    with atomic_path(target, directory=(fmt == "rosbag2")) as tmp:
        if fmt in ("mcap", "mcap-ros1"):
            _write_mcap(tmp, ts, streams, ros_version, compression, chunk_size, record, dict(mcap_options or {}))
        elif fmt == "bag":
            _write_bag1(tmp, ts, streams, compression)
        else:
            _write_bag2(tmp, ts, streams, storage, record)
            _rename_bag2_files(tmp, target.name)
        if tmp.is_file():
            tmp.chmod(0o644)  # a log, not a secret (mkstemp makes 0600)


def _built(ts: Typestore, msgtype: str, messages: Iterable[Mapping[str, Any]]) -> Iterator[object]:
    return (build_message(ts, msgtype, m) for m in messages)


# --------------------------------------------------------------------------- streams of the record


def _record_streams(ts: Typestore, rec: FlightRecord, pose_type: str, ros_version: int) -> list[_Stream]:
    T = ts.types
    seq = ros_version == 1

    def header(ns: int, i: int, frame_id: str = rec.frame_id) -> object:
        sec, nsec = stamp_parts(ns)
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if seq:
            return T["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id=frame_id)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def multiarray(arr: TimedArray) -> Callable[[int], object]:
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        return lambda i: T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.array(arr.data[i], dtype=np.float64))

    pose_ns = seconds_to_ns(rec.pose.stamp)
    P, Q = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]

    def pose(i: int) -> object:
        d = rec.pose.data[i]
        h = header(int(pose_ns[i]), i)
        if pose_type.endswith("PoseStamped"):
            return T[pose_type](header=h, pose=T["geometry_msgs/msg/Pose"](position=P(x=d[0], y=d[1], z=d[2]),
                                                                        orientation=Q(x=d[3], y=d[4], z=d[5], w=d[6])))
        if pose_type.endswith("TransformStamped"):
            tf = T["geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=d[0], y=d[1], z=d[2]),
                                                rotation=Q(x=d[3], y=d[4], z=d[5], w=d[6]))
            return T[pose_type](header=h, child_frame_id="body", transform=tf)
        cov = np.zeros(36)
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=P(x=d[0], y=d[1], z=d[2]), orientation=Q(x=d[3], y=d[4], z=d[5], w=d[6])),
            covariance=cov)
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twc = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=cov)
        return T[pose_type](header=h, child_frame_id="body", pose=pwc, twist=twc)

    V3, Tw = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Twist"]

    def cmd(i: int) -> object:
        c = rec.cmd.data[i]
        return Tw(linear=V3(x=c[0], y=c[1], z=c[2]), angular=V3(x=c[3], y=c[4], z=c[5]))

    out = [
        _Stream(rec.topics["pose"], pose_type, seconds_to_ns(rec.pose.log_time), pose, extra={"key": "pose"}),
        _Stream(rec.topics["cmd"], "geometry_msgs/msg/Twist", seconds_to_ns(rec.cmd.log_time), cmd, extra={"key": "cmd"}),
        _Stream(rec.topics["truth"], "std_msgs/msg/Float64MultiArray", seconds_to_ns(rec.truth.log_time),
                multiarray(rec.truth), extra={"key": "truth"}),
    ]
    if rec.reference is not None:
        ref, ref_ns = rec.reference, seconds_to_ns(rec.reference.stamp)

        def point(i: int) -> object:
            d = ref.data[i]
            return T["geometry_msgs/msg/PointStamped"](header=header(int(ref_ns[i]), i, rec.reference_frame),
                                                        point=P(x=d[0], y=d[1], z=d[2]))

        out.append(_Stream(rec.topics["reference"], "geometry_msgs/msg/PointStamped", seconds_to_ns(ref.log_time), point,
                           extra={"key": "reference"}))
    if rec.nominal is not None:
        out.append(_Stream(rec.topics["nominal"], "std_msgs/msg/Float64MultiArray", seconds_to_ns(rec.nominal.log_time),
                           multiarray(rec.nominal), extra={"key": "nominal"}))
    return out


def _merged(streams: Sequence[_Stream]) -> Iterator[tuple[_Stream, int, object]]:
    """All messages of all streams in log-time order (ties: stream order)."""
    heap = [(int(s.log_ns[0]), s.rank, 0) for s in streams if len(s.log_ns)]
    heapq.heapify(heap)
    while heap:
        ns, rank, i = heapq.heappop(heap)
        s = streams[rank]
        msg = s.make(i) if callable(s.make) else next(s.make)
        yield s, ns, msg
        if i + 1 < len(s.log_ns):
            heapq.heappush(heap, (int(s.log_ns[i + 1]), rank, i + 1))


# --------------------------------------------------------------------------- format back ends


def _write_mcap(path: Path, ts: Typestore, streams: Sequence[_Stream], ros_version: int, compression: str,
                chunk_size: int, rec: FlightRecord, options: dict[str, Any]) -> None:
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
    with open(path, "wb") as fh:
        w = McapWriter(fh, chunk_size=chunk_size, compression=comp, **options)
        w.start(profile="ros1" if ros_version == 1 else "ros2", library="tbmpc log writer")
        channels: dict[int, int] = {}
        schemas: dict[str, int] = {}
        for s in streams:
            if s.msgtype not in schemas:
                text, _ = ts.generate_msgdef(s.msgtype, ros_version=ros_version)
                name = denormalize_msgtype(s.msgtype) if ros_version == 1 else s.msgtype
                schemas[s.msgtype] = w.register_schema(name, "ros1msg" if ros_version == 1 else "ros2msg", text.encode())
            channels[s.rank] = w.register_channel(s.topic, "ros1" if ros_version == 1 else "cdr", schemas[s.msgtype])
        ser = ts.serialize_ros1 if ros_version == 1 else ts.serialize_cdr
        seqs = {r: 0 for r in channels}
        for s, ns, msg in _merged(streams):
            w.add_message(channels[s.rank], log_time=ns, data=bytes(ser(msg, s.msgtype)), publish_time=ns,
                          sequence=seqs[s.rank])
            seqs[s.rank] += 1
        meta = {"yaw": repr(float(rec.yaw)), **{str(k): str(v) for k, v in rec.metadata.items()}}
        w.add_metadata("tbmpc", meta)
        w.finish()


def _write_bag1(path: Path, ts: Typestore, streams: Sequence[_Stream], compression: str) -> None:
    path.unlink(missing_ok=True)  # atomic_path made the temp file; rosbags refuses an existing one
    w = Bag1Writer(path)
    if compression in ("lz4", "zstd"):
        w.set_compression(Bag1Writer.CompressionFormat.LZ4)
    with w:
        conns = {s.rank: w.add_connection(s.topic, s.msgtype, typestore=ts) for s in streams}
        for s, ns, msg in _merged(streams):
            w.write(conns[s.rank], ns, ts.serialize_ros1(msg, s.msgtype))


def _write_bag2(path: Path, ts: Typestore, streams: Sequence[_Stream], storage: str, rec: FlightRecord) -> None:
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    w = Bag2Writer(path, version=9, storage_plugin=plugin)
    w.set_custom_data("tbmpc.yaw", repr(float(rec.yaw)))
    for k, v in rec.metadata.items():
        w.set_custom_data(f"tbmpc.{k}", str(v))
    with w:
        conns = {s.rank: w.add_connection(s.topic, s.msgtype, typestore=ts) for s in streams}
        for s, ns, msg in _merged(streams):
            w.write(conns[s.rank], ns, ts.serialize_cdr(msg, s.msgtype))


def _rename_bag2_files(bag: Path, name: str) -> None:
    """rosbags names the storage file after the (temporary) directory; give it the final
    bag name, ``<name>_0.db3`` / ``<name>_0.mcap`` as ``ros2 bag record`` does."""
    meta = bag / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    for f in sorted(bag.iterdir()):
        if f.name == "metadata.yaml":
            continue
        new = f"{name}_0{f.suffix}"
        f.rename(bag / new)
        text = text.replace(f.name, new)
    meta.write_text(text, encoding="utf-8")
