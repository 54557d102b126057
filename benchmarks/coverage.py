"""Benchmark: the coverage of W on a flight it never saw (README: `tbmpc hull`, coverage).

Three simulated identification flights (seeds 41, 42, 43 by default; `tbmpc simulate --scenario
identification --duration 90`, as the Makefile's `data` target makes the sample logs) are ingested
together with pipelines/ardrone2.yaml; the sweep chooses (α, β) with W calibrated to
``identification.coverage`` (the pipeline's path), and W is made on them with each coverage of
``--coverages`` (``none``: the plain hull). A fourth flight (seed 44) is the holdout: its residuals
under the same model, never used to build or calibrate W, are counted outside W and outside the
plain hull. Acceptance: with coverage 0.999 at most 0.3 % of the unseen flight's residuals lie
outside W.

Usage: .venv/bin/python benchmarks/coverage.py [--seeds 41,42,43,44] [--duration 90] [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tbmpc_cli.stages.sweep import tube_settings  # noqa: E402
from tbmpc_cli.core.config import load_config  # noqa: E402
from tbmpc_cli.ident.coverage import disturbance_set  # noqa: E402
from tbmpc_cli.stages.inputs import hull_options, load_inputs, select_axes  # noqa: E402
from tbmpc_cli.ident.identify import identify  # noqa: E402
from tbmpc_cli.ident.sweep import sweep_alpha_beta  # noqa: E402
from tbmpc_cli.stages.simulate import simulate_to_log  # noqa: E402

ACCEPT = 0.003


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="41,42,43,44", help="identification flights, the last one unseen")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--coverages", default="none,0.99,0.999,0.9995,1")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    cfg = load_config(ROOT / "pipelines" / "ardrone2.yaml")
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        logs = []
        for s in seeds:
            p = Path(tmp) / f"ident-seed{s}.mcap"
            simulate_to_log(cfg, "identification", s, args.duration, p)
            logs.append(p)
        ds, unseen = load_inputs(logs[:-1], cfg), load_inputs(logs[-1:], cfg)
        print(f"simulated and ingested {len(seeds)} flights of {args.duration:g} s in {time.perf_counter() - t:.1f} s "
              f"(identification: seeds {seeds[:-1]}, unseen: seed {seeds[-1]})")
        axes = select_axes(ds, cfg, None)
        ic = dataclasses.replace(cfg.identification, coverage=0.999, inflate=(0.0, 0.0, 0.0))
        t = time.perf_counter()
        c2 = dataclasses.replace(cfg, identification=ic)
        sw = sweep_alpha_beta(ds, tube_settings(c2), axes=axes, alphas=ic.sweep.grid("alpha"), betas=ic.sweep.grid("beta"),
                              hull=hull_options(c2), jobs=args.jobs)
        best = sw.require_best()
        print(f"sweep with coverage 0.999: α = {best.alpha:g}, β = {best.beta:g} of {len(sw.cells)} cells "
              f"({sum(c.feasible for c in sw.cells)} feasible) in {time.perf_counter() - t:.1f} s")
        model = identify(ds, alpha=best.alpha, beta=best.beta, axes=axes).model
        print(f"{'coverage':>9} {'margin θ·σ [pos, vel, tilt]':>34} {'block outside W':>16} {'plain':>7} "
              f"{'unseen outside W':>22} {'plain hull':>20}")
        ok = True
        for text in args.coverages.split(","):
            p = None if text == "none" else float(text)
            t = time.perf_counter()
            d = disturbance_set(ds, model, axes, coverage=p, holdout=unseen)
            dt = time.perf_counter() - t
            c = d.coverage or {}
            b, h = c["block"], c["holdout"]
            margin = "[" + ", ".join(f"{v:.2e}" for v in d.inflate) + "]"
            print(f"{text:>9} {margin:>34} {b['outside']:>7} ({100 * b['outside_fraction']:.3f} %) {b['plain_outside']:>7} "
                  f"{h['outside']:>5}/{h['n']} ({100 * h['outside_fraction']:.3f} %) "
                  f"{h['plain_outside']:>5} ({100 * h['plain_outside_fraction']:.3f} %)   [{dt:.2f} s]")
            if p == 0.999:
                ok = h["outside_fraction"] <= ACCEPT
                print(f"          acceptance (coverage 0.999: unseen outside W <= {100 * ACCEPT:.1f} %): "
                      f"{'PASS' if ok else 'FAIL'} — {100 * h['outside_fraction']:.3f} % vs plain hull "
                      f"{100 * h['plain_outside_fraction']:.3f} %")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
