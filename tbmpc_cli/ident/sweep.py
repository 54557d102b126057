"""The α/β sweep (paper §4.3, docs/design.md §3): choose the bounds of (12) by the size of Z.

For every (α, β) of the grid: identify (A, B) by (12) (with the options of
:func:`~.identify.identify`: a trim intercept per axis and row, kept in W, and b_v
free or 0), W = conv{W_k} of the residuals (:mod:`.hull`, with the configured trimming / inflation, or the box
margin calibrated to ``identification.coverage`` on the cell's own residuals, :mod:`.coverage`), the
ε-outer mRPI approximation Z of A_K = A + B K (Raković et al. 2005, Algorithm 1,
:func:`tbmpc_cli.sets.mrpi.mrpi_outer` with the design's state scaling), the
position width of Z

    z_position_width = h_Z(e₁) + h_Z(−e₁),   h_Z(d) = (1 − α_R)⁻¹ Σ_{i<s} h_W((A_K^i)ᵀ d)

from support values only (Z is never built), and condition (8) by the same
tightening as ``tbmpc sets`` (:func:`tbmpc_cli.sets.design.tighten`). The
chosen cell is the feasible one with the smallest width (the paper's rule;
widths equal to 1e-9 relative count as ties, which go to the first cell in
grid order, α-major: the tightest bounds giving that model).

Speed (:func:`sweep_alpha_beta`): (12) separates by rows and only row 2 depends
on α and only row 3 on β, so the sweep solves row 1 once, row 2 once per α and
row 3 once per β, each on its QR-reduced p×p form (:class:`~.identify.Regression`);
a cell then only assembles (A, B) and its residual cloud, hulls it (Qhull on the
cloud, then only W's vertices matter) and runs Algorithm 1. Rows of the grid
are spread over ``jobs`` worker processes, which die with the sweep (Ctrl-C,
SIGTERM, even SIGKILL of the parent: :mod:`.workers`). :func:`sweep_naive` is the
straightforward path (every cell solves (12) on the full data, one process) that
``benchmarks/sweep.py`` compares against; both give the same cells.

**No feasible cell.** Each cell carries its *violation* of condition (8), a scale-free total:
Σ_i max(0, h_Z(H_i) + margin − h_i) / r_i over the rows i of X and U, r_i the range of the row's
constraint (hi − lo for position, 2 v̄, 2 φ̄, 2 ū). The *closest* cell is the one of smallest
violation (ties: first in grid order). Its remedy (:func:`widening_remedy`) widens each failing
row's constraint to its support value plus the margin (h_i := h_Z(H_i) + margin, rounded outward
to three significant digits of the constraint's range): condition (8) is separable by rows, so
every row then holds — except that ε of Algorithm 1 is applied to states scaled by the constraint
half-ranges, so Z itself moves slightly with X. The remedy is therefore checked: the cell is
evaluated again under the widened constraints, and widened again from the new support values while
a row still fails (at most :data:`REMEDY_ROUNDS` evaluations); every row that failed on the way is
named, and ``verified`` says whether the cell then satisfies condition (8).

**The grid's edge.** The chosen cell on the lowest or highest α (β) of the grid is reported, since a
better cell may lie outside the grid, but only when that bound is active there: a_v ≥ α − tol
(a_φ ≥ β − tol) in some cell of that α row (β column). When a_v < α by more than :data:`BOUND_TOL`
in every such cell, the identified coefficient is interior, every grid value beyond it gives the
same model, and the grid value is not binding.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from tbmpc_cli.core.config import MAX_SWEEP_CELLS, MAX_SWEEP_COUNT, ConstraintsConfig, SetsConfig
from tbmpc_cli.core.errors import ConfigError, SetsError
from tbmpc_cli.core.progress import Progress
from tbmpc_cli.ident.errors import IdentError, NoFeasibleCell
from tbmpc_cli.ident.coverage import disturbance_with_coverage, pair_groups
from tbmpc_cli.ident.hull import Disturbance, disturbance_from_points
from tbmpc_cli.ident.workers import worker_pool
from tbmpc_cli.ident.identify import Regression, assemble
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.sets.design import constraint_sets, state_scale, tighten
from tbmpc_cli.sets.mrpi import mrpi_outer

#: widths within this relative distance of the smallest count as equal (ties: first cell in grid order)
TIE_RTOL = 1e-9
#: a_v (a_φ) below α (β) by more than this is interior: the bound is not active
BOUND_TOL = 1e-9
#: most evaluations of the closest cell under widened constraints (module docstring)
REMEDY_ROUNDS = 4
_AXES_DIRS = np.vstack([np.eye(3), -np.eye(3)])
#: the constraint key of each row of condition (8): X's [I; −I] rows, then U's [1; −1]
ROW_KEYS = ("position", "velocity", "angle", "position", "velocity", "angle", "input", "input")


def row_ranges(c: ConstraintsConfig) -> np.ndarray:
    """The range of each row's constraint (order :data:`ROW_KEYS`): hi − lo, 2 v̄, 2 φ̄, 2 ū."""
    lo, hi = c.position
    r = [hi - lo, 2.0 * c.velocity, 2.0 * c.angle]
    return np.array([*r, *r, 2.0 * c.input, 2.0 * c.input], dtype=float)


