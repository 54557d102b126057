"""``tbmpc fly --plant rotorpy`` and identification flights on RotorPy (tbmpc_cli.plants.rotorpy):
the vehicles, the winds, determinism per seed, and the whole pipeline on RotorPy (docs/design.md §1)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tbmpc_cli.plants.rotorpy import rotorpy_available

WHY = rotorpy_available()
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"RotorPy is not installed (pip install -e '.[rotorpy]'): {WHY}")

from tbmpc_cli.core.config import load_config  # noqa: E402
from tbmpc_cli.plants.errors import PlantError  # noqa: E402
from tbmpc_cli.plants.rotorpy import RotorpyPlant, RotorpySettings  # noqa: E402
from tbmpc_cli.stages.fly import PlantOptions, fly_controller, simulate_plant  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARDRONE, PX4 = ROOT / "pipelines" / "ardrone2.yaml", ROOT / "pipelines" / "px4.yaml"
DEMO = ROOT / "build" / "demo" / "controller.json"
WIND = PlantOptions(vehicle="hummingbird", wind="gusts", wind_args=(0.3, -0.2, 0.0, 0.2, 2.0))


@pytest.mark.parametrize("vehicle", ["hummingbird", "crazyflie", "px4_sih"])
def test_each_vehicle_holds_its_height_and_follows_a_tilt(vehicle: str) -> None:
    p = RotorpyPlant(RotorpySettings(vehicle=vehicle, tilt_per_unit=1.0, mocap_noise=0.0, mocap_angle_noise=0.0),
                     0.05, 0.0, 1, 3.0)
    for _ in range(20):  # 1 s at a 0.1 rad forward tilt set-point
        p.send(np.array([0.1, 0.0]))
        p.advance()
    T = p.truth()
    assert abs(p.state["x"][2] - 1.0) < 0.05  # the altitude loop by thrust
    assert abs(T[2] - 0.1) < 0.02 and abs(T[5]) < 1e-6  # the attitude loop reached the set-point, no roll
    assert 0.5 < T[1] < 1.1  # ≈ g tan(0.1) t less drag, along +x
    obs = p.observe()
    assert abs(obs.states["x"][2] - T[2]) < 1e-9 and abs(obs.yaw) < 1e-12


def test_the_same_seed_flies_the_same_flight_and_wind_moves_it() -> None:
    def fly(wind: str, args: tuple[float, ...]) -> np.ndarray:
        p = RotorpyPlant(RotorpySettings(wind=wind, wind_args=args), 0.05, 0.0, 4, 2.0)
        for _ in range(20):
            p.hover()
            p.advance()
        return p.truth()

    a, b = fly("gusts", (1.0, 0.0, 0.0, 0.3, 1.0)), fly("gusts", (1.0, 0.0, 0.0, 0.3, 1.0))
    assert np.array_equal(a, b)
    calm = fly("none", ())
    assert a[1] - calm[1] > 0.01  # a 1 m/s wind along +x pushes the hovering vehicle along +x


@pytest.mark.parametrize("wind, args, needle", [("hurricane", (), "unknown RotorPy wind"),
                                                ("constant", (1.0,), "takes 3 finite numbers"),
                                                ("gusts", (0, 0, 0, 0.1, 0.0), "T > 0")])
def test_bad_winds_and_vehicles_are_one_clear_error(wind: str, args: tuple, needle: str) -> None:
    with pytest.raises(PlantError, match=needle):
        RotorpyPlant(RotorpySettings(wind=wind, wind_args=args), 0.05, 0.0, 0, 1.0)
    with pytest.raises(PlantError, match="unknown RotorPy vehicle 'x500'"):
        RotorpyPlant(RotorpySettings(vehicle="x500"), 0.05, 0.0, 0, 1.0)


def test_fly_rotorpy_with_the_demo_controller(tmp_path: Path) -> None:
    if not DEMO.is_file():
        pytest.skip("build/demo/controller.json is missing: run make demo")
    cfg = load_config(ARDRONE)
    r = fly_controller(cfg, DEMO, "rotorpy", tmp_path / "r.mcap", duration=8.0, options=WIND)
    s = r.summary
    assert s["stopped"] is None and s["steps"] == 160 and s["controlled_steps"] == 140 and s["fallbacks"] == 0
    assert np.abs(r.flight.states[139, [0, 3]] - 0.4).max() < 0.1  # at the first validation waypoint (0.4, 0.4) by 7 s
    assert (tmp_path / "r.mcap").stat().st_size > 10_000


@pytest.fixture(scope="module")
def rotorpy_run(tmp_path_factory):
    """Two 60 s identification flights on the Hummingbird with gusts, then ``tbmpc run`` with
    ``run.validation.plant: rotorpy`` (a 40 s validation flight flown on RotorPy itself)."""
    import yaml

    tmp = tmp_path_factory.mktemp("rotorpy")
    cfg = load_config(PX4)
    logs = []
    for seed in (1, 2):
        r = simulate_plant(cfg, "rotorpy", "identification", seed, 60.0, tmp / f"id{seed}.mcap", options=WIND)
        assert r.summary["stopped"] is None
        logs.append(str(tmp / f"id{seed}.mcap"))
    doc = yaml.safe_load(PX4.read_text())
    wind = "gusts:" + ",".join(f"{v:g}" for v in WIND.wind_args)
    doc["run"] = {"logs": logs, "c_code": False, "jobs": 2,
                  "validation": {"plant": "rotorpy", "vehicle": "hummingbird", "wind": wind, "seed": 3, "duration": 40.0}}
    conf = tmp / "rotorpy.yaml"
    conf.write_text(yaml.safe_dump(doc, sort_keys=False))
    build = tmp / "build"
    p = subprocess.run([sys.executable, "-m", "tbmpc_cli", "run", str(conf), "--build", str(build)],
                       capture_output=True, text=True, cwd=ROOT)
    return {"tmp": tmp, "conf": conf, "build": build, "wind": wind, "run": p}


@pytest.mark.slow
def test_rotorpy_identification_then_tbmpc_run_validated_on_rotorpy(rotorpy_run) -> None:
    """The run writes a controller and a report, and its validation flight on RotorPy keeps X, U and the
    tube on every step, with W's coverage consistent (about 2 min)."""
    p, build = rotorpy_run["run"], rotorpy_run["build"]
    assert p.returncode == 0, p.stderr
    assert "validation flight on RotorPy (hummingbird" in p.stdout + p.stderr
    assert (build / "controller.json").is_file() and (build / "report.md").is_file()
    doc = json.loads((build / "replay.json").read_text())
    for key in ("tube", "state_constraints", "input_constraints"):
        assert doc[key]["inside"] == doc[key]["total"] > 1500, key
    assert doc["verdict"]["coverage"]["consistent"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known gap: on RotorPy the residuals of far jumps lie outside the W of "
                                       "identification flights of small steps, and the tube is left (measured: 20 runs "
                                       "outside W in 40 s); W needs flights that excite the range flown")
