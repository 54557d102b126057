"""A simulated flight laid out as the config's ``log:`` section reads it: its topics, message
types, field paths, frames and command signs, so that ``tbmpc ingest`` and ``tbmpc replay``
with the same config read back the flight the simulator flew.

The simulator's :class:`~tbmpc_cli.logs.record.FlightRecord` is in the z-up ENU world with an
FLU body (REP 103) and carries the body set-points U (forward, left) as a Twist. Ingest maps what it
reads to that world by ``p_world = M p_raw`` and ``R_world = M R_raw B`` (:func:`tbmpc_cli.logs.states.log_frame`):

* ``log.frame: ned`` (PX4): ``M = T`` with ``T = [[0, 1, 0], [1, 0, 0], [0, 0, −1]]`` (north,
  east, down -> east, north, up) and ``B = diag(1, −1, −1)`` (FRD -> FLU body), as
  px4_ros_com's ``frame_transforms`` does;
* ``log.frame: enu`` with ``log.pose``: ``M = diag(signs) · Π(up_axis)``, ``B = Mᵀ``
  (:func:`tbmpc_cli.logs.states.frame_matrix`).

So the simulator writes the inverse, ``p_raw = Mᵀ p_world``, ``R_raw = Mᵀ R_world Bᵀ``
(M and B are orthogonal), each field divided by its sign (a leading ``-`` in the path), and
each command field ``U / (sign · scale)`` (ingest reads ``U = sign · scale · field``).

Message type of a topic (:func:`choose_type`), first match wins: the px4_msgs type of a PX4
topic name (``vehicle_local_position``, ``/fmu/out/vehicle_attitude``, ... ; definitions in
:mod:`.px4_msgs`), then the standard ROS types the readers know (PoseStamped for ``log.pose``,
Twist for ``linear.x``, TwistStamped, PointStamped, Vector3Stamped, Odometry,
Float64MultiArray for ``data[i]``), else a type made for the paths (``tbmpc_sim/msg/...``,
float64 leaves, a header), whose definition is embedded in the log like any custom type.
Every configured path must resolve to a number (a 4-array for ``log.attitude.q``); a topic's
message carries all the roles configured on it (position and velocity of
``vehicle_local_position`` share one message). Velocities are the simulator's true
velocity at each mocap frame (PX4's estimator outputs a smooth velocity); a
``vehicle_local_position`` message also carries vx, vy, vz and the NED ``heading`` when the
config does not read them.

The landed flag (:func:`land_detected`): a PX4 log (any configured topic of a px4_msgs type)
also gets ``<namespace>/vehicle_land_detected`` (px4_msgs/VehicleLandDetected), or the config's
``log.airborne.landed_topic`` when it names one; PX4's land detector publishes it at 1 Hz and at
every change, so the messages come every second from the first pose and at the true takeoff and
touchdown (the log's metadata ``takeoff_time``, ``landing_time``); ``landed``, ``maybe_landed``,
``ground_contact`` (and ``at_rest``, ``has_low_throttle``) are true exactly on the ground.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from scipy.spatial.transform import Rotation

from tbmpc_cli.core.config import LogConfig
from tbmpc_cli.logs.extract import parse_field_path
from tbmpc_cli.logs.messages import typestore
from tbmpc_cli.logs.record import FlightRecord, TimedArray
from tbmpc_cli.logs.states import log_frame, quat_to_matrix
from tbmpc_cli.logs.writer import ExtraTopic, POSE_TYPES
from tbmpc_cli.sim.errors import SimError
from tbmpc_cli.sim.px4_msgs import px4_type

#: the boot time of the simulated PX4 (its ``timestamp`` fields count µs from boot)
BOOT_OFFSET_S = 10.0
_NUMERIC = {"bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
            "float32", "float64"}
#: standard types tried in this order for a topic that is not a PX4 one
STANDARD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseStamped",
                  "geometry_msgs/msg/PointStamped", "geometry_msgs/msg/Vector3Stamped", "nav_msgs/msg/Odometry",
                  "std_msgs/msg/Float64MultiArray")


# --------------------------------------------------------------------------- field paths


@dataclass(frozen=True)
class FieldPath:
    """A configured field path: ``parts`` ((name, index or None), ...) and the ``sign`` of a leading ``-``."""

    text: str
    parts: tuple[tuple[str, Optional[int]], ...]
    sign: float

    @classmethod
    def parse(cls, spec: str, key: str) -> "FieldPath":
        parsed = parse_field_path(spec)
        if parsed is None:
            raise SimError(f"key '{key}' = {spec!r} is not a field path (write e.g. linear.x, -roll_body or data[1])")
        return cls(spec, *parsed)


@dataclass
class _Field:
    path: FieldPath
    #: (n,) for a number, (n, k) for a whole array (log.attitude.q)
    values: np.ndarray
    key: str


@dataclass
class _Topic:
    topic: str
    role: str
    stamp: np.ndarray
    log_time: np.ndarray
    fields: list[_Field] = field(default_factory=list)
    #: a type that must be used (log.pose: a pose type the readers know)
    only: tuple[str, ...] = ()
    #: further top-level number fields per message (PX4 fields the config does not read)
    defaults: dict[str, np.ndarray] = field(default_factory=dict)


def _resolve(ts: Any, msgtype: str, path: FieldPath, width: int) -> bool:
    """Does ``path`` name a number (``width`` 0) or a numeric array of ``width`` entries in ``msgtype``?"""
    from rosbags.interfaces import Nodetype

    current = msgtype
    for i, (name, idx) in enumerate(path.parts):
        try:
            fields = dict(ts.get_msgdef(current).fields)
        except Exception:  # rosbags: unknown type
            return False
        if name not in fields:
            return False
        node, spec = fields[name]
        last = i == len(path.parts) - 1
        if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (inner_node, inner_spec), count = spec
            if idx is None:
                return (last and width > 0 and inner_node == Nodetype.BASE and inner_spec[0] in _NUMERIC
                        and (node == Nodetype.SEQUENCE or count == width))
            if node == Nodetype.ARRAY and idx >= count:
                return False
            if inner_node == Nodetype.BASE:
                return last and width == 0 and inner_spec[0] in _NUMERIC
            current = inner_spec
            continue
        if idx is not None:
            return False
        if node == Nodetype.BASE:
            return last and width == 0 and spec[0] in _NUMERIC
        current = spec
    return False


def _width(f: _Field) -> int:
    return 0 if f.values.ndim == 1 else int(f.values.shape[1])


def choose_type(ts: Any, t: _Topic, ros_version: int) -> tuple[str, Optional[str]]:
    """(message type, its definition or None for a standard one) for topic ``t`` (module docstring)."""
    candidates: list[tuple[str, Optional[str]]] = []
    px4 = px4_type(t.topic)
    if px4 is not None and not t.only:
        candidates.append(px4)
    candidates += [(name, None) for name in (t.only or STANDARD_TYPES)]
    for name, text in candidates:
        store = typestore(ros_version, {name: text}) if text else ts
        if all(_resolve(store, name, f.path, _width(f)) for f in t.fields):
            return name, text
    if t.only:
        raise SimError(f"key '{t.fields[0].key}': no pose type ({', '.join(t.only)}) has these fields")
    return _made_type(t)


def _camel(text: str) -> str:
    words = re.findall(r"[A-Za-z0-9]+", text)
    name = "".join(w[:1].upper() + w[1:] for w in words) or "Topic"
    return name if name[0].isalpha() else "T" + name


def _made_type(t: _Topic) -> tuple[str, str]:
    """A ``tbmpc_sim/msg/<Topic>`` type with a header and the configured paths as float64 fields
    (nested messages for dotted paths, arrays for indexed ones)."""
    root = _camel(t.topic)
    tree: dict[str, Any] = {}
    for f in t.fields:
        node = tree
        for i, (name, idx) in enumerate(f.path.parts):
            last = i == len(f.path.parts) - 1
            if last:
                size = _width(f) if idx is None else idx + 1
                prev = node.get(name)
                if isinstance(prev, dict):
                    raise SimError(f"key '{f.key}' = '{f.path.text}': '{name}' is used both as a number and a message")
                node[name] = max(int(prev or 0), size)
            else:
                if idx is not None:
                    raise SimError(f"key '{f.key}' = '{f.path.text}': an index inside a path needs a message array; "
                                   "the simulator writes plain fields (use e.g. data[1] or a.b)")
                child = node.setdefault(name, {})
                if not isinstance(child, dict):
                    raise SimError(f"key '{f.key}' = '{f.path.text}': '{name}' is used both as a number and a message")
                node = child
    sections: list[tuple[str, str]] = []

    def emit(name: str, node: dict[str, Any]) -> None:
        lines = ["std_msgs/Header header"] if name == root else []
        for fname, sub in node.items():
            if isinstance(sub, dict):
                child = name + _camel(fname)
                lines.append(f"tbmpc_sim/{child} {fname}")
                emit(child, sub)
            else:
                lines.append(f"float64 {fname}" if sub == 0 else f"float64[{sub}] {fname}")
        sections.append((name, "\n".join(lines) + "\n"))

    emit(root, tree)
    main = next(text for n, text in sections if n == root)
    deps = "".join("=" * 80 + f"\nMSG: tbmpc_sim/{n}\n{text}" for n, text in sections if n != root)
    return f"tbmpc_sim/msg/{root}", main + deps


def _set(doc: dict[str, Any], path: FieldPath, value: Any) -> None:
    node = doc
    for i, (name, idx) in enumerate(path.parts):
        last = i == len(path.parts) - 1
        if idx is not None:
            arr = node.setdefault(name, [])
            while len(arr) <= idx:
                arr.append(0.0 if last else {})
            if last:
                arr[idx] = value
            else:
                node = arr[idx]
        elif last:
            node[name] = value
        else:
            node = node.setdefault(name, {})


# --------------------------------------------------------------------------- frames


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices -> (n, 4) unit quaternions (w, x, y, z), w ≥ 0
    (:meth:`scipy.spatial.transform.Rotation.from_matrix`)."""
    xyzw = Rotation.from_matrix(np.asarray(R, dtype=float).reshape(-1, 3, 3)).as_quat()
    q = np.column_stack([xyzw[:, 3], xyzw[:, :3]])
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