def violation(support: Sequence[float], c: ConstraintsConfig, margin: float) -> float:
    """The scale-free violation of condition (8): Σ_i max(0, h_Z(H_i) + margin − h_i) / r_i (module docstring),
    ``support`` the 8 support values in the order of :data:`ROW_KEYS`."""
    X, U, _, _ = constraint_sets(c)
    excess = np.maximum(0.0, np.asarray(support, dtype=float) + margin - np.r_[X.h, U.h])
    return float(np.sum(excess / row_ranges(c)))


@dataclass(frozen=True)
class HullOptions:
    """How W is made from a residual cloud (see :mod:`.hull`; ``coverage``: the margin calibrated by
    :mod:`.coverage` on the folds ``labels`` of the cloud's rows)."""

    trim_quantile: float = 0.0
    inflate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    coverage: float | None = None
    labels: np.ndarray | None = field(default=None, compare=False, repr=False)

    def with_folds(self, ds: Dataset, axes: Sequence[str]) -> "HullOptions":
        """These options with the fold labels of ``ds``'s pairs, which a coverage is calibrated on."""
        if self.coverage is None or self.labels is not None:
            return self
        return replace(self, labels=pair_groups(ds, axes)[0])

    def disturbance(self, cloud: np.ndarray) -> Disturbance:
        """W of ``cloud`` (the residuals of ``labels``' pairs when a coverage is set)."""
        if self.coverage is None:
            return disturbance_from_points(cloud, trim_quantile=self.trim_quantile, inflate=self.inflate)
        return disturbance_with_coverage(cloud, self.labels, trim_quantile=self.trim_quantile,
                                         coverage=self.coverage, report=False)

    def summary(self) -> dict[str, Any]:
        return {"trim_quantile": self.trim_quantile, "inflate": list(self.inflate), "coverage": self.coverage}


@dataclass(frozen=True)
class TubeSettings:
    """What each cell's tube needs besides (A, B) and W: the feedback K of (6), the constraints (3)
    and the set computations' settings (ε, s_max, margin of condition (8))."""

    K: tuple[float, ...]
    constraints: ConstraintsConfig
    sets: SetsConfig = SetsConfig()


