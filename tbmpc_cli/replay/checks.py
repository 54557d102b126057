"""The four checks of a validation flight (paper §5.2, docs/design.md §2 ``replay.json``).

* disturbance: W_k^m = X_{k+1} − A X_k − B U_k (11) ∈ W, for every usable pair
  (both samples checked and in the same segment);
* tube: X_k − X̄_k ∈ Z — exact membership by the LP over Z's generators
  (:meth:`tbmpc_cli.sets.mrpi.MRPI.distance`), which is what Proposition 1
  guarantees when every W_k^m ∈ W and X_0 − X̄_0 ∈ Z;
* state constraints: X_k ∈ X; input constraints: U_k ∈ U.

The verdict (:func:`judge`) separates the guarantee — X, U and the tube, where any
sample outside fails — from W's coverage: W is the hull of finitely many residuals,
stated to hold a fraction of them (``identification.coverage``), so the flight's
residuals outside W are tested against that fraction (one-sided binomial test,
runs of consecutive outside residuals counted once, :class:`CoverageTest`).

Every excess is the ∞-norm distance to the set in the state's own units (0
inside), so events of different checks read the same way. Membership holds
up to :data:`TOLERANCE` (rounding in the logged floats and the LP), stated in
``replay.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from tbmpc_cli.replay.data import AxisTrace, Section
from tbmpc_cli.core.tube import MRPI, sum_of_hulls_distance
from tbmpc_cli.core.polytope import Polytope

#: membership tolerance (∞-norm, state units) for rounding in logged values and LP solutions
TOLERANCE = 1e-7


def disturbances(X: np.ndarray, U: np.ndarray, A: np.ndarray, B: np.ndarray, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W_k^m of (11) for the usable pairs: ((m, 3) realisations, (m,) grid indices k)."""
    k = np.flatnonzero(pair)
    W = X[k + 1] - X[k] @ A.T - np.outer(U[k], B.ravel())
    return W, k


def polytope_distance(P: Polytope, points: np.ndarray) -> np.ndarray:
    """∞-norm distance from each point to P (0 inside): the facet test first, an exact
    LP over P's vertices only for points outside it."""
    pts = np.atleast_2d(points)
    dist = np.zeros(len(pts))
    outside = ~P.contains(pts, tol=0.0)
    if np.any(outside):
        if P.vertices is not None and P.dim > 1:
            G = P.vertices[None, :, :]
            dist[outside] = [sum_of_hulls_distance(p, G) for p in pts[outside]]
        else:  # boxes of X and U (rows [I; −I]): the ∞-distance is the largest bound violation
            dist[outside] = np.max(pts[outside] @ P.H.T - P.h, axis=1)
    return dist


def _section(axis_dists: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], tol: float) -> Section:
    """Build a Section from per-axis (distances, grid indices, times)."""
    sec = Section()
    for axis, (dist, ks, ts) in axis_dists.items():
        sec.total += len(dist)
        bad = dist > tol
        sec.inside += int((~bad).sum())
        if len(dist):
            sec.max_excess = max(sec.max_excess, float(dist.max()))
        sec.events += [
            {"axis": axis, "k": int(k), "t": float(t), "excess": float(d)} for k, t, d in zip(ks[bad], ts[bad], dist[bad])
        ]
    sec.events.sort(key=lambda e: (e["k"], e["axis"]))
    return sec


def check_flight(
    traces: Mapping[str, AxisTrace], W: Polytope, Z: MRPI, X: Polytope, U: Polytope, tol: float = TOLERANCE
) -> dict[str, Section]:
    """The four sections of ``replay.json`` over all axes."""

    def per_axis(fn: Callable[[AxisTrace], tuple[np.ndarray, np.ndarray]]) -> Section:
        out = {}
        for axis, tr in traces.items():
            dist, ks = fn(tr)
            out[axis] = (dist, ks, tr.t[ks])
        return _section(out, tol)

    def checked(tr: AxisTrace) -> np.ndarray:
        return np.flatnonzero(tr.checked)

    return {
        "disturbance": per_axis(lambda tr: (polytope_distance(W, tr.W_meas), tr.W_k)),
        "tube": per_axis(lambda tr: (np.atleast_1d(Z.distance((tr.X - tr.Xbar)[checked(tr)])), checked(tr))),
        "state_constraints": per_axis(lambda tr: (polytope_distance(X, tr.X[checked(tr)]), checked(tr))),
        "input_constraints": per_axis(lambda tr: (polytope_distance(U, tr.U[checked(tr), None]), checked(tr))),
    }


# --------------------------------------------------------------------------- the verdict (docs/design.md §2)

#: the checks of the guarantee: any sample outside fails the flight (Proposition 1's conclusions)
GUARANTEE = ("tube", "state_constraints", "input_constraints")
#: significance of the one-sided binomial test of W's coverage
COVERAGE_SIGNIFICANCE = 0.01


