"""The nominal trajectory X̄_k, Ū_k of a validation flight, on the dataset's τ grid.

Logged: ``/tbmpc/nominal`` (std_msgs/Float64MultiArray, data = X̄ of x (3),
X̄ of y (3), Ū of x, Ū of y — X̄_k before step k and the move Ū_k of that step)
is aligned to the grid by time.

Rebuilt: the nominal system (4) does not depend on measurements — X̄_{k+1} =
A X̄_k + B Ū_k with Ū_k the first move of QP (10) at X̄_k for the tracked
waypoint — so it is replayed exactly from ``/tbmpc/reference``
(geometry_msgs/PointStamped: per heading axis when ``frame_id`` is "heading",
as tbmpc's flights log it, else world coordinates rotated by the flight's yaw) with the runtime itself
(:class:`tbmpc_cli.controller.runtime.TubeMPC`), starting each control phase
(a run of steps after an auto-hover pause, where the runtime is reset) from
X̄_0 — the first logged nominal state of the phase when the log has one, else
the measured state there (the runtime's reset rule nominal := x0; then the
rebuilt X̄ differs from the flown one by the difference between the two
state estimates at the reset instant, which the report states).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.replay.errors import ReplayError

NOMINAL_TOPIC = "/tbmpc/nominal"
REFERENCE_TOPIC = "/tbmpc/reference"
#: header.frame_id of a waypoint given per heading axis (anything else is world coordinates)
HEADING_FRAME = "heading"
NOMINAL_LAYOUT = {"x": (slice(0, 3), 6), "y": (slice(3, 6), 7)}


def align(grid_t: np.ndarray, msg_t: np.ndarray, tau: float, what: str) -> np.ndarray:
    """Grid index of each message (time within τ/4 of a grid time), −1 where none is."""
    if len(grid_t) == 0:
        return np.full(len(msg_t), -1)
    j = np.clip(np.searchsorted(grid_t, msg_t), 1, len(grid_t) - 1) if len(grid_t) > 1 else np.zeros(len(msg_t), int)
    if len(grid_t) > 1:
        j = np.where(np.abs(grid_t[j - 1] - msg_t) <= np.abs(grid_t[j] - msg_t), j - 1, j)
    ok = np.abs(grid_t[j] - msg_t) <= tau / 4
    if np.any(np.diff(j[ok]) == 0):
        raise ReplayError(f"topic '{what}': two messages fall on one grid step (τ = {tau:g} s); is τ the controller's period?")
    return np.where(ok, j, -1)


def heading_frame(xy_world: np.ndarray, yaw: float) -> np.ndarray:
    """World (x, y) to the heading frame of :mod:`tbmpc_cli.logs.record`."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([c * xy_world[:, 0] + s * xy_world[:, 1], -s * xy_world[:, 0] + c * xy_world[:, 1]])


@dataclass
class Nominal:
    Xbar: dict[str, np.ndarray]  # axis -> (K, 3)
    Ubar: dict[str, np.ndarray]  # axis -> (K,)
    reference: dict[str, np.ndarray]  # axis -> (K,), NaN where no reference
    controlled: np.ndarray  # (K,) bool
    source: str  # "logged" or "rebuilt"


def logged_nominal(K: int, idx: np.ndarray, data: np.ndarray, axes: tuple[str, ...]) -> tuple[dict, dict, np.ndarray]:
    """Place the ``/tbmpc/nominal`` rows on the grid (idx from :func:`align`)."""
    if data.ndim != 2 or data.shape[1] != 8:
        raise ReplayError(f"topic '{NOMINAL_TOPIC}': expected 8 numbers per message (X̄x, X̄y, Ūx, Ūy), got {data.shape[1:]}")
    ok = idx >= 0
    controlled = np.zeros(K, dtype=bool)
    controlled[idx[ok]] = True
    Xbar, Ubar = {}, {}
    for a in axes:
        xs, us = NOMINAL_LAYOUT[a]
        Xbar[a] = np.full((K, 3), np.nan)
        Ubar[a] = np.full(K, np.nan)
        Xbar[a][idx[ok]] = data[ok, xs]
        Ubar[a][idx[ok]] = data[ok, us]
    return Xbar, Ubar, controlled


def phase_starts(controlled: np.ndarray) -> np.ndarray:
    """First step of each run of controlled steps (the runtime is reset there)."""
    prev = np.r_[False, controlled[:-1]]
    return controlled & ~prev


def rebuild_nominal(
    art: TubeDesign, axis: str, reference: np.ndarray, controlled: np.ndarray, X0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Replay the nominal system (4) with the runtime: X̄_k, Ū_k on the controlled steps.

    ``X0`` (K, 3) holds X̄_0 at each phase start (other rows unused).
    """
    from tbmpc_cli.controller.runtime import TubeMPC

    ctl = TubeMPC(art.without_time_limit(), axis=axis)  # replayed time is not wall time
    n = len(controlled)
    Xbar, Ubar = np.full((n, 3), np.nan), np.full(n, np.nan)
    starts = phase_starts(controlled)
    for k in np.flatnonzero(controlled):
        r = float(reference[k])
        if not np.isfinite(r):
            raise ReplayError(f"topic '{REFERENCE_TOPIC}': no waypoint at grid step {k} of a controlled phase")
        try:
            if starts[k]:
                ctl.reset(X0[k], reference=r)
            elif abs(r - ctl.reference) > 1e-9:
                ctl.set_reference(r)
        except ValueError as err:
            raise ReplayError(f"topic '{REFERENCE_TOPIC}': the controller refuses waypoint {r:g} on axis {axis} "
                              f"at grid step {k} ({err}); was this flight flown with this controller?") from err
        Xbar[k] = ctl.nominal_state
        ctl.step(Xbar[k])  # the nominal system does not depend on the measurement
        Ubar[k] = ctl.nominal_input
    return Xbar, Ubar
