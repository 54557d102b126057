"""PX4 ULog (``.ulg``) files: the wanted topics as numeric columns, decoded by pyulog (PX4's own parser)
after this module has checked every byte of the framing.

Format (https://docs.px4.io/main/en/dev_log/ulog_file_format.html): a 16-byte header
(magic ``ULog`` 0x01 0x12 0x35, the version byte at offset 7, start time in µs), then messages
``u16 size, u8 type, payload``: definitions (flag bits ``B``, formats ``F``, info
``I``/``M``, parameters ``P``/``Q``) and the data section (add-logged ``A``, data ``D``,
logging ``L``/``C``, sync ``S``, dropout ``O``, remove ``R``; info and parameters may recur). A topic
is a format name plus a multi instance id; here instance 0 is named ``vehicle_attitude`` and
instance N > 0 ``vehicle_attitude/N``. Array fields come out as columns ``q[0]`` … ``q[3]``.

pyulog trusts the file: it stops without a word at the first message it cannot frame (a size field
of 0 ends its data loop), skips messages it does not expect, and flattens nested formats by
recursion, so ``t_i: t_{i+1} a; t_{i+1} b`` over L levels costs 2^L fields. Hence, before
pyulog runs, :func:`walk` reads the file once itself:

1. the header: the magic and a known version byte (:data:`KNOWN_VERSIONS`);
2. the definitions: every ``F`` message is parsed (``name:type[n] field;...``) and each format's
   flattened size is computed with memoisation (fields = leaves + nested instances, and bytes),
   refusing a format past :data:`MAX_FORMAT_FIELDS` fields, :data:`MAX_FORMAT_BYTES` bytes (what a
   data message can hold) or :data:`MAX_NESTING` levels, one that refers to itself (a cycle) or to a
   type that is neither basic nor defined; a logged format must have a ``uint64_t timestamp``;
   damage in this section is always an error (without the formats no data can be decoded);
3. the data section: every message must have a known type and a size its type allows; a ``D``
   message must carry a subscribed ``msg_id`` and exactly its format's size without the trailing
   ``_padding`` fields (what PX4 writes and pyulog accepts); a ``msg_id`` subscribed twice is damage.
   The counts of ``D`` messages per ``msg_id`` are kept. Data appended after a crash (flag bits:
   data appended) starts its own subscriptions; it is not read, and a warning says how many bytes.

Any message that breaks these rules is *damage* at its byte offset: an error naming the offset,
the topic (by the ``msg_id``, or by the size when the id is unknown, or the last topic read before
it) and what is wrong. With ``recover`` the walk re-synchronises at the nearest later offset from
which :data:`RESYNC_CHAIN` valid messages follow (or the end of the file; candidates are the
exact 5-byte headers of the subscribed data messages and sync messages, searched by
``bytes.find``), pyulog decodes the salvaged messages only, and a warning states the loss: the
damaged byte ranges and per topic the messages recognised in them and the seconds their time
gap grew by. A last message that runs past the end of the file is a *truncation* (a power
loss, a copy cut short), salvaged the same way. After pyulog, its row count of every topic it
decoded is compared with the walk's count: a difference is an error too.

With no topic wanted (a listing: ``tbmpc inspect`` asks which topics there are) pyulog parses
the definitions only: the topics are those of the ``A`` messages the walk found.

Times: the ``timestamp`` field of each message (µs since PX4 boot, one clock for every
topic; pyulog's ``timestamp`` column) becomes int64 nanoseconds; ULog has no separate
receive time, so ``log_ns`` is the same array. A topic whose timestamps are all 0 (never set)
is refused (with ``recover``: left out, with a warning).
"""

from __future__ import annotations

import contextlib
import io
import mmap
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from tbmpc_cli.logs.errors import LogError

MAGIC = b"ULog\x01\x12\x35"
HEADER_BYTES = 16
#: the header's version byte (offset 7): 1 is the current format, 0 the first (pyulog reads both)
KNOWN_VERSIONS = (0, 1)
SYNC_BYTES = b"\x2F\x73\x13\x20\x25\x0C\xBB\x12"
#: basic field types and their sizes in bytes (the ULog specification)
BASIC_TYPES = {"int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4,
               "int64_t": 8, "uint64_t": 8, "float": 4, "double": 8, "bool": 1, "char": 1}
