"""``tbmpc ingest`` success paths: files written, --json summary, dataset.json contents, re-load."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from logs_synth import synth_record
from tbmpc_cli.core.artifacts import sha256_file
from tbmpc_cli.cli import app
from tbmpc_cli.stages.ingest import load_dataset
from tbmpc_cli.logs.writer import write_flight


def test_ingest_two_logs_json(tmp_path, cfg_file):
    cfg = cfg_file
    a, b = tmp_path / "a.mcap", tmp_path / "b_bag"
    write_flight(synth_record(duration=6.0, seed=1), a)
    write_flight(synth_record(duration=4.0, seed=2, yaw=-0.7), b, "rosbag2", "mcap")
    out = tmp_path / "build" / "dataset.npz"
    res = CliRunner().invoke(app, ["ingest", str(a), str(b), "--config", str(cfg), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout[res.stdout.index("{"):])
    assert summary["segments"] == 2 and summary["dataset"] == str(out)
    ds = load_dataset(out)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["schema"] == "tbmpc.dataset/1" and meta["n_samples"] == len(ds.t) == summary["samples"]
    assert [s["sha256"] for s in meta["sources"]] == [sha256_file(a), sha256_file(b)]
    assert meta["sources"][1]["format"].startswith("ROS 2 bag, mcap storage")
    assert abs(meta["sources"][1]["yaw"] + 0.7) < 1e-9
    assert [seg["samples"] for seg in meta["segments"]] == [int((ds.segment == s).sum()) for s in (0, 1)]
    assert meta["counts"]["valid"] == int(ds.valid.sum())
    assert {i["path"] for i in meta["inputs"]} >= {str(a), str(b), str(cfg)}
    assert ds.extra["flags"].shape == ds.t.shape and np.array_equal(ds.valid, ds.extra["flags"] == 0)
    assert set(meta["sources"][0]["topics"]) == {"pose", "command"}
    assert meta["velocity"]["half_width_s"] == 0.06