@dataclass
class SweepCell:
    alpha: float
    beta: float
    A: np.ndarray
    B: np.ndarray
    z_position_width: float | None
    feasible: bool
    #: smallest slack h_i − h_Z(H_i) of condition (8) (negative: violated), None when Z failed
    slack: float | None = None
    reason: str = ""
    mrpi_s: int | None = None
    #: h_Z(e_j) (3) then h_Z(−e_j) (3)
    z_support: list[float] | None = None
    #: h_Z(Kᵀ), h_Z(−Kᵀ): the support of KZ in ±1
    kz_support: list[float] | None = None
    w_vertices: int = 0
    #: the margin of W's box (the calibrated one when a coverage is set)
    w_inflate: list[float] | None = None
    #: condition (8)'s excess summed relative to the constraints' ranges (:func:`violation`; 0: feasible),
    #: None when Z failed
    violation: float | None = None

    @property
    def support(self) -> list[float] | None:
        """The 8 support values of condition (8) in the order of :data:`ROW_KEYS` (None when Z failed)."""
        if self.z_support is None or self.kz_support is None:
            return None
        return [*self.z_support, *self.kz_support]

    def to_dict(self) -> dict[str, Any]:
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "A": self.A.tolist(),
            "B": self.B.reshape(3, 1).tolist(),
            "z_position_width": self.z_position_width,
            "feasible": self.feasible,
            "slack": self.slack,
            "reason": self.reason,
            "mrpi_s": self.mrpi_s,
            "z_support": self.z_support,
            "kz_support": self.kz_support,
            "w_vertices": self.w_vertices,
            "w_inflate": self.w_inflate,
            "violation": self.violation,
        }


def _num(v: float) -> str:
    return f"{round(v, 12):g}"


@dataclass(frozen=True)
class Widening:
    """One constraint of (3) widened by a remedy: ``key`` of ``constraints``, the value before and after
    (``[lo, hi]`` for position, a bound otherwise) and the rows of condition (8) that needed it."""

    key: str
    old: tuple[float, float] | float
    new: tuple[float, float] | float
    rows: tuple[str, ...]

    def text(self) -> str:
        v = self.new
        val = f"[{_num(v[0])}, {_num(v[1])}]" if isinstance(v, tuple) else _num(v)
        return f"constraints.{self.key} to {val}"

    def to_dict(self) -> dict[str, Any]:
        as_json = (lambda v: list(v) if isinstance(v, tuple) else v)
        return {"key": f"constraints.{self.key}", "from": as_json(self.old), "to": as_json(self.new), "rows": list(self.rows)}


@dataclass(frozen=True)
class SweepRemedy:
    """The remedy of a sweep without a feasible cell (module docstring): the closest cell, the rows of
    condition (8) it fails (name, bound, support of Z, excess), the widenings that make them hold, the
    widened constraints, and the check — the cell evaluated again under them (``verified``: it is then
    feasible; ``after``: that evaluation)."""

    alpha: float
    beta: float
    violation: float
    failing: tuple[dict[str, Any], ...]
    widenings: tuple[Widening, ...]
    constraints: ConstraintsConfig
    verified: bool
    after: SweepCell

    def text(self) -> str:
        """One line: the closest cell, its failing rows by how much, the widening and its check."""
        parts = [f"'{r['name']}' by {r['excess']:.4g} (support of {'KZ' if r['key'] == 'constraints.input' else 'Z'} "
                 f"{r['support']:.4g})" for r in self.failing]
        rows = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
        head = (f"the closest, α = {self.alpha:g}, β = {self.beta:g} (summed excess {100 * self.violation:.3g} % of the "
                f"constraints' ranges): condition (8) fails on {rows}")
        if not self.widenings:
            return head
        texts = [w.text() for w in self.widenings]
        widen = "widen " + (texts[0] if len(texts) == 1 else ", ".join(texts[:-1]) + " and " + texts[-1])
        if self.verified:
            check = f"checked: that cell then satisfies condition (8), tightest slack {self.after.slack:.3g}"
        else:
            check = f"checked: not enough, that cell then still fails ({self.after.reason or 'no tube'})"
        return f"{head}; {widen} ({check}), or reduce W (identification) or change controller.K"

    def to_dict(self) -> dict[str, Any]:
        c = self.constraints
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "violation": self.violation,
            "failing": [dict(r) for r in self.failing],
            "widen": [w.to_dict() for w in self.widenings],
            "constraints": {"position": list(c.position), "velocity": c.velocity, "angle": c.angle, "input": c.input},
            "verified": self.verified,
            "after": {"feasible": self.after.feasible, "slack": self.after.slack, "z_position_width": self.after.z_position_width,
                      "reason": self.after.reason},
        }