# --------------------------------------------------------------------------- the layout


@dataclass
class Layout:
    """What to write: the record (topics renamed, data in the config's frame), streams of the
    record to leave out, extra topics, and per role the topic and message type (for the summary)."""

    record: FlightRecord
    skip: tuple[str, ...]
    extra: list[ExtraTopic]
    topics: dict[str, dict[str, str]]


def _at_poses(rec: FlightRecord, stream: TimedArray) -> np.ndarray:
    j = np.clip(np.searchsorted(stream.stamp, rec.pose.stamp), 0, len(stream.stamp) - 1)
    return stream.data[j]


def _world_velocity(rec: FlightRecord) -> np.ndarray:
    """The true world velocity at each pose: the simulator's world truth where the record has it,
    else the control-frame truth turned by the control yaw (metadata ``control_yaw``, default 0)."""
    world = getattr(rec, "world", None)
    if world is not None:
        return _at_poses(rec, world)[:, 3:6]
    T = _at_poses(rec, rec.truth)
    psi_c = float(rec.metadata.get("control_yaw", "0.0"))
    c, s = np.cos(psi_c), np.sin(psi_c)
    return np.stack([c * T[:, 1] - s * T[:, 4], s * T[:, 1] + c * T[:, 4], np.zeros(len(T))], axis=1)


