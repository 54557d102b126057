"""Benchmark: `tbmpc sets` on the paper's system with a data-driven W (docs/design.md §7: < 5 s incl. MOAS).

W is the hull of the one-step residuals of the paper's published (A, B) on the
bundled sample logs (data/*.mcap, ingested with pipelines/ardrone2.yaml), with
the config's stated inflation (identification.inflate), as the pipeline builds
it: a real residual cloud of about a hundred hull vertices. The script times each
part of the design in-process, then the whole `tbmpc sets` command as a
subprocess (interpreter start-up included), and, as the baseline in the same
run, the straightforward path: Z's supports one direction and one power at a
time in Python, and Gilbert–Tan without row pruning (every row of C A_K^t added).
Then the re-verification of the file written (docs/design.md §4, *Re-verification
on load*): ``load_sets`` as a whole, each of its checks on a fresh copy of the
design (Z's generators formed anew), and ``tbmpc export`` in-process, which
verifies the math once.

Usage: .venv/bin/python benchmarks/sets.py [LOG_OR_DATASET ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tbmpc_cli.core.config import load_config  # noqa: E402
from tbmpc_cli.stages.inputs import load_inputs  # noqa: E402
from tbmpc_cli.stages.hull import save_disturbance  # noqa: E402
from tbmpc_cli.ident.coverage import disturbance_set  # noqa: E402
from tbmpc_cli.core.model import LinearModel  # noqa: E402
from tbmpc_cli.stages.identify import save_model  # noqa: E402
from tbmpc_cli.sets.design import constraint_sets, design_sets, state_scale, tighten  # noqa: E402
from tbmpc_cli.sets.moas import moas  # noqa: E402
from tbmpc_cli.sets.mrpi import mrpi_outer  # noqa: E402
from tbmpc_cli.core.polytope import Polytope  # noqa: E402
from tbmpc_cli.core import paper  # noqa: E402
from tbmpc_cli.sets.verify import verify_terminal, verify_tightening, verify_tracking, verify_tube  # noqa: E402
from tbmpc_cli.stages.export import export_controller, load_controller  # noqa: E402
from tbmpc_cli.stages.sets import load_sets  # noqa: E402

CONFIG = ROOT / "pipelines" / "ardrone2.yaml"
A, B = paper.A, paper.B  # the paper's published model


def naive_support(AK: np.ndarray, V: np.ndarray, D: np.ndarray, s: int, alpha: float) -> np.ndarray:
    out = np.zeros(len(D))
    for k, d in enumerate(D):
        P = np.eye(3)
        total = 0.0
        for _ in range(s):
            total += max(float(d @ (P @ v)) for v in V)
            P = AK @ P
        out[k] = total / (1 - alpha)
    return out


def moas_unpruned(AK: np.ndarray, C: np.ndarray, c: np.ndarray, max_iter: int = 500) -> int:
    rows, bounds, At = [C], [c], AK.copy()
    for t in range(max_iter):
        H, h = np.vstack(rows), np.concatenate(bounds)
        done = True
        for i, d in enumerate(C @ At):
            res = linprog(-d, A_ub=H, b_ub=h, bounds=[(None, None)] * 3, method="highs")
            done &= -res.fun <= c[i] + 1e-9
        if done:
            return len(Polytope(H, h).minimal().h)  # the same redundancy removal as the real path
        rows.append(C @ At)
        bounds.append(c)
        At = AK @ At
    raise RuntimeError("not determined")


def _median_ms(fn, runs: int = 7) -> float:
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return 1e3 * float(np.median(out))


def verify_times(tmp: Path, cfg) -> None:
    """Median times of loading (and so re-verifying) the sets.json just written, of each check, and
    of the export."""
    sets = tmp / "sets.json"
    d = load_sets(sets)

    def fresh():  # the loaded design with Z's generators not yet formed (as load_sets meets it)
        return replace(d, mrpi=replace(d.mrpi))

    parts = {
        "Z faces (incl. forming the generators)": lambda: (lambda e: e.mrpi.support(e.Z.H))(fresh()),
        "Z invariant (A_K^s W ⊆ α W)": lambda: verify_tube(d.mrpi, "b"),
        "tightening (incl. forming the generators)": lambda: (lambda e: verify_tightening(
            e.mrpi, e.K, e.X, e.U, e.Xbar, e.Ubar, "b"))(fresh()),
        "X̄f(0)": lambda: verify_terminal(d.AK, d.K, d.Xbar, d.Ubar, d.Xf0, d.xf0_support_xbar,
                                         d.xf0_support_ubar, "b"),
        "Ω_t": lambda: verify_tracking(d.A, d.B, d.K, d.Xbar, d.Ubar, d.tracking, "b"),
    }
    print(f"re-verification of sets.json (median of 7; Ω_t {len(d.tracking.omega.h)} rows, "
          f"X̄f(0) {len(d.Xf0.h)} rows, s = {d.mrpi.s}):")
    for name, fn in parts.items():
        print(f"  {name:<42} {_median_ms(fn):8.1f} ms")
    print(f"  {'load_sets (parse and every check)':<42} {_median_ms(lambda: load_sets(sets)):8.1f} ms")
    out = tmp / "controller.json"
    print(f"  {'tbmpc export (in-process, no C code)':<42} "
          f"{_median_ms(lambda: export_controller(sets, cfg, out)):8.1f} ms")
    print(f"  {'load_controller':<42} {_median_ms(lambda: load_controller(out)):8.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", type=Path, help="logs or datasets for W (default: data/*.mcap)")
    cfg = load_config(CONFIG)
    logs = ap.parse_args().logs or sorted((ROOT / "data").glob("*.mcap"))
    if not logs:
        sys.exit("no sample logs in data/ (make data) and none given")
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    print(f"machine: {platform.machine()} {cpu}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    t = time.perf_counter()
    ds = load_inputs(logs, cfg)
    model = LinearModel(tau=cfg.tau, A=A, B=B)
    ic = cfg.identification  # the pipeline's W: calibrated to the config's coverage (or its explicit inflate)
    dist = disturbance_set(ds, model, ds.axes, inflate=ic.inflate if ic.coverage is None else None, coverage=ic.coverage)
    W = dist.W
    print(f"W: hull of {dist.n_points} residuals of the paper's (A, B) on {len(logs)} log(s): "
          f"{len(W.vertices)} vertices, {len(W.h)} facets ({time.perf_counter() - t:.2f} s to ingest and hull)")

    times = {}
    t = time.perf_counter()
    d = design_sets(model, W, cfg.controller, cfg.constraints, cfg.sets)
    times["design (in-process)"] = time.perf_counter() - t
    print(f"mRPI: s = {d.mrpi.s}, alpha = {d.mrpi.alpha:.3e}, epsilon = {d.mrpi.epsilon:g}")
    for part, sec in d.timings.items():
        print(f"  {part:<11} {sec * 1e3:8.1f} ms")
    print(f"  MOAS: {len(d.Xf0.h)} rows, determination index {d.moas_index}")

    with tempfile.TemporaryDirectory() as tmp:
        save_model(Path(tmp) / "model.json", model)
        save_disturbance(Path(tmp) / "disturbance.json", W, dist.n_points)
        t = time.perf_counter()
        subprocess.run(
            [str(Path(sys.executable).with_name("tbmpc")), "-q", "sets", "--model", f"{tmp}/model.json",
             "--disturbance", f"{tmp}/disturbance.json", "--config", str(CONFIG), "--out", f"{tmp}/sets.json"],
            check=True,
        )
        times["tbmpc sets (subprocess)"] = time.perf_counter() - t
        verify_times(Path(tmp), cfg)

    # baseline: the straightforward path, same inputs
    Z = mrpi_outer(d.AK, W, cfg.sets.epsilon, scale=state_scale(cfg.constraints), extra_directions=d.K)
    D = Z.directions()
    t = time.perf_counter()
    ref = naive_support(d.AK, W.vertices, D[:20], Z.s, Z.alpha)
    per_dir = (time.perf_counter() - t) / 20
    assert np.allclose(ref, Z.support(D[:20]))
    times["baseline: supports one by one (extrapolated)"] = per_dir * len(D)
    X, U, xn, un = constraint_sets(cfg.constraints)
    tight = tighten(Z, d.K, X, U, xn, un, cfg.sets.margin)
    C = np.vstack([tight.Xbar.H, tight.Ubar.H @ d.K])
    c = np.concatenate([tight.Xbar.h, tight.Ubar.h])
    t = time.perf_counter()
    rows_unpruned = moas_unpruned(d.AK, C, c)
    times["baseline: MOAS without row pruning"] = time.perf_counter() - t
    t = time.perf_counter()
    pruned = moas(d.AK, C, c)
    times["MOAS with row pruning"] = time.perf_counter() - t
    print(f"  rows before redundancy removal: pruned {pruned.rows_before}; irredundant rows: pruned "
          f"{len(pruned.set.h)}, unpruned {rows_unpruned}")
    print()
    for name, sec in times.items():
        print(f"{name:<46} {sec:8.3f} s")
    verdict = "PASS" if times["tbmpc sets (subprocess)"] < 5.0 else "FAIL"
    print(f"target: tbmpc sets < 5 s including the MOAS -> {verdict}")


if __name__ == "__main__":
    main()
