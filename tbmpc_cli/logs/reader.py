"""Open a flight log of any supported format and return the raw messages of the wanted topics.

Formats, told apart by content, not by name: a bare MCAP file (magic bytes; ROS 2
CDR or ROS 1 encoding, read by :mod:`tbmpc_cli.logs.mcapfile`), a PX4 ULog
(``ULog`` magic; :mod:`tbmpc_cli.logs.ulog`, numeric columns, no payloads), a ROS 1 bag
(``#ROSBAG V2.0``; rosbags' AnyReader, which uses the bag's index), a ROS 2 bag
directory (``metadata.yaml``; mcap storage through :mod:`~tbmpc_cli.logs.mcapfile`,
sqlite3 storage through rosbags' AnyReader).

Only the wanted topics are read: other channels/connections are filtered out
before any payload is copied or decoded. Message types are registered from the
definitions embedded in the log (rosbags typestores), so custom types decode.

The number of messages read per topic is always compared with the count the log
declares (MCAP statistics or message indexes, the bag index, ``metadata.yaml``):
a mismatch is an error (a warning with ``recover``), never a silently short
dataset (rosbags yields 0 messages for some files).

Only regular files (and directories of regular files) are read: a FIFO, a device or a
socket given as a log is refused before a byte is read (it could block forever or never end).

The log's metadata (MCAP metadata records, ULog info messages) is kept for the dataset's
provenance within bounds (:func:`bounded_metadata`): each key and value cut to
:data:`MAX_METADATA_VALUE` characters, at most :data:`MAX_METADATA_ENTRIES` entries and
:data:`MAX_METADATA_TOTAL` characters in all; what is cut is counted under ``metadata.omitted``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import stat

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys.msg import normalize_msgtype

from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.mcapfile import MAGIC, McapContent, read_mcap
from tbmpc_cli.logs.messages import embedded_typestore
from tbmpc_cli.logs.ulog import MAGIC as ULOG_MAGIC, read_ulog

BAG1_MAGIC = b"#ROSBAG V2.0\n"
ULOG_FORMAT = "PX4 ULog"
MAX_METADATA_BYTES = 4 << 20
#: a metadata key or value longer than this (characters) is cut (:func:`bounded_metadata`)
MAX_METADATA_VALUE = 256
#: metadata entries kept per log
MAX_METADATA_ENTRIES = 200
#: characters of metadata (keys and values) kept per log
MAX_METADATA_TOTAL = 32 << 10
Progress = Optional[Callable[[int, int], None]]


@dataclass
class TopicMessages:
    """The raw messages of one topic, in log-time order."""

    topic: str
    msgtype: str
    log_ns: np.ndarray
    data: list[bytes]
    decode: Callable[[bytes], object]
    declared: Optional[int] = None
    #: "cdr" (ROS 2), "ros1": the serialisation of ``data``; "ulog": no payloads, ``columns`` instead
    encoding: str = "cdr"
    #: ULog: field name -> (n,) array (array fields as ``q[0]`` ...); ``data`` is empty then
    columns: Optional[dict[str, np.ndarray]] = None

    @property
    def count(self) -> int:
        return len(self.log_ns)


@dataclass
class RawLog:
    path: Path
    format: str
    #: every topic in the log -> its message type (for error messages and dataset.json)
    topics: dict[str, str]
    messages: dict[str, TopicMessages]
    declared_by: str = "none"
    metadata: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def read_log(path: str | Path, wanted: set[str], *, recover: bool = False, progress: Progress = None) -> RawLog:
    """Read the ``wanted`` topics of the log at ``path`` (see the module docstring)."""
    p = Path(path)
    require_regular(p)
    if p.is_dir():
        log = _read_bag2(p, wanted, recover, progress)
    else:
        with open(p, "rb") as fh:
            head = fh.read(len(BAG1_MAGIC))
        if head.startswith(MAGIC):
            log = _from_mcap([read_mcap(p, wanted, recover=recover, progress=progress)], p, "MCAP")
        elif head.startswith(ULOG_MAGIC):
            log = _read_ulog(p, wanted, recover)
        elif head == BAG1_MAGIC:
            log = _read_anyreader(p, [p], "ROS 1 bag", wanted, None)
        elif not head:
            raise LogError(f"{p}: empty file (0 bytes); the recording failed or the copy is incomplete")
        else:
            raise LogError(f"{p}: not a flight log (neither MCAP, ULog nor ROS 1 bag magic bytes); "
                           "pass a .mcap, .ulg or .bag file or a ROS 2 bag directory")
    _check_counts(log, recover)
    log.metadata = bounded_metadata(log.metadata)
    return log


def bounded_metadata(meta: dict[str, str]) -> dict[str, str]:
    """The metadata kept for a dataset: in order, each key and value cut to :data:`MAX_METADATA_VALUE`
    characters (a cut value ends with ``… (N characters)``, N its full length), entries kept while there are
    at most :data:`MAX_METADATA_ENTRIES` and :data:`MAX_METADATA_TOTAL` characters; the entries left out and
    the characters cut are counted in ``metadata.omitted``."""
    out: dict[str, str] = {}
    total = dropped = cut = 0
    for k, v in meta.items():
        k, v = str(k), str(v)
        if len(k) > MAX_METADATA_VALUE:
            dropped, cut = dropped + 1, cut + len(k) + len(v)
            continue
        if len(v) > MAX_METADATA_VALUE:
            keep = v[:MAX_METADATA_VALUE]
            cut += len(v) - len(keep)
            v = f"{keep}… ({len(v)} characters)"
        if len(out) >= MAX_METADATA_ENTRIES or total + len(k) + len(v) > MAX_METADATA_TOTAL:
            dropped, cut = dropped + 1, cut + len(k) + len(v)
            continue
        out[k] = v
        total += len(k) + len(v)
    if dropped or cut:
        out["metadata.omitted"] = f"{dropped} entries left out, {cut} characters not kept"
    return out


def refuse_time_mode(raw: RawLog, time_mode: str) -> None:
    """Refuse ``log.time: log`` for a PX4 ULog (LogError naming the key): a ULog has one clock, the
    ``timestamp`` field of every message (µs since boot), and no receive times to choose instead."""
    if raw.format == ULOG_FORMAT and time_mode == "log":
        raise LogError(f"{raw.path}: log.time: log does not apply to a PX4 ULog: it has one clock (each message's "
                       "timestamp field, µs since boot) and no receive times; remove log.time from the config")


def require_regular(p: Path) -> None:
    """Refuse (LogError) a path that is missing, or neither a regular file nor a directory (FIFO, device,
    socket): reading one could block forever or never end. Checked before anything is opened."""
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise LogError(f"{p}: log not found; pass a .mcap, .ulg or .bag file or a ROS 2 bag directory") from None
    except OSError as err:
        raise LogError(f"{p}: cannot read the log ({err.strerror})") from err
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a character device" if stat.S_ISCHR(mode)
                else "a block device" if stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
        raise LogError(f"{p}: is {kind}, not a log file; copy the recording to a regular file and pass that")


def _read_ulog(p: Path, wanted: set[str], recover: bool) -> RawLog:
    topics, data, info, warnings = read_ulog(p, wanted, recover)
    messages = {name: TopicMessages(name, topics[name], ns, [], _no_decoder, None, "ulog", cols)
                for name, (ns, cols) in data.items()}
    return RawLog(p, ULOG_FORMAT, topics, messages, "none", info, warnings)


def _no_decoder(raw: bytes) -> object:  # pragma: no cover - ULog topics carry columns, not payloads
    raise LogError("a ULog topic has no message payloads to decode")


def _check_counts(log: RawLog, recover: bool) -> None:
    for topic, tm in log.messages.items():
        if tm.declared is not None and tm.declared != len(tm.data):
            msg = (f"{log.path}: topic '{topic}': read {len(tm.data)} messages but the log declares {tm.declared} "
                   f"({log.declared_by})")
            if not recover:
                raise LogError(msg + "; the log is damaged or not fully readable", remedy="recover")
            log.warnings.append(msg + "; continuing with what was read (recovery mode)")


# --------------------------------------------------------------------------- MCAP (bare or ROS 2 bag storage)


def _from_mcap(parts: list[McapContent], path: Path, kind: str, declared: Optional[dict[str, int]] = None,
               declared_by: Optional[str] = None) -> RawLog:
    topics: dict[str, str] = {}
    chunks: dict[str, list[tuple[np.ndarray, list[bytes], Callable]]] = {}
    counts: dict[str, int] = {}
    have_counts = True
    encodings = set()
    warnings: list[str] = []
    metadata: dict[str, str] = {}
    #: one decoder per distinct (encoding, schema): the files of a split ROS 2 bag share them
    decoders: dict[tuple[str, str, str, bytes], Callable] = {}
    for c in parts:
        warnings.extend(c.warnings)
        for name, kv in c.metadata.items():
            metadata.update({f"{name}.{k}": v for k, v in kv.items()})
        for cid, ch in c.channels.items():
            schema = c.schemas.get(ch.schema_id)
            msgtype = normalize_msgtype(schema.name) if schema is not None else "(no schema)"
            topics[ch.topic] = msgtype
            encodings.add(ch.encoding)
            if c.declared is not None:
                counts[ch.topic] = counts.get(ch.topic, 0) + c.declared.get(cid, 0)
            if cid not in c.data:
                continue
            if schema is None:
                raise LogError(f"{path}: topic '{ch.topic}' has no schema (message definition); cannot decode it")
            key = (ch.encoding, schema.encoding, schema.name, bytes(schema.data))
            if key not in decoders:
                decoders[key] = _mcap_decoder(path, ch.topic, ch.encoding, schema.encoding, msgtype, schema.data)
            chunks.setdefault(ch.topic, []).append((np.asarray(c.log_ns[cid], dtype=np.int64), c.data[cid],
                                                    decoders[key]))
        have_counts = have_counts and c.declared is not None
    by = declared_by or (parts[0].declared_by if parts else "none")
    messages = {}
    for topic, items in chunks.items():
        if len({id(d) for _, _, d in items}) > 1:
            raise LogError(f"{path}: topic '{topic}' appears with several different message definitions; "
                           "ingest the parts as separate logs")
        ns = np.concatenate([a for a, _, _ in items])
        enc = next(ch.encoding for c in parts for ch in c.channels.values() if ch.topic == topic)
        data = [d for _, ds, _ in items for d in ds]
        order = np.argsort(ns, kind="stable")
        if np.any(order != np.arange(len(order))):
            ns, data = ns[order], [data[i] for i in order]
        if declared is not None:
            dec = declared.get(topic)
        else:
            dec = counts.get(topic) if have_counts else None
        messages[topic] = TopicMessages(topic, topics[topic], ns, data, items[0][2], dec, enc)
    enc = "/".join(sorted(encodings)) or "no channels"
    return RawLog(path, f"{kind} ({enc})", topics, messages, by if declared is None else (declared_by or by),
                  metadata, warnings)


def _mcap_decoder(path: Path, topic: str, encoding: str, schema_encoding: str, msgtype: str, text: bytes) -> Callable:
    fmt = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl"}.get(schema_encoding)
    if fmt is None or encoding not in ("cdr", "ros1"):
        raise LogError(f"{path}: topic '{topic}': message encoding '{encoding}' with schema encoding "
                       f"'{schema_encoding}' is not supported (need ROS 2 CDR or ROS 1)")
    try:
        ts = embedded_typestore({msgtype: (fmt, text.decode("utf-8"))})
    except Exception as err:  # rosbags' parser errors (TypesysError, ...) on an untrusted definition
        raise LogError(f"{path}: topic '{topic}': cannot parse the embedded definition of {msgtype} ({err})") from err
    if msgtype not in ts.fielddefs:
        raise LogError(f"{path}: topic '{topic}': the embedded schema does not define {msgtype}")
    if encoding == "cdr":
        return lambda raw: ts.deserialize_cdr(raw, msgtype)
    return lambda raw: ts.deserialize_ros1(raw, msgtype)


# --------------------------------------------------------------------------- ROS 2 bag directory


def _read_bag2(p: Path, wanted: set[str], recover: bool, progress: Progress) -> RawLog:
    meta_path = p / "metadata.yaml"
    if not meta_path.is_file():
        raise LogError(f"{p}: a directory without metadata.yaml is not a ROS 2 bag; pass the bag directory itself")
    if meta_path.stat().st_size > MAX_METADATA_BYTES:
        raise LogError(f"{meta_path}: larger than {MAX_METADATA_BYTES >> 20} MiB; not a ROS 2 bag metadata file")
    try:
        doc = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
        info = doc["rosbag2_bagfile_information"]
        storage = str(info.get("storage_identifier", ""))
        files = [str(f) for f in info.get("relative_file_paths", [])]
        declared = {str(t["topic_metadata"]["name"]): int(t["message_count"]) for t in info.get("topics_with_message_count", [])}
        compression = str(info.get("compression_mode", "") or "")
    except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError, ValueError) as err:
        raise LogError(f"{meta_path}: not a valid ROS 2 bag metadata file ({type(err).__name__}: {err})") from err
    for f in files:
        if Path(f).is_absolute() or ".." in Path(f).parts or not (p / f).is_file():
            raise LogError(f"{meta_path}: storage file '{f}' is missing or outside the bag directory")
    if storage == "mcap" and not compression and all(f.endswith(".mcap") for f in files):
        parts = [read_mcap(p / f, wanted, recover=recover, progress=progress) for f in files]
        return _from_mcap(parts, p, "ROS 2 bag, mcap storage", declared, "metadata.yaml")
    return _read_anyreader(p, [p], f"ROS 2 bag, {storage or 'unknown'} storage", wanted, declared)


# --------------------------------------------------------------------------- rosbags AnyReader (ROS 1 bag, sqlite3)


def _read_anyreader(p: Path, paths: list[Path], kind: str, wanted: set[str], declared: Optional[dict[str, int]]) -> RawLog:
    try:
        with AnyReader(paths) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            conns = [c for c in reader.connections if c.topic in wanted]
            counts: dict[str, int] = {}
            for c in conns:
                counts[c.topic] = counts.get(c.topic, 0) + max(int(c.msgcount), 0)
            got: dict[str, tuple[list[int], list[bytes]]] = {}
            for conn, ns, raw in reader.messages(connections=conns):
                ts_list, data = got.setdefault(conn.topic, ([], []))
                ts_list.append(ns)
                data.append(bytes(raw))
            messages = {}
            for c in conns:
                if c.topic in messages:
                    continue
                ns, data = got.get(c.topic, ([], []))
                dec = declared.get(c.topic) if declared is not None else counts.get(c.topic)
                messages[c.topic] = TopicMessages(c.topic, c.msgtype, np.asarray(ns, dtype=np.int64), data,
                                                  _any_decoder(reader, c.msgtype), dec,
                                                  "cdr" if reader.is2 else "ros1")
    except LogError:
        raise
    except Exception as err:  # rosbags ReaderError, sqlite3.DatabaseError, struct.error... on a damaged bag
        raise LogError(f"{p}: unreadable {kind} ({type(err).__name__}: {err}); the bag is damaged "
                       "(recovery mode salvages truncated MCAP files only)") from err
    return RawLog(p, kind, topics, messages, "metadata.yaml" if declared is not None else "bag index")


def _any_decoder(reader: AnyReader, msgtype: str) -> Callable:
    ts = reader.typestore  # usable after the reader is closed
    if reader.is2:
        return lambda raw: ts.deserialize_cdr(raw, msgtype)
    return lambda raw: ts.deserialize_ros1(raw, msgtype)