def failing_rows(cell: SweepCell, c: ConstraintsConfig, margin: float) -> list[dict[str, Any]]:
    """The rows of condition (8) that ``cell`` fails under ``c``, the binding one (largest excess relative
    to its constraint's range, ``relative``) first: name, key, bound h_i (of H x ≤ h), support h_Z(H_i)
    (h_KZ for the input), excess h_Z(H_i) + margin − h_i (> 0), and the row's index in :data:`ROW_KEYS`."""
    sup = cell.support
    if sup is None:
        return []
    X, U, xn, un = constraint_sets(c)
    out = []
    for i, (name, b, z, r) in enumerate(zip([*xn, *un], np.r_[X.h, U.h], sup, row_ranges(c))):
        if z + margin > b:
            out.append({"name": name, "key": f"constraints.{ROW_KEYS[i]}", "bound": float(b), "support": float(z),
                        "excess": float(z + margin - b), "relative": float((z + margin - b) / r), "row": i})
    return sorted(out, key=lambda r: -r["relative"])


def _ceil_to(v: float, step: float) -> float:
    """The smallest multiple of ``step`` at or above ``v`` (v nudged up so a rounded bound never lands below it)."""
    return round(math.ceil((v + 1e-9) / step) * step, 12)


def _round_step(r: float) -> float:
    """Three significant digits of a constraint's range ``r``."""
    return 10.0 ** (math.floor(math.log10(r)) - 2)


def widen(c: ConstraintsConfig, cell: SweepCell, margin: float, steps: np.ndarray,
          room: np.ndarray | None = None, caps: Mapping[str, float] | None = None) -> tuple[ConstraintsConfig, list[int]]:
    """``c`` with every row i of condition (8) (order :data:`ROW_KEYS`) that falls short for ``cell``,
    h_Z(H_i) + margin + room_i > h_i, moved out to that value rounded outward to ``steps``; and the indices
    of those rows. ``room`` (default 0: the rows that fail) leaves the nominal state room to fly;
    ``caps`` bounds velocity, angle or input."""
    sup = cell.support
    if sup is None:
        return c, []
    room_v = np.zeros(len(ROW_KEYS)) if room is None else np.asarray(room, dtype=float)
    caps = dict(caps or {})
    lo, hi = c.position
    vals = {"velocity": c.velocity, "angle": c.angle, "input": c.input}
    rows = [i for i, (z, r, b) in enumerate(zip(sup, room_v, _bounds(c))) if z + margin + r > b]
    for i in rows:
        need = _ceil_to(sup[i] + margin + room_v[i], float(steps[i]))
        if i == 0:
            hi = max(hi, need)
        elif i == 3:
            lo = min(lo, -need)
        else:
            key = ROW_KEYS[i]
            vals[key] = min(max(vals[key], need), caps.get(key, math.inf))
    return replace(c, position=(float(lo), float(hi)), **vals), rows


def widening_remedy(cell: SweepCell, A: np.ndarray, B: np.ndarray, cloud: np.ndarray, tube: TubeSettings,
                    hull: HullOptions) -> SweepRemedy:
    """The remedy of the closest cell (module docstring): widen its failing rows' constraints, evaluate the cell
    again (:func:`evaluate_cell` on its own A, B and residual cloud), widen again while rows fail, at most
    :data:`REMEDY_ROUNDS` evaluations."""
    lo, hi = tube.constraints.position
    orig, margin = replace(tube.constraints, position=(float(lo), float(hi))), tube.sets.margin
    steps = np.array([_round_step(r) for r in row_ranges(orig)])
    failing = tuple({k: v for k, v in r.items() if k != "row"} for r in failing_rows(cell, orig, margin))
    cons, now, seen = orig, cell, set()
    for _ in range(REMEDY_ROUNDS):
        new, rows = widen(cons, now, margin, steps)
        seen.update(rows)
        if new == cons:
            break
        cons = new
        now = evaluate_cell(cell.alpha, cell.beta, A, B, cloud, replace(tube, constraints=cons), hull)
        if now.feasible or now.support is None:
            break
    _, _, xn, un = constraint_sets(orig)
    names = [*xn, *un]
    widenings = []
    for key in ("position", "velocity", "angle", "input"):
        old, new_v = getattr(orig, key), getattr(cons, key)
        if old != new_v:
            widenings.append(Widening(key=key, old=tuple(old) if key == "position" else old,
                                      new=tuple(new_v) if key == "position" else new_v,
                                      rows=tuple(names[i] for i in sorted(seen) if ROW_KEYS[i] == key)))
    assert cell.violation is not None
    return SweepRemedy(alpha=cell.alpha, beta=cell.beta, violation=cell.violation, failing=failing,
                       widenings=tuple(widenings), constraints=cons, verified=now.feasible and cons != orig, after=now)


