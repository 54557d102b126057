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

A starter config's numbers, from the ingested dataset (its states are in the control frame: the
world axes turned by ``log.control_yaw``, and U is in the command's own unit):

* **airborne samples** (:func:`airborne`): those the ingest did not flag ``ground`` or
  ``takeoff_landing`` (its airborne detection: heights above the ground level today, and any
  other detector the config's ``log.airborne`` names, without a change here); when fewer than
  :data:`MIN_AIRBORNE` remain, every sample;
* **the envelope** (:func:`flight_envelope`): the extent of the position over both axes (X's
  position bound is shared by the axes), and per axis the :data:`ENVELOPE_PERCENTILE`-th
  percentile and the largest value of |v|, |tilt| and |U|;
* **the bounds** (:func:`starter_bounds`): the position range is the extent widened on each side
  by :data:`POSITION_MARGIN_FRACTION` of its span plus :data:`POSITION_MARGIN_FIXED` m (a
  validation flight of the same kind wanders as far again, and the tube Z takes its width off
  each side of X), rounded outwards to a twentieth of its order of magnitude; the velocity,
  tilt and input bounds are :data:`ENVELOPE_FACTOR` times the largest per-axis percentile and at
  least the largest value seen (so the identification flight itself lies in X and U), rounded up
  to two significant digits, the tilt capped at :data:`MAX_TILT_BOUND` rad and an input in
  radians or in fractions of a tilt limit at :data:`MAX_INPUT_BOUND`;
* **the unconstrained fit** (:func:`free_fit`): ordinary least squares of the velocity row
  ``v⁺ = a_v v + a_vφ φ + b_v U + c`` and the tilt row ``φ⁺ = a_φ φ + b_φ U + c`` on the usable
  pairs of both axes (each axis its own constant c: a trim offset), no bounds, no signs imposed;
* **the (α, β) grid** (:func:`grid_around`): the template's ``[lo, hi, count]`` is kept when the
  fitted a_v (a_φ) lies at least one grid step inside it; otherwise a grid of the same step and
  count (at least 5 values) is placed with the fitted value nearest three quarters of it (the
  sweep tightens α and β below the fit), its values multiples of the step, shifted into [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.logs.flags import GROUND, TAKEOFF_LANDING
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
    # the correlation over the samples that move: a vehicle on the ground sits tilted with no acceleration
    mv = ~rest if (~rest).sum() >= 20 else np.ones(len(rest), dtype=bool)
    corr = tuple(_corr(GRAVITY * np.tan(g.tilt[mv, i]), g.acc[mv, i]) for i in range(2))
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
    strongest first. ``fields``: (topic, path) -> (times, values) of numeric command candidates.
    Samples at rest (horizontal and vertical speed below :data:`REST_SPEED`: on the ground, where a
    vehicle sits tilted whatever it is commanded, or in a still hover) are left out, unless fewer than
    20 samples move."""
    out: dict[str, list[FieldCorr]] = {"x": [], "y": []}
    moving = (grid.speed >= REST_SPEED) | (np.abs(grid.vz) >= REST_SPEED)
    if moving.sum() < 20:
        moving = np.ones(len(grid.t), dtype=bool)
    for (topic, path), (t, v) in fields.items():
        if len(t) < 10 or not np.all(np.isfinite(v)) or np.ptp(v) == 0:
            continue
        j = hold_index(t, grid.t)
        ok = (j >= 0) & moving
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


# --------------------------------------------------------------------------- a starter config's numbers

#: fewer airborne samples than this: the envelope is taken over every sample
MIN_AIRBORNE = 20
#: the flight zone is the airborne extent widened on each side by this fraction of its span ...
POSITION_MARGIN_FRACTION = 0.25
#: ... plus this [m]
POSITION_MARGIN_FIXED = 0.5
#: the velocity, tilt and input bounds are ENVELOPE_FACTOR times this percentile of |.| (per axis, the largest)
ENVELOPE_PERCENTILE = 99.0
ENVELOPE_FACTOR = 1.5
#: the tilt bound never exceeds this [rad] (the model is a small-angle one)
MAX_TILT_BOUND = 1.0
#: an input in radians or in fractions of a tilt limit never exceeds this
MAX_INPUT_BOUND = 1.0
#: the smallest bounds written (a motionless log would give 0, which X and U refuse)
MIN_BOUNDS = {"velocity": 0.05, "angle": 0.01, "input": 0.01}
#: the quantities of the envelope: the state column of each (the input is U)
QUANTITIES = {"velocity": 1, "angle": 2, "input": None}


def airborne(ds: Dataset) -> np.ndarray:
    """(K,) bool: the samples the ingest did not flag ``ground`` or ``takeoff_landing`` (module docstring)."""
    flags = ds.extra.get("flags")
    if flags is None:
        return np.ones(len(ds.t), dtype=bool)
    return (np.asarray(flags, dtype=np.int64) & (GROUND | TAKEOFF_LANDING)) == 0


@dataclass
class Envelope:
    """What a dataset's airborne samples span (module docstring)."""

    n: int
    #: False when too few samples were airborne and every sample was used
    airborne_only: bool
    #: (lowest, highest) position over the axes [m]
    position: tuple[float, float]
    #: quantity ("velocity", "angle", "input") -> axis -> (percentile, largest) of |.|
    per_axis: dict[str, dict[str, tuple[float, float]]]

    def percentile(self, q: str) -> float:
        return max(p for p, _ in self.per_axis[q].values())

    def largest(self, q: str) -> float:
        return max(m for _, m in self.per_axis[q].values())

    def outside(self, position: tuple[float, float], velocity: float, angle: float, input: float) -> dict[str, str]:
        """What of the envelope lies outside these constraints: constraint -> how (empty: all of it inside)."""
        out = {}
        lo, hi = self.position
        if lo < position[0] or hi > position[1]:
            out["position"] = f"position [{lo:.3g}, {hi:.3g}] m not in [{position[0]:g}, {position[1]:g}]"
        for q, bound in (("velocity", velocity), ("angle", angle), ("input", input)):
            if self.largest(q) > bound:
                out[q] = f"|{q}| up to {self.largest(q):.4g} > {bound:g}"
        return out

    def summary(self) -> dict:
        return {"samples": self.n, "airborne_only": self.airborne_only, "position": list(self.position),
                "percentile": ENVELOPE_PERCENTILE,
                **{q: {a: {"percentile": p, "largest": m} for a, (p, m) in v.items()} for q, v in self.per_axis.items()}}


def flight_envelope(ds: Dataset, axes: Optional[list[str]] = None) -> Envelope:
    """The envelope of ``ds``'s airborne samples over ``axes`` (default: all; module docstring)."""
    axes = list(axes or ds.axes)
    mask = airborne(ds)
    only = int(mask.sum()) >= MIN_AIRBORNE
    if not only:
        mask = np.ones(len(ds.t), dtype=bool)
    pos = np.concatenate([ds.X[a][mask, 0] for a in axes])
    per_axis: dict[str, dict[str, tuple[float, float]]] = {}
    for q, col in QUANTITIES.items():
        per_axis[q] = {}
        for a in axes:
            v = np.abs(ds.U[a][mask] if col is None else ds.X[a][mask, col])
            per_axis[q][a] = (float(np.percentile(v, ENVELOPE_PERCENTILE)), float(v.max()))
    return Envelope(int(mask.sum()), only, (float(pos.min()), float(pos.max())), per_axis)


def nice_up(x: float) -> float:
    """``x`` rounded up to two significant digits."""
    if x <= 0:
        return 0.0
    e = int(np.floor(np.log10(x))) - 1
    return round(float(np.ceil(round(x / 10.0 ** e, 9)) * 10.0 ** e), max(0, -e))


def round_out(lo: float, hi: float) -> tuple[float, float]:
    """[lo, hi] widened to multiples of a twentieth of the order of magnitude of its width."""
    step = 10.0 ** np.floor(np.log10(hi - lo)) / 20
    d = max(0, int(-np.floor(np.log10(step))))
    return round(float(np.floor(round(lo / step, 9)) * step), d), round(float(np.ceil(round(hi / step, 9)) * step), d)


def starter_bounds(env: Envelope, capped_input: bool) -> dict[str, Any]:
    """Constraints ``position``, ``velocity``, ``angle``, ``input`` from ``env`` (module docstring);
    ``capped_input``: U is in radians or a fraction of a tilt limit (capped at :data:`MAX_INPUT_BOUND`)."""
    lo, hi = env.position
    margin = POSITION_MARGIN_FRACTION * (hi - lo) + POSITION_MARGIN_FIXED
    out: dict[str, Any] = {"position": round_out(lo - margin, hi + margin)}
    caps = {"velocity": math.inf, "angle": MAX_TILT_BOUND, "input": MAX_INPUT_BOUND if capped_input else math.inf}
    for q in QUANTITIES:
        raw = max(ENVELOPE_FACTOR * env.percentile(q), env.largest(q), MIN_BOUNDS[q])
        out[q] = min(nice_up(raw), caps[q])
    return out


@dataclass
class FreeFit:
    """The unconstrained least-squares fit of the velocity and tilt rows (module docstring)."""

    a_v: float
    a_vphi: float
    b_v: float
    a_phi: float
    b_phi: float
    #: axis -> (c of the velocity row, c of the tilt row)
    offsets: dict[str, tuple[float, float]]
    n_pairs: int

    def summary(self) -> dict:
        return {"a_v": self.a_v, "a_vphi": self.a_vphi, "b_v": self.b_v, "a_phi": self.a_phi, "b_phi": self.b_phi,
                "offsets": {a: list(c) for a, c in self.offsets.items()}, "n_pairs": self.n_pairs}


def free_fit(ds: Dataset, axes: Optional[list[str]] = None) -> Optional[FreeFit]:
    """The rows ``v⁺ = a_v v + a_vφ φ + b_v U + c_a`` and ``φ⁺ = a_φ φ + b_φ U + c_a`` by ordinary least
    squares on the usable pairs of ``axes`` (a constant c_a per axis); None with fewer pairs than
    unknowns + 10 or a rank-deficient regressor (no excitation)."""
    axes = list(axes or ds.axes)
    mask = ds.pair_mask()
    blocks = []
    for i, a in enumerate(axes):
        X, U, Xn = ds.X[a][:-1][mask], ds.U[a][:-1][mask], ds.X[a][1:][mask]
        one = np.zeros((len(U), len(axes)))
        one[:, i] = 1.0
        blocks.append((X, U, Xn, one))
    X = np.vstack([b[0] for b in blocks])
    U = np.concatenate([b[1] for b in blocks])
    Xn = np.vstack([b[2] for b in blocks])
    C = np.vstack([b[3] for b in blocks])
    rows = []
    for Phi, y in ((np.column_stack([X[:, 1], X[:, 2], U, C]), Xn[:, 1]), (np.column_stack([X[:, 2], U, C]), Xn[:, 2])):
        if len(y) < Phi.shape[1] + 10 or np.linalg.matrix_rank(Phi) < Phi.shape[1]:
            return None
        rows.append(np.linalg.lstsq(Phi, y, rcond=None)[0])
    v, t = rows
    offsets = {a: (float(v[3 + i]), float(t[2 + i])) for i, a in enumerate(axes)}
    return FreeFit(float(v[0]), float(v[1]), float(v[2]), float(t[0]), float(t[1]), offsets, len(U))


def grid_around(value: float, template: tuple[float, float, int]) -> tuple[tuple[float, float, int], bool]:
    """((lo, hi, count), kept): the template's grid when ``value`` lies at least one step inside it, else
    one of the template's step and count (at least 5 values, a step of at least 0.01) whose values
    are multiples of the step, with ``value`` nearest three quarters of it, shifted into [0, 1]
    (module docstring)."""
    lo, hi, n = template
    step = (hi - lo) / (n - 1) if n > 1 else 0.0
    if n > 1 and lo + step <= value <= hi - step:
        return (lo, hi, n), True
    n, step = max(n, 5), max(round(step, 6), 0.01)
    width = round((n - 1) * step, 6)
    if width > 1.0:
        n, width = int(1.0 / step) + 1, round(int(1.0 / step) * step, 6)
    new_lo = round(round((value - 0.75 * width) / step) * step, 6)
    new_lo = min(max(new_lo, 0.0), round(1.0 - width, 6))
    return (new_lo, round(new_lo + width, 6), n), False
