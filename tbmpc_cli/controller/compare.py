"""The two online laws side by side, for the report: which waypoints each accepts.

For each law (``tracking``, ``paper``) the controller is reset at rest at n
points spread over the interior of the tracking law's admissible range, and a
jump to each of the n points is asked for with ``set_reference``: n² jumps.
The tracking law accepts every one by construction (its QP's constraints do not
depend on the waypoint); the paper law accepts a jump only when QP (10) with
λ(X_r) X̄f(0) ⊕ {X_r} is feasible from the current nominal state, which fails
for long jumps and near the edges of X̄ where λ(X_r) shrinks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.controller.runtime import TubeMPC


@dataclass(frozen=True)
class LawAcceptance:
    law: str
    waypoint_range: tuple[float, float]
    accepted: int
    asked: int
    #: the longest accepted jump [m]
    longest: float


def jump_grid(art: TubeDesign, n: int = 13) -> np.ndarray:
    """n points spread over the interior of the tracking law's admissible range (its ends excluded),
    whichever law ``art`` flies."""
    lo, hi = art.tracking.theta_lo, art.tracking.theta_hi
    return np.linspace(lo, hi, n + 2)[1:-1]


def law_acceptance(art: TubeDesign, law: str, n: int = 13) -> LawAcceptance:
    """The n² jumps from rest of the module docstring under ``law`` (untimed, deterministic)."""
    a = dataclasses.replace(art.without_time_limit(), law=law)
    ctl = TubeMPC(a, axis=a.axes[0])
    pts = jump_grid(art, n)
    accepted, longest = 0, 0.0
    for p in pts:
        for q in pts:
            try:
                ctl.reset([p, 0.0, 0.0], reference=float(p))
                ctl.set_reference(float(q))
            except ValueError:
                continue
            accepted += 1
            longest = max(longest, abs(float(q - p)))
    return LawAcceptance(law=law, waypoint_range=ctl.waypoint_range, accepted=accepted, asked=len(pts) ** 2,
                         longest=longest)
