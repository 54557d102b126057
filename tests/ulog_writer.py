"""A small PX4 ULog writer for tests (the file format of https://docs.px4.io/main/en/dev_log/ulog_file_format.html).

    write_ulog(path, {"vehicle_local_position": {"timestamp": t_us, "x": x, "y": y, "z": z, "vx": vx, ...},
                      "vehicle_attitude": {"timestamp": t_us, "q": q_wxyz (n, 4)}, ...})

Each topic is a mapping field name -> array with one row per message: a ``timestamp``
field (µs, unsigned 64 bit; PX4's time since boot) is required; a 1-D array is a
scalar field, an (n, k) array a fixed-size array field ``type[k]`` (``q[0..3]``).
Field types follow the numpy dtype (float32 -> ``float``, float64 -> ``double``,
uint8 -> ``uint8_t``, bool -> ``bool``, int32 -> ``int32_t``, ...); pass float32
arrays for PX4's float fields.

What is written, in the order the format prescribes:

* the file header: magic ``ULog`` 0x01 0x12 0x35, version 1, the start timestamp (u64 µs);
* the flag bits message ``B`` (compat and incompat flags all 0, no appended data);
* ``I`` info messages (``info``: key -> str, int or float; ``sys_name`` by default);
* one ``F`` format message per topic (``name:uint64_t timestamp;float x;float[4] q;``);
* the data section: an ``A`` add-logged message per topic (multi_id 0, msg_id in topic
  order), then every topic's ``D`` data messages merged in timestamp order (ties in
  topic order), each ``msg_id u16`` + the packed fields (little endian, no padding).

Every message is ``u16 msg_size, u8 msg_type, payload``. The file appears atomically
(written beside it, then renamed).

For crafted (hostile) files: ``version`` sets the header's version byte; ``formats`` adds ``F``
messages of any text after the topics' own (``"t0:t1 a;t1 b;"``), and ``logged`` adds an ``A``
message for each of those format names (msg_ids after the topics', no data); :func:`messages`
lists the framing of a file's bytes (offset, payload size, type) so a test can damage one field.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
_TYPES = {
    np.dtype(np.int8): "int8_t", np.dtype(np.uint8): "uint8_t", np.dtype(np.int16): "int16_t",
    np.dtype(np.uint16): "uint16_t", np.dtype(np.int32): "int32_t", np.dtype(np.uint32): "uint32_t",
    np.dtype(np.int64): "int64_t", np.dtype(np.uint64): "uint64_t", np.dtype(np.float32): "float",
    np.dtype(np.float64): "double", np.dtype(np.bool_): "bool",
}

Value = Union[str, int, float]


def message(kind: str, payload: bytes) -> bytes:
    """One ULog message: ``u16 size, u8 type, payload``."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message '{kind}' of {len(payload)} bytes is longer than 65535")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _info(key: str, value: Value) -> bytes:
    if isinstance(value, str):
        raw = value.encode()
        typed = f"char[{len(raw)}] {key}".encode()
    elif isinstance(value, (bool, np.bool_)):
        raise TypeError(f"info '{key}': write booleans as int")
    elif isinstance(value, (int, np.integer)):
        typed, raw = f"int32_t {key}".encode(), struct.pack("<i", int(value))
    else:
        typed, raw = f"double {key}".encode(), struct.pack("<d", float(value))
    return message("I", bytes([len(typed)]) + typed + raw)


