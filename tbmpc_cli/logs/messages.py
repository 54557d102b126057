"""ROS message objects from plain values, and typestores built from message definitions.

Both the writer and the readers use rosbags' typestores (``rosbags.typesys``):
standard types come from the ROS 1 Noetic / ROS 2 Humble stores, custom types
are registered from their ``.msg`` text (the writer) or from the definitions
embedded in a log (the readers). :func:`build_message` turns nested mappings
into typestore message objects, so callers describe a message as
``{"header": {"stamp": 1.7e9, "frame_id": "world"}, "pose": {...}}``; fields
left out get ROS defaults (zero, empty string, empty sequence).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

TIME_TYPE = "builtin_interfaces/msg/Time"
_NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def typestore(ros_version: int, definitions: Mapping[str, str] | None = None) -> Typestore:
    """A fresh standard typestore (ROS 1 Noetic or ROS 2 Humble) plus ``definitions``
    (type name -> ROS ``.msg`` text, dependencies appended in the usual ``MSG:`` format)."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    for name, text in (definitions or {}).items():
        ts.register(get_types_from_msg(text, name))
    return ts


def embedded_typestore(definitions: Mapping[str, tuple[str, str]]) -> Typestore:
    """A typestore holding only the definitions found in a log: type name -> (format, text),
    format ``"msg"`` (ROS 1 / ROS 2 ``.msg`` with ``MSG:`` sections) or ``"idl"``."""
    ts = get_typestore(Stores.EMPTY)
    for name, (fmt, text) in definitions.items():
        if fmt == "idl":
            sep = "=" * 80 + "\n"
            parts = text.split(sep)[1:] if text.startswith(sep + "IDL: ") else [text]
            for part in parts:
                body = part.split("\n", 1)[1] if part.startswith("IDL: ") else part
                ts.register(get_types_from_idl(body))
        else:
            ts.register(get_types_from_msg(text, name))
    return ts


def stamp_parts(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec)."""
    return int(ns // 1_000_000_000), int(ns % 1_000_000_000)


def seconds_to_ns(t: np.ndarray | float) -> np.ndarray:
    """Float seconds (ROS time, ~1.7e9) -> int64 nanoseconds without the ~256 ns error of
    ``t * 1e9`` in float64: the integer and fractional seconds are converted separately."""
    t = np.asarray(t, dtype=float)
    sec = np.floor(t)
    return sec.astype(np.int64) * 1_000_000_000 + np.round((t - sec) * 1e9).astype(np.int64)


def build_message(ts: Typestore, typename: str, value: Mapping[str, Any] | None = None) -> object:
    """Build a typestore message of ``typename`` from a nested mapping.

    A ``builtin_interfaces/msg/Time`` field takes int nanoseconds, float seconds or
    ``{"sec", "nanosec"}``; sequences of numbers take lists or numpy arrays.
    """
    value = dict(value or {})
    if typename == TIME_TYPE and "ns" in value:
        sec, nsec = stamp_parts(int(value.pop("ns")))
        value = {"sec": sec, "nanosec": nsec}
    msgdef = ts.get_msgdef(typename)
    names = {name for name, _ in msgdef.fields}
    unknown = sorted(set(value) - names)
    if unknown:
        raise KeyError(f"{typename} has no field '{unknown[0]}' (fields: {', '.join(sorted(names))})")
    kwargs = {name: _field(ts, desc, value.get(name)) for name, desc in msgdef.fields}
    return msgdef.cls(**kwargs)


def _time_value(ts: Typestore, v: Any) -> object:
    if isinstance(v, (int, np.integer)):
        return build_message(ts, TIME_TYPE, {"ns": int(v)})
    if isinstance(v, (float, np.floating)):
        return build_message(ts, TIME_TYPE, {"ns": int(seconds_to_ns(float(v)))})
    return build_message(ts, TIME_TYPE, v)


def _field(ts: Typestore, desc: tuple, v: Any) -> Any:
    node, spec = desc
    if node == Nodetype.NAME:
        if spec == TIME_TYPE and v is not None and not isinstance(v, Mapping):
            return _time_value(ts, v)
        return v if (v is not None and not isinstance(v, Mapping)) else build_message(ts, spec, v)
    if node == Nodetype.BASE:
        base = spec[0]
        if base == "string":
            return "" if v is None else str(v)
        if v is None:
            return False if base == "bool" else 0 if base not in ("float32", "float64") else 0.0
        return v
    # ARRAY (fixed length) or SEQUENCE
    (inner_node, inner_spec), count = spec
    if inner_node == Nodetype.BASE and inner_spec[0] in _NUMPY:
        arr = np.asarray([] if v is None else v, dtype=_NUMPY[inner_spec[0]])
        if node == Nodetype.ARRAY and v is None:
            arr = np.zeros(count, dtype=_NUMPY[inner_spec[0]])
        return arr
    items = list(v or [])
    return [_field(ts, (inner_node, inner_spec), item) for item in items]
