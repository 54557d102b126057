"""Decoded messages -> numeric streams: pose, world velocity, commands by field path.

Pose types: geometry_msgs PoseStamped (``pose``), TransformStamped (``transform``),
nav_msgs/Odometry (``pose.pose``); velocity: geometry_msgs/TwistStamped (``twist.linear``).
Commands: any type, by dotted field path (``linear.x``, ``attitude.roll``,
``data[1]``), a leading ``-`` negating the field.

Split topics (:func:`extract_fields`): any type, each column by field path; a field
path may name a fixed array (``q`` of px4_msgs and ULog: a quaternion w, x, y, z) or a
geometry_msgs/Quaternion (x, y, z, w; returned as w, x, y, z too). ULog topics carry
columns instead of payloads (``q[0]`` ... ``q[3]``); the same field paths apply.
Flags (:func:`extract_flag`): one boolean field (the landed flag of PX4's
``vehicle_land_detected``) as 0/1.

Time of a message: its ``header.stamp`` when ``log.time`` is ``"header"`` and the
type has a header (and the stamps are set); for px4_msgs types (no header) the
``timestamp`` field (µs since PX4 boot, the one clock of every PX4 topic); for ULog
the ``timestamp`` field always; else the log (receive) time.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.fastdecode import TWIST_COLUMNS, decode_fixed
from tbmpc_cli.logs.reader import TopicMessages

POSE_FIELDS = {
    "geometry_msgs/msg/PoseStamped": ("pose.position", "pose.orientation"),
    "geometry_msgs/msg/TransformStamped": ("transform.translation", "transform.rotation"),
    "nav_msgs/msg/Odometry": ("pose.pose.position", "pose.pose.orientation"),
}
VELOCITY_FIELDS = {"geometry_msgs/msg/TwistStamped": "twist.linear"}
TWIST = "geometry_msgs/msg/Twist"
_PATH = re.compile(r"^-?[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?)*$")


@dataclass
class Stream:
    """One topic as numbers: ``t_ns`` (the chosen time, int64 ns), ``values`` (n, k)."""

    topic: str
    msgtype: str
    t_ns: np.ndarray
    log_ns: np.ndarray
    values: np.ndarray
    time_source: str
    #: per-message booleans, e.g. ``auto_hover`` for an all-zero Twist
    marks: dict[str, np.ndarray] = field(default_factory=dict)


def _decode_all(path: Path, tm: TopicMessages, role: str) -> list[Any]:
    out = []
    for i, raw in enumerate(tm.data):
        try:
            out.append(tm.decode(raw))
        except Exception as err:  # rosbags SerdeError, struct.error, IndexError on a damaged payload
            raise LogError(f"{path}: topic '{tm.topic}' ({role}): message {i} cannot be decoded as {tm.msgtype} "
                           f"({type(err).__name__}); the log is damaged") from err
    return out


def _stamps(path: Path, tm: TopicMessages, msgs: list[Any], time_mode: str) -> tuple[np.ndarray, str]:
    if tm.encoding == "ulog":
        return tm.log_ns.copy(), "ulog timestamp"
    if time_mode == "header" and msgs and tm.msgtype.startswith("px4_msgs/") and hasattr(msgs[0], "timestamp") \
            and not hasattr(msgs[0], "header"):
        us = np.array([int(m.timestamp) for m in msgs], dtype=np.int64)
        if np.all(us == 0):
            return tm.log_ns.copy(), "log (px4 timestamps are all zero)"
        return us * 1000, "px4 timestamp"
    if time_mode == "log" or not msgs or not hasattr(msgs[0], "header"):
        return tm.log_ns.copy(), "log"
    st = np.array([(m.header.stamp.sec, m.header.stamp.nanosec) for m in msgs], dtype=np.int64).reshape(-1, 2)
    return _choose(tm, st[:, 0] * 1_000_000_000 + st[:, 1], time_mode)


def _choose(tm: TopicMessages, header_ns: np.ndarray | None, time_mode: str) -> tuple[np.ndarray, str]:
    if time_mode == "log" or header_ns is None:
        return tm.log_ns.copy(), "log"
    if np.all(header_ns == 0):
        return tm.log_ns.copy(), "log (header stamps are all zero)"
    return header_ns, "header"


def _fixed_stream(path: Path, tm: TopicMessages, time_mode: str, key: str, width: int,
                  values: Callable[[list[Any]], np.ndarray]) -> Stream:
    """A stream of a fixed-layout message type: the first ``width`` columns of the vectorised decoder
    (:mod:`.fastdecode`) when it knows the type, else ``values`` of the decoded messages."""
    fast = decode_fixed(tm.msgtype, tm.encoding, tm.data)
    if fast is not None:
        t_ns, src = _choose(tm, fast[1], time_mode)
        return Stream(tm.topic, tm.msgtype, t_ns, tm.log_ns, fast[0][:, :width], src)
    msgs = _decode_all(path, tm, key)
    t_ns, src = _stamps(path, tm, msgs, time_mode)
    return Stream(tm.topic, tm.msgtype, t_ns, tm.log_ns, values(msgs).reshape(-1, width), src)


def extract_pose(path: Path, tm: TopicMessages, time_mode: str, key: str) -> Stream:
    """(n, 7): position x, y, z and quaternion x, y, z, w in mocap coordinates."""
    if tm.msgtype not in POSE_FIELDS:
        raise LogError(f"{path}: topic '{tm.topic}' ({key}) has type {tm.msgtype}; a pose topic must be "
                       "geometry_msgs/PoseStamped, TransformStamped or nav_msgs/Odometry")
    pos_get, rot_get = attrgetter(POSE_FIELDS[tm.msgtype][0]), attrgetter(POSE_FIELDS[tm.msgtype][1])

    def values(msgs: list[Any]) -> np.ndarray:
        return np.array([(p.x, p.y, p.z, q.x, q.y, q.z, q.w) for p, q in ((pos_get(m), rot_get(m)) for m in msgs)],
                        dtype=float)

    return _fixed_stream(path, tm, time_mode, key, 7, values)


def extract_velocity(path: Path, tm: TopicMessages, time_mode: str, key: str) -> Stream:
    """(n, 3): world-frame linear velocity in mocap coordinates."""
    if tm.msgtype not in VELOCITY_FIELDS:
        raise LogError(f"{path}: topic '{tm.topic}' ({key}) has type {tm.msgtype}; a velocity topic must be "
                       "geometry_msgs/TwistStamped (world frame)")
    get = attrgetter(VELOCITY_FIELDS[tm.msgtype])
    return _fixed_stream(path, tm, time_mode, key, 3,
                         lambda msgs: np.array([(v.x, v.y, v.z) for v in map(get, msgs)], dtype=float))


#: one field path: ((name, index or None), ...) and the sign of a leading ``-``
FieldParts = tuple[tuple[tuple[str, Optional[int]], ...], float]


def parse_field_path(spec: Any) -> Optional[FieldParts]:
    """The parts and sign of the dotted field path ``spec`` (``-attitude.q``, ``data[1]``), or None
    for text that is not one. The one parser of field paths: ingest's getters here and the
    simulator's layout (:class:`tbmpc_cli.sim.topics.FieldPath`)."""
    if not isinstance(spec, str) or not _PATH.match(spec):
        return None
    parts = []
    for part in spec.lstrip("-").split("."):  # name or name[i], by _PATH
        name, _, index = part.partition("[")
        parts.append((name, int(index[:-1]) if index else None))
    return tuple(parts), -1.0 if spec.startswith("-") else 1.0