def constraints_with_room(cell: SweepCell, A: np.ndarray, B: np.ndarray, cloud: np.ndarray, tube: TubeSettings,
                          hull: HullOptions, room: Sequence[float],
                          caps: Mapping[str, float] | None = None) -> tuple[ConstraintsConfig, SweepCell]:
    """Constraints that hold the tube of ``cell`` and leave its nominal state room to fly: every row i of
    condition (8) (order :data:`ROW_KEYS`) gets h_i ≥ h_Z(H_i) + margin + room_i, rounded outward to three
    significant digits of its range, and never below ``tube.constraints``; ``room`` is where the nominal
    state must be able to go (e.g. a flight's envelope: its highest position for row 0, minus its lowest for
    row 3, a percentile of |v|, |φ|, |U| for the others), so X̄ = X ⊖ Z holds that envelope. Z moves
    slightly with X (ε scales with X's half-ranges), so the cell is evaluated again under the new
    constraints and widened again while a row falls short, at most :data:`REMEDY_ROUNDS` evaluations.
    ``caps`` bounds velocity, angle or input (a small-angle model, a fraction of a tilt limit): a need
    above a cap is capped and the returned cell then says whether it holds. Returns (constraints, the cell
    evaluated under them)."""
    cons, now = tube.constraints, cell
    steps = np.array([_round_step(r) for r in row_ranges(cons)])
    for _ in range(REMEDY_ROUNDS):
        new, rows = widen(cons, now, tube.sets.margin, steps, np.asarray(room, dtype=float), caps)
        if not rows or new == cons:
            break
        cons = new
        now = evaluate_cell(cell.alpha, cell.beta, A, B, cloud, replace(tube, constraints=cons), hull)
    return cons, now


def _bounds(c: ConstraintsConfig) -> list[float]:
    """The right-hand sides h_i of condition (8)'s rows, order :data:`ROW_KEYS`."""
    X, U, _, _ = constraint_sets(c)
    return [float(v) for v in np.r_[X.h, U.h]]


