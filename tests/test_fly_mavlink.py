"""``tbmpc fly --plant mavlink:URL`` without hardware: the bridge against the autopilot emulator
(tbmpc_cli.plants.autopilot) on loopback, in front of the built-in simulator.

* over a perfect link (lock-step) the flight is the direct one of the same simulator, to MAVLink's
  float32 resolution;
* the safety paths (the peer stops, lags, sends garbage, a NaN, a state outside X) stop the tilt
  command within 0.5 s, at a state rate of 20 Hz and of 50 Hz (τ = 0.05 s);
* nothing arms or switches mode unless asked; the offboard switch comes after the set-point stream;
  heartbeats at ≥ 2 Hz; Ctrl-C sends the hover set-point and exits 130.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink", reason="pymavlink is not installed (pip install pymavlink)")

from tbmpc_cli.controller.policy import TubePolicy  # noqa: E402
from tbmpc_cli.core.config import load_config  # noqa: E402
from tbmpc_cli.plants.autopilot import PX4_OFFBOARD, PX4_POSCTL, Faults, SimAutopilot  # noqa: E402
from tbmpc_cli.plants.errors import PlantError  # noqa: E402
from tbmpc_cli.plants.loop import fly_loop  # noqa: E402
from tbmpc_cli.plants.mavlink import MavlinkBridge, MavlinkSettings  # noqa: E402
from tbmpc_cli.plants.sim import SimPlant  # noqa: E402
from tbmpc_cli.sim.scenario import build_scenario  # noqa: E402
from tbmpc_cli.stages.export import load_controller  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "pipelines" / "ardrone2.yaml"
CFG = load_config(CONFIG)
G = CFG.simulate.euler_angle_max


@pytest.fixture(scope="module")
def art():
    demo = ROOT / "build" / "demo" / "controller.json"
    if not demo.is_file():
        pytest.skip("build/demo/controller.json is missing: run make demo")
    return load_controller(demo)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scenario(duration: float):
    steps = int(round(duration / CFG.tau))
    return build_scenario(CFG.simulate, "validation", np.random.default_rng(0), steps, CFG.tau, duration), steps


def plant(duration: float, seed: int = 7) -> SimPlant:
    scn, _ = scenario(duration)
    return SimPlant(CFG.simulate, CFG.tau, 0.0, seed, duration + 5.0, start=tuple(scn.waypoints[0]))


def test_a_perfect_link_in_lockstep_flies_the_direct_flight(art) -> None:
    scn, steps = scenario(8.0)
    direct = fly_loop(plant(8.0), TubePolicy(art), scn, steps, art.X)
    port = free_port()
    peer = SimAutopilot(plant(8.0), f"udpout:127.0.0.1:{port}", tilt_per_unit=G, lockstep=True).start()
    # in lock-step the age limit bounds the peer's compute time per step, not the data's age: generous on a busy machine
    bridge = MavlinkBridge(MavlinkSettings(url=f"udpin:127.0.0.1:{port}", tau=CFG.tau, tilt_per_unit=G, lockstep=True,
                                           max_age=2.0))
    try:
        over = fly_loop(bridge, TubePolicy(art), scn, steps, art.X, max_age=2.0)
    finally:
        bridge.close()
        peer.stop()
    assert peer.error is None and over.stop is None and direct.stop is None
    assert len(over.t) == len(direct.t) == 160
    # MAVLink's fields are float32 (relative resolution 6e-8): the states and inputs agree to that, not bit for bit
    assert np.abs(over.states - direct.states).max() < 1e-6
    assert np.abs(over.cmd - direct.cmd).max() < 1e-6
    assert np.abs(over.nominal[20:] - direct.nominal[20:]).max() < 1e-6
    assert np.abs(direct.cmd[20:]).max() > 0.05  # a flight that moves, not a hover
    # what the autopilot got: level at hover, the tilt set-points G·u otherwise, a thrust in (0, 1)
    tilts = np.array([r[1] for r in peer.received])
    assert len(tilts) >= 160 and np.abs(tilts[:20]).max() == 0.0
    assert np.abs(tilts[20:160] / G - direct.cmd[20:160]).max() < 1e-6
    assert all(0.0 < r[2] < 1.0 for r in peer.received)


#: the link faults at both state rates; the state checks (NaN, outside X) do not depend on the rate: 50 Hz
FAULTS = [(rate, f, r) for rate in (20.0, 50.0) for f, r in (("silent", "stale"), ("lag", "stale"), ("garbage", "link"))] \
    + [(50.0, "nan", "nan"), (50.0, "jump", "outside_X")]


@pytest.mark.parametrize("rate, fault, reason", FAULTS)
def test_the_safety_paths_stop_the_tilt_within_half_a_second(art, rate: float, fault: str, reason: str) -> None:
    scn, steps = scenario(6.0)
    port = free_port()
    peer = SimAutopilot(plant(6.0), f"udpout:127.0.0.1:{port}", tilt_per_unit=G, state_rate=rate,
                        faults=Faults(**{f"{fault}_at": 2.5})).start()
    bridge = MavlinkBridge(MavlinkSettings(url=f"udpin:127.0.0.1:{port}", tau=CFG.tau, tilt_per_unit=G, max_age=0.2))
    try:
        res = fly_loop(bridge, TubePolicy(art), scn, steps, art.X, max_age=0.2)
        stopped = time.monotonic()
        time.sleep(0.1)  # the hover set-point reaches the emulator
    finally:
        bridge.close()
        peer.stop()
    assert peer.error is None and peer.fault_time is not None
    assert res.stop is not None and res.stop.reason == reason, res.stop
    assert stopped - peer.fault_time < 0.5
    assert 0 < len(res.t) < steps
    last = peer.received[-1][1]
    assert np.array_equal(last, [0.0, 0.0])  # the last set-point is the hover (level)
    assert np.abs(np.array([r[1] for r in peer.received])).max() > 0  # it had been commanding tilts


def test_nothing_arms_or_switches_mode_unless_asked(art) -> None:
    port = free_port()
    peer = SimAutopilot(plant(4.0), f"udpout:127.0.0.1:{port}", tilt_per_unit=G, state_rate=50.0).start()
    bridge = MavlinkBridge(MavlinkSettings(url=f"udpin:127.0.0.1:{port}", tau=CFG.tau, tilt_per_unit=G))
    try:
        time.sleep(1.2)
        assert peer.mode == PX4_POSCTL and not peer.armed and peer.received == []
        beats = np.array(peer.heartbeats)
        assert len(beats) >= 4 and np.diff(beats).max() < 0.5  # ≥ 2 Hz
    finally:
        bridge.close()
        peer.stop()


def test_offboard_comes_after_the_set_point_stream_and_arming_when_asked(art) -> None:
    port = free_port()
    peer = SimAutopilot(plant(6.0), f"udpout:127.0.0.1:{port}", tilt_per_unit=G, state_rate=50.0).start()
    bridge = MavlinkBridge(MavlinkSettings(url=f"udpin:127.0.0.1:{port}", tau=CFG.tau, tilt_per_unit=G,
                                           arm=True, offboard=True, prestream=1.0))
    try:
        assert peer.armed and peer.mode == PX4_OFFBOARD and bridge.mode == PX4_OFFBOARD
        (t_switch, mode, before), = peer.mode_changes
        assert before >= 15  # 1 s of hover set-points at 1/τ = 20 Hz came first (PX4: > 2 Hz)
        assert all(np.array_equal(r[1], [0.0, 0.0]) for r in peer.received[:before])
    finally:
        bridge.close()
        peer.stop()


def test_the_emulator_refuses_offboard_without_a_stream_and_the_bridge_says_so(art) -> None:
    port = free_port()
    peer = SimAutopilot(plant(4.0), f"udpout:127.0.0.1:{port}", tilt_per_unit=G, state_rate=50.0).start()
    bridge = MavlinkBridge(MavlinkSettings(url=f"udpin:127.0.0.1:{port}", tau=CFG.tau, tilt_per_unit=G))
    try:
        with pytest.raises(PlantError, match="refused the mode switch"):
            bridge._command(176, 1.0, 6.0, "mode switch")  # no set-points were streamed
        assert peer.mode == PX4_POSCTL
    finally:
        bridge.close()
        peer.stop()


def test_no_autopilot_is_one_clear_error() -> None:
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(PlantError, match=r"no autopilot heartbeat within 0\.5 s"):
        MavlinkBridge(MavlinkSettings(url=f"udpin:127.0.0.1:{port}", tau=0.05, connect_timeout=0.5))
    assert time.monotonic() - t0 < 2.0


def test_ctrl_c_sends_the_hover_and_exits_130(art, tmp_path: Path) -> None:
    port = free_port()
    peer = SimAutopilot(plant(60.0), f"udpout:127.0.0.1:{port}", tilt_per_unit=G, state_rate=50.0).start()
    log = tmp_path / "m.mcap"
    code = "import sys, tbmpc_cli.cli, tbmpc_cli.cli.fly; from tbmpc_cli.cli import main; sys.argv[0] = 'tbmpc'; main()"
    p = subprocess.Popen([sys.executable, "-c", code, "fly", "--controller", str(ROOT / "build/demo/controller.json"),
                          "--config", str(CONFIG), "--plant", f"mavlink:udpin:127.0.0.1:{port}", "--duration", "60",
                          "--out", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(peer.received) < 60:  # 1 s of hover, then ~2 s of tilts
            time.sleep(0.05)
        assert np.abs(np.array([r[1] for r in peer.received])).max() > 0
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
        peer.stop()
    assert p.returncode == 130, stderr
    assert np.array_equal(peer.received[-1][1], [0.0, 0.0])
    assert "interrupted: the hover set-point was sent" in stderr and log.is_file()