#: the payload of a data message holds 2 bytes of msg_id and at most 65533 bytes of fields
MAX_FORMAT_BYTES = 0xFFFF - 2
#: flattened entries of one format (leaf fields, array elements counted one by one, plus nested
#: instances): what pyulog builds per subscription; a real PX4 format has at most a few hundred
MAX_FORMAT_FIELDS = 1 << 16
#: nesting levels of formats (PX4 nests at most 3)
MAX_NESTING = 32
#: valid messages that must follow an offset for recovery to re-synchronise there
RESYNC_CHAIN = 4
#: bytes searched at a time for a re-synchronisation candidate (a message is at most 65538 bytes)
RESYNC_WINDOW = 1 << 17
DEFINITION_TYPES = frozenset(b"BFIMPQ")
DATA_TYPES = frozenset(b"ADLCSORIMPQ")  # message types of the data section
_HDR = struct.Struct("<HB")
_U16 = struct.Struct("<H")
_U64 = struct.Struct("<Q")
_FIELD = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d{1,5})\])? ([A-Za-z_][A-Za-z0-9_]*)$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def instance_name(name: str, multi_id: int) -> str:
    """The topic name of a ULog instance: ``name`` for instance 0, ``name/N`` for N > 0."""
    return name if multi_id == 0 else f"{name}/{multi_id}"


# --------------------------------------------------------------------------- formats


@dataclass
class Format:
    """One ``F`` message: ``name`` and its fields (type, array size or 0, field name), at byte ``offset``."""

    name: str
    fields: list[tuple[str, int, str]]
    offset: int


@dataclass
class Flat:
    """A format flattened as pyulog flattens it: entries (leaves + nested instances), bytes; for a
    top-level format the bytes without the trailing ``_padding`` fields and the ``timestamp`` offset."""

    entries: int
    size: int
    min_size: int = 0
    timestamp_at: Optional[int] = None


def parse_format(p: Path, payload: bytes, offset: int) -> Format:
    """Parse an ``F`` payload ``name:type[n] field;...`` (LogError naming the byte offset and the format)."""
    text = payload.decode("utf-8", "replace")
    name, colon, body = text.partition(":")
    shown = name[:60] if name else "(no name)"
    if not colon or not _NAME.match(name):
        raise LogError(f"{p}: damaged ULog definitions: the format message at byte {offset} ('{shown}') is not "
                       "'name:type field;...'; the file is damaged")
    fields = []
    for part in body.split(";"):
        if not part:
            continue
        m = _FIELD.match(part)
        if m is None:
            raise LogError(f"{p}: damaged ULog definitions: format '{name}' at byte {offset}: field '{part[:60]}' is "
                           "not 'type name' or 'type[n] name' (a truncated or damaged definition)")
        if any(f[2] == m.group(3) for f in fields):
            raise LogError(f"{p}: damaged ULog definitions: format '{name}' at byte {offset} has two fields named "
                           f"'{m.group(3)}'")
        fields.append((m.group(1), int(m.group(2) or 0), m.group(3)))
    if not fields:
        raise LogError(f"{p}: damaged ULog definitions: format '{name}' at byte {offset} has no fields")
    return Format(name, fields, offset)