@dataclass
class SweepResult:
    alphas: list[float]
    betas: list[float]
    cells: list[SweepCell]  # α-major: cells[i * len(betas) + j] is (alphas[i], betas[j])
    axes: list[str]
    n_pairs: int
    hull: HullOptions
    epsilon: float
    notes: list[str] = field(default_factory=list)
    #: the remedy when no cell is feasible (:func:`widening_remedy`; set by :func:`sweep_alpha_beta`)
    remedy: SweepRemedy | None = None

    @property
    def closest(self) -> SweepCell | None:
        """With no feasible cell, the cell of smallest :func:`violation` (first in grid order on ties);
        None when a cell is feasible or no cell has a tube."""
        if self.best is not None:
            return None
        scored = [c for c in self.cells if c.violation is not None]
        return min(scored, key=lambda c: c.violation) if scored else None  # type: ignore[arg-type,return-value]

    @property
    def best(self) -> SweepCell | None:
        feas = [c for c in self.cells if c.feasible and c.z_position_width is not None]
        if not feas:
            return None
        low = min(c.z_position_width for c in feas)  # type: ignore[type-var]
        # widths equal up to rounding (a bound that is not active gives the same model): first in grid order
        return next(c for c in feas if c.z_position_width <= low * (1 + TIE_RTOL))  # type: ignore[operator]

    def width_grid(self) -> np.ndarray:
        """(len(alphas), len(betas)) position widths, NaN where Z could not be computed."""
        w = [np.nan if c.z_position_width is None else c.z_position_width for c in self.cells]
        return np.array(w, dtype=float).reshape(len(self.alphas), len(self.betas))

    def feasible_grid(self) -> np.ndarray:
        return np.array([c.feasible for c in self.cells]).reshape(len(self.alphas), len(self.betas))

    def payload(self) -> dict[str, Any]:
        best = self.best
        return {
            "cells": [c.to_dict() for c in self.cells],
            "best": None if best is None else {"alpha": best.alpha, "beta": best.beta},
            "criterion": "smallest z_position_width = h_Z(e1) + h_Z(-e1) among cells satisfying condition (8)",
            "grid": {"alpha": self.alphas, "beta": self.betas},
            "axes": self.axes,
            "n_pairs": self.n_pairs,
            "epsilon": self.epsilon,
            "hull": self.hull.summary(),
            "n_feasible": int(sum(c.feasible for c in self.cells)),
            "closest": self.closest_summary(),
            "remedy": None if self.remedy is None else self.remedy.to_dict(),
            "notes": [*self.notes, *self.edge_notes()],
        }

    def closest_summary(self) -> dict[str, Any] | None:
        """The closest cell (no feasible cell): α, β, feasible (false), violation, the rows it fails."""
        c = self.closest
        if c is None:
            return None
        rows = self.remedy.failing if self.remedy is not None else ()
        return {"alpha": c.alpha, "beta": c.beta, "feasible": c.feasible, "violation": c.violation,
                "z_position_width": c.z_position_width, "reason": c.reason, "failing": [dict(r) for r in rows]}

    def bound_active(self, name: str, value: float) -> bool:
        """Whether the bound ``name`` (``alpha``: a_v ≤ α, ``beta``: a_φ ≤ β) at the grid value ``value`` is
        active in some cell of that α row (β column): the coefficient within :data:`BOUND_TOL` of it."""
        k = 1 if name == "alpha" else 2
        return any(c.A[k, k] >= value - BOUND_TOL for c in self.cells if getattr(c, name) == value)

    def edge_notes(self) -> list[str]:
        """Warnings when the choice sits on the border of the grid with its bound active there (a better
        cell may lie outside); none for a bound that is not active (module docstring)."""
        best = self.best
        out: list[str] = []
        if best is None:
            return out
        for name, vals, v, coef in (("alpha", self.alphas, best.alpha, "a_v = α"), ("beta", self.betas, best.beta, "a_φ = β")):
            if len(vals) > 1 and v in (min(vals), max(vals)) and self.bound_active(name, v):
                side = "lowest" if v == min(vals) else "highest"
                out.append(
                    f"the chosen {name} = {v:g} is the {side} value of the grid; a better cell may lie outside it "
                    f"({coef} there: the bound is active; widen identification.sweep.{name})"
                )
        return out

    def require_best(self) -> SweepCell:
        """The chosen cell, or :class:`NoFeasibleCell` naming the closest cell and why it fails."""
        best = self.best
        if best is not None:
            return best
        grid = f"{len(self.alphas)}×{len(self.betas)} grid α ∈ [{min(self.alphas):g}, {max(self.alphas):g}], β ∈ [{min(self.betas):g}, {max(self.betas):g}]"
        closest = self.closest
        if closest is not None and self.remedy is not None:
            why = self.remedy.text()
        elif closest is not None:
            why = f"the closest, α = {closest.alpha:g}, β = {closest.beta:g}: {closest.reason}"
        else:
            c = self.cells[0]
            if all("is not Schur" in x.reason for x in self.cells):  # the config's K, not the data: bad input
                raise ConfigError(f"key 'controller.K': stabilises no model of the {grid}; e.g. α = {c.alpha:g}, "
                                  f"β = {c.beta:g}: {c.reason}")
            why = f"no cell has an mRPI set; e.g. α = {c.alpha:g}, β = {c.beta:g}: {c.reason}"
            if "interior" in c.reason:
                raise NoFeasibleCell(f"no cell of the {grid} satisfies condition (8); {why}", remedy="inflate")
        raise NoFeasibleCell(f"no cell of the {grid} satisfies condition (8); {why}")


