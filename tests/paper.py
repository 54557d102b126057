"""Reference data shared by tests: the paper's published system (tbmpc_cli.core.paper) and a residual-like cloud."""

from __future__ import annotations

import numpy as np

from tbmpc_cli.core import paper as _paper

A, B, K, TAU, Q = _paper.A, _paper.B, _paper.K, _paper.TAU, _paper.Q
R = np.array([[_paper.R]])
#: the paper's printed X̄ and Ū (read as H = [I; −I], docs/design.md §3)
XBAR_H = np.vstack([np.eye(3), -np.eye(3)])
XBAR_H_OFFSETS = np.r_[_paper.XBAR_HI, -_paper.XBAR_LO]
UBAR = _paper.UBAR
CONFIG = "pipelines/ardrone2.yaml"


def residual_cloud(n: int = 3000, seed: int = 1) -> np.ndarray:
    """A residual-like cloud (uniform in a box, so its hull has ~100 vertices) of the paper's size."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * np.array([0.003, 0.02, 0.012])
