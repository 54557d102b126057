"""The evidence ``tbmpc inspect`` reads from the motion: which frame and up axis the data support,
and which command field drives which tilt with which sign.

Frame candidates (:data:`CANDIDATES`): ENU with the up axis z, y or x
(``M = Π(up_axis)``, :func:`tbmpc_cli.logs.states.frame_matrix`, body ``B = Mᵀ``), and NED with an
FRD body (``M = [[0, 1, 0], [1, 0, 0], [0, 0, −1]]``, ``B = diag(1, −1, −1)``). Under each,
``p = M p_raw`` and ``R = M R_raw B`` on a uniform grid (step :data:`GRID_DT`; positions by
the local quadratic fit of :mod:`.states`, attitudes by nlerp), and three tests:

1. **gravity in the attitude**: the body z axis of a multirotor points up, within its tilt of
   the vertical; ``R₃₃ = cos(tilt)``. A candidate whose median tilt over the log exceeds
   :data:`MAX_TILT`, or whose median tilt at rest (speed below :data:`REST_SPEED`) exceeds
   :data:`MAX_REST_TILT`, is rejected: a rest attitude is a pure rotation about the true
   vertical, so this tells the up axis whenever the heading at rest is not zero;
2. **tilt drives the acceleration**: in the heading frame of each sample's own yaw a positive
   tilt (pitch on x, minus roll on y) accelerates along the positive axis, ``v̇ ≈ g tan(tilt)``
   less drag. The correlation of ``g tan(tilt)`` with the acceleration (the derivative of the
   velocity by a second local quadratic fit, half-width :data:`ACCEL_HALF_WIDTH`) is high and
   positive on both axes only in the right frame: a NED log read as ENU gives negative
   correlations (up is down, the body's z axis points down), a wrong up axis none;
3. **the vertical spread**: the RMS speed along the candidate's vertical against the
   horizontal one (a flight holds its height while it moves), reported.

The frame chosen is the non-rejected candidate with the largest ``min(corr_x, corr_y)``; it
is *supported* when that exceeds :data:`MIN_SUPPORT`.

Command signs: every candidate command field, zero-order held on the grid, is correlated with
each heading-frame tilt shifted by a lag in [0, :data:`MAX_LAG`] s (the tilt follows its
reference through the attitude loop and the link delay); each axis takes the field (a
different one per axis) with the largest |correlation| at its best lag, and the sign of that
correlation is the sign of the field path (``-pitch_body``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from tbmpc_cli.logs.states import (FRD_TO_FLU, NED_TO_ENU, frame_matrix, heading_tilts, local_quadratic, nlerp,
                                   rotate_to_heading, world_attitude, yaw_of)
from tbmpc_cli.logs.timebase import hold_index

GRID_DT = 0.05
#: half-width of the position fit [s] (velocity) and of the velocity fit (acceleration)
VELOCITY_HALF_WIDTH = 0.1
ACCEL_HALF_WIDTH = 0.15
#: a candidate whose median tilt of the body z axis from its vertical is larger is rejected [rad]
MAX_TILT = 0.6
#: "at rest": horizontal and vertical speed below this [m/s]
REST_SPEED = 0.05
#: ... where a multirotor is level: a candidate whose median tilt at rest is larger is rejected [rad]
MAX_REST_TILT = 0.25
MIN_SUPPORT = 0.5
MAX_LAG = 1.0
#: a command field correlated this weakly with every tilt is not suggested
MIN_COMMAND_CORR = 0.3
GRAVITY = 9.81



@dataclass(frozen=True)
class Candidate:
    frame: str
    up_axis: str
    M: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)

    @property
    def name(self) -> str:
        return "ned" if self.frame == "ned" else f"enu, up {self.up_axis}"


def _enu(up: str) -> Candidate:
    M = frame_matrix(up, (1.0, 1.0, 1.0))
    return Candidate("enu", up, M, M.T.copy())


CANDIDATES = (_enu("z"), _enu("y"), _enu("x"), Candidate("ned", "z", NED_TO_ENU, FRD_TO_FLU))


@dataclass
class Motion:
    """Position, attitude (and optional velocity) of one log in raw coordinates, times in seconds."""

    t_p: np.ndarray
    p: np.ndarray
    t_q: np.ndarray
    #: quaternions x, y, z, w (normalised)
    q: np.ndarray
    t_v: Optional[np.ndarray] = None
    v: Optional[np.ndarray] = None


@dataclass
class Grid:
    """The motion on the grid under one candidate: heading-frame tilts and accelerations."""

    t: np.ndarray
    tilt: np.ndarray  # (n, 2)
    acc: np.ndarray  # (n, 2)
    speed: np.ndarray  # (n,) horizontal
    vz: np.ndarray
    cos_tilt: np.ndarray


@dataclass
class FrameScore:
    candidate: Candidate
    corr: tuple[float, float]
    median_tilt: float
    rest_tilt: Optional[float]
    rest_samples: int
    vertical_rms: float
    horizontal_rms: float
    rejected: str = ""
    #: the motion on the grid under this candidate (the command correlations use the chosen one's)
    grid: Optional[Grid] = field(default=None, repr=False, compare=False)

    @property
    def score(self) -> float:
        return -np.inf if self.rejected else min(self.corr)

    def summary(self) -> dict:
        return {"frame": self.candidate.frame, "up_axis": self.candidate.up_axis, "corr_x": self.corr[0],
                "corr_y": self.corr[1], "median_tilt_rad": self.median_tilt, "rest_tilt_rad": self.rest_tilt,
                "rest_samples": self.rest_samples, "vertical_speed_rms": self.vertical_rms,
                "horizontal_speed_rms": self.horizontal_rms, "rejected": self.rejected or None}


@dataclass
class RawGrid:
    """What every candidate shares: the velocity and acceleration (n, 3) and the attitude (n, 4:
    x, y, z, w) on the grid in raw coordinates. ``M`` is linear (a signed permutation), so the
    fits and the interpolation are made once, and each candidate rotates their results."""

    t: np.ndarray
    v: np.ndarray
    a: np.ndarray
    q: np.ndarray


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10:
        return 0.0
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else 0.0


def grid_times(m: Motion) -> np.ndarray:
    start = max(m.t_p[0], m.t_q[0], *(() if m.t_v is None else (m.t_v[0],)))
    end = min(m.t_p[-1], m.t_q[-1], *(() if m.t_v is None else (m.t_v[-1],)))
    if end - start < 20 * GRID_DT:
        return np.zeros(0)
    return start + GRID_DT * np.arange(int((end - start) / GRID_DT) + 1)


def raw_grid(m: Motion, tg: np.ndarray) -> RawGrid:
    """The motion at the grid times ``tg`` in raw coordinates (:class:`RawGrid`, module docstring)."""
    if m.v is not None and m.t_v is not None:
        v = np.stack([np.interp(tg, m.t_v, m.v[:, i]) for i in range(3)], axis=1)
    else:
        _, v, used = local_quadratic(m.t_p, m.p, tg, VELOCITY_HALF_WIDTH)
        v[used < 3] = np.nan
    _, a, _ = local_quadratic(tg, np.nan_to_num(v), tg, ACCEL_HALF_WIDTH)
    return RawGrid(tg, v, a, nlerp(m.q, m.t_q, tg))


def on_grid(raw: RawGrid, c: Candidate) -> Grid:
    """Heading-frame tilts and accelerations on the grid under candidate ``c`` (module docstring)."""
    vw, aw = raw.v @ c.M.T, raw.a @ c.M.T
    R = world_attitude(raw.q, c.M, c.B)
    ah = rotate_to_heading(aw, yaw_of(R))
    return Grid(raw.t, heading_tilts(R), ah[:, :2], np.hypot(vw[:, 0], vw[:, 1]), vw[:, 2],
                np.clip(R[:, 2, 2], -1.0, 1.0))


def score_frame(raw: RawGrid, c: Candidate) -> FrameScore:
    g = on_grid(raw, c)
    tilt = np.arccos(g.cos_tilt)
    rest = (g.speed < REST_SPEED) & (np.abs(g.vz) < REST_SPEED)
    corr = tuple(_corr(GRAVITY * np.tan(g.tilt[:, i]), g.acc[:, i]) for i in range(2))
    fs = FrameScore(c, corr, float(np.median(tilt)), float(np.median(tilt[rest])) if rest.sum() >= 5 else None,
                    int(rest.sum()), float(np.sqrt(np.nanmean(g.vz ** 2))), float(np.sqrt(np.nanmean(g.speed ** 2))),
                    grid=g)
    if fs.median_tilt > MAX_TILT:
        fs.rejected = (f"the body z axis is {np.degrees(fs.median_tilt):.0f}° from this vertical (median): "
                       "not a hovering multirotor's attitude")
    elif fs.rest_tilt is not None and fs.rest_tilt > MAX_REST_TILT:
        fs.rejected = (f"at rest the body z axis is {np.degrees(fs.rest_tilt):.0f}° from this vertical: "
                       "a rest attitude is a rotation about the true vertical only")
    return fs


def choose_frame(m: Motion) -> tuple[Optional[FrameScore], list[FrameScore]]:
    """(the chosen candidate's score or None, every candidate's score) (module docstring)."""
    tg = grid_times(m)
    if len(tg) == 0:
        return None, []
    raw = raw_grid(m, tg)
    scores = [score_frame(raw, c) for c in CANDIDATES]
    best = max(scores, key=lambda s: s.score)
    return (None if best.rejected else best), scores


@dataclass
class FieldCorr:
    topic: str
    path: str
    corr: float
    lag: float


def lagged_corr(u: np.ndarray, tilt: np.ndarray, dt: float = GRID_DT) -> tuple[float, float]:
    """(correlation, lag [s]) of ``u(t)`` with ``tilt(t + lag)`` at the lag in [0, MAX_LAG] with the largest |corr|."""
    best = (0.0, 0.0)
    for k in range(int(round(MAX_LAG / dt)) + 1):
        a, b = (u, tilt) if k == 0 else (u[:-k], tilt[k:])
        c = _corr(a, b)
        if abs(c) > abs(best[0]):
            best = (c, k * dt)
    return best


def command_correlations(grid: Grid, fields: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]) -> dict[str, list[FieldCorr]]:
    """Per axis ("x", "y") every candidate field's best lagged correlation with that axis' tilt,
    strongest first. ``fields``: (topic, path) -> (times, values) of numeric command candidates."""
    out: dict[str, list[FieldCorr]] = {"x": [], "y": []}
    for (topic, path), (t, v) in fields.items():
        if len(t) < 10 or not np.all(np.isfinite(v)) or np.ptp(v) == 0:
            continue
        j = hold_index(t, grid.t)
        ok = j >= 0
        if ok.sum() < 20:
            continue
        u = np.where(ok, v[np.maximum(j, 0)], np.nan)
        for i, axis in enumerate(("x", "y")):
            c, lag = lagged_corr(u, grid.tilt[:, i])
            out[axis].append(FieldCorr(topic, path, c, lag))
    for axis in out:
        out[axis].sort(key=lambda f: -abs(f.corr))
    return out


def assign_axes(corrs: dict[str, list[FieldCorr]]) -> dict[str, Optional[FieldCorr]]:
    """One field per axis, of one topic, different fields, maximising the sum of |corr| over the axes."""
    best: tuple[float, dict[str, Optional[FieldCorr]]] = (-1.0, {"x": None, "y": None})
    for fx in corrs["x"][:20] or [None]:
        for fy in corrs["y"][:20] or [None]:
            if fx is not None and fy is not None and (fx.path == fy.path or fx.topic != fy.topic):
                continue
            total = (abs(fx.corr) if fx else 0.0) + (abs(fy.corr) if fy else 0.0)
            if total > best[0]:
                best = (total, {"x": fx, "y": fy})
    return best[1]
