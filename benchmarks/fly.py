"""Speed of ``tbmpc fly --plant rotorpy`` against real time (target: 2x faster or better).

Flies the demo controller (build/demo/controller.json, `make demo`) on RotorPy's Hummingbird with gusts
for ``--duration`` seconds through the stage function the command calls (the closed loop, the
controller's QP every τ, RotorPy's RK4 at 200 Hz, 100 Hz mocap into the estimator, the MCAP write),
and, in the same run, the same flight with RotorPy's own ``Multirotor.step`` (scipy solve_ivp, RK45)
for 2 s as the baseline the plant replaces, plus ``--plant sim`` for comparison. States the machine
and its load (the 1-minute load average and the CPUs).

    .venv/bin/python benchmarks/fly.py [--duration 60] [--vehicle hummingbird]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--vehicle", default="hummingbird")
    ap.add_argument("--controller", default=str(ROOT / "build" / "demo" / "controller.json"))
    ap.add_argument("--config", default=str(ROOT / "pipelines" / "ardrone2.yaml"))
    args = ap.parse_args()
    from tbmpc_cli.core.config import load_config
    from tbmpc_cli.plants.rotorpy import RotorpyPlant, RotorpySettings, rotorpy_available
    from tbmpc_cli.stages.fly import PlantOptions, fly_controller

    why = rotorpy_available()
    if why is not None:
        print(f"RotorPy is not installed ({why}): pip install -e '.[rotorpy]'")
        return 2
    if not Path(args.controller).is_file():
        print(f"{args.controller} is missing: run make demo")
        return 2
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}; load average (1 min) {load:.2f} before the run")
    cfg = load_config(args.config)
    opts = PlantOptions(vehicle=args.vehicle, wind="gusts", wind_args=(0.3, -0.2, 0.0, 0.2, 2.0), seed=1)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        r = fly_controller(cfg, args.controller, "rotorpy", Path(d) / "r.mcap", duration=args.duration, options=opts)
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        s = fly_controller(cfg, args.controller, "sim", Path(d) / "s.mcap", duration=args.duration)
        wall_sim = time.perf_counter() - t0
    factor = args.duration / wall
    print(f"fly --plant rotorpy ({args.vehicle}, gusts): {args.duration:.0f} s of flight in {wall:.2f} s = "
          f"{factor:.2f}x real time (target >= 2x: {'met' if factor >= 2 else 'NOT met'}); "
          f"{r.summary['fallbacks']} fallbacks, worst tube excess {r.summary['worst_tube_excess']:.3g}")
    print(f"fly --plant sim: {args.duration:.0f} s in {wall_sim:.2f} s = {args.duration / wall_sim:.1f}x real time "
          f"({s.summary['fallbacks']} fallbacks)")

    # baseline: RotorPy's own Multirotor.step (solve_ivp RK45) at the same 200 Hz, hovering 2 s
    p = RotorpyPlant(RotorpySettings(vehicle=args.vehicle), cfg.tau, 0.0, 1, 3.0)
    n = 400
    t0 = time.perf_counter()
    for _ in range(n):
        p.state = p.vehicle.step(p.state, {"cmd_thrust": p.mass * 9.81, "cmd_q": np.array([0.0, 0.0, 0.0, 1.0])}, p.dt)
    t_ivp = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for _ in range(n):
        p.state = p._rk4(p.state, {"cmd_thrust": p.mass * 9.81, "cmd_q": np.array([0.0, 0.0, 0.0, 1.0])})
    t_rk4 = (time.perf_counter() - t0) / n
    print(f"one 5 ms physics step: RotorPy's solve_ivp (RK45) {t_ivp * 1e3:.2f} ms "
          f"(= {0.005 / t_ivp:.2f}x real time for the physics alone), the plant's RK4 {t_rk4 * 1e3:.2f} ms "
          f"(= {0.005 / t_rk4:.2f}x)")
    load_after = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average (1 min) after the run: {load_after:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
