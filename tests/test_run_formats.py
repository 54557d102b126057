"""`tbmpc run` replays the validation flight it simulates, whatever the log format and time source.

One simulated identification flight is laid out as each config reads it (tbmpc_cli.sim.topics) and
written in each format the simulator writes; each case runs the whole pipeline (a short flight and
a 3 × 3 sweep grid, no C code, to stay fast). The PX4 layout is the hard case for replay: its
states carry ``timestamp`` (µs since the simulated boot, ≈ 10 s) while ``/tbmpc/reference`` and
``/tbmpc/nominal`` carry ROS time (≈ 1.7e9 s), so they meet only through the log's receive clock.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs.record import TimedArray
from tbmpc_cli.logs.writer import write_flight
from tbmpc_cli.sim.topics import BOOT_OFFSET_S, config_layout
from tbmpc_cli.stages.pipeline import STAGE_NAMES, run_pipeline, validation_format
from tbmpc_cli.stages.replay import load_replay
from tbmpc_cli.stages.simulate import fly, tube_policy

from paper import CONFIG

SECTIONS = ("disturbance", "tube", "state_constraints", "input_constraints")
IDENT_SECONDS = 90.0
VALIDATION = "{seed: 7, duration: 10.0}"
START = 1.7e9  # simulate.start_time: the ROS time of the first mocap frame

PX4_LOG = """log:
  frame: ned
  position: {topic: /fmu/out/vehicle_local_position, x: x, y: y, z: z}
  attitude: {topic: /fmu/out/vehicle_attitude, q: q}
  command: {topic: /fmu/out/vehicle_attitude_setpoint, x: -pitch_body, y: -roll_body, scale: 1.0}
"""

#: case -> (log section: "px4" or the shipped AR.Drone one, simulate --format, --storage, the validation
#: log run writes, the time source of the grid (its command topic), the waypoints' time source)
CASES = {
    "px4-mcap": ("px4", "mcap", "sqlite3", "validation.mcap", "px4 timestamp", "header"),
    "px4-rosbag2": ("px4", "rosbag2", "sqlite3", "validation.mcap", "px4 timestamp", "header"),
    "ros2-mcap": ("ardrone", "mcap", "sqlite3", "validation.mcap", "log", "header"),
    "ros1-bag": ("ardrone", "bag", "sqlite3", "validation.bag", "log", "header"),
}


def _config_text(kind: str, logs: str) -> str:
    lines = Path(CONFIG).read_text().replace("[0.90, 0.99, 10]", "[0.90, 0.98, 3]").splitlines()
    if kind == "px4":
        start = lines.index("log:")
        end = next(i for i in range(start + 1, len(lines)) if lines[i][:1].isalpha())
        lines = lines[:start] + PX4_LOG.strip("\n").splitlines() + [""] + lines[end:]
    return ("\n".join(lines) + f"\nrun:\n  logs: ['{logs}']\n  jobs: 1\n  c_code: false\n"
            f"  validation: {VALIDATION}\n")


@pytest.fixture(scope="module")
def record():
    """The identification flight, flown once: the log section only lays it out."""
    return fly(load_config(CONFIG), "identification", 1, IDENT_SECONDS)


def _write(rec, cfg, path: Path, fmt: str, storage: str) -> Path:
    layout = config_layout(rec, cfg.log, ros_version=1 if fmt in ("bag", "mcap-ros1") else 2)
    write_flight(layout.record, path, fmt=fmt, storage=storage, extra=layout.extra, skip=layout.skip)  # type: ignore[arg-type]
    return path


@pytest.fixture(scope="module")
def runs(record, tmp_path_factory):
    """Each case's whole pipeline, run lazily once per module."""
    done: dict[str, dict] = {}

    def get(case: str) -> dict:
        if case not in done:
            kind, fmt, storage, _, _, _ = CASES[case]
            tmp = tmp_path_factory.mktemp(case)
            ident = tmp / ("ident" if fmt == "rosbag2" else f"ident.{'bag' if fmt == 'bag' else 'mcap'}")
            cfg_path = tmp / "cfg.yaml"
            cfg_path.write_text(_config_text(kind, str(ident)))
            cfg = load_config(cfg_path)
            _write(record, cfg, ident, fmt, storage)
            lines: list[str] = []
            result = run_pipeline(cfg, tmp / "build", say=lines.append, warn=lambda _m: None)
            done[case] = {"tmp": tmp, "cfg": cfg, "cfg_path": cfg_path, "build": tmp / "build", "result": result,
                          "lines": lines}
        return done[case]

    return get


@pytest.mark.parametrize("case", list(CASES))
def test_run_writes_the_controller_and_a_report_for_every_format(runs, case):
    _, fmt, _, validation, grid_source, ref_source = CASES[case]
    r = runs(case)
    b = r["build"]
    assert {s.name: s.status for s in r["result"].stages} == {n: "ran" for n in STAGE_NAMES}
    for f in ("controller.json", "report.md", "report.html", "replay.json", validation):
        assert (b / f).exists(), f
    # the validation flight is written in the identification log's format (a ROS 2 bag and PX4 as MCAP)
    head = (b / validation).read_bytes()[:16]
    assert head.startswith(b"#ROSBAG V2.0") if fmt == "bag" else head.startswith(b"\x89MCAP0\r\n")
    rep = load_replay(b / "replay.json")
    for name in SECTIONS:
        sec = rep.sections[name]
        assert sec.total >= 300 and sec.inside == sec.total, (name, sec.total, sec.inside)
    assert rep.nominal_source == "logged" and rep.rebuild_max_diff is not None and rep.rebuild_max_diff <= 1e-9
    al = rep.alignment
    assert al is not None and al["grid"]["time_source"] == grid_source
    ref, nom = al["topics"]["/tbmpc/reference"], al["topics"]["/tbmpc/nominal"]
    assert ref["time_source"] == ref_source and nom["time_source"] == "log"
    # every nominal state of the flight lands on a grid step: 10 s at τ = 0.05 s after the 1 s hover
    assert nom["on_grid"] == int(rep.traces["x"].controlled.sum()) >= 170
    if grid_source == "px4 timestamp":  # the boot clock: ROS time minus (start − boot offset)
        for topic in (ref, nom):
            assert topic["shift_s"] == pytest.approx(-(START - BOOT_OFFSET_S), abs=1e-6)
        assert al["grid"]["range_s"][0] == pytest.approx(BOOT_OFFSET_S, abs=2.0)
    else:  # one clock already: nothing moves
        assert ref["shift_s"] == 0.0 and nom["shift_s"] == 0.0


