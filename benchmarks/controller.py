"""Online step time of the Tube-Based MPC, both laws × both QP solvers, measured in one run on one machine.

Scenarios (the demo design of the tests, tests/controller_helpers.py; N = 30, τ = 0.05 s):

* ``manoeuvre`` — far waypoint jumps across the admissible range every ``--jump-every`` steps
  (alternately next to either end of the range, every third one anywhere in it), disturbances
  at adversarial vertices of W (the vertex pushing the next state hardest toward its closest
  face of X); the paper law gets the same waypoints and refuses those it cannot reach in N steps;
* ``hover`` — one waypoint in the middle of the range, disturbances at random vertices of W (scaled).

Measured per run: the Python runtime ``TubeMPC.step`` (a waypoint change's ``set_reference`` is
counted in the step it precedes) with DAQP (the default) and OSQP, median / p99 / max step time,
DAQP's or OSQP's iterations (median / p99 / max), fallbacks, clipped steps and refused waypoints;
the generated C controller (DAQP; ``tbmpc_driver --bench`` fed the states the Python runtime
visited, ``--c-repeats`` times, the run with the median p99 reported and the range of the p99s;
``tbmpc_set_reference`` counted in the step as well) for both laws; and the baseline:
the same QP re-built with cvxpy and solved (Clarabel) at states of the manoeuvre,
with the ratios of the medians. Then the same manoeuvres with two busy processes beside them
(``python -c "while True: pass"``), and the acceptance of 169 waypoint jumps from rest at 13
interior points of the admissible range, without and with the load.

Targets (manoeuvre, this 2-core machine): Python median <= 60 µs, p99 <= 150 µs; C p99 <= 20 µs;
with two busy processes no admissible waypoint refused.

    .venv/bin/python benchmarks/controller.py [--steps 6000] [--jump-every 100] [--baseline-steps 150]
                                              [--no-load] [--guarantee EPISODES] [--offset-weights 30,40,60,1000]

``--guarantee E`` also runs the tube-guarantee check of tests/test_controller_guarantee.py with E
episodes of 600 steps per law.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import controller_helpers as h  # noqa: E402
from tbmpc_cli.controller.condensed import condense_design
from tbmpc_cli import TubeMPC  # noqa: E402
from tbmpc_cli.core.design import TubeDesign  # noqa: E402
from tbmpc_cli.stages.export import generate_c_code  # noqa: E402

LAWS = ("tracking", "paper")
SOLVERS = ("daqp", "osqp")


# --------------------------------------------------------------------------- machine


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> str:
    a, b, c = os.getloadavg()
    return f"{a:.2f} {b:.2f} {c:.2f}"


def machine() -> str:
    import daqp  # noqa: F401
    import osqp
    from importlib.metadata import version

    return (f"{platform.platform()} | {cpu_model()} | {os.cpu_count()} CPUs | Python {platform.python_version()} | "
            f"numpy {np.__version__} | DAQP {version('daqp')} | OSQP {osqp.__version__}")


@contextmanager
def busy(n: int):
    """``n`` busy processes beside the benchmark for the duration of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(1.0)  # let them reach full speed
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


# --------------------------------------------------------------------------- the closed loops


def artifact(law: str, solver: str = "daqp") -> TubeDesign:
    """The demo controller of ``law`` on ``solver``, without the wall-clock limit: the figures measure
    the solve, not the limit (the C code has no clock)."""
    return h.law_controller(law, name=solver)


@dataclasses.dataclass
class Run:
    times: np.ndarray  # s per step
    iters: np.ndarray
    fallbacks: int
    clipped: int
    accepted: int
    refused: int
    cmds: list[str]  # for the C driver
    states: list[tuple[np.ndarray, float]]  # (X̄_k, r) per step, for the baseline
    ubar: np.ndarray


def waypoints(lo: float, hi: float, n: int, seed: int) -> list[float]:
    rng = np.random.default_rng(seed)
    far = [lo + 0.02, hi - 0.02]
    return [far[j % 2] if j % 3 else float(rng.uniform(lo, hi)) for j in range(n)]


