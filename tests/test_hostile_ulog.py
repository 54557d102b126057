"""Hostile PX4 ULogs: a corpus of damaged and crafted files built here from :mod:`ulog_writer`, each run through
``tbmpc ingest`` and ``tbmpc inspect`` (CliRunner) or the reader.

Every damage that loses data is exit 2 with one line naming the byte offset and the topic (or the format),
nothing written; with ``--recover`` a salvage whose warning states the messages and seconds lost per topic.

==  ===========================================================  ==================================================
 #  log                                                          outcome
==  ===========================================================  ==================================================
 1  a data message's u16 size zeroed (each topic, 10/50/95 %)    exit 2 "damaged ULog at byte N ... topic 'T'";
                                                                 --recover: that topic 1 message short, stated
 2  every 4th message: size zeroed, msg_id flipped, type flipped the reader refuses naming the byte; recovery
                                                                 reads exactly the other messages, loss stated
 3  a data message's msg_id flipped                              exit 2 naming the msg_id and the topic by size
 4  a format definition cut short (its size field)               exit 2 naming the format and byte, also --recover
 5  nested formats of 20 / 30 levels (2^L fields), a 64 KB one    exit 2 naming the format and the bound, at once
 6  a format containing itself, a two-format cycle               exit 2 naming the file and the format(s)
 7  version byte 99                                              exit 2 naming byte 7 and the versions known
 8  all attitude timestamps 0                                    exit 2 naming the topic and its timestamps
 9  300 info messages of 60 KB                                   dataset; dataset.json of tens of KB, cut counted
10  2 KB of garbage in the data                                  exit 2; --recover: the loss per topic stated
11  a logged format without timestamp / with an undefined type   exit 2 naming the format
12  ``log.time: log`` on a ULog                                  refused naming log.time
==  ===========================================================  ==================================================
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from logs_field import Motion, px4_log_yaml, px4_topics, record
from logs_helpers import one_error
from tbmpc_cli.cli import app
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.reader import (MAX_METADATA_ENTRIES, MAX_METADATA_VALUE, RawLog, bounded_metadata, read_log,
                                   refuse_time_mode)
from tbmpc_cli.logs.ulog import MAX_FORMAT_BYTES, MAX_FORMAT_FIELDS, flatten, parse_format
from ulog_writer import message, messages, ulog_bytes

NAMES = ("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint")
ROLE = {"vehicle_local_position": "position", "vehicle_attitude": "attitude", "vehicle_attitude_setpoint": "command"}


@pytest.fixture(scope="module")
def flight():
    """(topics, the ULog's bytes, its framing, msg_id -> topic, messages per topic) of a 10 s PX4 flight."""
    rec, vel = record(Motion(yaw0=0.3), 10.0, seed=1)
    topics = px4_topics(rec, vel)
    data = ulog_bytes(topics)
    frame = messages(data)
    ids = {struct.unpack_from("<H", data, o + 4)[0]: data[o + 6: o + 3 + s].decode() for o, s, k in frame if k == "A"}
    return topics, data, frame, ids, {k: len(v["timestamp"]) for k, v in topics.items()}


@pytest.fixture()
def cfg(tmp_path: Path) -> Path:
    p = tmp_path / "px4.yaml"
    p.write_text(px4_log_yaml(*NAMES))
    return p


def ingest(log: Path, cfg: Path, *extra: str):
    out = log.parent / "out" / "dataset.npz"
    return CliRunner().invoke(app, ["ingest", str(log), "--config", str(cfg), "--out", str(out), *extra]), out


def inspect(log: Path, *extra: str):
    return CliRunner().invoke(app, ["inspect", str(log), *extra])


refused = one_error


def both_refuse(log: Path, cfg: Path, *must: str, recover: bool = False) -> None:
    """``ingest`` and ``inspect`` (with ``--recover`` too when asked) refuse naming ``must``; nothing written."""
    for extra in ([], ["--recover"]) if recover else ([],):
        res, out = ingest(log, cfg, *extra)
        refused(res, str(log), *must)
        assert not out.parent.exists() or not any(out.parent.iterdir())
        refused(inspect(log, *extra), str(log), *must)


def damaged(flight, tmp_path: Path, name: str, edit) -> Path:
    data = bytearray(flight[1])
    edit(data)
    p = tmp_path / name
    p.write_bytes(bytes(data))
    return p


def data_messages(flight, topic: str) -> list[int]:
    ids = {t: m for m, t in flight[3].items()}
    return [o for o, s, k in flight[2] if k == "D" and struct.unpack_from("<H", flight[1], o + 3)[0] == ids[topic]]


def lost_per_topic(warning: str) -> dict[str, tuple[int, float]]:
    """The loss a recovery warning states: topic -> (messages, seconds)."""
    part = warning.split("lost per topic: ")[1]
    return {m.group(1): (int(m.group(2)), float(m.group(3)))
            for m in re.finditer(r"'([^']+)' ~?(\d+) message\(s\), ([0-9.]+) s", part)}


# --------------------------------------------------------------------------- 1-3: the framing


@pytest.mark.parametrize("topic, frac", [("vehicle_attitude", 0.1), ("vehicle_local_position", 0.5),
                                         ("vehicle_attitude_setpoint", 0.95)])
def test_a_zeroed_size_field_is_refused_and_salvaged_with_the_loss(flight, tmp_path, cfg, topic, frac):
    offs = data_messages(flight, topic)
    at = offs[int(frac * (len(offs) - 1))]
    log = damaged(flight, tmp_path, "zero.ulg", lambda d: d.__setitem__(slice(at, at + 2), b"\0\0"))
    both_refuse(log, cfg, f"damaged ULog at byte {at}", f"topic '{topic}'", "size field says 0 bytes", "--recover")
    res, out = ingest(log, cfg, "--recover")
    assert res.exit_code == 0, res.output
    warning = next(line for line in res.output.splitlines() if "salvaged in recovery mode" in line)
    lost = lost_per_topic(warning)
    assert list(lost) == [topic] and lost[topic][0] == 1
    period = 0.05 if topic == "vehicle_attitude_setpoint" else 1 / 120
    assert lost[topic][1] == pytest.approx(period, abs=0.4e-3)  # one message: the gap grows by one period
    meta = json.loads(out.with_suffix(".json").read_text())
    counts = {t["topic"]: t["messages"] for t in meta["sources"][0]["topics"].values()}
    assert counts == {t: flight[4][t] - (t == topic) for t in NAMES}


def test_every_header_damage_is_refused_or_salvaged_exactly(tmp_path):
    """Every 4th message of a 3 s flight's data section: its size zeroed, its msg_id flipped (data), its type
    byte flipped. Without recovery each is refused naming its byte; with it the other messages are all read
    and the damaged one's topic is stated one message short (never a silent short read)."""
    rec, vel = record(Motion(yaw0=0.3), 3.0, seed=2)
    topics = px4_topics(rec, vel)
    data = ulog_bytes(topics)
    frame = messages(data)
    ids = {struct.unpack_from("<H", data, o + 4)[0]: data[o + 6: o + 3 + s].decode() for o, s, k in frame if k == "A"}
    n = {k: len(v["timestamp"]) for k, v in topics.items()}
    p = tmp_path / "d.ulg"
    cases = 0
    for off, size, kind in frame[:8] + frame[8::4]:
        if kind not in "DA":
            continue
        for mode in ("size", "msg_id", "type"):
            if mode == "msg_id" and kind != "D":
                continue
            x = bytearray(data)
            if mode == "size":
                x[off:off + 2] = b"\0\0"
            elif mode == "msg_id":
                x[off + 3] ^= 0x40
            else:
                x[off + 2] ^= 0x20
            p.write_bytes(bytes(x))
            with pytest.raises(LogError, match=f"at byte {off}"):
                read_log(p, set(NAMES))
            cases += 1
            if kind == "A":
                continue
            raw = read_log(p, set(NAMES), recover=True)
            topic = ids[struct.unpack_from("<H", data, off + 3)[0]]
            assert {t: raw.messages[t].count for t in NAMES} == {t: n[t] - (t == topic) for t in NAMES}, (off, mode)
            assert lost_per_topic(raw.warnings[-1])[topic][0] == 1, raw.warnings[-1]
    assert cases > 450


def test_a_flipped_msg_id_names_the_topic_by_its_size(flight, tmp_path, cfg):
    at = data_messages(flight, "vehicle_local_position")[100]
    log = damaged(flight, tmp_path, "id.ulg", lambda d: d.__setitem__(slice(at + 3, at + 5), struct.pack("<H", 9)))
    both_refuse(log, cfg, f"byte {at}", "msg_id 9", "no subscription", "it is topic 'vehicle_local_position'")
    res, out = ingest(log, cfg, "--recover")
    assert res.exit_code == 0, res.output
    assert lost_per_topic(res.output.replace("\n", " "))["vehicle_local_position"][0] == 1


# --------------------------------------------------------------------------- 4-6: the definitions


def test_a_truncated_definition_is_refused_naming_the_format(flight, tmp_path, cfg):
    off, size, _ = [m for m in flight[2] if m[2] == "F"][1]
    text = flight[1][off + 3: off + 3 + size].decode()
    assert text.startswith("vehicle_attitude:")
    log = damaged(flight, tmp_path, "def.ulg", lambda d: d.__setitem__(slice(off, off + 2), struct.pack("<H", size - 10)))
    both_refuse(log, cfg, "damaged ULog definitions", "format 'vehicle_attitude'", f"byte {off}", recover=True)


def nested(levels: int) -> list[str]:
    """``t_i: t_{i+1} a; t_{i+1} b`` for i < L, a one-byte leaf, and a logged topic ``bomb`` using ``t0``:
    2^L fields flattened from about 20 bytes a level."""
    return [f"t{i}:t{i + 1} a;t{i + 1} b;" for i in range(levels)] + [f"t{levels}:uint8_t v;",
                                                                       "bomb:uint64_t timestamp;t0 x;"]


@pytest.mark.parametrize("levels", [20, 30])
def test_nested_formats_are_bounded_before_pyulog_decodes(flight, tmp_path, cfg, levels):
    log = tmp_path / f"n{levels}.ulg"
    log.write_bytes(ulog_bytes(flight[0], formats=nested(levels), logged=["bomb"]))
    assert log.stat().st_size - len(flight[1]) < 1200  # about 1 KB of definitions
    both_refuse(log, cfg, "ULog format 't0'", f"more than {MAX_FORMAT_FIELDS} fields", "t0 -> t1 -> t2")


def test_a_format_too_large_for_a_data_message_is_refused(flight, tmp_path, cfg):
    log = tmp_path / "big.ulg"
    log.write_bytes(ulog_bytes(flight[0], formats=["blob:uint64_t timestamp;double[8200] x;"], logged=["blob"]))
    both_refuse(log, cfg, "ULog format 'blob'", f"more than {MAX_FORMAT_BYTES} bytes")


@pytest.mark.parametrize("formats, must", [(["loop:uint64_t timestamp;loop x;"], "'loop' (byte"),
                                           (["a:uint64_t timestamp;b x;", "b:float y;a z;"], "a -> b -> a")])
def test_a_self_referencing_format_names_the_file_and_the_format(flight, tmp_path, cfg, formats, must):
    log = tmp_path / "self.ulg"
    log.write_bytes(ulog_bytes(flight[0], formats=formats, logged=[formats[0].split(":")[0]]))
    both_refuse(log, cfg, must, "contains itself")


def test_flattened_sizes_match_pyulog_on_a_nested_format(tmp_path):
    """A nested array of a two-field format and trailing padding: 12 entries, 28 bytes, 26 logged (the
    trailing padding is not), read back through the walk and pyulog as r[i].a / r[i].b columns."""
    fmts = {f.name: f for f in (parse_format(tmp_path, b"inner:float a;uint16_t b;", 0),
                                parse_format(tmp_path, b"outer:uint64_t timestamp;inner[3] r;uint8_t[2] _padding0;", 0))}
    flat = flatten(tmp_path, fmts)["outer"]
    assert (flat.entries, flat.size, flat.min_size, flat.timestamp_at) == (12, 28, 26, 0)
    out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
    out += message("B", bytes(16) + bytes(24))
    out += message("F", b"inner:float a;uint16_t b;")
    out += message("F", b"outer:uint64_t timestamp;inner[3] r;uint8_t[2] _padding0;")
    out += message("A", struct.pack("<BH", 0, 0) + b"outer")
    for k in range(5):
        payload = struct.pack("<Q", 1000 * (k + 1)) + b"".join(struct.pack("<fH", k + i / 10, 7 * i) for i in range(3))
        out += message("D", struct.pack("<H", 0) + payload)
    p = tmp_path / "nested.ulg"
    p.write_bytes(bytes(out))
    cols = read_log(p, {"outer"}).messages["outer"].columns
    assert cols is not None
    np.testing.assert_allclose(cols["r[2].a"], np.arange(5) + 0.2, rtol=1e-6)
    np.testing.assert_array_equal(cols["r[1].b"], np.full(5, 7))
    np.testing.assert_array_equal(cols["timestamp"], 1000 * np.arange(1, 6))


@pytest.mark.parametrize("formats, must", [(["nots:float x;"], "'nots' (subscribed at byte"),
                                           (["ghost:uint64_t timestamp;phantom p;"], "type 'phantom'")])
def test_a_logged_format_without_timestamp_or_with_an_undefined_type_is_refused(flight, tmp_path, cfg, formats, must):
    log = tmp_path / "fmt.ulg"
    log.write_bytes(ulog_bytes(flight[0], formats=formats, logged=[formats[0].split(":")[0]]))
    both_refuse(log, cfg, must)


# --------------------------------------------------------------------------- 7-9, 12: header, times, metadata


def test_an_unknown_version_byte_is_refused(flight, tmp_path, cfg):
    log = tmp_path / "v99.ulg"
    log.write_bytes(ulog_bytes(flight[0], version=99))
    both_refuse(log, cfg, "version byte (byte 7) is 99", "versions known are 0, 1")
    v0 = tmp_path / "v0.ulg"
    v0.write_bytes(ulog_bytes(flight[0], version=0))
    assert read_log(v0, {"vehicle_attitude"}).messages["vehicle_attitude"].count == flight[4]["vehicle_attitude"]


def test_all_zero_timestamps_say_the_timestamps_are_wrong(flight, tmp_path, cfg):
    topics = {k: dict(v) for k, v in flight[0].items()}
    n = len(topics["vehicle_attitude"]["timestamp"])
    topics["vehicle_attitude"]["timestamp"] = np.zeros(n, np.uint64)
    log = tmp_path / "zero_ts.ulg"
    log.write_bytes(ulog_bytes(topics))
    both_refuse(log, cfg, "topic 'vehicle_attitude'", f"all {n} timestamps are 0")
    res, out = ingest(log, cfg, "--recover")  # the topic is left out with the reason; nothing to ingest then
    assert res.exit_code == 2 and f"all {n} timestamps are 0" in res.output and not out.exists()


def test_huge_info_messages_are_cut_in_the_dataset(flight, tmp_path, cfg):
    log = tmp_path / "info.ulg"
    log.write_bytes(ulog_bytes(flight[0], info={f"k{i}": "x" * 60000 for i in range(300)}))
    assert log.stat().st_size > 18_000_000
    res, out = ingest(log, cfg)
    assert res.exit_code == 0, res.output
    text = out.with_suffix(".json").read_text()
    assert len(text) < 100_000
    meta = json.loads(text)["sources"][0]["metadata"]
    assert meta["ulog.k0"] == "x" * MAX_METADATA_VALUE + "… (60000 characters)"
    kept = sum(k.startswith("ulog.k") for k in meta)
    assert 0 < kept < 300
    assert meta["metadata.omitted"].startswith(f"{300 - kept} entries left out")


def test_bounded_metadata_counts_what_it_cuts():
    md = {"short": "v", "long": "y" * 1000, "k" * 300: "dropped key"} | {f"m{i}": "z" for i in range(300)}
    out = bounded_metadata(md)
    assert out["short"] == "v" and out["long"] == "y" * MAX_METADATA_VALUE + "… (1000 characters)"
    assert "k" * 300 not in out and len(out) == MAX_METADATA_ENTRIES + 1
    dropped = 1 + (302 - MAX_METADATA_ENTRIES)  # the long key, and the entries past the bound
    cut = (1000 - MAX_METADATA_VALUE) + 300 + len("dropped key") + (dropped - 1) * (len("m299") + 1)
    assert out["metadata.omitted"] == f"{dropped} entries left out, {cut} characters not kept"
    assert bounded_metadata({"a": "b"}) == {"a": "b"}


def test_log_time_log_is_refused_for_a_ulog(tmp_path):
    ulog = RawLog(tmp_path / "f.ulg", "PX4 ULog", {}, {})
    with pytest.raises(LogError, match=r"f\.ulg: log\.time: log does not apply to a PX4 ULog"):
        refuse_time_mode(ulog, "log")
    refuse_time_mode(ulog, "header")
    refuse_time_mode(RawLog(tmp_path / "f.mcap", "MCAP (cdr)", {}, {}), "log")


# --------------------------------------------------------------------------- 10: garbage


def test_garbage_in_the_data_is_refused_and_salvaged_with_the_loss_per_topic(flight, tmp_path, cfg):
    start = len(flight[1]) // 2
    junk = np.random.default_rng(3).integers(0, 256, 2000, dtype=np.uint8).tobytes()
    log = damaged(flight, tmp_path, "junk.ulg", lambda d: d.__setitem__(slice(start, start + 2000), junk))
    both_refuse(log, cfg, "damaged ULog at byte", "topic '")
    raw = read_log(log, set(NAMES), recover=True)
    lost = lost_per_topic(raw.warnings[-1])
    for t in NAMES:  # what the warning states is what is missing
        assert lost[t][0] == flight[4][t] - raw.messages[t].count, (t, raw.warnings[-1])
    period = {"vehicle_attitude": 1 / 120, "vehicle_local_position": 1 / 120, "vehicle_attitude_setpoint": 0.05}
    for t, (k, secs) in lost.items():
        assert secs == pytest.approx(k * period[t], abs=1e-3)
    res, out = ingest(log, cfg, "--recover")
    assert res.exit_code == 0 and "lost per topic" in res.output and out.exists()


# --------------------------------------------------------------------------- the walk against pyulog


def test_a_count_pyulog_disagrees_with_is_an_error(flight, tmp_path, monkeypatch):
    """Defence in depth: should pyulog ever decode fewer rows than the walk framed, the read fails naming
    the topic and both counts (a warning in recovery mode)."""
    from pyulog import ULog

    log = tmp_path / "f.ulg"
    log.write_bytes(flight[1])
    init = ULog.Data.__init__

    def short(self, sub):
        init(self, sub)
        self.data = {k: v[:-1] for k, v in self.data.items()}

    monkeypatch.setattr(ULog.Data, "__init__", short)
    n = flight[4]["vehicle_attitude"]
    with pytest.raises(LogError, match=f"topic 'vehicle_attitude': pyulog decoded {n - 1} messages but the file "
                                       f"holds {n}"):
        read_log(log, {"vehicle_attitude"})
    raw = read_log(log, {"vehicle_attitude"}, recover=True)
    assert raw.messages["vehicle_attitude"].count == n - 1 and "pyulog decoded" in raw.warnings[0]


def test_appended_data_is_left_out_with_a_warning(flight, tmp_path):
    """Flag bits with data appended (what PX4 appends after a crash starts its own subscriptions): the data
    before the first appended offset is read and the warning states the bytes left out; a message that
    crosses that offset is damage named by its byte."""
    data, frame, ids = flight[1], flight[2], flight[3]
    assert frame[0][2] == "B" and frame[0][0] == 16
    d_offs = [o for o, s, k in frame if k == "D"]
    split = d_offs[len(d_offs) // 2]
    before = {t: sum(1 for o in d_offs if o < split and ids[struct.unpack_from("<H", data, o + 3)[0]] == t)
              for t in NAMES}
    for at, ok in ((split, True), (split + 7, False)):
        x = bytearray(data)
        x[19 + 8] = 1  # incompat flag 0, bit 0: data appended
        x[19 + 16: 19 + 24] = struct.pack("<Q", at)
        p = tmp_path / "appended.ulg"
        p.write_bytes(bytes(x))
        if ok:
            raw = read_log(p, set(NAMES))
            assert {t: raw.messages[t].count for t in NAMES} == before
            assert raw.warnings == [f"{p}: the {len(data) - split} bytes of data appended from byte {split} on "
                                    "(flag bits: data appended, e.g. after a crash) are not read"]
        else:
            with pytest.raises(LogError, match=f"at byte {split} .*runs past the end of the data segment"):
                read_log(p, set(NAMES))