def test_the_ros1_bag_replays_as_the_ros2_mcap(runs):
    """The same flight in ROS 1 and ROS 2 serialisation (float64 everywhere): the same dataset, design and
    validation flight, so the replay's numbers agree exactly."""
    a, b = load_replay(runs("ros2-mcap")["build"] / "replay.json"), load_replay(runs("ros1-bag")["build"] / "replay.json")
    assert {k: s.to_dict() for k, s in a.sections.items()} == {k: s.to_dict() for k, s in b.sections.items()}
    for axis in ("x", "y"):
        np.testing.assert_array_equal(a.traces[axis].controlled, b.traces[axis].controlled)
        np.testing.assert_allclose(a.traces[axis].X, b.traces[axis].X, atol=1e-9, rtol=0)


def _px4_validation(r: dict, path: Path, shift_stamps: float = 0.0, shift_all: float = 0.0) -> Path:
    """The px4 case's validation flight again, written with the waypoints' header stamps moved by
    ``shift_stamps`` and both topics' stamps and receive times by ``shift_all``."""
    cfg = r["cfg"]
    v = cfg.run.validation
    rec = fly(cfg, "validation", v.seed, v.duration, policy=tube_policy(r["build"] / "controller.json"))
    ref, nom = rec.reference, rec.nominal
    assert ref is not None and nom is not None
    rec = dataclasses.replace(
        rec, reference=TimedArray(ref.stamp + shift_stamps + shift_all, ref.log_time + shift_all, ref.data),
        nominal=TimedArray(nom.stamp + shift_all, nom.log_time + shift_all, nom.data))
    return _write(rec, cfg, path, "mcap", "sqlite3")


def _replay(r: dict, log: Path, out: Path, *extra: str):
    return CliRunner().invoke(app, ["replay", str(log), "--controller", str(r["build"] / "controller.json"),
                                    "--config", str(r["cfg_path"]), "--out", str(out), *extra])


def test_tbmpc_replay_on_a_px4_validation_flight(runs, tmp_path):
    r = runs("px4-mcap")
    res = _replay(r, r["build"] / "validation.mcap", tmp_path / "replay.json", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["ok"] and doc["alignment"]["grid"]["topic"] == "/fmu/out/vehicle_attitude_setpoint"
    assert {k: doc[k]["inside"] for k in SECTIONS} == {k: doc[k]["total"] for k in SECTIONS}
    assert json.loads((tmp_path / "replay.json").read_text())["alignment"] == doc["alignment"]
    # waypoints stamped on a third clock (a node's time from 0) meet the boot clock through the receive clock
    log = _px4_validation(r, tmp_path / "other-clock.mcap", shift_stamps=-START)
    res = _replay(r, log, tmp_path / "other.json", "--json")
    assert res.exit_code == 0, res.output
    other = json.loads(res.stdout)
    ref = other["alignment"]["topics"]["/tbmpc/reference"]
    assert ref["receive_minus_time_s"] == pytest.approx(START, abs=1e-6)
    assert ref["shift_s"] == pytest.approx(BOOT_OFFSET_S, abs=1e-6)  # 0-based stamps onto the 10 s boot clock
    assert {k: other[k] for k in SECTIONS} == {k: doc[k] for k in SECTIONS}


def test_waypoints_outside_the_flight_are_one_line_naming_topics_clocks_and_the_fix(runs, tmp_path):
    r = runs("px4-mcap")
    log = _px4_validation(r, tmp_path / "elsewhere.mcap", shift_all=1000.0)
    res = _replay(r, log, tmp_path / "r.json")
    assert res.exit_code == 2, res.output
    err = [line for line in res.stderr.splitlines() if not line.startswith("warning:")]
    assert len(err) == 1 and "Traceback" not in res.output, err
    line = err[0]
    for part in ("'/tbmpc/reference'", "'/tbmpc/nominal'", "header times", "log times", "px4 timestamp",
                 "'/fmu/out/vehicle_attitude_setpoint'", "received 1700001001.", "no clock setting"):
        assert part in line, (part, line)
    assert not (tmp_path / "r.json").exists()


def test_the_validation_format_follows_the_first_identification_log(tmp_path, record):
    cfg = load_config(CONFIG)
    short = dataclasses.replace(record, pose=TimedArray(record.pose.stamp[:50], record.pose.log_time[:50],
                                                        record.pose.data[:50]))
    cases = {"a.bag": ("bag", ("bag", ".bag")), "a.mcap": ("mcap", ("mcap", ".mcap")),
             "r1.mcap": ("mcap-ros1", ("mcap-ros1", ".mcap")), "bag2": ("rosbag2", ("mcap", ".mcap"))}
    for name, (fmt, want) in cases.items():
        p = _write(short, cfg, tmp_path / name, fmt, "sqlite3")
        assert validation_format([p, tmp_path / "a.bag"]) == want, name
    assert validation_format([]) == ("mcap", ".mcap")
