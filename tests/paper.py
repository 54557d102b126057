"""Reference data shared by tests: the paper's published system (docs/design.md §3)."""

from __future__ import annotations

import numpy as np

A = np.array([[1.0, 0.049, 0.0524], [0.0, 0.97, 0.4294], [0.0, 0.0, 0.9389]])
B = np.array([[0.005], [0.01], [0.0695]])
K = -np.array([[0.5, 0.4, 1.0]])
TAU = 0.05
Q = np.diag([0.8, 1.2, 1.0])
R = np.array([[5.0]])
#: the paper's printed X̄ and Ū (read as H = [I; −I], docs/design.md §3)
XBAR_H = np.vstack([np.eye(3), -np.eye(3)])
XBAR_H_OFFSETS = np.array([1.3, 0.321, 0.094, 0.1, 0.321, 0.094])
UBAR = 0.332
CONFIG = "pipelines/ardrone2.yaml"


def residual_cloud(n: int = 3000, seed: int = 1) -> np.ndarray:
    """A residual-like cloud (uniform in a box, so its hull has ~100 vertices) of the paper's size."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * np.array([0.003, 0.02, 0.012])