def flatten(p: Path, formats: dict[str, Format]) -> dict[str, Flat]:
    """Each format's flattened size, every format computed once (memoised depth-first walk, so the cost is
    the number of fields written, not the number flattened). Refuses (naming the format) a cycle, an
    undefined type, nesting deeper than :data:`MAX_NESTING`, or more than :data:`MAX_FORMAT_FIELDS`
    entries or :data:`MAX_FORMAT_BYTES` bytes."""
    memo: dict[str, Flat] = {}
    cap_e, cap_b = MAX_FORMAT_FIELDS + 1, MAX_FORMAT_BYTES + 1  # values are clipped here: no huge integers

    def where(f: Format) -> str:
        return f"format '{f.name}' (byte {f.offset})"

    def size_of(name: str, chain: list[str]) -> Flat:
        if name in memo:
            return memo[name]
        fmt = formats[name]
        if name in chain:
            loop = " -> ".join(chain[chain.index(name):] + [name])
            raise LogError(f"{p}: ULog {where(fmt)} contains itself ({loop}); such a format never ends: "
                           "the file is damaged or crafted")
        if len(chain) >= MAX_NESTING:
            raise LogError(f"{p}: ULog {where(formats[chain[0]])} nests formats more than {MAX_NESTING} levels deep "
                           f"(at '{name}'); PX4 nests at most a few")
        entries = size = 0
        for ty, n, fname in fmt.fields:
            count = max(n, 1)
            if ty in BASIC_TYPES:
                entries += count
                size += count * BASIC_TYPES[ty]
            elif ty in formats:
                sub = size_of(ty, chain + [name])
                entries += count * (1 + sub.entries)
                size += count * sub.size
            else:
                raise LogError(f"{p}: ULog {where(fmt)}: field '{fname}' has type '{ty}', neither a basic type "
                               "nor a format defined in the file; the definitions are damaged")
            entries, size = min(entries, cap_e), min(size, cap_b)
        if entries > MAX_FORMAT_FIELDS or size > MAX_FORMAT_BYTES:
            what = (f"more than {MAX_FORMAT_FIELDS} fields" if entries > MAX_FORMAT_FIELDS
                    else f"more than {MAX_FORMAT_BYTES} bytes")
            path = chain + [name]
            via = " -> ".join(path if len(path) <= 6 else path[:3] + ["…"] + path[-2:])
            root = formats[path[0]]
            raise LogError(f"{p}: ULog {where(root)} flattens to {what}"
                           + (f" through its nested formats ({via})" if len(path) > 1 else "")
                           + f"; a ULog data message holds at most {MAX_FORMAT_BYTES} bytes and {MAX_FORMAT_FIELDS} "
                           "fields are the bound here: the file is damaged or crafted")
        memo[name] = Flat(entries, size)
        return memo[name]

    for name in formats:
        size_of(name, [])
    for name, fmt in formats.items():  # the top-level view pyulog takes of a logged format
        flat = memo[name]
        fsizes = []
        ts = None
        at = 0
        for ty, n, fname in fmt.fields:
            s = max(n, 1) * (BASIC_TYPES[ty] if ty in BASIC_TYPES else memo[ty].size)
            if fname == "timestamp" and ty == "uint64_t" and n == 0:
                ts = at
            fsizes.append((fname, s))
            at += s
        trail = 0
        for fname, s in reversed(fsizes):
            if not fname.startswith("_padding"):
                break
            trail += s
        flat.min_size, flat.timestamp_at = flat.size - trail, ts
    return memo


# --------------------------------------------------------------------------- the walk


@dataclass
class Hole:
    """A damaged byte range ``[start, end)`` skipped in recovery: why, the ``D`` counts per msg_id before it
    (the index of the first message after it), and the data messages recognised inside it per msg_id."""

    start: int
    end: int
    reason: str
    counts_before: dict[int, int]
    recognised: dict[int, int]
    truncation: bool = False


@dataclass
class Walk:
    """What :func:`walk` found in the file at ``path``: its size and version, the formats, the
    subscriptions (msg_id -> (topic, format name)) with their data message sizes, ``D`` counts per
    msg_id, the logged topics in order, the end of the definitions, the damage (``holes``) and the kept
    data byte ranges."""

    path: Path
    size: int
    version: int
    formats: dict[str, Format]
    flats: dict[str, Flat]
    subs: dict[int, tuple[str, str]] = field(default_factory=dict)
    #: msg_id -> the payload size of its data messages (2 + the format without its trailing padding)
    sizes: dict[int, int] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    logged: list[str] = field(default_factory=list)
    data_start: int = HEADER_BYTES
    holes: list[Hole] = field(default_factory=list)
    kept: list[tuple[int, int]] = field(default_factory=list)
    n_messages: int = 0
    #: msg_id of the last data message walked (-1: none yet)
    last_mid: int = -1
    #: where the data walked ends: the file size, or the offset where appended data begins
    data_end: int = 0


class _Damage(Exception):
    """A message at ``at`` that breaks the framing rules: why, the next offset its own size gives when that
    size is trustworthy, the msg_id of a damaged data message, whether it is a cut at the end of the file."""

    def __init__(self, reason: str, next_at: Optional[int] = None, msg_id: Optional[int] = None,
                 truncation: bool = False, named: bool = False):
        super().__init__(reason)
        self.reason, self.next_at, self.msg_id, self.truncation, self.named = reason, next_at, msg_id, truncation, named
        self.at = 0


def walk(p: Path, recover: bool) -> Walk:
    """Walk the framing of the ULog at ``p`` (module docstring, steps 1–3). Without ``recover`` the first
    damage raises LogError (remedy ``recover``); with it each damaged range becomes a :class:`Hole`."""
    with open(p, "rb") as fh:
        size = fh.seek(0, 2)
        if size <= HEADER_BYTES:
            raise LogError(f"{p}: a ULog header and nothing else ({size} bytes); the logger stopped at once: "
                           "pass another log")
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            version = mm[7]
            if version not in KNOWN_VERSIONS:
                raise LogError(f"{p}: ULog version byte (byte 7) is {version}; the versions known are "
                               f"{', '.join(map(str, KNOWN_VERSIONS))}: the file is damaged or of a newer format")
            w, segments = _definitions(p, mm, size, version)
            _data(mm, w, segments, recover)
            return w