def _parsed(path: Path, spec: str, key: str) -> FieldParts:
    parsed = parse_field_path(spec)
    if parsed is None:
        raise LogError(f"{path}: {key} = '{spec}' is not a field path (write e.g. linear.x, -roll or data[1])")
    return parsed


def field_getter(path: Path, spec: str, key: str) -> tuple[Callable[[Any], Any], float]:
    """A getter for the dotted field path ``spec`` and its sign (a leading ``-`` negates)."""
    parts, sign = _parsed(path, spec, key)

    def get(msg: Any) -> Any:
        v = msg
        for name, idx in parts:
            v = getattr(v, name)
            if idx is not None:
                v = v[idx]
        return v

    return get, sign


def _top_fields(tm: TopicMessages, msgs: list[Any]) -> str:
    if tm.columns is not None:
        names = []
        for n in tm.columns:
            base = re.sub(r"\[\d+\]$", "", n)
            if base not in names:
                names.append(base)
        return ", ".join(names)
    fields_here = getattr(msgs[0], "__dataclass_fields__", {}) if msgs else {}
    return ", ".join(n for n in fields_here if not n.startswith("__"))


def _column(path: Path, tm: TopicMessages, spec: str, key: str) -> np.ndarray:
    """A ULog field path: ``x``, ``q`` (an array: all of ``q[0]``, ``q[1]``, ...), ``q[2]``, ``a.b``."""
    cols = tm.columns or {}
    name = spec.lstrip("-")
    if name in cols:
        return np.asarray(cols[name], dtype=float)
    parts = [cols[f"{name}[{i}]"] for i in range(len(cols)) if f"{name}[{i}]" in cols]
    if parts:
        return np.stack([np.asarray(c, dtype=float) for c in parts], axis=1)
    raise LogError(f"{path}: topic '{tm.topic}' (ULog {tm.msgtype}): {key} = '{spec}' is not a field; "
                   f"fields: {_top_fields(tm, [])}")


