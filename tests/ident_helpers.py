"""Synthetic data for the identification tests (plain functions imported by tests/test_ident_*.py; the
shared fixtures are in tests/conftest.py)."""

from __future__ import annotations

import numpy as np

from typing import Sequence

from tbmpc_cli.core import paper
from tbmpc_cli.ident.identify import (Regression, assemble, bounded_lsq, pair_axes, row_data, row_upper, solve_direct,
                                     trim_columns, usable_pairs)
from tbmpc_cli.ident.sweep import HullOptions, SweepResult, TubeSettings, check_grid, evaluate_cell
from tbmpc_cli.logs.dataset import Dataset

#: the paper's published model (tbmpc_cli.core.paper)
PAPER_A, PAPER_B, PAPER_K = paper.A, paper.B, paper.K


def simulate_dataset(
    A: np.ndarray = PAPER_A,
    B: np.ndarray = PAPER_B,
    *,
    n: int = 2000,
    noise: tuple[float, float, float] = (1e-4, 1e-3, 1e-3),
    segments: int = 6,
    seed: int = 0,
    tau: float = 0.05,
    axes: tuple[str, ...] = ("x", "y"),
    trim: dict[str, np.ndarray] | None = None,
) -> Dataset:
    """A dataset from X⁺ = A X + B U + c_a + W, U = K X + random steps (both axes, ``segments`` equal
    segments); ``trim`` gives c_a per axis (default 0)."""
    rng = np.random.default_rng(seed)
    seg = np.repeat(np.arange(segments), int(np.ceil(n / segments)))[:n]
    X, U = {}, {}
    for a in axes:
        x = np.zeros((n, 3))
        u = np.zeros(n)
        step = 0.0
        for k in range(n - 1):
            if k % 15 == 0:
                step = rng.uniform(-0.4, 0.4)
            u[k] = float(np.clip(PAPER_K[0] @ x[k] + step, -1, 1))
            x[k + 1] = A @ x[k] + B[:, 0] * u[k] + rng.normal(0, noise) + (0.0 if trim is None else trim[a])
        u[-1] = u[-2]
        X[a], U[a] = x, u
    return Dataset(t=np.arange(n) * tau, segment=seg, valid=np.ones(n, bool), X=X, U=U, tau=tau)


def sweep_naive(
    ds: Dataset,
    tube: TubeSettings,
    *,
    axes: Sequence[str],
    alphas: Sequence[float],
    betas: Sequence[float],
    hull: HullOptions = HullOptions(),
    trim: bool = True,
) -> SweepResult:
    """The test oracle of :func:`tbmpc_cli.ident.sweep.sweep_alpha_beta` (and the benchmark's baseline):
    the straightforward path, every cell solves the three rows of (12) on the full data (with one free
    trim intercept per axis and row when ``trim``, as the sweep does by default)."""
    a, b = check_grid(alphas, betas)
    hull = hull.with_folds(ds, axes)
    X, U, Xn = usable_pairs(ds, axes)
    Regression.from_pairs(X, U, Xn, where=str(ds.path or "dataset"))  # the same sample and excitation checks
    data = [row_data(X, U, Xn, r) for r in range(3)]
    T = trim_columns(pair_axes(ds, axes), len(axes)) if trim else np.zeros((len(U), 0))
    cells = []
    for al in a:
        for be in b:
            theta = []
            for r, (Phi, y) in enumerate(data):
                up = row_upper(r, al, be)
                if T.shape[1] == 0:
                    theta.append(solve_direct(Phi, y, up))
                    continue
                full = bounded_lsq(np.hstack([Phi, T]), y, np.concatenate([up, np.full(T.shape[1], np.inf)]),
                                   np.concatenate([np.zeros(len(up)), np.full(T.shape[1], -np.inf)]))
                theta.append(full[:len(up)])
            A, B = assemble(theta)
            cloud = np.column_stack([y - Phi @ th for (Phi, y), th in zip(data, theta)])
            cells.append(evaluate_cell(al, be, A, B, cloud, tube, hull))
    return SweepResult(alphas=a, betas=b, cells=cells, axes=list(axes), n_pairs=len(U), hull=hull, epsilon=tube.sets.epsilon)