def _definitions(p: Path, mm: mmap.mmap, size: int, version: int) -> tuple[Walk, list[int]]:
    """The definitions section: formats parsed and flattened; returns the walk and the end of the data walked
    (the file end, or the first appended-data offset of the flag bits: what PX4 appends after a crash
    starts its own subscriptions and is not read)."""
    formats: dict[str, Format] = {}
    pos, ends = HEADER_BYTES, [size]
    last = "the header"
    while pos + 3 <= size:
        length, kind = _HDR.unpack_from(mm, pos)
        if kind in (ord("A"), ord("L"), ord("C")):
            break
        if pos + 3 + length > size:
            raise LogError(f"{p}: truncated ULog in its definitions (the message at byte {pos}, after {last}, runs "
                           f"past the end of the file, {size} bytes); no data can be read")
        payload = bytes(mm[pos + 3: pos + 3 + length])
        if kind not in DEFINITION_TYPES or not _plausible(kind, payload):
            raise LogError(f"{p}: damaged ULog definitions: the message at byte {pos} ({_type(kind)}, {length} bytes, "
                           f"after {last}) is not a valid definition; without the definitions no data can be decoded")
        if kind == ord("B"):
            if pos != HEADER_BYTES:
                raise LogError(f"{p}: damaged ULog definitions: a flag bits message at byte {pos} (it must be the "
                               f"first message, at byte {HEADER_BYTES})")
            incompat = payload[8:16]
            if incompat[0] & ~1 or any(incompat[1:]):
                raise LogError(f"{p}: ULog flag bits (byte {pos}) set incompatible flags {incompat.hex()} this reader "
                               "does not know; the file is damaged or of a newer format")
            if incompat[0] & 1:
                offs = [o for o in struct.unpack_from("<QQQ", payload, 16) if o]
                if any(not pos + 3 + length <= o <= size for o in offs) or offs != sorted(offs):
                    raise LogError(f"{p}: ULog flag bits (byte {pos}) give appended-data offsets {offs} outside the "
                                   f"file ({size} bytes); the file is damaged")
                ends = offs[:1] or [size]
        elif kind == ord("F"):
            fmt = parse_format(p, payload, pos)
            if fmt.name in formats:
                raise LogError(f"{p}: damaged ULog definitions: format '{fmt.name}' is defined twice (bytes "
                               f"{formats[fmt.name].offset} and {pos})")
            formats[fmt.name] = fmt
            last = f"format '{fmt.name}' (byte {pos})"
        pos += 3 + length
    flats = flatten(p, formats)
    return Walk(p, size, version, formats, flats, data_start=pos, data_end=ends[-1]), ends


def _type(kind: int) -> str:
    return f"type {chr(kind)!r}" if 32 < kind < 127 else f"type 0x{kind:02x}"


def _plausible(kind: int, payload: bytes) -> bool:
    """Whether a non-data message's payload fits its type (sizes of the ULog specification)."""
    n = len(payload)
    if kind == ord("B"):
        return n >= 40
    if kind == ord("F"):
        return n >= 3
    if kind in (ord("I"), ord("P")):
        return _info_ok(payload, 0)
    if kind in (ord("M"), ord("Q")):
        return n >= 1 and _info_ok(payload, 1)
    if kind == ord("A"):
        return n >= 4
    if kind == ord("L"):
        return n >= 9
    if kind == ord("C"):
        return n >= 11
    if kind == ord("S"):
        return payload == SYNC_BYTES
    if kind in (ord("O"), ord("R")):
        return n == 2
    return False


def _info_ok(payload: bytes, at: int) -> bool:
    """Whether an info or parameter payload (after ``at`` leading bytes) is ``u8 key length, "type key", value``
    with a value of the size its type gives (a ``char[n]`` string at most n bytes)."""
    if len(payload) <= at:
        return False
    klen = payload[at]
    key = payload[at + 1: at + 1 + klen].decode("utf-8", "replace")
    m = _FIELD.match(key)
    if klen == 0 or at + 1 + klen > len(payload) or m is None:
        return False
    ty, n = m.group(1), int(m.group(2) or 0)
    value = len(payload) - at - 1 - klen
    if ty == "char":
        return value <= max(n, 1) if m.group(2) else value == 1
    if ty not in BASIC_TYPES:
        return True  # pyulog keeps other values as bytes
    return value == max(n, 1) * BASIC_TYPES[ty]