def _columns(name: str, fields: Mapping[str, np.ndarray]) -> tuple[list[tuple[str, str, int]], np.ndarray, int]:
    """(format entries (type, field, array size), the packed rows (n, row bytes) as uint8, n)."""
    if "timestamp" not in fields:
        raise ValueError(f"topic '{name}': a 'timestamp' field (µs) is required")
    order = ["timestamp"] + [f for f in fields if f != "timestamp"]
    n = len(np.asarray(fields["timestamp"]))
    entries, parts = [], []
    for f in order:
        a = np.asarray(fields[f])
        if f == "timestamp":
            a = a.astype(np.uint64)
        if a.shape[0] != n or a.ndim not in (1, 2):
            raise ValueError(f"topic '{name}': field '{f}' must have {n} rows (1-D or 2-D), got shape {a.shape}")
        if a.dtype not in _TYPES:
            raise ValueError(f"topic '{name}': field '{f}' has dtype {a.dtype}, not a ULog type")
        k = a.shape[1] if a.ndim == 2 else 0
        entries.append((_TYPES[a.dtype], f, k))
        le = a.astype(a.dtype.newbyteorder("<"), copy=False)
        parts.append(np.ascontiguousarray(le).view(np.uint8).reshape(n, -1))
    return entries, (np.hstack(parts) if parts else np.zeros((n, 0), np.uint8)), n


def ulog_bytes(topics: Mapping[str, Mapping[str, np.ndarray]], *, start_us: Optional[int] = None,
               info: Optional[Mapping[str, Value]] = None, version: int = 1, formats: Sequence[str] = (),
               logged: Sequence[str] = ()) -> bytes:
    """The ULog file holding ``topics`` (see the module docstring), as bytes."""
    packed = {name: _columns(name, fields) for name, fields in topics.items()}
    first = [int(np.asarray(t["timestamp"])[0]) for t in topics.values() if len(np.asarray(t["timestamp"]))]
    start = int(start_us if start_us is not None else (min(first) if first else 0))
    out = bytearray(MAGIC + bytes([version]) + struct.pack("<Q", start))
    out += message("B", bytes(8) + bytes(8) + struct.pack("<QQQ", 0, 0, 0))
    for k, v in {"sys_name": "tbmpc test ULog writer", **dict(info or {})}.items():
        out += _info(k, v)
    for name, (entries, _, _) in packed.items():
        fmt = "".join(f"{ty}{f'[{k}]' if k else ''} {f};" for ty, f, k in entries)
        out += message("F", f"{name}:{fmt}".encode())
    for text in formats:
        out += message("F", text.encode())
    msgs: list[tuple[int, int, int, bytes]] = []
    for msg_id, (name, (_, rows, n)) in enumerate(packed.items()):
        out += message("A", struct.pack("<BH", 0, msg_id) + name.encode())
        ts = np.asarray(topics[name]["timestamp"]).astype(np.uint64)
        head = struct.pack("<H", msg_id)
        msgs.extend((int(ts[i]), msg_id, i, head + rows[i].tobytes()) for i in range(n))
    for i, name in enumerate(logged):
        out += message("A", struct.pack("<BH", 0, len(packed) + i) + name.encode())
    msgs.sort(key=lambda m: (m[0], m[1], m[2]))
    out += b"".join(message("D", m[3]) for m in msgs)
    return bytes(out)


def messages(data: bytes) -> list[tuple[int, int, str]]:
    """The framing of a ULog file's bytes: (offset, payload size, type letter) of each message after the
    16-byte header, up to the first message that runs past the end."""
    out, pos = [], 16
    while pos + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, pos)
        if pos + 3 + size > len(data):
            break
        out.append((pos, size, chr(kind)))
        pos += 3 + size
    return out


def write_ulog(path: Union[str, Path], topics: Mapping[str, Mapping[str, np.ndarray]], *,
               start_us: Optional[int] = None, info: Optional[Mapping[str, Value]] = None, version: int = 1,
               formats: Sequence[str] = (), logged: Sequence[str] = ()) -> Path:
    """Write ``topics`` as a ULog file at ``path`` (atomically); returns the path."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
    try:
        tmp.write_bytes(ulog_bytes(topics, start_us=start_us, info=info, version=version, formats=formats,
                                   logged=logged))
        tmp.replace(p)
    finally:
        tmp.unlink(missing_ok=True)
    return p
