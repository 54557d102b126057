"""Benchmark: `tbmpc sweep-alpha-beta` over a 20 × 20 (α, β) grid (target: < 10 s on two cores).

Data: the bundled sample logs in data/ (ingested with pipelines/ardrone2.yaml)
when they exist, else a synthetic dataset of the same size from the paper's model.
Compares, in the same run:

* the fast path (tbmpc_cli.ident.sweep.sweep_alpha_beta) with 2 worker processes and with 1;
* the straightforward per-cell path (sweep_naive: each cell solves problem (12) on the full
  data, one process) — both give the same cells (checked below);
* running the stages per cell (identify + hull + `tbmpc sets`' design_sets, as a user would
  chain the commands) on a few cells, extrapolated to the grid.

Usage: .venv/bin/python benchmarks/sweep.py [--grid N] [--cells-pipeline K]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from tbmpc_cli.stages.sweep import tube_settings  # noqa: E402
from tbmpc_cli.core.config import load_config  # noqa: E402
from tbmpc_cli.stages.inputs import hull_options, load_inputs, select_axes  # noqa: E402
from tbmpc_cli.ident.coverage import disturbance_set  # noqa: E402
from tbmpc_cli.ident.identify import identify  # noqa: E402
from tbmpc_cli.ident.sweep import sweep_alpha_beta  # noqa: E402
from ident_helpers import sweep_naive  # noqa: E402
from tbmpc_cli.sets.design import design_sets  # noqa: E402
from tbmpc_cli.core.errors import TbmpcError  # noqa: E402

TARGET_S = 10.0


def dataset(cfg):
    logs = sorted(p for p in (ROOT / "data").glob("*") if p.suffix in (".mcap", ".bag") or p.is_dir())
    ident = [p for p in logs if "ident" in p.name]  # the identification flights, when named so
    logs = ident or logs
    if logs:
        return load_inputs(logs, cfg), f"sample logs {', '.join(p.name for p in logs)}"
    from ident_helpers import simulate_dataset

    return simulate_dataset(n=6000, noise=(1e-3, 4e-3, 2e-3), segments=10, seed=0), "synthetic (paper model, 2 × 6000 samples; data/ is empty)"


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=20)
    ap.add_argument("--cells-pipeline", type=int, default=4)
    args = ap.parse_args()
    cfg = load_config(ROOT / "pipelines" / "ardrone2.yaml")
    ds, what = dataset(cfg)
    axes = select_axes(ds, cfg, None)
    n = args.grid
    a = list(np.linspace(0.90, 0.99, n))
    b = list(np.linspace(0.90, 0.99, n))
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, os.cpu_count() = {os.cpu_count()}")
    print(f"python {platform.python_version()}, numpy {np.__version__}")
    print(f"data: {what}; {int(ds.pair_mask().sum()) * len(axes)} one-step pairs over axes {axes}")
    print(f"grid: {n} × {n} = {n * n} cells, epsilon = {cfg.sets.epsilon:g}")

    tube, hull = tube_settings(cfg), hull_options(cfg)  # the pipeline's tubes and W of a cell, as the sweep builds them
    fast2, t_fast2 = timed(lambda: sweep_alpha_beta(ds, tube, axes=axes, alphas=a, betas=b, jobs=2, hull=hull))
    fast1, t_fast1 = timed(lambda: sweep_alpha_beta(ds, tube, axes=axes, alphas=a, betas=b, jobs=1, hull=hull))
    naive, t_naive = timed(lambda: sweep_naive(ds, tube, axes=axes, alphas=a, betas=b, hull=hull))
    same = all(
        f.feasible == g.feasible and (f.z_position_width is None or abs(f.z_position_width - g.z_position_width) <= 1e-8 * f.z_position_width)
        for f, g in zip(fast2.cells, naive.cells)
    )

    cells = fast2.cells[:: max(1, len(fast2.cells) // args.cells_pipeline)][: args.cells_pipeline]
    t0 = time.perf_counter()
    for c in cells:
        m = identify(ds, alpha=c.alpha, beta=c.beta, axes=axes).model
        W = disturbance_set(ds, m, axes, trim_quantile=hull.trim_quantile, inflate=hull.inflate, coverage=hull.coverage).W
        try:
            design_sets(m, W, cfg.controller, cfg.constraints, cfg.sets)
        except TbmpcError:
            pass
    t_pipe = (time.perf_counter() - t0) / len(cells) * n * n

    best = fast2.best
    print(f"fast path, 2 processes:        {t_fast2:7.2f} s   ({t_fast2 / (n * n) * 1e3:.1f} ms/cell)")
    print(f"fast path, 1 process:          {t_fast1:7.2f} s")
    print(f"straightforward per cell (1):  {t_naive:7.2f} s   speed-up of the fast path on 2 cores: {t_naive / t_fast2:.1f}×")
    print(f"stages per cell (identify+hull+sets), extrapolated from {len(cells)} cells: {t_pipe:7.1f} s   ({t_pipe / t_fast2:.0f}×)")
    print(f"same cells (fast vs straightforward): {same}")
    if best is not None:
        print(f"chosen: alpha = {best.alpha:.4f}, beta = {best.beta:.4f}, width {best.z_position_width:.4f} m, "
              f"{sum(c.feasible for c in fast2.cells)} feasible cells")
    else:
        print("no feasible cell")
    print(f"target: 20 × 20 in < {TARGET_S:g} s on two cores: {'met' if t_fast2 < TARGET_S else 'NOT met'}"
          f" (load average {os.getloadavg()[0]:.1f} at the end: other work on the machine slows every figure)")
    return 0 if same else 1  # timings are reported, not asserted; differing cells are a bug


if __name__ == "__main__":
    raise SystemExit(main())