def field_values(path: Path, tm: TopicMessages, msgs: list[Any], spec: str, key: str) -> np.ndarray:
    """(n,) numbers or (n, k) arrays of the field path ``spec`` (sign applied); a
    geometry_msgs/Quaternion-like value (x, y, z, w attributes) comes back as (n, 4) w, x, y, z."""
    if tm.columns is not None:
        return _parsed(path, spec, key)[1] * _column(path, tm, spec, key)
    get, sign = field_getter(path, spec, key)
    try:
        first = get(msgs[0]) if msgs else 0.0
        if all(hasattr(first, a) for a in "xyzw") and not isinstance(first, np.ndarray):
            vals = np.array([(v.w, v.x, v.y, v.z) for v in map(get, msgs)], dtype=float).reshape(-1, 4)
        elif isinstance(first, (np.ndarray, list, tuple)):
            vals = np.array([np.asarray(get(m), dtype=float) for m in msgs], dtype=float)
            if vals.ndim != 2:
                raise TypeError("is a ragged sequence")
        elif isinstance(first, (bool, str, bytes)) or not isinstance(first, (int, float, np.number)):
            raise TypeError(f"is {type(first).__name__}, not a number")
        else:
            vals = np.array([float(get(m)) for m in msgs], dtype=float)
    except (AttributeError, IndexError, TypeError, ValueError) as err:
        raise LogError(f"{path}: topic '{tm.topic}' ({tm.msgtype}): {key} = '{spec}' does not name a "
                       f"numeric field ({err}); top-level fields: {_top_fields(tm, msgs)}") from None
    return sign * vals


def extract_fields(path: Path, tm: TopicMessages, time_mode: str, specs: dict[str, str], key: str,
                   widths: dict[str, int]) -> Stream:
    """Split topics: the columns of ``specs`` (name -> field path) side by side, each of the width in
    ``widths`` (1 for a number, 4 for a quaternion); errors name ``key.name``."""
    msgs = [] if tm.columns is not None else _decode_all(path, tm, key)
    cols = []
    for name, spec in specs.items():
        v = field_values(path, tm, msgs, spec, f"{key}.{name}")
        v = v[:, None] if v.ndim == 1 else v
        if v.shape[1] != widths[name]:
            what = "a number" if widths[name] == 1 else f"{widths[name]} numbers (w, x, y, z)"
            raise LogError(f"{path}: topic '{tm.topic}' ({tm.msgtype}): {key}.{name} = '{spec}' has "
                           f"{v.shape[1]} value(s) per message; it must name {what}")
        cols.append(v)
    vals = np.hstack(cols) if cols else np.zeros((tm.count, 0))
    t_ns, src = _stamps(path, tm, msgs, time_mode)
    return Stream(tm.topic, tm.msgtype, t_ns, tm.log_ns, vals, src)


