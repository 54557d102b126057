"""The tube guarantee (Mayne, Seron & Raković 2005, Prop. 2; for the tracking law Limon et al.
2010, Theorem 1): on the identified linear model X⁺ = A X + B U + W with W_k ∈ W, the runtime
keeps X ∈ X, U ∈ U and X − X̄ ∈ Z for every disturbance sequence, from every initial state where
the nominal QP is feasible — for both laws; the tracking law with far waypoint jumps anywhere in
the admissible range.

Disturbances: W's vertices, interior points (random convex combinations), and an adversary
that at each step picks the vertex pushing the next state hardest toward its closest
constraint (or pushing U toward its bound). Reference changes along the way, refused ones
included. Z membership is exact (LP over the generators of (1 − α)⁻¹ ⊕ A_K^i W).
The longer version is ``benchmarks/controller.py --guarantee``.
"""

from __future__ import annotations

import numpy as np
import pytest

import controller_helpers as h
from tbmpc_cli import TubeMPC
from tbmpc_cli.core.design import TubeDesign


def run_episodes(art: TubeDesign, episodes: int, steps: int, seed: int, w_scale: float = 1.0) -> dict[str, float]:
    """Closed-loop episodes on the model with disturbances from ``w_scale`` W; returns violation
    counts (all zero for w_scale <= 1) and how much of Z the errors used (max over Z's faces)."""
    rng = np.random.default_rng(seed)
    V = art.W.vertices
    Hx, hx = art.X.H, art.X.h
    u_max = float(art.U.h[0])
    Z = art.mrpi
    ctl = TubeMPC(art, axis="x")
    counts = {"episodes": 0, "steps": 0, "x_violations": 0, "u_violations": 0, "tube_violations": 0, "refused": 0,
              "clipped": 0, "jumps": 0}
    lo, hi = ctl.waypoint_range
    usage = 0.0
    Zo = art.Z
    while counts["episodes"] < episodes:
        x0 = rng.uniform([-0.2, -0.3, -0.12], [1.4, 0.3, 0.12])
        try:
            ctl.reset(x0, reference=float(rng.uniform(lo, hi)))
        except ValueError:
            continue  # not in the feasible region: not an initial state of the guarantee
        counts["episodes"] += 1
        mode = counts["episodes"] % 3  # 0 vertices, 1 interior, 2 adversarial
        x = x0.copy()
        errors = np.empty((steps, 3))
        for k in range(steps):
            if k % 150 == 149:
                # tracking: a far jump anywhere in the admissible range; paper: a step of up to 0.4 m
                r = rng.uniform(lo, hi) if art.law == "tracking" else np.clip(ctl.reference + rng.uniform(-0.4, 0.4), lo, hi)
                try:
                    ctl.set_reference(float(r))
                    counts["jumps"] += 1
                except ValueError:
                    counts["refused"] += 1
            errors[k] = x - ctl.nominal_state
            u = ctl.step(x)
            counts["u_violations"] += abs(u) > u_max + 1e-12
            counts["clipped"] += ctl.last.clipped
            x_next = art.A @ x + art.B[:, 0] * u
            if mode == 0:
                w = V[rng.integers(len(V))]
            elif mode == 1:
                lam = rng.dirichlet(np.ones(len(V)))
                w = lam @ V
            else:
                slack = (hx - Hx @ x_next) / (hx - Hx @ np.zeros(3) + 1e-9)
                i = int(np.argmin(slack))
                d = Hx[i] if rng.random() < 0.8 else -art.K[0] * np.sign(u)  # toward X's edge or U's bound
                w = V[np.argmax(V @ d)]
            x = x_next + w_scale * w
            counts["x_violations"] += bool(np.any(Hx @ x > hx + 1e-12))
        counts["tube_violations"] += int(np.sum(~Z.contains(errors, tol=1e-9)))
        usage = max(usage, float(np.max((errors @ Zo.H.T) / Zo.h)))
        counts["steps"] += steps
    counts["tube_usage"] = usage
    return counts


@pytest.mark.parametrize("law", ["tracking", "paper"])
def test_tube_guarantee_100_episodes_600_steps(law):
    art = h.law_controller(law)
    counts = run_episodes(art, episodes=100, steps=600, seed=5)
    print(counts)
    assert counts["steps"] == 60_000
    assert counts["x_violations"] == 0
    assert counts["u_violations"] == 0 and counts["clipped"] == 0
    assert counts["tube_violations"] == 0
    assert counts["tube_usage"] > 0.6  # the adversary does push the error toward the edge of Z
    if law == "tracking":
        assert counts["refused"] == 0 and counts["jumps"] == 400  # 4 per episode (steps 149, 299, 449, 599)


def test_the_check_has_teeth_disturbances_outside_W_leave_the_tube():
    art = h.law_controller()
    counts = run_episodes(art, episodes=6, steps=300, seed=6, w_scale=1.6)
    assert counts["tube_violations"] > 0 and counts["tube_usage"] > 1.0
