"""The control policy a simulated flight is flown with.

A policy is called at every control instant (period τ) of an active phase of
the flight, with the estimated state X_meas per axis of the CONTROL frame
(``"x"``, ``"y"``: arrays [position, velocity, tilt], the world turned by the
fixed control yaw ψ_c, tbmpc_cli.core.frames) and the scheduled waypoint per
control axis (X_r = [r, 0, 0]). It returns U per control axis; the simulator adds
the scenario's excitation, turns the pair into the body set-points of the yaw
ψ̂ the estimator measured (``frames.to_body(u_c, ψ̂, ψ_c)``), clips each to
[−1, 1] (the firmware's range) and sends them. Note that an exactly all-zero
command engages the AR.Drone's auto-hover.

Required::

    reset(states, references) -> None       # start of an active phase (after every hover phase)
    command(t, states, references) -> {"x": U_x, "y": U_y}

Optional hooks, used for logging when present (docs/design.md §2)::

    reference() -> {"x": r_x, "y": r_y}     # the waypoint actually tracked (may lag the schedule,
                                            # e.g. while a new one is not admissible): /tbmpc/reference
    nominal() -> {"x": (X̄_k (3,), Ū_k), "y": (...)}   # the nominal state and move of the last
                                            # command: /tbmpc/nominal

The controller stage implements it with TubeMPC (X̄ before the step, Ū of the step).
"""

from __future__ import annotations

from typing import Mapping, Protocol, runtime_checkable

import numpy as np

States = Mapping[str, np.ndarray]
References = Mapping[str, float]


@runtime_checkable
class Policy(Protocol):
    def reset(self, states: States, references: References) -> None: ...

    def command(self, t: float, states: States, references: References) -> Mapping[str, float]: ...


class LinearFeedback:
    """The paper's identification law U = K (X_meas − X_r), X_r = [r, 0, 0], per control axis (§4.3)."""

    def __init__(self, K: tuple[float, float, float] | np.ndarray) -> None:
        self.K = np.asarray(K, dtype=float).reshape(3)

    def reset(self, states: States, references: References) -> None:
        return None

    def command(self, t: float, states: States, references: References) -> dict[str, float]:
        out: dict[str, float] = {}
        for axis, X in states.items():
            err = np.asarray(X, dtype=float).copy()
            err[0] -= references[axis]
            out[axis] = float(self.K @ err)
        return out