# --------------------------------------------------------------------------- one cell


def evaluate_cell(alpha: float, beta: float, A: np.ndarray, B: np.ndarray, cloud: np.ndarray, tube: TubeSettings,
                  hull: HullOptions) -> SweepCell:
    """W, Z, the position width and condition (8) of one (α, β) (module docstring)."""
    cell = SweepCell(alpha=float(alpha), beta=float(beta), A=A, B=B, z_position_width=None, feasible=False)
    K = np.asarray(tube.K, dtype=float).reshape(1, 3)
    try:
        dist = hull.disturbance(cloud)
        cell.w_vertices = dist.n_vertices
        cell.w_inflate = dist.inflate.tolist()
        Z = mrpi_outer(
            A + B @ K, dist.W, tube.sets.epsilon, scale=state_scale(tube.constraints), max_s=tube.sets.max_s, n_directions=0
        )
    except (SetsError, IdentError) as err:
        cell.reason = str(err)
        return cell
    X, U, xn, un = constraint_sets(tube.constraints)
    tight = tighten(Z, K, X, U, xn, un, tube.sets.margin)
    # tighten's rows are X's [I; −I] then U's [1; −1]: h_Z(±e_j) and h_KZ(±1) = h_Z(±Kᵀ)
    sup = [row["support"] for row in tight.rows]
    assert np.array_equal(X.H, _AXES_DIRS) and np.array_equal(U.H, [[1.0], [-1.0]])
    cell.mrpi_s = Z.s
    cell.z_support = sup[:6]
    cell.kz_support = sup[6:8]
    cell.z_position_width = float(sup[0] + sup[3])
    cell.slack = float(tight.worst()["slack"])
    cell.feasible = tight.feasible
    cell.violation = 0.0 if cell.feasible else violation(sup, tube.constraints, tube.sets.margin)
    if not cell.feasible:
        w = tight.worst()
        cell.reason = f"condition (8) fails on '{w['name']}' by {tube.sets.margin - w['slack']:.4g} (support of Z {w['support']:.4g})"
    return cell


# --------------------------------------------------------------------------- the fast sweep