def _check(mm: mmap.mmap, pos: int, end: int, w: Walk) -> tuple[int, int, int]:
    """(message type, msg_id of a data message or -1, the next offset) of the data-section message at
    ``pos``, or _Damage saying what is wrong with it."""
    if pos + 3 > end:
        raise _Damage(f"{end - pos} stray byte(s) where a message header belongs", truncation=end == w.size)
    length, kind = _HDR.unpack_from(mm, pos)
    nxt = pos + 3 + length
    framed = nxt if nxt <= end else None
    where = "file" if end == w.size else "data segment"
    if kind == 68:  # "D"
        if pos + 5 > end:
            raise _Damage("a data message cut inside its msg_id", truncation=end == w.size)
        mid = _U16.unpack_from(mm, pos + 3)[0]  # read even when the size field says less: a damaged size
        want = w.sizes.get(mid)
        if length < 2:
            if want is None:
                raise _Damage(f"a data message whose size field says {length} bytes (too short to hold a msg_id)")
            raise _Damage(f"a data message whose size field says {length} bytes; its msg_id {mid} is topic "
                          f"'{w.subs[mid][0]}', whose messages have {want - 2}", None, mid, named=True)
        if want is None:
            same = [m for m, s in w.sizes.items() if s == length]
            raise _Damage(f"a data message with msg_id {mid}, which no subscription (A message) declares"
                          + _by_size(w, length - 2), framed, same[0] if len(same) == 1 else None)
        topic = w.subs[mid][0]
        if length != want:
            raise _Damage(f"a data message of topic '{topic}' (msg_id {mid}) of {length - 2} bytes, but its format "
                          f"'{w.subs[mid][1]}' has {want - 2}", None, mid, named=True)
        if framed is None:
            raise _Damage(f"a data message of topic '{topic}' runs past the end of the {where}", None, mid,
                          truncation=end == w.size, named=True)
        return kind, mid, nxt
    if kind not in DATA_TYPES:
        raise _Damage(f"a message of {_type(kind)} (not a ULog data-section message), {length} bytes", framed)
    if framed is None:
        raise _Damage(f"a message of {_type(kind)} ({length} bytes) runs past the end of the {where}",
                      truncation=end == w.size)
    payload = bytes(mm[pos + 3: nxt])
    if not _plausible(kind, payload):
        raise _Damage(f"a message of {_type(kind)} whose {length} bytes do not fit its type", framed)
    if kind == 65:  # "A"
        name = payload[3:].decode("utf-8", "replace")
        mid = _U16.unpack_from(payload, 1)[0]
        if name not in w.formats:
            raise _Damage(f"a subscription (A message) of '{name[:60]}', a format the definitions do not hold", framed)
        if mid in w.subs:
            raise _Damage(f"a second subscription of msg_id {mid} (topic '{w.subs[mid][0]}' has it)", framed, named=True)
    return kind, -1, nxt


def _by_size(w: Walk, n: int) -> str:
    same = sorted({w.subs[m][0] for m, s in w.sizes.items() if s == n + 2})
    if len(same) == 1:
        return f"; by its size ({n} bytes) it is topic '{same[0]}'"
    return f"; {len(same)} topics have its size ({n} bytes)" if same else f"; no topic has its size ({n} bytes)"


def _subscribe(mm: mmap.mmap, pos: int, nxt: int, w: Walk) -> None:
    multi_id = mm[pos + 3]
    mid = _U16.unpack_from(mm, pos + 4)[0]
    name = bytes(mm[pos + 6: nxt]).decode("utf-8", "replace")
    flat = w.flats[name]
    if flat.timestamp_at is None or flat.timestamp_at + 8 > flat.min_size:
        raise LogError(f"{w.path}: ULog format '{name}' (subscribed at byte {pos}) has no top-level uint64_t "
                       "timestamp field; every ULog data message needs one: the file is damaged or crafted")
    topic = instance_name(name, multi_id)
    w.subs[mid] = (topic, name)
    w.sizes[mid] = flat.min_size + 2
    w.counts.setdefault(mid, 0)
    w.logged.append(topic)


