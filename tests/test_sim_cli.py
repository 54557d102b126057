"""`tbmpc simulate`: writes real logs in every format, deterministically, and fails cleanly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.ingest import ingest_logs
from tbmpc_cli.logs.reader import read_log

CFG = "pipelines/ardrone2.yaml"
runner = CliRunner()


def simulate(*args: str):
    return runner.invoke(app, ["simulate", "--config", CFG, *args])


def test_simulate_writes_an_mcap_with_a_json_summary_and_is_byte_deterministic(tmp_path: Path):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    res = simulate("--seed", "4", "--duration", "6", "--out", str(a), "--json")
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["log"] == str(a) and s["format"] == "mcap" and s["seed"] == 4
    assert s["command_messages"] == 121 and s["hover_commands"] == 20
    assert s["inside_flight_zone"] is True and 0 < s["max_speed"] < 1
    assert simulate("--seed", "4", "--duration", "6", "--out", str(b)).exit_code == 0
    assert a.read_bytes() == b.read_bytes()
    assert simulate("--seed", "5", "--duration", "6", "--out", str(c)).exit_code == 0
    assert a.read_bytes() != c.read_bytes()
    log = read_log(a, {"/vrpn_client_node/ardrone/pose", "/cmd_vel", "/sim/truth", "/tbmpc/reference"})
    assert len(log.messages["/vrpn_client_node/ardrone/pose"].data) == s["pose_messages"]
    assert log.metadata["tbmpc.seed"] == "4"


@pytest.mark.parametrize("fmt,storage", [("bag", "sqlite3"), ("rosbag2", "sqlite3"), ("rosbag2", "mcap")])
def test_simulate_writes_ros_bags_that_ingest_back(tmp_path: Path, fmt: str, storage: str):
    out = tmp_path / ("flight.bag" if fmt == "bag" else "flight")
    res = simulate("--seed", "2", "--duration", "5", "--yaw", "0.7", "--out", str(out), "--format", fmt,
                   "--storage", storage)
    assert res.exit_code == 0, res.output
    assert out.is_file() if fmt == "bag" else (out / "metadata.yaml").is_file()
    ds = ingest_logs([out], load_config(CFG))
    assert ds.meta["counts"]["flagged"]["auto_hover"] > 0  # the first second hovers
    assert ds.valid.sum() > 50
    # the simulator's heading frame comes back although the pose is rotated by 0.7 rad
    x = ds.X["x"][ds.valid, 0]
    assert -0.2 < x.min() and x.max() < 0.5


def test_validation_without_a_controller_exits_2_with_one_line(tmp_path: Path):
    out = tmp_path / "v.mcap"
    res = simulate("--scenario", "validation", "--out", str(out))
    assert res.exit_code == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "--controller" in lines[0] and "Traceback" not in res.output
    assert not out.exists()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--scenario", "loops"], "--scenario"),
        (["--format", "csv"], "--format"),
        (["--storage", "leveldb", "--format", "rosbag2"], "--storage"),
        (["--duration", "-3"], "duration"),
        (["--duration", "nan"], "duration"),
        (["--yaw", "inf"], "yaw"),
    ],
)
def test_bad_options_exit_2_and_write_nothing(tmp_path: Path, args, needle):
    out = tmp_path / "x.mcap"
    res = simulate("--out", str(out), *args)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and "Traceback" not in res.output
    assert not out.exists()


def test_bad_simulate_config_key_exits_2_naming_it(tmp_path: Path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(Path(CFG).read_text() + "\nsimulate:\n  mocap_rate: 100.0\n  mocap_drop: 0.9\n")
    out = tmp_path / "x.mcap"
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--out", str(out)])
    assert res.exit_code == 2 and "simulate.mocap_drop" in res.stderr and not out.exists()
    cfg.write_text(Path(CFG).read_text() + "\nsimulate:\n  mocap_rate: 100.0\n")  # 1200/100 = 12 steps: fine
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--out", str(out), "--duration", "3"])
    assert res.exit_code == 0, res.output
    cfg.write_text(Path(CFG).read_text() + "\nsimulate:\n  mocap_rate: 110.0\n")
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--out", str(out), "--duration", "3"])
    assert res.exit_code == 2 and "simulate.rate" in res.stderr


def test_an_existing_log_is_not_clobbered_by_a_failed_run(tmp_path: Path):
    out = tmp_path / "keep.mcap"
    out.write_bytes(b"precious")
    res = simulate("--out", str(out), "--scenario", "validation")
    assert res.exit_code == 2 and out.read_bytes() == b"precious"
    np.testing.assert_equal(out.stat().st_size, 8)
