"""``tbmpc fly --plant sim``: the exported controller against the project's simulator stepped by τ,
the log it writes (replayed with the config), the safety checks of the loop and Ctrl-C
(docs/design.md §2, §3)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

import tbmpc_cli.cli  # noqa: F401  (the commands)
import tbmpc_cli.cli.fly  # noqa: F401  (registers tbmpc fly)
from tbmpc_cli.cli.app import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.plants.loop import Observation, fly_loop
from tbmpc_cli.sim.scenario import Scenario
from tbmpc_cli.stages.export import load_controller
from tbmpc_cli.stages.fly import PlantOptions, fly_controller

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "pipelines" / "ardrone2.yaml"


@pytest.fixture(scope="module")
def controller(tmp_path_factory) -> Path:
    demo = ROOT / "build" / "demo" / "controller.json"
    if demo.is_file():
        return demo
    pytest.skip("build/demo/controller.json is missing: run make demo")


def topics(log: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(log, "rb") as fh:
        for _, channel, _ in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_fly_sim_writes_a_log_that_replay_passes(controller: Path, tmp_path: Path) -> None:
    log = tmp_path / "fly.mcap"
    r = CliRunner().invoke(app, ["fly", "--controller", str(controller), "--config", str(CONFIG), "--plant", "sim",
                                 "--duration", "20", "--out", str(log), "--seed", "3"])
    assert r.exit_code == 0, r.output
    assert "refusals 0, fallbacks 0, clipped 0, worst tube excess 0" in r.output
    n = topics(log)
    # 20 s at τ = 0.05: 400 steps, the first second (simulate.hover_start) hovering
    assert n["/cmd_vel"] == 400 and n["/tbmpc/reference"] == 400
    assert n["/tbmpc/nominal"] == 380 and n["/tbmpc/status"] == 380
    assert n["/vrpn_client_node/ardrone/pose"] > 20 * 100  # mocap at 120 Hz, a few frames dropped
    rep = CliRunner().invoke(app, ["replay", str(log), "--controller", str(controller), "--config", str(CONFIG),
                                   "--out", str(tmp_path / "replay.json")])
    assert rep.exit_code == 0, rep.output
    doc = json.loads((tmp_path / "replay.json").read_text())
    for key in ("tube", "state_constraints", "input_constraints", "disturbance"):
        assert doc[key]["inside"] == doc[key]["total"] > 700, key  # ~2 grid samples per step and axis
    assert doc["nominal"]["source"] == "logged" and doc["alignment"]["waypoint_frames"] == ["control"]


def test_the_flight_tracks_the_validation_waypoints_and_reports_its_counts(controller: Path, tmp_path: Path) -> None:
    cfg = load_config(CONFIG)
    r = fly_controller(cfg, controller, "sim", tmp_path / "f.mcap", duration=14.0, options=PlantOptions(seed=1))
    s = r.summary
    assert (s["steps"], s["controlled_steps"], s["hover_steps"]) == (280, 260, 20)
    assert (s["refusals"], s["fallbacks"], s["clipped"]) == (0, 0, 0) and s["worst_tube_excess"] == 0.0
    f = r.flight
    # simulate.validation_waypoints, 6 s each after the 1 s hover: (0.4, 0.4), (0.7, 0.4) from 7 s, (0.7, 0.7)
    # from 13 s; the tracked waypoint is the scheduled one (all admissible)
    assert [tuple(f.reference[k]) for k in (100, 200, 279)] == [(0.4, 0.4), (0.7, 0.4), (0.7, 0.7)]
    assert np.abs(f.states[259, [0, 3]] - [0.7, 0.4]).max() < 0.06  # settled 6 s after the jump
    st = f.status[~np.isnan(f.status[:, 0])]
    assert st.shape == (260, 12) and np.all(st[:, [0, 6]] == 1.0) and np.all(st[:, [1, 7]] >= 0)


def test_a_waypoints_file_is_flown_and_bad_ones_are_refused(controller: Path, tmp_path: Path) -> None:
    wp = tmp_path / "wp.yaml"
    wp.write_text("waypoints: [[0.2, 0.3], [1.1, 0.3]]\nhold: 3\n")
    cfg = load_config(CONFIG)
    r = fly_controller(cfg, controller, "sim", tmp_path / "w.mcap", duration=6.0, waypoints=wp)
    assert r.summary["hover_steps"] == 0 and np.array_equal(r.flight.reference[-1], [1.1, 0.3])
    assert abs(r.flight.states[-1, 3] - 0.3) < 0.05
    for text, needle in (("waypoints: [[0.2, 3.0]]\nhold: 3\n", "outside the controller's admissible range"),
                         ("waypoints: [[0.2]]\n", "finite [x, y] pairs"),
                         ("hold: 3\n", "needs a key 'waypoints'"),
                         ("waypoints: [[0, 0]]\nhold: 0.0\n", "key 'hold'"),
                         ("waypoints: [[0, 0]]\nspeed: 1\n", "unknown key 'speed'")):
        wp.write_text(text)
        res = CliRunner().invoke(app, ["fly", "--controller", str(controller), "--config", str(CONFIG), "--plant", "sim",
                                       "--duration", "2", "--waypoints", str(wp), "--out", str(tmp_path / "bad.mcap")])
        assert res.exit_code == 2, res.output
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0], res.output
        assert not (tmp_path / "bad.mcap").exists()


def test_bad_plant_and_options_are_one_line_exit_2(controller: Path, tmp_path: Path) -> None:
    for extra, needle in ((["--plant", "gazebo"], "unknown plant 'gazebo'"),
                          (["--plant", "sim", "--arm"], "--arm, --offboard and --lockstep are for"),
                          (["--plant", "sim", "--max-age", "0"], "--max-age"),
                          (["--plant", "sim", "--format", "rosbag2"], "--format")):
        res = CliRunner().invoke(app, ["fly", "--controller", str(controller), "--config", str(CONFIG), "--duration", "2",
                                       "--out", str(tmp_path / "x.mcap"), *extra])
        assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1 and needle in res.output, res.output


class StubPlant:
    """A plant whose state goes bad at step ``bad_at``: records what the loop sends."""

    tau, control_yaw, clock_offset = 0.05, 0.0, 100.0

    def __init__(self, bad_at: int, bad: np.ndarray, age: float = 0.0) -> None:
        self.k, self.bad_at, self.bad, self.age = 0, bad_at, bad, age
        self.sent: list[tuple[str, np.ndarray]] = []

    def observe(self) -> Observation:
        x = self.bad if self.k >= self.bad_at else np.array([0.4, 0.0, 0.0])
        return Observation(t=self.k * self.tau, states={"x": x.copy(), "y": np.array([0.4, 0.0, 0.0])}, yaw=0.0,
                           age=self.age if self.k >= self.bad_at else 0.0)

    def send(self, u):
        self.sent.append(("tilt", np.asarray(u)))

    def hover(self):
        self.sent.append(("hover", np.zeros(2)))

    def advance(self):
        self.k += 1

    def poses(self):
        return []

    def close(self):
        pass


@pytest.mark.parametrize("bad, age, reason", [
    (np.array([np.nan, 0.0, 0.0]), 0.0, "nan"),
    (np.array([0.4, 0.0, 0.31]), 0.0, "outside_X"),  # |tilt| ≤ 0.3 in X
    (np.array([0.4, 0.0, 0.0]), 0.25, "stale"),
])
def test_the_loop_stops_the_tilt_command_on_a_bad_state(controller: Path, bad: np.ndarray, age: float, reason: str) -> None:
    from tbmpc_cli.controller.policy import TubePolicy

    art = load_controller(controller)
    plant = StubPlant(7, bad, age)
    scn = Scenario("t", np.array([[0.4, 0.4]]), 10.0, (), np.zeros((50, 2)))
    res = fly_loop(plant, TubePolicy(art), scn, 50, art.X, max_age=0.2)
    assert res.stop is not None and res.stop.reason == reason and abs(res.stop.t - 0.35) < 1e-12
    assert [kind for kind, _ in plant.sent] == ["tilt"] * 7 + ["hover"]  # no tilt after the bad state
    assert len(res.t) == 7


def test_a_stop_event_ends_the_flight_with_the_hover_and_the_log_so_far(controller: Path, tmp_path: Path) -> None:
    cfg = load_config(CONFIG)
    stop = threading.Event()
    seen: list[float] = []

    def progress(f: float) -> None:
        seen.append(f)
        if f >= 0.3:
            stop.set()

    r = fly_controller(cfg, controller, "sim", tmp_path / "s.mcap", duration=20.0, stop=stop, progress=progress)
    assert r.summary["stopped"]["reason"] == "interrupted"
    assert 0.3 * 400 <= r.summary["steps"] <= 0.3 * 400 + 5
    assert topics(tmp_path / "s.mcap")["/cmd_vel"] == r.summary["steps"]


@pytest.mark.slow
def test_ctrl_c_sends_the_hover_writes_the_log_and_exits_130(controller: Path, tmp_path: Path) -> None:
    log = tmp_path / "c.mcap"
    code = "import sys, tbmpc_cli.cli, tbmpc_cli.cli.fly; from tbmpc_cli.cli import main; sys.argv[0] = 'tbmpc'; main()"
    p = subprocess.Popen([sys.executable, "-c", code, "fly", "--controller", str(controller), "--config", str(CONFIG),
                          "--plant", "sim", "--duration", "600", "--out", str(log)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    time.sleep(9.0)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert "interrupted: the hover set-point was sent" in stderr
    assert "stopped: interrupted" in stdout
    assert log.is_file() and 20 < topics(log)["/cmd_vel"] < 60000