def _data(mm: mmap.mmap, w: Walk, ends: list[int], recover: bool) -> None:
    """The data section, segment by segment (module docstring, step 3); fills ``w``."""
    pos = w.data_start
    for end in ends:
        run = pos
        while pos < end:
            try:
                pos = _run(mm, pos, end, w)
            except _Damage as dmg:
                at = dmg.at
                where = "" if dmg.named else (f", after a message of topic '{w.subs[w.last_mid][0]}'"
                                              if w.last_mid in w.subs else ", before any data message")
                if not recover:
                    raise LogError(_damage_text(w, dmg, where), remedy="recover") from None
                if at > run:
                    w.kept.append((run, at))
                nxt = end if dmg.truncation else _resync(mm, at, end, w, dmg.next_at)
                w.holes.append(Hole(at, nxt, f"{dmg.reason}{where}", dict(w.counts),
                                    _recognised(mm, at, nxt, w, dmg.msg_id), dmg.truncation))
                pos = run = nxt
        if pos > run:
            w.kept.append((run, pos))
        pos = end


def _run(mm: mmap.mmap, pos: int, end: int, w: Walk) -> int:
    """Walk valid messages from ``pos`` to ``end`` (returned), counting data messages per msg_id; raises
    _Damage (with ``at``) at the first message that breaks the rules."""
    counts, sizes = w.counts, w.sizes
    unpack, u16 = _HDR.unpack_from, _U16.unpack_from
    n, mid = 0, w.last_mid
    try:
        while pos < end:
            if pos + 5 <= end:  # the hot path: a well-formed data message
                length, kind = unpack(mm, pos)
                if kind == 68:
                    m = u16(mm, pos + 3)[0]
                    nxt = pos + 3 + length
                    if sizes.get(m) == length and nxt <= end:
                        counts[m] += 1
                        mid = m
                        pos = nxt
                        n += 1
                        continue
            kind, m, nxt = _check(mm, pos, end, w)
            if kind == 65:
                _subscribe(mm, pos, nxt, w)
            elif m >= 0:
                counts[m] += 1
                mid = m
            pos = nxt
            n += 1
        return pos
    except _Damage as dmg:
        dmg.at = pos
        raise
    finally:
        w.n_messages += n
        w.last_mid = mid


def _damage_text(w: Walk, dmg: _Damage, where: str) -> str:
    if dmg.truncation:
        return (f"{w.path}: truncated ULog (the message at byte {dmg.at} runs past the end of the file, {w.size} bytes: "
                f"{dmg.reason}{where}; {w.n_messages} whole messages before it)")
    return (f"{w.path}: damaged ULog at byte {dmg.at} of {w.size}: {dmg.reason}{where}; the messages after it "
            "cannot be framed")


def _patterns(w: Walk) -> list[bytes]:
    """The exact first bytes of every subscribed data message (size, ``D``, msg_id) and of a sync message."""
    pats = [struct.pack("<HB", 8, ord("S")) + SYNC_BYTES]
    pats += [struct.pack("<HBH", s, 68, mid) for mid, s in w.sizes.items()]
    return pats


def _candidates(mm: mmap.mmap, start: int, stop: int, pats: list[bytes]) -> list[int]:
    """Offsets in ``[start, stop)`` where one of ``pats`` begins (``mmap.find``, no byte-by-byte loop)."""
    found = set()
    for pat in pats:
        i = mm.find(pat, start, stop + len(pat) - 1)
        while 0 <= i < stop:
            found.add(i)
            i = mm.find(pat, i + 1, stop + len(pat) - 1)
    return sorted(found)


def _chain_ok(mm: mmap.mmap, pos: int, end: int, w: Walk) -> bool:
    """Whether :data:`RESYNC_CHAIN` valid messages follow ``pos`` (or valid messages up to ``end`` exactly)."""
    for _ in range(RESYNC_CHAIN):
        if pos == end:
            return True
        try:
            _, _, pos = _check(mm, pos, end, w)
        except _Damage:
            return False
    return True


def _resync(mm: mmap.mmap, at: int, end: int, w: Walk, framed: Optional[int]) -> int:
    """The nearest offset after the damage at ``at`` from which the framing holds again (module docstring):
    the damaged message's own end when its size is trustworthy and a valid chain follows, or an earlier
    candidate header; ``end`` when there is none."""
    best = framed if framed is not None and framed < end and _chain_ok(mm, framed, end, w) else None
    pats = _patterns(w)
    lo = at + 1
    limit = best if best is not None else end
    while lo < limit:
        hi = min(limit, lo + RESYNC_WINDOW)
        for c in _candidates(mm, lo, hi, pats):
            if _chain_ok(mm, c, end, w):
                return c
        lo = hi
    return best if best is not None else end