def test_far_jumps_across_the_admissible_range_on_rotorpy_keep_the_tube(rotorpy_run) -> None:
    """Far waypoint jumps (10 % to 90 % of the admissible range, both axes) in gusts, flown on RotorPy with
    tbmpc fly: replay must find X, U and the tube held on every step."""
    import yaml
    from tbmpc_cli.stages.export import load_controller

    tmp, conf, build = rotorpy_run["tmp"], rotorpy_run["conf"], rotorpy_run["build"]
    assert rotorpy_run["run"].returncode == 0
    lo, hi = load_controller(build / "controller.json").waypoint_range
    a, b = lo + 0.1 * (hi - lo), lo + 0.9 * (hi - lo)
    assert b - a > 0.5  # the jumps span most of the admissible range
    wp = tmp / "jumps.yaml"
    wp.write_text(yaml.safe_dump({"waypoints": [[a, a], [b, b], [a, b], [b, a], [a, a]], "hold": 8.0}))
    tb = [sys.executable, "-m", "tbmpc_cli"]
    p = subprocess.run([*tb, "fly", "--controller", str(build / "controller.json"), "-c", str(conf), "--plant", "rotorpy",
                        "--vehicle", "hummingbird", "--wind", rotorpy_run["wind"], "--seed", "5", "--waypoints", str(wp),
                        "--duration", "40", "-o", str(tmp / "jumps.mcap")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([*tb, "replay", str(tmp / "jumps.mcap"), "--controller", str(build / "controller.json"),
                        "-c", str(conf), "-o", str(tmp / "jumps.json")], capture_output=True, text=True, cwd=ROOT)
    jumps = json.loads((tmp / "jumps.json").read_text())
    for key in ("tube", "state_constraints", "input_constraints"):
        assert jumps[key]["inside"] == jumps[key]["total"] > 700, key
    assert p.returncode == 0, p.stderr