def _landed_at(rec: FlightRecord, t: np.ndarray) -> np.ndarray:
    """Landed at times t: before ``takeoff_time`` or from ``landing_time`` on (the record's metadata)."""
    md = rec.metadata
    if "takeoff_time" not in md or "landing_time" not in md:
        return np.zeros(len(t), dtype=bool)
    return (t < float(md["takeoff_time"])) | (t >= float(md["landing_time"]))


def land_detected(rec: FlightRecord, period: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(times, landed) of the land detector's messages: every ``period`` s from the first pose and at
    each change of the true landed state (module docstring)."""
    if len(rec.pose.stamp) == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    t0, t1 = float(rec.pose.stamp[0]), float(rec.pose.stamp[-1])
    ticks = t0 + period * np.arange(int(np.floor((t1 - t0) / period)) + 1)
    changes = [float(rec.metadata[k]) for k in ("takeoff_time", "landing_time") if k in rec.metadata]
    t = np.unique(np.concatenate([ticks, [c for c in changes if t0 <= c <= t1]]))
    return t, _landed_at(rec, t)


def _land_topic_name(lc: LogConfig, planned: dict[str, "_Topic"]) -> Optional[str]:
    """The landed flag's topic: ``log.airborne.landed_topic``, else vehicle_land_detected beside the
    PX4 topics of a PX4 log (none for another log)."""
    airborne = getattr(lc, "airborne", None)
    named = getattr(airborne, "landed_topic", None)
    if named:
        return named
    px4 = [t for t in planned if px4_type(t) is not None]
    if not px4:
        return None
    namespace = px4[0].rstrip("/").rsplit("/", 1)[0] if "/" in px4[0].rstrip("/") else ""
    return f"{namespace}/vehicle_land_detected" if namespace or px4[0].startswith("/") else "vehicle_land_detected"


def _land_topic(rec: FlightRecord, lc: LogConfig, topic: str, ros_version: int) -> tuple[ExtraTopic, dict[str, str]]:
    """The landed flag as an extra topic: px4_msgs/VehicleLandDetected for a PX4 topic name, else a
    ``tbmpc_sim/msg/<Topic>`` type with a header and the bool ``log.airborne.landed_field``."""
    t, landed = land_detected(rec)
    start = float(rec.pose.stamp[0]) if len(rec.pose.stamp) else 0.0
    px4 = px4_type(topic)
    field_name = getattr(getattr(lc, "airborne", None), "landed_field", "landed")
    if px4 is not None:
        msgtype, text = px4
        stamps = _px4_time(t, start)
        flags = ("landed", "maybe_landed", "ground_contact", "has_low_throttle", "at_rest")

        def px4_msgs():
            for i in range(len(t)):
                on = bool(landed[i])
                yield {"timestamp": int(stamps[i]), **{f: on for f in flags}, "close_to_ground_or_skipped_check": on}

        return ExtraTopic(topic, msgtype, t, px4_msgs(), text), {"topic": topic, "type": msgtype}
    if not re.fullmatch(r"[a-z][a-z0-9_]*", field_name):
        raise SimError(f"key 'log.airborne.landed_field' = {field_name!r}: the simulator writes the landed flag as a "
                       "plain bool field (e.g. landed) of its own message")
    msgtype = f"tbmpc_sim/msg/{_camel(topic)}"
    text = f"std_msgs/Header header\nbool {field_name}\n"

    def made():
        for i in range(len(t)):
            yield {"header": {"stamp": float(t[i]), "frame_id": "world"}, field_name: bool(landed[i])}

    return ExtraTopic(topic, msgtype, t, made(), text), {"topic": topic, "type": msgtype}


def _px4_time(t: np.ndarray, start: float) -> np.ndarray:
    return np.round((np.asarray(t) - start + BOOT_OFFSET_S) * 1e6).astype(np.uint64)


def config_layout(record: FlightRecord, lc: LogConfig, ros_version: int = 2) -> Layout:
    """Lay ``record`` out as the config's ``log`` section ``lc`` reads it (module docstring)."""
    rec = dataclasses.replace(record, topics=dict(record.topics))
    M, B = log_frame(lc)
    identity = np.array_equal(M, np.eye(3)) and np.array_equal(B, np.eye(3))
    world_p = record.pose.data[:, :3]
    xyzw = record.pose.data[:, 3:7]
    R_raw = M.T @ quat_to_matrix(xyzw) @ B.T
    q_raw = matrix_to_quat_wxyz(R_raw)  # (w, x, y, z)
    p_raw = world_p @ M  # rows: Mᵀ p
    v_raw = _world_velocity(record) @ M
    # the NED heading of each pose (PX4's vehicle_local_position.heading): π/2 − the ENU yaw
    R_w = quat_to_matrix(xyzw)
    heading_ned = np.angle(np.exp(1j * (np.pi / 2 - np.arctan2(R_w[:, 1, 0], R_w[:, 0, 0]))))
    pose_t, pose_log = record.pose.stamp, record.pose.log_time
    planned: dict[str, _Topic] = {}
    skip: list[str] = []
    roles: dict[str, dict[str, str]] = {}

    def plan(topic: str, role: str, stamp: np.ndarray, log_time: np.ndarray, key: str) -> _Topic:
        t = planned.get(topic)
        if t is None:
            t = planned[topic] = _Topic(topic, role, stamp, log_time)
        elif t.stamp is not stamp:
            raise SimError(f"key '{key}': topic '{topic}' also carries the {t.role}, which the simulator writes at "
                           "other times; give the command its own topic")
        return t

    pose = getattr(lc, "pose", None)
    if pose is not None:
        rec.topics["pose"] = pose.topic
        roles["pose"] = {"topic": pose.topic, "type": POSE_TYPES["PoseStamped"]}
        if not identity:
            data = np.column_stack([p_raw, q_raw[:, 1:], q_raw[:, :1]])
            rec.pose = dataclasses.replace(record.pose, data=data)
    else:
        position, attitude = lc.position, lc.attitude
        for axis, col in (("x", 0), ("y", 1), ("z", 2)):
            key = f"log.position.{axis}"
            fp = FieldPath.parse(getattr(position, axis), key)
            plan(position.topic, "position", pose_t, pose_log, key).fields.append(_Field(fp, p_raw[:, col] * fp.sign, key))
        fq = FieldPath.parse(attitude.q, "log.attitude.q")
        if fq.sign < 0:
            raise SimError("key 'log.attitude.q': a quaternion field cannot be negated")
        plan(attitude.topic, "attitude", pose_t, pose_log, "log.attitude.q").fields.append(_Field(fq, q_raw, "log.attitude.q"))
        skip.append("pose")
    vel = getattr(lc, "velocity", None)
    if vel is not None:
        for axis, col in (("x", 0), ("y", 1), ("z", 2)):
            key = f"log.velocity.{axis}"
            spec = getattr(vel, axis, None) or f"twist.linear.{axis}"
            fp = FieldPath.parse(spec, key)
            plan(vel.topic, "velocity", pose_t, pose_log, key).fields.append(_Field(fp, v_raw[:, col] * fp.sign, key))
    cmd = lc.command
    if pose is not None:
        planned_roles = {pose.topic: "pose", **{t.topic: t.role for t in planned.values()}}
    else:
        planned_roles = {t.topic: t.role for t in planned.values()}
    if cmd.topic in planned_roles:
        raise SimError(f"key 'log.command.topic': '{cmd.topic}' is also the {planned_roles[cmd.topic]} topic; "
                       "the simulator writes commands on a topic of their own")
    U = record.cmd.data[:, :2]
    twist_fields = {"x": "linear.x", "y": "linear.y"}
    paths = {a: FieldPath.parse(getattr(cmd, a), f"log.command.{a}") for a in ("x", "y")}
    if all(paths[a].text == twist_fields[a] for a in paths) and cmd.scale == 1.0:
        rec.topics["cmd"] = cmd.topic  # the simulator's own Twist: bit for bit (auto-hover kept)
        roles["command"] = {"topic": cmd.topic, "type": "geometry_msgs/msg/Twist"}
    else:
        skip.append("cmd")
        t = plan(cmd.topic, "command", record.cmd.stamp, record.cmd.log_time, "log.command.x")
        for k, a in enumerate(("x", "y")):
            t.fields.append(_Field(paths[a], U[:, k] / (paths[a].sign * cmd.scale), f"log.command.{a}"))
    ts = typestore(ros_version)
    extra = []
    start = float(record.pose.stamp[0]) if len(record.pose.stamp) else 0.0
    for t in planned.values():
        msgtype, text = choose_type(ts, t, ros_version)
        for r in {f.key.split(".")[1] for f in t.fields}:
            roles[r] = {"topic": t.topic, "type": msgtype}
        if msgtype == "px4_msgs/msg/VehicleLocalPosition":  # what PX4 fills in and the config does not read
            configured = {f.path.parts[0][0] for f in t.fields}
            t.defaults = {k: v for k, v in (("vx", v_raw[:, 0]), ("vy", v_raw[:, 1]), ("vz", v_raw[:, 2]),
                                            ("z_deriv", v_raw[:, 2]), ("heading", heading_ned))
                          if k not in configured}
        extra.append(ExtraTopic(t.topic, msgtype, t.log_time, _messages(t, msgtype, start), text))
    land = _land_topic_name(lc, planned)
    if land is not None:
        used = {pose.topic} if pose is not None else set()
        if land in used | set(planned) | {cmd.topic}:
            raise SimError(f"key 'log.airborne.landed_topic': '{land}' is also a pose, position, attitude or command "
                           "topic; the simulator writes the landed flag on a topic of its own")
        topic, role = _land_topic(record, lc, land, ros_version)
        extra.append(topic)
        roles["landed"] = role
    return Layout(rec, tuple(skip), extra, roles)


def _messages(t: _Topic, msgtype: str, start: float):
    """One nested mapping per message (lazily) for :func:`tbmpc_cli.logs.messages.build_message`."""
    px4 = msgtype.startswith("px4_msgs/")
    stamps = _px4_time(t.stamp, start) if px4 else None
    for i in range(len(t.stamp)):
        doc: dict[str, Any] = {}
        if px4:
            doc["timestamp"] = int(stamps[i])
            if msgtype.endswith(("LocalPosition", "Attitude", "Odometry")):
                doc["timestamp_sample"] = int(stamps[i])
        elif msgtype not in ("geometry_msgs/msg/Twist", "std_msgs/msg/Float64MultiArray"):
            doc["header"] = {"stamp": float(t.stamp[i]), "frame_id": "world"}
        for name, values in t.defaults.items():
            doc[name] = float(values[i])
        for f in t.fields:
            v = f.values[i]
            _set(doc, f.path, [float(x) for x in v] if np.ndim(v) else float(v))
        if msgtype == "px4_msgs/msg/VehicleLocalPosition":
            doc.update(xy_valid=True, z_valid=True, v_xy_valid=True, v_z_valid=True, heading_good_for_control=True)
        yield _arrays(doc)


def _arrays(doc: Any) -> Any:
    """Lists of numbers become numpy arrays (what build_message expects for numeric arrays)."""
    if isinstance(doc, dict):
        return {k: _arrays(v) for k, v in doc.items()}
    if isinstance(doc, list):
        if all(isinstance(v, (int, float)) for v in doc):
            return np.asarray(doc, dtype=float)
        return [_arrays(v) for v in doc]
    return doc