def _recognised(mm: mmap.mmap, start: int, stop: int, w: Walk, own: Optional[int]) -> dict[int, int]:
    """Data messages per msg_id whose exact header appears in the skipped range, and the damaged message itself
    when its msg_id is known or its size and msg_id fit a subscription (a damaged type byte)."""
    out: dict[int, int] = {}
    if own is None and start + 5 <= stop:  # a damaged type byte: its size and msg_id may still fit a topic
        length, mid = _U16.unpack_from(mm, start)[0], _U16.unpack_from(mm, start + 3)[0]
        if w.sizes.get(mid) == length:
            own = mid
    if own is not None:
        out[own] = 1
    for c in _candidates(mm, start + 1 if own is not None else start, stop, _patterns(w)):
        if mm[c + 2] == 68:
            mid = _U16.unpack_from(mm, c + 3)[0]
            out[mid] = out.get(mid, 0) + 1
    return out


# --------------------------------------------------------------------------- reading


def read_ulog(p: Path, wanted: set[str], recover: bool) -> tuple[dict[str, str], dict[str, tuple[np.ndarray, dict[str, np.ndarray]]],
                                                                  dict[str, str], list[str]]:
    """(every topic -> its format name, wanted topic -> (times ns, columns), info metadata, warnings):
    :func:`walk`, then pyulog on the file (or, after damage in recovery mode, on the salvaged messages),
    then its counts checked against the walk's."""
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    w = walk(p, recover)
    warnings: list[str] = []
    bases = {x.split("/")[0] for x in wanted}
    sink = io.StringIO()  # pyulog prints its warnings on stdout
    source: object = str(p)
    if w.data_end < w.size:
        warnings.append(f"{p}: the {w.size - w.data_end} bytes of data appended from byte {w.data_end} on (flag bits: "
                        "data appended, e.g. after a crash) are not read")
    if w.holes or w.data_end < w.size:
        source = io.BytesIO(_salvaged(p, w))
    try:
        with contextlib.redirect_stdout(sink):
            ulog = ULog(source, message_name_filter_list=sorted(bases), parse_header_only=not wanted)
    except (ULogException, struct.error, ValueError, KeyError, IndexError, UnicodeDecodeError, OverflowError) as err:
        raise LogError(f"{p}: not a readable ULog ({type(err).__name__}: {err}); the file is damaged") from err
    if ulog.file_corruption:
        said = sink.getvalue().strip()
        msg = f"{p}: corrupt ULog (pyulog skipped damaged messages{': ' + said.splitlines()[0] if said else ''})"
        if not recover:
            raise LogError(msg + "; recovery mode uses the readable messages", remedy="recover")
        warnings.append(msg + "; continuing with the readable messages (recovery mode)")
    topics = {name: name.split("/")[0] for name in w.logged}
    data: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    by_id = {d.msg_id: d for d in ulog.data_list}
    times: dict[str, np.ndarray] = {}  # every decoded message's time (s), for the loss of a salvage
    for mid, (name, fmt) in w.subs.items():
        if fmt not in bases or not wanted:
            continue
        d = by_id.get(mid)
        rows = 0 if d is None else len(d.data["timestamp"])
        if rows != w.counts[mid]:
            msg = (f"{p}: topic '{name}': pyulog decoded {rows} messages but the file holds {w.counts[mid]} "
                   f"(msg_id {mid}); the log is damaged")
            if not recover:
                raise LogError(msg, remedy="recover")
            warnings.append(msg + "; continuing with what pyulog decoded (recovery mode)")
    for d in ulog.data_list:
        name = instance_name(d.name, d.multi_id)
        topics[name] = d.name
        if name not in wanted:
            continue
        ts = np.asarray(d.data["timestamp"], dtype=np.uint64)
        cols = {k: np.asarray(v) for k, v in d.data.items()}
        absurd = ts > np.uint64(1 << 62)
        times[name] = np.where(absurd, np.nan, ts.astype(float) * 1e-6)
        if np.any(absurd):
            first = int(np.argmax(absurd))
            msg = (f"{p}: topic '{name}': {int(absurd.sum())} of {len(ts)} timestamps beyond 2^62 µs (the first at "
                   f"message {first}); the log is damaged")
            if not recover:
                raise LogError(msg, remedy="recover")
            warnings.append(msg + "; those messages are dropped (recovery mode)")
            ts, cols = ts[~absurd], {k: v[~absurd] for k, v in cols.items()}
        if len(ts) >= 2 and not np.any(ts):
            msg = (f"{p}: topic '{name}': all {len(ts)} timestamps are 0 (the timestamp field was never set); "
                   "its messages cannot be placed in time")
            if not recover:
                raise LogError(msg, remedy="recover")
            warnings.append(msg + "; the topic is left out (recovery mode)")
            continue
        if name in data:
            raise LogError(f"{p}: topic '{name}' is subscribed twice (two A messages); the log is damaged")
        data[name] = (ts.astype(np.int64) * 1000, cols)
    if w.holes:
        warnings.append(_loss_text(p, w, {k: v for k, v in times.items() if k in data}))
    info = {f"ulog.{k}": str(v) for k, v in ulog.msg_info_dict.items() if isinstance(v, (str, int, float))}
    return topics, data, info, warnings