def outside_runs(events: Sequence[Mapping[str, Any]]) -> int:
    """The events of the coverage test: maximal runs of consecutive grid steps k (per axis) whose
    residual is outside W, each counted once. Residuals are correlated in time (a command held back
    by the link, a gust, a mocap glitch moves a few consecutive residuals together), so a run is one
    excursion, not independent trials."""
    runs = 0
    by_axis: dict[str, list[int]] = {}
    for e in events:
        by_axis.setdefault(str(e["axis"]), []).append(int(e["k"]))
    for ks in by_axis.values():
        ks = sorted(set(ks))
        runs += sum(1 for i, k in enumerate(ks) if i == 0 or k != ks[i - 1] + 1)
    return runs


@dataclass(frozen=True)
class CoverageTest:
    """W's stated coverage against the flight: H0 "a residual is outside W with probability ≤ p0",
    p0 = 1 − the stated coverage (else the predicted fraction; with neither, W claims every residual:
    p0 = 0). The statistic is the number of runs (:func:`outside_runs`) among the ``n`` residuals and
    the p-value P(Bin(n, p0) ≥ runs) (one-sided, ``scipy.stats.binomtest``); H0 is rejected below
    ``significance``. ``p_value_residuals`` is the same test on the raw count (not the verdict's)."""

    n: int
    outside: int
    runs: int
    #: the fraction outside W the design allows (p0) and where it comes from
    allowed: float
    basis: str
    stated_coverage: float | None
    predicted_outside: float | None
    p_value: float
    p_value_residuals: float
    significance: float

    @property
    def consistent(self) -> bool:
        return self.p_value >= self.significance

    @property
    def expected(self) -> float:
        """n p0: the runs the allowed fraction leads one to expect at most."""
        return self.n * self.allowed

    def sentence(self) -> str:
        """One line: counts, the test and its outcome."""
        counted = (f"{self.outside} of {self.n} residuals outside W in {self.runs} run(s) of consecutive steps "
                   "(a run counts once: residuals are correlated in time)")
        if self.allowed > 0:
            test = (f"{self.basis} allows a fraction {self.allowed:.3g} (≤ {self.expected:.3g} expected); "
                    f"one-sided binomial P(≥ {self.runs}) = {self.p_value:.3g}")
        else:
            test = f"{self.basis}: no residual may be outside"
        if self.predicted_outside is not None and self.stated_coverage is not None:
            test += f" (W's own estimate of the fraction outside: {self.predicted_outside:.3g})"
        outcome = ("consistent with it" if self.consistent else
                   f"more outside than it allows (p = {self.p_value:.3g} < {self.significance:g})")
        return f"{counted}; {test}: {outcome}"

    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n, "outside": self.outside, "runs": self.runs, "allowed": self.allowed, "basis": self.basis,
                "stated_coverage": self.stated_coverage, "predicted_outside": self.predicted_outside,
                "expected": self.expected, "p_value": self.p_value, "p_value_residuals": self.p_value_residuals,
                "significance": self.significance, "statistic": "runs of consecutive outside residuals per axis",
                "consistent": self.consistent}


def _binom_sf(k: int, n: int, p: float) -> float:
    """P(Bin(n, p) ≥ k) (scipy.stats.binomtest, alternative "greater")."""
    if k <= 0:
        return 1.0
    if p <= 0.0:
        return 0.0
    from scipy.stats import binomtest

    return float(binomtest(k, n, p, alternative="greater").pvalue)


def coverage_test(disturbance: Section, stated_coverage: float | None, predicted_outside: float | None,
                  significance: float = COVERAGE_SIGNIFICANCE) -> CoverageTest:
    """The test of :class:`CoverageTest` on the disturbance section of a replay."""
    n, out = disturbance.total, disturbance.total - disturbance.inside
    runs = outside_runs(disturbance.events)
    if stated_coverage is not None and 0.0 <= stated_coverage <= 1.0:
        allowed, basis = 1.0 - stated_coverage, f"the stated coverage {stated_coverage:g}"
    elif predicted_outside is not None and 0.0 <= predicted_outside <= 1.0:
        allowed, basis = predicted_outside, "the predicted fraction outside W (no coverage stated)"
    else:
        allowed, basis = 0.0, "W states no coverage, so it claims every residual"
    return CoverageTest(n=n, outside=out, runs=runs, allowed=float(allowed), basis=basis,
                        stated_coverage=stated_coverage, predicted_outside=predicted_outside,
                        p_value=_binom_sf(runs, n, allowed), p_value_residuals=_binom_sf(out, n, allowed),
                        significance=significance)