@dataclass(frozen=True)
class _RowSolutions:
    """Row 1 once, row 2 per α, row 3 per β: coefficients and residuals."""

    theta1: np.ndarray
    r1: np.ndarray
    theta2: list[np.ndarray]
    r2: list[np.ndarray]
    theta3: list[np.ndarray]
    r3: list[np.ndarray]

    def cell_inputs(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A, B = assemble([self.theta1, self.theta2[i], self.theta3[j]])
        return A, B, np.column_stack([self.r1, self.r2[i], self.r3[j]])


_WORKER: dict[str, Any] = {}


def _init_worker(rows: _RowSolutions, alphas: list[float], betas: list[float], tube: TubeSettings, hull: HullOptions) -> None:
    _WORKER.update(rows=rows, alphas=alphas, betas=betas, tube=tube, hull=hull)


def _grid_row(i: int) -> tuple[int, list[SweepCell]]:
    rows, alphas, betas, tube, hull = (_WORKER[k] for k in ("rows", "alphas", "betas", "tube", "hull"))
    out = []
    for j, b in enumerate(betas):
        A, B, cloud = rows.cell_inputs(i, j)
        out.append(evaluate_cell(alphas[i], b, A, B, cloud, tube, hull))
    return i, out


@contextmanager
def _row_map(jobs: int, n_rows: int, initargs: tuple[Any, ...]) -> Iterator[Callable[..., Iterator[Any]]]:
    """A ``map`` over the grid rows: in this process (``jobs <= 1`` or one row) or, results in any
    order, over a pool of workers that die with this process and are terminated however the block
    ends (:mod:`.workers`)."""
    if jobs <= 1 or n_rows == 1:
        _init_worker(*initargs)
        try:
            yield map
        finally:
            _WORKER.clear()
    else:
        with worker_pool(min(jobs, n_rows), _init_worker, initargs) as pool:
            yield pool.imap_unordered


def check_grid(alphas: Sequence[float], betas: Sequence[float]) -> tuple[list[float], list[float]]:
    """The grid's values, rounded to 12 digits (so that 0.9 + 0.01·4 is written as 0.94, a change of the
    bound below 1e-12), checked to lie in [0, 1] and within the limits of the grid's size."""
    a = [round(float(v), 12) for v in alphas]
    b = [round(float(v), 12) for v in betas]
    for name, vals in (("alpha", a), ("beta", b)):
        if not vals or not all(0.0 <= v <= 1.0 for v in vals):
            raise IdentError(f"sweep grid '{name}': needs values in [0, 1], got {vals}")
        if len(vals) > MAX_SWEEP_COUNT:
            raise IdentError(f"sweep grid '{name}': {len(vals)} values are above {MAX_SWEEP_COUNT} (MAX_SWEEP_COUNT)")
    if len(a) * len(b) > MAX_SWEEP_CELLS:
        raise IdentError(f"sweep grid: {len(a)}×{len(b)} = {len(a) * len(b)} cells are above {MAX_SWEEP_CELLS} "
                         "(MAX_SWEEP_CELLS); use a coarser grid")
    return a, b


def sweep_alpha_beta(
    ds: Dataset,
    tube: TubeSettings,
    *,
    axes: Sequence[str],
    alphas: Sequence[float],
    betas: Sequence[float],
    hull: HullOptions = HullOptions(),
    jobs: int = 1,
    progress: Progress | None = None,
    trim: bool = True,
    velocity_input: bool = True,
) -> SweepResult:
    """Every cell of the grid ``alphas`` × ``betas`` by the fast path of the module doc; ``progress``
    gets the fraction of cells done. ``trim`` and ``velocity_input`` are (12)'s options as in
    :func:`~.identify.identify` (one intercept per axis and row, kept in W; b_v free), so that a cell is
    the identification of its bounds. With no feasible cell, ``remedy`` is the closest cell's
    (:func:`widening_remedy`)."""
    a, b = check_grid(alphas, betas)
    hull = hull.with_folds(ds, axes)
    reg = Regression.from_dataset(ds, axes, trim=trim, velocity_input=velocity_input, where=str(ds.path or "dataset"))
    t1 = reg.solve(0, 1.0, 1.0)
    t2 = [reg.solve(1, al, 1.0) for al in a]
    t3 = [reg.solve(2, 1.0, be) for be in b]
    rows = _RowSolutions(
        theta1=t1,
        r1=reg.rows[0].residual(t1),
        theta2=t2,
        r2=[reg.rows[1].residual(t) for t in t2],
        theta3=t3,
        r3=[reg.rows[2].residual(t) for t in t3],
    )
    grid: list[list[SweepCell] | None] = [None] * len(a)
    with _row_map(jobs, len(a), (rows, a, b, tube, hull)) as row_map:
        for done, (i, cells) in enumerate(row_map(_grid_row, range(len(a))), start=1):
            grid[i] = cells
            if progress:
                progress(done / len(a))
    cells = [c for row in grid for c in (row or [])]
    result = SweepResult(alphas=a, betas=b, cells=cells, axes=list(axes), n_pairs=reg.n_pairs, hull=hull,
                         epsilon=tube.sets.epsilon)
    closest = result.closest
    if closest is not None:
        k = cells.index(closest)
        A, B, cloud = rows.cell_inputs(*divmod(k, len(b)))
        result.remedy = widening_remedy(closest, A, B, cloud, tube, hull)
    return result
