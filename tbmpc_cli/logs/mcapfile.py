"""A defensive MCAP container reader: only the wanted channels, CRCs checked, counts declared.

Why not ``mcap.reader.make_reader(...).iter_messages(topics=...)`` (docs/design.md §5):

* mcap 1.6 raises ``KeyError`` on chunk-indexed files written with
  ``repeat_channels=False`` (the summary lacks channels that only appear inside
  chunks); here channels are collected from the summary *and* from every chunk;
* it builds a ``Message`` (copying the payload) for every record of every chunk
  it opens, camera frames included; here a record of an unwanted channel is
  skipped by its length, never copied or decoded;
* a truncated file has no summary; here ``recover=True`` salvages every whole
  chunk (and unchunked message) by a linear record scan, then decompresses the chunk
  cut by the truncation as far as it goes (zstd and lz4 stream decoders yield the
  records before the cut; an uncompressed chunk is read as is) and keeps every
  complete message record of it, counted in the warning (its CRC cannot be checked:
  it covers the whole chunk). A 60 s mocap log is often one chunk: without this the
  crash flight would be lost whole.

The file is memory-mapped and scanned linearly through the data section
(records are ``opcode u8, length u64, body``; MCAP spec). Compressed chunks are
decompressed (zstd, lz4) and their ``uncompressed_crc`` checked (an uncompressed
chunk with flipped bits is otherwise silently wrong). A chunk whose chunk index
(in the summary) lists no wanted channel is skipped without reading it.

Declared counts: the Statistics record's ``channel_message_counts``; without
statistics, the entries of the Message Index records; else none.
"""

from __future__ import annotations

import io
import mmap
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import lz4.frame
import zstandard

try:  # zlib-ng's crc32 is the same CRC-32 as zlib's, ~12× faster (a 4 GB camera log: 0.3 s instead of 4 s)
    from zlib_ng.zlib_ng import crc32 as _crc32
except ImportError:  # pragma: no cover - zlib-ng is a dependency; stay correct without it
    from zlib import crc32 as _crc32
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, ChunkIndex, Footer, Metadata, Schema, Statistics

from tbmpc_cli.logs.errors import LogError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
#: cap on one chunk's uncompressed size (a corrupt size field must not allocate gigabytes)
MAX_CHUNK_BYTES = 1 << 30


@dataclass
class McapChannel:
    id: int
    topic: str
    encoding: str
    schema_id: int


@dataclass
class McapContent:
    """What :func:`read_mcap` found: schemas and channels by id, wanted messages per channel
    (``log_ns`` list, ``data`` list of bytes), declared counts per channel (or ``None``),
    metadata records, and warnings about what ``recover`` salvaged."""

    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, McapChannel] = field(default_factory=dict)
    log_ns: dict[int, list[int]] = field(default_factory=dict)
    data: dict[int, list[bytes]] = field(default_factory=dict)
    declared: Optional[dict[int, int]] = None
    declared_by: str = "none"
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    truncated: bool = False


def _parse(cls, body: bytes):
    return cls.read(ReadDataStream(io.BytesIO(body)))


class _Corrupt(Exception):
    pass


_ERRORS = (_Corrupt, struct.error, ValueError, UnicodeDecodeError, EOFError, zstandard.ZstdError, RuntimeError)


@dataclass
class _ChunkResult:
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    schemas: list[Schema] = field(default_factory=list)


def read_mcap(path: str | Path, wanted_topics: set[str], *, recover: bool = False,
              progress: Optional[Callable[[int, int], None]] = None) -> McapContent:
    """Read the messages of ``wanted_topics`` from a bare MCAP file.

    Raises :class:`LogError` (naming the file and byte offset) for a file that is not
    MCAP, truncated (unless ``recover``), or has a corrupt chunk (unless ``recover``:
    then the chunk is skipped and a warning says so). ``progress(done_bytes, total)``
    is called per chunk.
    """
    p = Path(path)
    try:
        fh = open(p, "rb")
    except OSError as err:
        raise LogError(f"{p}: cannot open log ({err.strerror})") from err
    with fh:
        size = p.stat().st_size
        if size < len(MAGIC):
            raise LogError(f"{p}: empty or not an MCAP file ({size} bytes); record the flight again or pass the right file")
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            return _read(p, memoryview(mm), size, wanted_topics, recover, progress)
        finally:
            try:
                mm.close()
            except BufferError:  # a view is still held by an exception's traceback; freed with it
                pass