def _salvaged(p: Path, w: Walk) -> bytes:
    """The file's header and definitions followed by the kept data ranges only (appended-data flags cleared:
    the salvaged stream is one section)."""
    with open(p, "rb") as fh:
        head = bytearray(fh.read(w.data_start))
        if len(head) >= HEADER_BYTES + 3 and head[HEADER_BYTES + 2] == ord("B"):
            head[HEADER_BYTES + 3 + 8] &= ~1 & 0xFF  # incompat flag bit 0: data appended
            head[HEADER_BYTES + 3 + 16: HEADER_BYTES + 3 + 40] = bytes(24)
        parts = [bytes(head)]
        for a, b in w.kept:
            fh.seek(a)
            parts.append(fh.read(b - a))
    return b"".join(parts)


def hole_losses(w: Walk, times: dict[str, np.ndarray]) -> dict[str, tuple[int, bool, Optional[float]]]:
    """Per topic with a loss: (messages lost, whether that count is an estimate, seconds lost or None when the
    topic's times are not known). ``times``: topic -> the times in s of all its decoded messages (NaN for
    one whose timestamp was refused), in file order.

    For each hole and topic: ``r`` data messages recognised in the skipped bytes (an exact lower bound);
    inside the topic's messages (some kept before and after), the seconds lost are the gap across the hole
    minus the topic's median period and the messages about that over the period; at an end of the topic, or
    with no times, the messages are estimated from the bytes skipped (the topic's share of the kept data
    bytes) and the seconds from the period. The count given is the larger of ``r`` and the estimate."""
    kept_bytes = max(1, sum(b - a for a, b in w.kept))
    known = {topic: (t, np.flatnonzero(np.isfinite(t))) for topic, t in times.items()}
    out: dict[str, list] = {}
    for h in w.holes:
        for mid, (topic, _) in w.subs.items():
            r = h.recognised.get(mid, 0)
            t, fin = known.get(topic, (None, None))
            period = float(np.median(np.diff(t[fin]))) if t is not None and len(fin) >= 2 else None
            k = h.counts_before.get(mid, 0)
            j = int(np.searchsorted(fin, k)) if fin is not None else 0
            secs: Optional[float] = None
            if period is not None and period > 0 and t is not None and 0 < j < len(fin):
                secs = max(0.0, float(t[fin[j]] - t[fin[j - 1]]) - period * (fin[j] - fin[j - 1]))
                est = int(round(secs / period))
            else:
                est = int(round(w.counts.get(mid, 0) * (h.end - h.start) / kept_bytes))
                if period is not None:
                    secs = max(est, r) * period
            n = max(r, est)
            if n == 0 and (secs is None or period is None or secs < 0.5 * period):
                continue
            acc = out.setdefault(topic, [0, False, None if secs is None else 0.0])
            acc[0] += n
            acc[1] = acc[1] or est > r
            if secs is not None:
                acc[2] = (acc[2] or 0.0) + secs
    return {k: (v[0], v[1], v[2]) for k, v in out.items()}


def _loss_text(p: Path, w: Walk, times: dict[str, np.ndarray]) -> str:
    """The recovery warning: the damaged ranges and the loss per topic (:func:`hole_losses`)."""
    losses = hole_losses(w, times)
    nbytes = sum(h.end - h.start for h in w.holes)
    first = w.holes[0]
    kind = "truncated" if all(h.truncation for h in w.holes) else "damaged"
    head = (f"{p}: {kind} ULog, salvaged in recovery mode: {len(w.holes)} damaged range(s), {nbytes} bytes skipped "
            f"(the first at byte {first.start}: {first.reason})")
    if w.holes[-1].end == w.data_end:
        head += f"; the last {w.data_end - w.holes[-1].start} bytes of the data are lost"
    parts = [f"'{topic}' {'~' if est else ''}{n} message(s)" + (f", {secs:.3f} s" if secs is not None else "")
             for topic, (n, est, secs) in sorted(losses.items())]
    return head + "; lost per topic: " + (", ".join(parts) if parts else "no data message")