def extract_command(path: Path, tm: TopicMessages, time_mode: str, fields: dict[str, str], scale: float,
                    key: str) -> Stream:
    """(n, len(fields)): ``scale * sign * field`` per axis; marks ``auto_hover`` for an all-zero Twist."""
    if tm.columns is not None:
        s = extract_fields(path, tm, time_mode, fields, key, {a: 1 for a in fields})
        s.values = scale * s.values
        s.marks["auto_hover"] = np.zeros(tm.count, dtype=bool)
        return s
    if tm.msgtype == TWIST and all(spec.lstrip("-") in TWIST_COLUMNS for spec in fields.values()):
        fast = decode_fixed(tm.msgtype, tm.encoding, tm.data)
        if fast is not None:
            cols = [(-1.0 if spec.startswith("-") else 1.0) * scale * fast[0][:, TWIST_COLUMNS[spec.lstrip("-")]]
                    for spec in fields.values()]
            return Stream(tm.topic, tm.msgtype, tm.log_ns.copy(), tm.log_ns, np.stack(cols, axis=1), "log",
                          {"auto_hover": np.all(fast[0] == 0, axis=1)})
    msgs = _decode_all(path, tm, key)
    cols = []
    for axis, spec in fields.items():
        get, sign = field_getter(path, spec, f"{key}.{axis}")
        try:
            raw = [get(m) for m in msgs[:1]]
            if raw and (isinstance(raw[0], (bool, str, bytes)) or not isinstance(raw[0], (int, float, np.number))):
                raise TypeError(f"is {type(raw[0]).__name__}, not a number")
            col = np.array([float(get(m)) for m in msgs], dtype=float)
        except (AttributeError, IndexError, TypeError) as err:
            fields_here = getattr(msgs[0], "__dataclass_fields__", {}) if msgs else {}
            names = ", ".join(n for n in fields_here if not n.startswith("__"))
            raise LogError(f"{path}: topic '{tm.topic}' ({tm.msgtype}): {key}.{axis} = '{spec}' does not name a "
                           f"numeric field ({err}); top-level fields: {names}") from None
        cols.append(sign * scale * col)
    vals = np.stack(cols, axis=1) if cols else np.zeros((len(msgs), 0))
    t_ns, src = _stamps(path, tm, msgs, time_mode)
    marks = {}
    if tm.msgtype == TWIST:
        marks["auto_hover"] = np.array([m.linear.x == 0 and m.linear.y == 0 and m.linear.z == 0 and m.angular.x == 0
                                        and m.angular.y == 0 and m.angular.z == 0 for m in msgs], dtype=bool)
    else:
        marks["auto_hover"] = np.zeros(len(msgs), dtype=bool)
    return Stream(tm.topic, tm.msgtype, t_ns, tm.log_ns, vals, src, marks)



def extract_flag(path: Path, tm: TopicMessages, time_mode: str, spec: str, key: str) -> Stream:
    """(n, 1) 0.0 / 1.0: a boolean field by field path (PX4 ``vehicle_land_detected.landed``: a ULog
    ``bool``/``uint8`` column or a px4_msgs ``bool``), timed like every stream (:func:`_stamps`). A
    value other than false/true (0/1) is refused naming ``key``: the field is no flag."""
    _, sign = _parsed(path, spec, key)
    if sign < 0:
        raise LogError(f"{path}: topic '{tm.topic}': {key} = '{spec}': a flag cannot be negated; "
                       "name the boolean field that is true on the ground")
    msgs: list[Any] = []
    if tm.columns is not None:
        vals = _column(path, tm, spec, key)
    else:
        msgs = _decode_all(path, tm, key)
        get, _ = field_getter(path, spec, key)
        try:
            raw = [get(m) for m in msgs]
        except (AttributeError, IndexError, TypeError) as err:
            raise LogError(f"{path}: topic '{tm.topic}' ({tm.msgtype}): {key} = '{spec}' is not a field ({err}); "
                           f"top-level fields: {_top_fields(tm, msgs)}") from None
        bad = next((v for v in raw if not isinstance(v, (bool, int, np.bool_, np.integer))), None)
        if bad is not None:
            raise LogError(f"{path}: topic '{tm.topic}' ({tm.msgtype}): {key} = '{spec}' is "
                           f"{type(bad).__name__}, not a boolean field; top-level fields: {_top_fields(tm, msgs)}")
        vals = np.array([int(v) for v in raw], dtype=float)
    if vals.ndim != 1 or not np.all((vals == 0) | (vals == 1)):
        raise LogError(f"{path}: topic '{tm.topic}' ({tm.msgtype}): {key} = '{spec}' holds values other than "
                       "false/true (0/1); name a boolean field, e.g. landed")
    t_ns, src = _stamps(path, tm, msgs, time_mode)
    return Stream(tm.topic, tm.msgtype, t_ns, tm.log_ns, vals.astype(float)[:, None], src)