def _read(p: Path, buf: memoryview, size: int, wanted: set[str], recover: bool, progress) -> McapContent:
    if bytes(buf[:8]) != MAGIC:
        raise LogError(f"{p}: not an MCAP file (bad magic bytes); pass a .mcap, a ROS 1 .bag or a ROS 2 bag directory")
    out = McapContent(p)
    data_end = size
    chunk_index: dict[int, ChunkIndex] = {}
    summary_channels = False
    footer = _footer(buf, size)
    if footer is None:
        out.truncated = True
        if not recover:
            raise LogError(f"{p}: truncated MCAP (no footer at the end; {size} bytes); "
                           "recovery mode salvages the whole chunks", remedy="recover")
        out.warnings.append(f"{p}: truncated MCAP (no footer, no summary; {size} bytes): read linearly with "
                            "recovery mode; declared message counts are unavailable")
    elif footer.summary_start:
        if not 8 <= footer.summary_start < size:
            raise LogError(f"{p}: corrupt MCAP footer (summary offset {footer.summary_start} outside the file)")
        data_end = footer.summary_start
        try:
            _check_summary_crc(p, buf, size, footer)
            stats, ci = _summary(p, buf, footer.summary_start, size - len(MAGIC) - 29, out)
        except LogError as err:
            if not recover:
                raise
            out.schemas.clear()
            out.channels.clear()
            out.warnings.append(f"{err}; ignored it in recovery mode and read the data section alone "
                                "(declared message counts are unavailable)")
        else:
            chunk_index = {c.chunk_start_offset: c for c in ci}
            summary_channels = bool(out.channels)
            if stats is not None:
                out.declared, out.declared_by = dict(stats.channel_message_counts), "MCAP statistics"
    else:
        data_end = size - len(MAGIC) - 29
    index_counts: dict[int, int] = {}
    lost = [0, 0]  # records, bytes

    def fail(pos: int, op: int, length: int, err: Exception) -> None:
        what = "chunk" if op == OP_CHUNK else f"record (opcode 0x{op:02x})"
        if not recover:
            raise LogError(f"{p}: corrupt MCAP {what} at byte {pos} ({err}); "
                           "the file is damaged: recovery mode skips it, or re-export the log", remedy="recover") from None
        lost[0] += 1
        lost[1] += length

    def wanted_ids() -> frozenset[int]:
        return frozenset(c for c, ch in out.channels.items() if ch.topic in wanted)

    pos = 8  # one pass over the data section, record by record in file order
    while pos < data_end:
        if pos + 9 > data_end:
            _truncated(p, out, recover, pos, size)
            break
        op, length = _REC.unpack_from(buf, pos)
        body_at, end = pos + 9, pos + 9 + length
        if end > data_end:
            salvaged = None
            if op == OP_CHUNK and recover:
                try:
                    res, got, usize = _partial_chunk(buf, body_at, data_end, wanted_ids(), frozenset(out.channels))
                    before = sum(len(v) for v in out.data.values())
                    _merge_chunk(out, wanted, res)
                    salvaged = (sum(len(v) for v in out.data.values()) - before, got, usize)
                except _ERRORS:
                    salvaged = None
            _truncated(p, out, recover, pos, size, salvaged)
            break
        try:
            if op == OP_SCHEMA:
                s = _parse(Schema, bytes(buf[body_at:end]))
                out.schemas[s.id] = s
            elif op == OP_CHANNEL:
                _add_channel(out, _parse(Channel, bytes(buf[body_at:end])))
            elif op == OP_MESSAGE:
                m = _message(out, buf, body_at, end, wanted)
                if m is not None:
                    _keep(out, [m])
            elif op == OP_CHUNK:
                ci = chunk_index.get(pos)
                skip = (ci is not None and summary_channels and ci.message_index_offsets
                        and not any(out.channels[c].topic in wanted for c in ci.message_index_offsets if c in out.channels))
                if not skip:
                    _merge_chunk(out, wanted, _chunk(buf, body_at, end, wanted_ids(), frozenset(out.channels)))
                    if progress is not None:
                        progress(end, size)
            elif op == OP_MESSAGE_INDEX:
                cid, nbytes = struct.unpack_from("<HI", buf, body_at)
                index_counts[cid] = index_counts.get(cid, 0) + nbytes // 16
            elif op == OP_METADATA:
                m = _parse(Metadata, bytes(buf[body_at:end]))
                out.metadata[m.name] = dict(m.metadata)
            elif op == OP_DATA_END or op == OP_FOOTER:
                break
        except _ERRORS as err:
            fail(pos, op, length, err)
        pos = end
    lost_chunks, lost_bytes = lost
    if lost_chunks:
        out.warnings.append(f"{p}: skipped {lost_chunks} corrupt record(s) ({lost_bytes} bytes) in recovery mode; "
                            "their messages are lost")
    if out.declared is None and index_counts:
        out.declared, out.declared_by = index_counts, "MCAP message indexes"
    return out


