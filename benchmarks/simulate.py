"""Speed of ``tbmpc simulate`` (no docs/design.md target; `make data` and the tests depend on it).

Measures, in one run on one machine, an identification flight of the paper's setup:
the closed loop (RK4 truth at ``simulate.rate``, 120 Hz mocap, 20 Hz ground station)
and the MCAP write, against the baseline of flying it in real time (the real
AR.Drone) and against one RK4 axis-step alone (the floor of the pure-Python loop).

    .venv/bin/python benchmarks/simulate.py [--duration 120]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs.writer import write_flight
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.sim.vehicle import AxisParams, rk4_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--config", default="pipelines/ardrone2.yaml")
    args = ap.parse_args()
    cfg = load_config(args.config)
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}")

    t0 = time.perf_counter()
    rec = fly(cfg, "identification", 1, args.duration)
    t_sim = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "flight.mcap"
        t0 = time.perf_counter()
        write_flight(rec, out)
        t_write = time.perf_counter() - t0
        size = out.stat().st_size

    steps = int(round(args.duration * cfg.simulate.rate))
    p = AxisParams.from_config(cfg.simulate)
    n = 200_000
    t0 = time.perf_counter()
    s = (0.0, 0.1, 0.01)
    for _ in range(n):
        s = rk4_step(p, s[0], s[1], s[2], 0.1, False, 0.0, 1.0 / cfg.simulate.rate)
    t_rk4 = (time.perf_counter() - t0) / n

    print(f"flight: {args.duration:.0f} s, {steps} integration steps x 2 axes, {len(rec.pose.stamp)} poses, "
          f"{len(rec.cmd.stamp)} commands")
    print(f"simulate: {t_sim:.2f} s = {args.duration / t_sim:.0f}x real time (baseline: a real flight, 1x); "
          f"{t_sim / steps * 1e6:.1f} us per step")
    print(f"floor: one RK4 axis-step {t_rk4 * 1e6:.2f} us -> {2 * t_rk4 * steps:.2f} s of the simulate time "
          f"({2 * t_rk4 * steps / t_sim:.0%})")
    print(f"write MCAP: {t_write:.2f} s, {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
