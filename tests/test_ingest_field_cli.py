"""``tbmpc ingest`` on field logs through the real CLI: PX4 ULog, non-regular inputs, nothing usable,
a truncated single-chunk MCAP with --recover, --estimate-delay."""

from __future__ import annotations

import hashlib
import json
import os
import threading
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from logs_field import Motion, px4_log_yaml, px4_topics, record
from logs_helpers import one_error
from logs_synth import synth_record
from tbmpc_cli.core.artifacts import sha256_file
from tbmpc_cli.cli import app
from tbmpc_cli.logs.writer import write_flight
from ulog_writer import write_ulog


def run(*args: str):
    return CliRunner().invoke(app, ["ingest", *map(str, args)])


fails = one_error


def test_ulog_ingest_and_truncated_ulog(tmp_path):
    rec, vel = record(Motion(yaw0=0.3), 10.0, seed=1)
    log = write_ulog(tmp_path / "flight.ulg", px4_topics(rec, vel))
    cfg = tmp_path / "px4.yaml"
    cfg.write_text(px4_log_yaml("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint"))
    out = tmp_path / "ds.npz"
    res = run(log, "--config", cfg, "--out", out, "--json")
    assert res.exit_code == 0, res.output
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["sources"][0]["format"] == "PX4 ULog" and meta["counts"]["valid"] > 180
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(log.read_bytes()[:-5])
    fails(run(cut, "--config", cfg, "--out", tmp_path / "c.npz"), str(cut), "truncated ULog", "--recover")
    assert not (tmp_path / "c.npz").exists()
    res = run(cut, "--config", cfg, "--out", tmp_path / "c.npz", "--recover")
    assert res.exit_code == 0 and "truncated ULog" in res.output


def test_fifo_and_device_refused_before_reading(tmp_path, cfg_file):
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    fails(run(fifo, "--config", cfg_file, "--out", tmp_path / "a.npz"), str(fifo), "FIFO")
    if Path("/dev/zero").exists():
        fails(run("/dev/zero", "--config", cfg_file, "--out", tmp_path / "b.npz"), "/dev/zero", "character device")
    assert not list(tmp_path.glob("*.npz"))


def test_hashing_matches_sha256_file_and_stops(tmp_path):
    write_flight(synth_record(duration=3.0), tmp_path / "bag", "rosbag2", "mcap")
    f = tmp_path / "x.bin"
    f.write_bytes(np.random.default_rng(0).bytes(3 << 20))
    go = threading.Event()
    assert sha256_file(f, go) == hashlib.sha256(f.read_bytes()).hexdigest()  # an independent digest
    assert sha256_file(tmp_path / "bag", go) == sha256_file(tmp_path / "bag")
    go.set()
    assert sha256_file(f, go) == "" and sha256_file(tmp_path / "bag", go) == ""


def test_nothing_usable_is_refused(tmp_path, cfg_file):
    log = tmp_path / "f.mcap"
    write_flight(synth_record(duration=8.0, seed=2, pose_rate=15.0), log)
    out = tmp_path / "ds.npz"
    fails(run(log, "--config", cfg_file, "--out", out), str(log), "no usable pair", "'sparse_pose'")
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_truncated_single_chunk_mcap_recovers(tmp_path, cfg_file):
    """A 60 s log in one zstd chunk cut at 60 %: --recover keeps >= 40 % of the full log's valid samples."""
    full = tmp_path / "full.mcap"
    write_flight(synth_record(duration=60.0, seed=3, noise=5e-4), full, chunk_size=1 << 30)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.6 * len(data))])
    fails(run(cut, "--config", cfg_file, "--out", tmp_path / "c.npz"), "truncated MCAP", "--recover")
    assert run(full, "--config", cfg_file, "--out", tmp_path / "f.npz").exit_code == 0
    res = run(cut, "--config", cfg_file, "--out", tmp_path / "c.npz", "--recover")
    assert res.exit_code == 0, res.output
    v_full = json.loads((tmp_path / "f.json").read_text())["counts"]["valid"]
    meta = json.loads((tmp_path / "c.json").read_text())
    assert meta["counts"]["valid"] >= 0.4 * v_full, (meta["counts"]["valid"], v_full)
    w = [x for x in meta["warnings"] if "of the chunk cut there" in x]
    assert len(w) == 1 and int(w[0].split(" and ")[1].split()[0]) > 0


def test_estimate_delay_printed_and_recorded(tmp_path, cfg_file):
    log = tmp_path / "f.mcap"
    write_flight(synth_record(duration=10.0, seed=4), log)
    out = tmp_path / "ds.npz"
    res = run(log, "--config", cfg_file, "--out", out, "--estimate-delay")
    assert res.exit_code == 0, res.output
    assert "input delay" in res.output and "log.command.delay" in res.output
    meta = json.loads(out.with_suffix(".json").read_text())
    d = meta["input_delay"]
    assert d["source"] == "estimated" and d["delay_s"] == d["estimate"]["delay_s"]
    assert 0.0 <= d["delay_s"] <= 0.3