def fly(art: TubeDesign, scenario: str, steps: int, jump_every: int, seed: int = 0) -> Run:
    ctl = TubeMPC(art, axis="x")
    rng = np.random.default_rng(seed)
    V = art.W.vertices
    lo, hi = artifact("tracking").waypoint_range  # the same waypoints for both laws
    mid = 0.5 * (lo + hi)
    x = np.array([mid, 0.0, 0.0])
    ctl.reset(x, reference=mid)
    plan = waypoints(lo, hi, steps // jump_every + 1, seed) if scenario == "manoeuvre" else []
    cmds = ["reset %r %r %r %r" % (*map(float, x), mid)]
    times, iters, ubar = np.empty(steps), np.empty(steps, dtype=int), np.empty(steps)
    states = []
    fallbacks = clipped = accepted = refused = 0
    gc.collect()
    for k in range(steps):
        t_ref = 0.0
        if plan and k % jump_every == jump_every - 1:
            r = plan[k // jump_every]
            cmds.append("ref %r" % r)
            t0 = time.perf_counter()
            try:
                ctl.set_reference(r)
                accepted += 1
            except ValueError:
                refused += 1
            t_ref = time.perf_counter() - t0
        cmds.append("step %r %r %r" % tuple(map(float, x)))
        states.append((ctl.nominal_state, ctl.reference))
        t0 = time.perf_counter()
        u = ctl.step(x)
        times[k] = time.perf_counter() - t0 + t_ref
        s = ctl.last
        iters[k], ubar[k] = s.iterations, ctl.nominal_input
        fallbacks += s.fallback
        clipped += s.clipped
        x_next = art.A @ x + art.B[:, 0] * u
        if scenario == "manoeuvre":
            w = h.adversary(art, x_next)
        else:
            w = V[rng.integers(len(V))] * rng.uniform(0.3, 1.0)
        x = x_next + w
    return Run(times, iters, fallbacks, clipped, accepted, refused, cmds, states, ubar)


# --------------------------------------------------------------------------- C


class CDriver:
    """The generated C controller of one law, built once."""

    def __init__(self, art: TubeDesign, tmp: Path, cflags: str = "-O3 -march=native"):
        self.folder = tmp / f"c_{art.law}"
        generate_c_code(art, self.folder)
        cc = shutil.which("cc") or shutil.which("gcc")
        subprocess.run(["make", "-s", "-j2", f"CC={cc}", f"CFLAGS={cflags}"], cwd=self.folder, check=True,
                       capture_output=True)

    def bench(self, cmds: list[str], repeats: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step times (s; an accepted waypoint's set_reference added to its step), iterations (all
        rounds), Ū, and the rounds after the first (a deferred row was violated: tbmpc_controller.c),
        of the run whose p99 is the median of ``repeats`` runs of the same states (a single run's p99
        moves by a few µs with what else the shared machine does); ``self.p99s`` keeps every run's."""
        runs = [self._bench_once(cmds) for _ in range(max(1, repeats))]
        p99 = [float(np.percentile(r[0], 99)) for r in runs]
        self.p99s = sorted(p99)
        return runs[int(np.argsort(p99)[len(p99) // 2])]

    def _bench_once(self, cmds: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        r = subprocess.run([str(self.folder / "tbmpc_driver"), "x", "--bench"], input="\n".join(cmds) + "\n",
                           capture_output=True, text=True, check=True)
        times, iters, ubar, rounds, pending = [], [], [], [], 0.0
        for ln in r.stdout.splitlines():
            f = ln.split()
            if f[0] == "ref" and f[1] == "0":
                pending = float(f[2])
            elif f[0] == "step":
                if f[1] != "0":
                    raise RuntimeError(f"C driver: {ln}")
                times.append((float(f[-1]) + pending) * 1e-9)
                iters.append(int(f[8]))
                ubar.append(float(f[3]))
                rounds.append(int(f[14]))
                pending = 0.0
        return np.array(times), np.array(iters), np.array(ubar), np.array(rounds)


# --------------------------------------------------------------------------- the baseline


def baseline(art: TubeDesign, run: Run, n: int) -> tuple[np.ndarray, float]:
    """cvxpy re-build + solve (Clarabel, an interior-point method, default tolerances) at ``n``
    states of the run: times and the largest difference of Ū_0 from the runtime's (a check that
    both solve the same problem: tests/controller_helpers.py writes it with the runtime's tightening)."""
    import cvxpy as cp

    pick = np.linspace(0, len(run.states) - 1, min(n, len(run.states))).astype(int)
    times, diff = np.empty(len(pick)), 0.0
    for j, k in enumerate(pick):
        x0, r = run.states[k]
        t0 = time.perf_counter()
        prob, U = h.tracking_problem(art, x0, r)[:2] if art.law == "tracking" else h.qp10_problem(art, x0, r)
        prob.solve(solver=cp.CLARABEL)
        u0 = float(U.value[0])
        times[j] = time.perf_counter() - t0
        diff = max(diff, abs(u0 - run.ubar[k]))
    return times, diff


# --------------------------------------------------------------------------- report


def pct(t: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(t)), float(np.percentile(t, 99)), float(np.max(t))


def line(name: str, t: np.ndarray, iters: np.ndarray | None = None, extra: str = "") -> dict[str, float]:
    med, p99, mx = (v * 1e6 for v in pct(t))
    it = "" if iters is None else "   iterations %3d / %3d / %3d" % tuple(round(v) for v in pct(iters))
    print(f"  {name:<34} median {med:8.1f} µs   p99 {p99:8.1f} µs   max {mx:8.1f} µs{it}{extra}")
    return {"median": med, "p99": p99, "max": mx}


def jump_grid(law: str) -> tuple[int, int]:
    """From rest at 13 interior points of the admissible range, a jump to each of the 13: accepted
    (tbmpc_cli.controller.compare, as the report counts them)."""
    from tbmpc_cli.controller.compare import law_acceptance

    a = law_acceptance(artifact("tracking"), law)
    return a.accepted, a.asked


def section(args, c: dict[str, CDriver], title: str, base: bool) -> dict:
    print(f"\n{title} (load average at start {load()})")
    res: dict = {}
    for scenario in ("manoeuvre", "hover"):
        print(f" {scenario}: {args.steps} steps" + (f", a far waypoint jump every {args.jump_every} steps "
              f"({args.jump_every * 0.05:g} s), adversarial W" if scenario == "manoeuvre" else ", random vertices of W"))
        for law in LAWS:
            for solver in SOLVERS:
                art = artifact(law, solver)
                run = fly(art, scenario, args.steps, args.jump_every)
                extra = f"   fallbacks {run.fallbacks}, clipped {run.clipped}"
                if scenario == "manoeuvre":
                    extra += f", waypoints accepted {run.accepted}, refused {run.refused}"
                res[(scenario, law, solver)] = line(f"Python {law:<8} {solver}", run.times, run.iters, extra)
                res[(scenario, law, solver, "run")] = run
            if law in c:
                run = res[(scenario, law, "daqp", "run")]
                t, it, ub, rounds = c[law].bench(run.cmds, args.c_repeats)
                dev = float(np.abs(ub - run.ubar).max())
                spread = f"p99 of {len(c[law].p99s)} runs {c[law].p99s[0] * 1e6:.1f}–{c[law].p99s[-1] * 1e6:.1f} µs, "
                res[(scenario, law, "C")] = line(f"C      {law:<8} daqp", t, it, f"   {spread}max |Ū_C − Ū_Python| {dev:.1e}, "
                                                 f"deferred rows re-added at {int((rounds > 0).sum())} steps")
        if base and scenario == "manoeuvre":
            for law in LAWS:
                run = res[(scenario, law, "daqp", "run")]
                t, diff = baseline(artifact(law), run, args.baseline_steps)
                s = line(f"baseline cvxpy {law:<8}", t, extra=f"   ({len(t)} states; max |Ū − runtime| {diff:.1e}, "
                         "the same QP with the runtime's tightening)")
                for solver in SOLVERS:
                    ratio = s["median"] / res[(scenario, law, solver)]["median"]
                    print(f"    Python {law} {solver}: {ratio:6.0f}x faster than the baseline (medians)")
                res[("baseline", law)] = s
    print(f" load average at the end {load()}")
    return res


def settle_time(art: TubeDesign, start: float, goal: float, tol: float) -> float:
    """Seconds until the nominal state stays within ``tol`` of ``goal`` after a jump from rest at ``start``
    (nominal system only: no disturbance enters it); inf when not within 60 s."""
    ctl = TubeMPC(art, axis="x")
    ctl.reset([start, 0.0, 0.0], reference=start)
    ctl.set_reference(goal)
    since = None
    for k in range(int(60.0 / art.tau)):
        ctl.step(ctl.nominal_state)
        inside = abs(ctl.nominal_state[0] - goal) < tol
        since = (since if since is not None else k * art.tau) if inside else None
    return since if since is not None else float("inf")


def offset_weights(args, weights: list[float], tmp: Path) -> None:
    """The tracking law's offset weight T: its C p99 over the manoeuvre against the response."""
    lo, hi = artifact("tracking").waypoint_range
    print(f"\noffset weight T of the tracking law (manoeuvre as above; load {load()}):")
    for T in weights:
        art = artifact("tracking")
        art.T = T
        run = fly(art, "manoeuvre", args.steps, args.jump_every)
        cdrv = CDriver(art, tmp / f"T{T:g}") if shutil.which("make") else None
        c = ""
        if cdrv is not None:
            t, _, _, _ = cdrv.bench(run.cmds, args.c_repeats)
            c = f"C p99 {np.percentile(t, 99) * 1e6:6.1f} µs, "
        small = settle_time(art, 0.4, 0.55, 0.01)
        far = settle_time(art, lo + 0.02, hi - 0.02, 0.001)
        print(f"  T = {T:<6g} {c}Python p99 {np.percentile(run.times, 99) * 1e6:6.1f} µs, DAQP iterations p99 "
              f"{np.percentile(run.iters, 99):.0f} max {run.iters.max()}; 0.15 m step to 1 cm in {small:.2f} s, "
              f"{hi - lo - 0.04:.2f} m jump to 1 mm in {far:.2f} s")
    paper = artifact("paper")
    print(f"  paper law: 0.15 m step to 1 cm in {settle_time(paper, 0.4, 0.55, 0.01):.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--jump-every", type=int, default=100)
    ap.add_argument("--baseline-steps", type=int, default=150)
    ap.add_argument("--no-load", action="store_true", help="skip the runs with two busy processes")
    ap.add_argument("--c-repeats", type=int, default=5, help="runs of the C driver over the same states; the median run (by p99) is reported")
    ap.add_argument("--guarantee", type=int, default=0, metavar="EPISODES")
    ap.add_argument("--offset-weights", default="30,40,60,1000", metavar="T,T,...",
                    help="offset weights of the tracking law to compare (C p99 against the response); '' skips")
    args = ap.parse_args()

    print(f"machine: {machine()}")
    art = artifact("tracking")
    lo, hi = art.waypoint_range
    for law in LAWS:
        q = condense_design(artifact(law))
        print(f"{law} law: condensed QP, {q.nz} variables, {q.m} constraints ({q.ms} simple bounds, "
              f"{q.n_term} terminal rows)")
    print(f"admissible waypoints of the tracking law [{lo:.4f}, {hi:.4f}] m")
    c: dict[str, CDriver] = {}
    tmp = Path(tempfile.mkdtemp(prefix="tbmpc-bench-"))
    try:
        if shutil.which("make") and (shutil.which("cc") or shutil.which("gcc")):
            for law in LAWS:
                c[law] = CDriver(artifact(law), tmp)
            print("C: generated code, make with CFLAGS=-O3 -march=native (the Makefile's default)")
        else:
            print("C: skipped (no C compiler or make)")
        quiet = section(args, c, "QUIET (no extra load)", base=True)
        grid = {law: jump_grid(law) for law in LAWS}
        loaded, grid_l = None, None
        if not args.no_load:
            with busy(2):
                loaded = section(args, c, "LOADED: two busy processes beside the benchmark", base=False)
                grid_l = {law: jump_grid(law) for law in LAWS}
        if args.offset_weights:
            offset_weights(args, [float(v) for v in args.offset_weights.split(",")], tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print("\nwaypoint jumps from rest, 13 interior points x 13 (accepted):")
    for law in LAWS:
        print(f"  {law:<8} quiet {grid[law][0]}/{grid[law][1]}"
              + (f", loaded {grid_l[law][0]}/{grid_l[law][1]}" if grid_l else ""))

    print("\ntargets (manoeuvre, default law tracking with DAQP; the paper law beside it):")
    checks = []
    for tag, res in (("quiet", quiet), ("loaded", loaded)):
        if res is None:
            continue
        for law in LAWS:
            py = res[("manoeuvre", law, "daqp")]
            checks += [(f"{tag} {law}: Python median <= 60 µs ({py['median']:.1f})", py["median"] <= 60),
                       (f"{tag} {law}: Python p99 <= 150 µs ({py['p99']:.1f})", py["p99"] <= 150)]
            if ("manoeuvre", law, "C") in res:
                cc = res[("manoeuvre", law, "C")]
                checks.append((f"{tag} {law}: C p99 <= 20 µs ({cc['p99']:.1f})", cc["p99"] <= 20))
        run = res[("manoeuvre", "tracking", "daqp", "run")]
        checks.append((f"{tag}: no admissible waypoint refused by the tracking law ({run.refused} of "
                       f"{run.accepted + run.refused})", run.refused == 0))
    if grid_l:
        checks.append((f"loaded: all 169 jumps from rest accepted by the tracking law ({grid_l['tracking'][0]})",
                       grid_l["tracking"][0] == 169))
        checks.append(("paper law: the same jumps accepted with and without load (untimed trial solve)",
                       grid_l["paper"] == grid["paper"]))
    for name, ok in checks:
        print(f"  [{'ok' if ok else 'MISSED'}] {name}")

    if args.guarantee:
        from test_controller_guarantee import run_episodes

        for law in LAWS:
            t0 = time.perf_counter()
            counts = run_episodes(artifact(law), episodes=args.guarantee, steps=600, seed=11)
            print(f"guarantee {law} ({args.guarantee} episodes x 600 steps, {time.perf_counter() - t0:.0f} s): {counts}")


if __name__ == "__main__":
    main()
