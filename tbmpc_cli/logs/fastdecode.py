"""Vectorised decoding of the fixed-layout standard types (PoseStamped, TwistStamped, Twist).

A 10-minute log has ~84 000 pose and command messages; decoding each into a
Python object costs ~12 µs (1 s in all). These types are a header (stamp, a
frame_id string) plus float64 fields, so messages of one length with one
frame_id length share a byte layout, and numpy reads them all at once.

Layouts: ROS 2 CDR little-endian (encapsulation ``00 01 00 00``; then
``int32 sec, uint32 nanosec, uint32 len, frame_id (len bytes incl. NUL)``, padding
to 8 relative to the end of the encapsulation, the float64s) and ROS 1
(``uint32 seq, uint32 sec, uint32 nsec, uint32 len, frame_id``, the float64s
unaligned). Anything else (big-endian CDR, other types, ragged frame_ids) returns
``None`` and the caller decodes message by message; the tests check that both
paths agree bit for bit.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

#: msgtype -> (has header, number of float64 fields after it, names of those fields)
LAYOUTS = {
    "geometry_msgs/msg/PoseStamped": (True, 7),
    "geometry_msgs/msg/TwistStamped": (True, 6),
    "geometry_msgs/msg/Twist": (False, 6),
}
TWIST_COLUMNS = {"linear.x": 0, "linear.y": 1, "linear.z": 2, "angular.x": 3, "angular.y": 4, "angular.z": 5}
_CDR_LE = b"\x00\x01\x00\x00"


def decode_fixed(msgtype: str, encoding: str, data: list[bytes]) -> Optional[tuple[np.ndarray, Optional[np.ndarray]]]:
    """(values (n, k) float64, header stamps (n,) int64 ns or None) or None when not applicable."""
    if msgtype not in LAYOUTS or encoding not in ("cdr", "ros1") or not data:
        return None
    has_header, k = LAYOUTS[msgtype]
    n = len(data)
    lengths = np.fromiter((len(d) for d in data), dtype=np.int64, count=n)
    if np.any(lengths != lengths[0]):
        return None
    L = int(lengths[0])
    buf = np.frombuffer(b"".join(data), dtype=np.uint8).reshape(n, L)
    if encoding == "cdr":
        if L < 4 or np.any(buf[:, :4] != np.frombuffer(_CDR_LE, dtype=np.uint8)):
            return None
        base, stamp_at, len_at = 4, 4, 12
    else:
        base, stamp_at, len_at = 0, 4, 12
    stamps = None
    if has_header:
        if L < len_at + 4:
            return None
        slen = buf[:, len_at:len_at + 4].copy().view("<u4")[:, 0]
        if np.any(slen != slen[0]):
            return None
        end = len_at + 4 + int(slen[0])
        start = base + ((end - base + 7) // 8) * 8 if encoding == "cdr" else end
        sec = buf[:, stamp_at:stamp_at + 4].copy().view("<i4" if encoding == "cdr" else "<u4")[:, 0].astype(np.int64)
        nsec = buf[:, stamp_at + 4:stamp_at + 8].copy().view("<u4")[:, 0].astype(np.int64)
        stamps = sec * 1_000_000_000 + nsec
    else:
        start = base
    if L != start + 8 * k:
        return None
    values = buf[:, start:start + 8 * k].copy().view("<f8").reshape(n, k)
    return values, stamps
