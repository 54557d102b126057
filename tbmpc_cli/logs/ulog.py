"""PX4 ULog (``.ulg``) files: the wanted topics as numeric columns, read by pyulog (PX4's own parser).

Format (https://docs.px4.io/main/en/dev_log/ulog_file_format.html): a 16-byte header
(magic ``ULog`` 0x01 0x12 0x35, version, start time in µs), then messages
``u16 size, u8 type, payload``: definitions (flag bits ``B``, formats ``F``, info
``I``/``M``, parameters ``P``) and the data section (add-logged ``A``, data ``D``,
logging ``L``, sync ``S``, dropout ``O``). A topic is a format name plus a multi
instance id; here instance 0 is named ``vehicle_attitude`` and instance N > 0
``vehicle_attitude/N``. Array fields come out as columns ``q[0]`` … ``q[3]``.

Before pyulog runs, the message framing is walked once (:func:`scan`): a file whose
last message runs past its end is *truncated* (a power loss, a copy cut short). pyulog
silently stops at the cut and skips corrupt messages (``file_corruption``); here either
is an error naming the file, unless ``recover``, which keeps what pyulog read and says so.
With no topic wanted (a listing: ``tbmpc inspect`` asks which topics there are) pyulog parses
the definitions only: the topics are those of the ``A`` messages the walk found.

Times: the ``timestamp`` field of each message (µs since PX4 boot, one clock for every
topic; pyulog's ``timestamp`` column) becomes int64 nanoseconds; ULog has no separate
receive time, so ``log_ns`` is the same array.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
from pathlib import Path
import numpy as np

from tbmpc_cli.logs.errors import LogError

MAGIC = b"ULog\x01\x12\x35"
HEADER_BYTES = 16
_HDR = struct.Struct("<HB")
DATA_TYPES = frozenset(b"ADLCSOR")  # message types of the data section


def instance_name(name: str, multi_id: int) -> str:
    """The topic name of a ULog instance: ``name`` for instance 0, ``name/N`` for N > 0."""
    return name if multi_id == 0 else f"{name}/{multi_id}"


def scan(p: Path) -> tuple[int, int, int, list[str]]:
    """Walk the message framing: (number of messages, byte offset where the walk ended, file size,
    the logged topics of the ``A`` messages). The walk ends at the file end, or at the first
    message that runs past it (truncation)."""
    with open(p, "rb") as fh:
        size = fh.seek(0, 2)
        if size <= HEADER_BYTES:
            return 0, size, size, []
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            pos, n, logged = HEADER_BYTES, 0, []
            unpack = _HDR.unpack_from
            add = ord("A")
            while pos + 3 <= size:
                length, kind = unpack(mm, pos)
                if pos + 3 + length > size:
                    break
                if kind == add and length > 3:
                    name = bytes(mm[pos + 6: pos + 3 + length]).decode("utf-8", "replace")
                    logged.append(instance_name(name, mm[pos + 3]))
                pos += 3 + length
                n += 1
            return n, pos, size, logged


def read_ulog(p: Path, wanted: set[str], recover: bool) -> tuple[dict[str, str], dict[str, tuple[np.ndarray, dict[str, np.ndarray]]],
                                                                  dict[str, str], list[str]]:
    """(every topic -> its format name, wanted topic -> (times ns, columns), info metadata, warnings)."""
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    n_msgs, end, size, logged = scan(p)
    warnings: list[str] = []
    if size <= HEADER_BYTES:
        raise LogError(f"{p}: a ULog header and nothing else ({size} bytes); the logger stopped at once: pass another log")
    truncated = end < size
    if truncated:
        msg = (f"{p}: truncated ULog (the message at byte {end} runs past the end of the file, {size} bytes; "
               f"{n_msgs} whole messages before it)")
        if not recover:
            raise LogError(msg, remedy="recover")
        warnings.append(msg + f"; read the {n_msgs} whole messages in recovery mode, the last {size - end} bytes are lost")
    bases = {w.split("/")[0] for w in wanted}
    sink = io.StringIO()  # pyulog prints its warnings on stdout
    try:
        with contextlib.redirect_stdout(sink):
            ulog = ULog(str(p), message_name_filter_list=sorted(bases), parse_header_only=not wanted)
    except (ULogException, struct.error, ValueError, KeyError, IndexError, UnicodeDecodeError, OverflowError) as err:
        raise LogError(f"{p}: not a readable ULog ({type(err).__name__}: {err}); the file is damaged") from err
    if ulog.file_corruption:
        msg = f"{p}: corrupt ULog (pyulog skipped damaged messages{': ' + sink.getvalue().strip().splitlines()[0] if sink.getvalue().strip() else ''})"
        if not recover:
            raise LogError(msg + "; recovery mode uses the readable messages", remedy="recover")
        warnings.append(msg + "; continuing with the readable messages (recovery mode)")
    topics = {name: name.split("/")[0] for name in logged}
    data: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    for d in ulog.data_list:
        name = instance_name(d.name, d.multi_id)
        topics[name] = d.name
        if name in wanted:
            ts = np.asarray(d.data["timestamp"], dtype=np.uint64)
            if np.any(ts > np.uint64(1 << 62)):
                raise LogError(f"{p}: topic '{name}': timestamps beyond 2^62 µs; the log is damaged")
            cols = {k: np.asarray(v) for k, v in d.data.items()}
            data[name] = (ts.astype(np.int64) * 1000, cols)
    info = {f"ulog.{k}": str(v) for k, v in ulog.msg_info_dict.items() if isinstance(v, (str, int, float))}
    return topics, data, info, warnings