@dataclass(frozen=True)
class Verdict:
    """A validation flight's verdict: the guarantee (:data:`GUARANTEE`: X, U and the tube, any sample
    outside fails) and W's coverage (:class:`CoverageTest`); the flight passes when both hold. A residual
    outside W is not a failure by itself: W is a hull of finitely many samples, stated to hold a fraction
    of the residuals, and the tube absorbs what the guarantee then shows it did."""

    sections: Mapping[str, Section]
    coverage: CoverageTest

    @property
    def guarantee_failed(self) -> list[str]:
        return [k for k in GUARANTEE if k in self.sections and not self.sections[k].ok]

    @property
    def guarantee_ok(self) -> bool:
        return not self.guarantee_failed

    @property
    def ok(self) -> bool:
        return self.guarantee_ok and self.coverage.consistent

    def guarantee_sentence(self) -> str:
        """One line on X, U and the tube."""
        parts = [f"{k.replace('_', ' ')} {self.sections[k].inside}/{self.sections[k].total}" for k in GUARANTEE
                 if k in self.sections]
        if self.guarantee_ok:
            return "holds: every checked step inside (" + ", ".join(parts) + ")"
        return "FAILS: samples outside in " + ", ".join(
            f"{k.replace('_', ' ')} ({self.sections[k].total - self.sections[k].inside} of {self.sections[k].total}, "
            f"max excess {self.sections[k].max_excess:.3g})" for k in self.guarantee_failed)

    def reasons(self) -> list[str]:
        """What failed, one phrase each ([] when the flight passes)."""
        out = []
        if not self.guarantee_ok:
            out.append("the guarantee fails in " + ", ".join(self.guarantee_failed))
        if not self.coverage.consistent:
            out.append(f"more residuals outside W than its coverage allows ({self.coverage.runs} run(s), "
                       f"p = {self.coverage.p_value:.3g} < {self.coverage.significance:g})")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok,
                "guarantee": {"ok": self.guarantee_ok, "checks": list(GUARANTEE), "failed": self.guarantee_failed},
                "coverage": self.coverage.to_dict()}


def judge(sections: Mapping[str, Section], coverage: Mapping[str, Any] | None,
          significance: float = COVERAGE_SIGNIFICANCE) -> Verdict:
    """The :class:`Verdict` of the four sections, with W's stated coverage (``target``) and predicted
    fraction outside (``predicted_outside``) from replay.json's ``coverage`` (None: neither is known)."""
    cov = coverage or {}

    def num(key: str) -> float | None:
        v = cov.get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) else None

    return Verdict(sections=sections, coverage=coverage_test(sections["disturbance"], num("target"),
                                                             num("predicted_outside"), significance))


# --------------------------------------------------------------------------- what the flight was

#: the simulator's parameters a sentence names (SimulateConfig keys, docs/design.md §1 simulate), with units
PLANT_KEYS = {"euler_angle_max": "rad", "tilt_bandwidth": "1/s", "drag_linear": "1/s", "drag_quadratic": "1/m",
              "gust_sigma": "m/s²", "gust_max": "m/s²", "delay": "s", "attitude_lag": "s", "tilt_bias": "rad",
              "wind": "m/s²", "mocap_rate": "Hz", "mocap_noise": "m"}


def _value(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def flight_sentence(flight: Mapping[str, Any] | None) -> str | None:
    """What the validation flight was, from replay.json ``flight``: "SIMULATED by ..." with the run
    (scenario, seed, duration) and the plant (the simulator's parameters, those not at their defaults
    named first), or "a recorded log" with its format and command type; None when not recorded."""
    if not flight:
        return None
    cmd = flight.get("command") if isinstance(flight.get("command"), Mapping) else {}
    what = f"{flight.get('format', '?')}, command topic {cmd.get('topic', '?')} ({cmd.get('type', '?')})"
    if not flight.get("simulated"):
        return f"a recorded log ({what}): not simulated (no tbmpc.simulator metadata, no /sim/truth topic)"
    run = flight.get("run") if isinstance(flight.get("run"), Mapping) else {}
    ran = ", ".join(f"{k} {run[k]}" for k in ("scenario", "seed", "duration") if k in run)
    plant = flight.get("plant") if isinstance(flight.get("plant"), Mapping) else {}
    params = plant.get("parameters") if isinstance(plant.get("parameters"), Mapping) else None
    if params is None:
        body = str(plant.get("note", "the plant's parameters are not recorded"))
    else:
        changed = plant.get("non_default") if isinstance(plant.get("non_default"), Mapping) else {}
        shown = [f"{k} = {_value(params[k])} {u}" for k, u in PLANT_KEYS.items() if k in params]
        body = (f"{plant.get('note', 'parameters recorded')}; "
                + (f"not at the defaults: {', '.join(f'{k} = {_value(v)}' for k, v in changed.items())}; "
                   if changed else "every parameter at the simulator's default; ")
                + ", ".join(shown))
    return (f"SIMULATED by {flight.get('simulator', 'tbmpc')} ({ran or 'run not recorded'}; {what}; evidence: "
            f"{flight.get('evidence')}), not flown: the plant is tbmpc's simulator of a quadrotor's horizontal "
            f"dynamics with {body}. The verdict is about that plant, not about a vehicle")