def _footer(buf: memoryview, size: int) -> Optional[Footer]:
    if size < 8 + 8 + 29 or bytes(buf[size - 8:]) != MAGIC:
        return None
    at = size - 8 - 29
    op, length = _REC.unpack_from(buf, at)
    if op != OP_FOOTER or length != 20:
        return None
    return _parse(Footer, bytes(buf[at + 9: at + 29]))


def _check_summary_crc(p: Path, buf: memoryview, size: int, footer: Footer) -> None:
    if footer.summary_crc == 0:
        return
    end = size - 8 - 4  # through the footer's summary_offset_start field
    if _crc32(buf[footer.summary_start:end]) != footer.summary_crc:
        raise LogError(f"{p}: the MCAP summary section fails its CRC (damaged file); "
                       "recovery mode reads the data section alone", remedy="recover")


def _summary(p: Path, buf: memoryview, start: int, stop: int, out: McapContent):
    stats, chunk_indexes = None, []
    pos = start
    while pos + 9 <= stop:
        op, length = _REC.unpack_from(buf, pos)
        body = bytes(buf[pos + 9: pos + 9 + length])
        if len(body) != length:
            raise LogError(f"{p}: corrupt MCAP summary record at byte {pos}")
        try:
            if op == OP_SCHEMA:
                s = _parse(Schema, body)
                out.schemas[s.id] = s
            elif op == OP_CHANNEL:
                _add_channel(out, _parse(Channel, body))
            elif op == OP_STATISTICS:
                stats = _parse(Statistics, body)
            elif op == OP_CHUNK_INDEX:
                chunk_indexes.append(_parse(ChunkIndex, body))
        except (struct.error, ValueError, UnicodeDecodeError, EOFError) as err:
            raise LogError(f"{p}: corrupt MCAP summary record at byte {pos} ({err})") from None
        pos += 9 + length
    return stats, chunk_indexes


def _add_channel(out: McapContent, ch: Channel) -> None:
    out.channels[ch.id] = McapChannel(ch.id, ch.topic, ch.message_encoding, ch.schema_id)


def _truncated(p: Path, out: McapContent, recover: bool, pos: int, size: int,
               salvaged: Optional[tuple[int, int, int]] = None) -> None:
    out.truncated = True
    if not recover:
        raise LogError(f"{p}: truncated MCAP (a record at byte {pos} runs past the end of the file); "
                       "recovery mode salvages the whole chunks and what the cut chunk holds", remedy="recover")
    if salvaged is not None:
        n, got, usize = salvaged
        out.warnings.append(f"{p}: truncated at byte {pos} of {size}: salvaged the records before it and {n} wanted "
                            f"message(s) of the chunk cut there (decompressed {got} of its {usize} bytes; its CRC "
                            "cannot be checked) in recovery mode; the rest of that chunk and the summary are lost")
        return
    out.warnings.append(f"{p}: truncated at byte {pos} of {size}: salvaged the records before it in recovery mode; "
                        f"the last {size - pos} bytes (a partial chunk and the summary) are lost")


def _message(out: McapContent, buf, at: int, end: int, wanted: set[str]) -> Optional[tuple[int, int, bytes]]:
    cid, _seq, log_time, _pub = _MSG.unpack_from(buf, at)
    ch = out.channels.get(cid)
    if ch is None:
        raise _Corrupt(f"message on unknown channel {cid}")
    if ch.topic in wanted:
        return cid, log_time, bytes(buf[at + _MSG.size:end])
    return None


def _keep(out: McapContent, msgs: list[tuple[int, int, bytes]]) -> None:
    for cid, log_time, data in msgs:
        out.log_ns.setdefault(cid, []).append(log_time)
        out.data.setdefault(cid, []).append(data)


def _chunk_header(buf: memoryview, at: int) -> tuple[int, int, str, int]:
    """(uncompressed size, CRC, compression, offset of the records' u64 length) of the chunk body at ``at``."""
    _start, _stop, usize, crc = _CHUNK.unpack_from(buf, at)
    q = at + _CHUNK.size
    (clen,) = struct.unpack_from("<I", buf, q)
    return usize, crc, bytes(buf[q + 4: q + 4 + clen]).decode(), q + 4 + clen


