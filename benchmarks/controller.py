"""Online step time of the Tube-Based MPC (DESIGN.md §7), measured in one run on one machine:

* the Python runtime ``TubeMPC.step`` (QP (10) by warm-started OSQP + λ + plan check + feedback),
* the generated C controller (``tbmpc export --c-code``; ``tbmpc_step``, timed inside the driver),
* the baseline: the same QP (10) re-built and solved with cvxpy each step (OSQP backend, same tolerance).

All three fly the same 10 000-step closed loop on the paper's model with disturbances from W and a
new waypoint every 500 steps. Targets: Python median <= 100 µs, p99 <= 500 µs, >= 50x faster than
the baseline; C median <= 20 µs.

    .venv/bin/python benchmarks/controller.py [--steps 10000] [--baseline-steps 300] [--guarantee EPISODES]

``--guarantee E`` also runs the tube-guarantee check of tests/test_controller_guarantee.py with E
episodes of 600 steps (the suite runs 100).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import controller_helpers as h  # noqa: E402
from tbmpc_cli import TubeMPC  # noqa: E402
from tbmpc_cli.controller.artifact import ControllerArtifact  # noqa: E402
from tbmpc_cli.controller.codegen import generate_c_code  # noqa: E402

WAYPOINTS = [0.2, 0.5, 0.8, 1.0, 0.7, 0.4, 0.1, 0.3, 0.6, 0.9, 0.6, 0.4]  # steps <= 0.3 m, cyclic


def machine() -> str:
    import osqp

    return (
        f"{platform.platform()} | {platform.processor() or platform.machine()} | "
        f"{os.cpu_count()} CPUs | Python {platform.python_version()} | OSQP {osqp.__version__} | "
        f"load average {os.getloadavg()[0]:.2f} (other processes inflate the tails)"
    )


def stats(name: str, t: np.ndarray) -> dict[str, float]:
    us = np.asarray(t) * 1e6
    s = {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "worst": float(us.max()), "n": len(us)}
    print(f"{name:<28} median {s['median']:9.1f} µs   p99 {s['p99']:9.1f} µs   worst {s['worst']:9.1f} µs   ({s['n']} steps)")
    return s


def python_run(art: ControllerArtifact, steps: int, seed: int = 0):
    """The closed loop with the Python runtime; returns step times, the commands for the C driver
    and the states visited (for the baseline)."""
    ctl = TubeMPC(art, axis="x")
    rng = np.random.default_rng(seed)
    V = art.W.vertices
    x = np.array([0.0, 0.0, 0.0])
    ctl.reset(x, reference=WAYPOINTS[0])
    cmds = ["reset 0.0 0.0 0.0 %r" % WAYPOINTS[0]]
    times = np.empty(steps)
    visited = []
    refs = []
    fallbacks = 0
    for k in range(steps):
        if k and k % 500 == 0:
            r = WAYPOINTS[(k // 500) % len(WAYPOINTS)]
            cmds.append("ref %r" % r)
            t0 = time.perf_counter()
            ctl.set_reference(r)  # a waypoint change: λ and the trial solve are part of that step
            t_ref = time.perf_counter() - t0
        else:
            t_ref = 0.0
        cmds.append("step %r %r %r" % tuple(map(float, x)))
        visited.append(ctl.nominal_state)
        refs.append(ctl.reference)
        t0 = time.perf_counter()
        u = ctl.step(x)
        times[k] = time.perf_counter() - t0 + t_ref
        fallbacks += ctl.last.fallback
        x = art.A @ x + art.B[:, 0] * u + V[rng.integers(len(V))] * rng.uniform(0.3, 1.0)
    return times, cmds, visited, refs, fallbacks


def c_run(art: ControllerArtifact, cmds: list[str], cflags: str = "-O3 -march=native") -> np.ndarray | None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or shutil.which("make") is None:
        print("C controller: skipped (no C compiler or make)")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "controller_c"
        generate_c_code(art, folder)
        subprocess.run(["make", "-s", "-j2", f"CC={cc}", f"CFLAGS={cflags}"], cwd=folder, check=True, capture_output=True)
        r = subprocess.run([str(folder / "tbmpc_driver"), "x", "--bench"], input="\n".join(cmds) + "\n",
                           capture_output=True, text=True, check=True)
    lines = [ln.split() for ln in r.stdout.splitlines() if ln.startswith("step")]
    return np.array([float(ln[-1]) for ln in lines]) * 1e-9


def cvxpy_baseline(art: ControllerArtifact, states: list[np.ndarray], refs: list[float]) -> np.ndarray:
    """Re-build QP (10) with cvxpy and solve it (OSQP, same eps) at each state."""
    import cvxpy as cp

    times = np.empty(len(states))
    for k, (x0, r) in enumerate(zip(states, refs)):
        t0 = time.perf_counter()
        prob, U = h.qp10_problem(art, x0, r)
        prob.solve(solver=cp.OSQP, eps_abs=art.solver.eps, eps_rel=art.solver.eps)
        _ = float(U.value[0])  # the applied input also needs K (X − X̄): negligible beside the solve
        times[k] = time.perf_counter() - t0
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--baseline-steps", type=int, default=300)
    ap.add_argument("--guarantee", type=int, default=0, metavar="EPISODES")
    args = ap.parse_args()

    print(f"machine: {machine()}")
    art = h.paper_controller()
    art.solver = dataclasses.replace(art.solver, time_limit=0.0)
    print(f"QP (10): N = {art.N}, {4 * art.N} variables, terminal set {len(art.Xf0.h)} rows; "
          f"OSQP eps {art.solver.eps:g}, rho {art.solver.rho:g}, check_termination {art.solver.check_termination}")
    py, cmds, states, refs, fallbacks = python_run(art, args.steps)
    s_py = stats("Python runtime (TubeMPC)", py)
    print(f"{'':<28} fallbacks: {fallbacks}")
    c = c_run(art, cmds)
    s_c = stats("generated C, -O3 -march=native (default)", c) if c is not None else None
    c3 = c_run(art, cmds, "-O3")
    s_c3 = stats("generated C, -O3 (portable)", c3) if c3 is not None else None
    pick = np.linspace(0, len(states) - 1, min(args.baseline_steps, len(states))).astype(int)
    base = cvxpy_baseline(art, [states[i] for i in pick], [refs[i] for i in pick])
    s_b = stats("baseline: cvxpy rebuild+solve", base)
    speedup = s_b["median"] / s_py["median"]
    print(f"speed-up of the runtime over the baseline (medians): {speedup:.0f}x")
    checks = [
        ("Python median <= 100 µs", s_py["median"] <= 100),
        ("Python p99 <= 500 µs", s_py["p99"] <= 500),
        ("Python >= 50x faster than the baseline", speedup >= 50),
        ("Python worst < 4 ms (paper)", s_py["worst"] < 4000),
    ]
    if s_c is not None:
        checks.append(("C (-O3 -march=native, default) median <= 20 µs", s_c["median"] <= 20))
    if s_c3 is not None:
        checks.append(("C (-O3, portable) median <= 20 µs", s_c3["median"] <= 20))
    for name, ok in checks:
        print(f"  [{'ok' if ok else 'MISSED'}] {name}")

    if args.guarantee:
        from test_controller_guarantee import run_episodes

        t0 = time.perf_counter()
        counts = run_episodes(art, episodes=args.guarantee, steps=600, seed=11)
        print(f"guarantee ({args.guarantee} episodes x 600 steps, {time.perf_counter() - t0:.0f} s): {counts}")


if __name__ == "__main__":
    main()