def _chunk(buf: memoryview, at: int, end: int, wanted_ids: frozenset[int], known_ids: frozenset[int]) -> _ChunkResult:
    """Decompress and CRC-check one chunk; keep the messages of ``wanted_ids`` (and of channels
    not known yet, resolved by :func:`_merge_chunk`). All or nothing: a corrupt chunk raises."""
    usize, crc, compression, q = _chunk_header(buf, at)
    (rlen,) = struct.unpack_from("<Q", buf, q)
    q += 8
    if q + rlen > end or usize > MAX_CHUNK_BYTES:
        raise _Corrupt("chunk sizes do not fit the record")
    data = _decompress(buf[q: q + rlen], compression, usize, cut=False)
    if len(data) != usize:
        raise _Corrupt(f"chunk decompresses to {len(data)} bytes, expected {usize}")
    if crc != 0 and _crc32(data) != crc:
        raise _Corrupt("chunk CRC mismatch")
    return _records(memoryview(data), wanted_ids, known_ids, partial=False)


def _partial_chunk(buf: memoryview, at: int, stop: int, wanted_ids: frozenset[int],
                   known_ids: frozenset[int]) -> tuple[_ChunkResult, int, int]:
    """A chunk cut at ``stop`` (the file end): (its complete records, bytes decompressed, uncompressed size).
    Stream decoders return the output of every complete block before the cut."""
    usize, _crc, compression, q = _chunk_header(buf, at)
    q += 8
    if q > stop or usize > MAX_CHUNK_BYTES:
        raise _Corrupt("the chunk header is cut")
    data = _decompress(bytes(buf[q:stop]), compression, usize, cut=True)[:usize]
    return _records(memoryview(data), wanted_ids, known_ids, partial=True), len(data), usize


#: compressed bytes fed to the zstd stream decoder at a time: one piece expands to at most
#: 256 zstd blocks (RLE blocks of 4 bytes each), 32 MiB, so a crafted chunk cannot make the salvage
#: allocate much beyond the chunk's declared size
_ZSTD_PIECE = 1024


def _decompress(raw: bytes | memoryview, compression: str, usize: int, cut: bool) -> bytes | memoryview:
    """A chunk's records, at most ``usize`` bytes; of a chunk ``cut`` at the file end, the output of
    every complete compressed block before the cut."""
    if compression == "zstd":
        return _zstd_prefix(bytes(raw), usize) if cut else zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
    if compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(raw, max_length=usize)
    if compression == "":
        return raw
    raise _Corrupt(f"unsupported chunk compression '{compression}'")


def _zstd_prefix(raw: bytes, usize: int) -> bytes:
    """The decompressed prefix of a cut zstd stream, stopped once ``usize`` bytes (the chunk's declared
    size) are out."""
    d = zstandard.ZstdDecompressor().decompressobj()
    out = bytearray()
    for i in range(0, len(raw), _ZSTD_PIECE):
        out += d.decompress(raw[i : i + _ZSTD_PIECE])
        if len(out) >= usize:
            break
    return bytes(out)


def _records(view: memoryview, wanted_ids: frozenset[int], known_ids: frozenset[int], partial: bool) -> _ChunkResult:
    """The records of a decompressed chunk; ``partial``: stop at the first record cut by the end."""
    pos, n = 0, len(view)
    res = _ChunkResult()
    while pos < n:
        if pos + 9 > n:
            if partial:
                break
            raise _Corrupt("record runs past the chunk end")
        op, length = _REC.unpack_from(view, pos)
        b, e = pos + 9, pos + 9 + length
        if e > n:
            if partial:
                break
            raise _Corrupt("record runs past the chunk end")
        if op == OP_MESSAGE:
            cid, _seq, log_time, _pub = _MSG.unpack_from(view, b)
            if cid in wanted_ids or cid not in known_ids:
                res.messages.append((cid, log_time, bytes(view[b + _MSG.size:e])))
        elif op == OP_CHANNEL:
            res.channels.append(_parse(Channel, bytes(view[b:e])))
        elif op == OP_SCHEMA:
            res.schemas.append(_parse(Schema, bytes(view[b:e])))
        pos = e
    return res


def _merge_chunk(out: McapContent, wanted: set[str], res: _ChunkResult) -> None:
    for s in res.schemas:
        out.schemas[s.id] = s
    for ch in res.channels:
        _add_channel(out, ch)
    keep = []
    for cid, log_time, data in res.messages:
        ch = out.channels.get(cid)
        if ch is None:
            raise _Corrupt(f"message on unknown channel {cid}")
        if ch.topic in wanted:
            keep.append((cid, log_time, data))
    _keep(out, keep)
