"""The bounds on every value that sizes a computation or conditions the online QP, stated once.

Two readers apply them and name the key that breaks one: the pipeline config
(:func:`tbmpc_cli.core.config.check_limits` and the sections' checks, key
``controller.N``) and the loaders and writers of ``sets.json`` and
``controller.json`` (:mod:`tbmpc_cli.stages.design_file`, key ``N``), since a
file can be edited and its checksum recomputed (docs/design.md §2, §4). A value
inside these bounds keeps a load under a few seconds and well under 1 GB, and the
online QP well posed (its Hessian factorisable by DAQP); a value outside them is
refused before anything is computed from it.

* Sizes: the horizon N (the condensed QP holds N² entries), s of Algorithm 1 and
  the generator count s × |vert W| and its product with Z's faces (Z's support
  values cost one product per generator and direction), Z's directions, the rows
  of every stored polytope, W's vertices and those enumerated for a terminal
  set, the MOAS determination index.
* Weights: Q, R (their eigenvalues) and the offset weight T of the tracking law
  lie within a range of orders of magnitude; the condensed Hessian of the law must
  have a condition number below :data:`MAX_QP_CONDITION` (checked on the design,
  where the model is known).
* Solver settings: :data:`SOLVER_BOUNDS`, by their name in ``controller.json``'s
  ``solver`` (:class:`tbmpc_cli.core.design.SolverSettings`); the config gives
  four of them as ``controller.qp_*`` (:data:`SOLVER_CONFIG_KEYS`).

A :class:`Bound` is an interval with open or closed ends; :meth:`Bound.problem`
is the message of a value outside it (``must be <= 500 (MAX_HORIZON), got 2000``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: smallest sampling period [s]: 1 kHz, beyond any motion-capture rate the pipeline reads
MIN_TAU = 1.0e-3
#: longest horizon N [steps]: the condensed QP holds N² entries per axis
MAX_HORIZON = 500
#: most values per axis of the α/β sweep grid, and most cells of the whole grid
MAX_SWEEP_COUNT = 200
MAX_SWEEP_CELLS = 10_000
#: most spread directions of Z's outer polytope (sets.directions, mrpi.n_directions)
MAX_DIRECTIONS = 5_000
#: caps on s of Algorithm 1 (sets.max_s, mrpi.s) and on the MOAS determination index (sets.moas_max_iter)
MAX_MRPI_S = 100_000
MAX_MOAS_ITER = 10_000
#: most grid samples of one log: its duration / tau (2e6 is 27 h at tau = 0.05 s, ~200 MB of arrays)
MAX_GRID_SAMPLES = 2_000_000
#: most generators A_K^i w_v of Z (s × the vertices of W): ~50 MB
MAX_TUBE_GENERATORS = 2_000_000
#: most products of Z's support values on load: (its faces + 8) × the generators (~7 ns each: ~3.5 s)
MAX_TUBE_PRODUCTS = 500_000_000
#: most vertices of W (a hull of ~10⁴ residuals has ~100)
MAX_W_VERTICES = 2_000
#: most rows of a stored polytope (W; Z has its 2n + 2 + n_directions)
MAX_SET_ROWS = 5_000
#: most rows of a terminal set (X̄f(0), Ω_t; the paper's: 74 and 180): their vertices are enumerated on
#: load, and a 4-D polytope of m rows can have ~m²/2 of them (1000 rows: ~1.6 s and ~350 MB in Qhull at worst)
MAX_TERMINAL_ROWS = 1_000
#: most vertices of a terminal set, as enumerated on load (the paper's Ω_t: ~1600)
MAX_TERMINAL_VERTICES = 50_000
#: range of the weights Q, R (their eigenvalues; the paper's are 0.8–5)
MIN_WEIGHT = 1.0e-6
MAX_WEIGHT = 1.0e6
#: largest offset weight T of the tracking law [1/m²] (its default is 1000; at 1e12 DAQP's answers drift)
MAX_OFFSET_WEIGHT = 1.0e8
#: largest condition number of the online QP's condensed Hessian (the paper's design: ~200)
MAX_QP_CONDITION = 1.0e10
#: largest iteration budget per solve (DAQP and OSQP keep it in a C int)
MAX_QP_ITER = 1_000_000
#: largest wall-clock budget per step's solve [s]
MAX_QP_TIME_LIMIT = 10.0


def _fmt(v: float) -> str:
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    return f"{v:g}"


@dataclass(frozen=True)
class Bound:
    """lo ≤ v ≤ hi (``lo_open``/``hi_open``: strict); ``name`` (``lo_name``) is the constant of this
    module that sets hi (lo), named in the message."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    name: str = ""
    #: the constant that sets ``lo``, where one does
    lo_name: str = ""

    def holds(self, v: float) -> bool:
        """v inside the interval (NaN, ±inf and an integer beyond the float range are not)."""
        try:
            x = float(v)
        except (OverflowError, TypeError, ValueError):
            return False
        if not math.isfinite(x):
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def text(self) -> str:
        """``in (0, 0.01)``, ``in [1, 500] (MAX_HORIZON)``."""
        iv = f"{'(' if self.lo_open else '['}{_fmt(self.lo)}, {_fmt(self.hi)}{')' if self.hi_open else ']'}"
        return f"in {iv}" + (f" ({self.name})" if self.name else "")

    def problem(self, v: float) -> str | None:
        """None when ``v`` holds, else the message: ``must be in (0, 0.01), got v`` for an interval;
        for a cap named by a constant the side that fails, ``must be >= 1, got 0`` or
        ``must be <= 500 (MAX_HORIZON), got 2000``."""
        if self.holds(v):
            return None
        try:
            shown = _fmt(v)
        except (TypeError, ValueError, OverflowError):
            shown = repr(v)[:40]
        if len(shown) > 40:
            shown = f"a number of {len(shown)} digits"
        if not self.name:
            return f"must be {self.text()}, got {shown}"
        try:
            low = float(v) < self.lo or (self.lo_open and float(v) == self.lo)
        except (TypeError, ValueError, OverflowError):
            low = False
        if low:
            named = f" ({self.lo_name})" if self.lo_name else ""
            return f"must be {'>' if self.lo_open else '>='} {_fmt(self.lo)}{named}, got {shown}"
        return f"must be {'<' if self.hi_open else '<='} {_fmt(self.hi)} ({self.name}), got {shown}"


#: bounds by the key of sets.json / controller.json (the config's keys are in its checks)
HORIZON = Bound(1, MAX_HORIZON, name="MAX_HORIZON")
OFFSET_WEIGHT = Bound(0.0, MAX_OFFSET_WEIGHT, lo_open=True, name="MAX_OFFSET_WEIGHT")
WEIGHT = Bound(MIN_WEIGHT, MAX_WEIGHT, name="MAX_WEIGHT", lo_name="MIN_WEIGHT")
MRPI_S = Bound(1, MAX_MRPI_S, name="MAX_MRPI_S")
DIRECTIONS = Bound(0, MAX_DIRECTIONS, name="MAX_DIRECTIONS")
MOAS_INDEX = Bound(0, MAX_MOAS_ITER, name="MAX_MOAS_ITER")

#: the online QP's solver settings by their name in controller.json's ``solver``
SOLVER_BOUNDS: dict[str, Bound] = {
    "eps": Bound(0.0, 1e-2, lo_open=True, hi_open=True),
    "max_iter": Bound(1, MAX_QP_ITER, name="MAX_QP_ITER"),
    "time_limit": Bound(0.0, MAX_QP_TIME_LIMIT, name="MAX_QP_TIME_LIMIT"),
    "margin": Bound(0.0, 1e-2, hi_open=True),
    "rho": Bound(0.0, 1e6, lo_open=True),
    "sigma": Bound(0.0, 1e6, lo_open=True),
    "alpha": Bound(0.0, 2.0, lo_open=True, hi_open=True),
    "scaling": Bound(0, 100),
    "check_termination": Bound(1, MAX_QP_ITER, name="MAX_QP_ITER"),
}
#: the solver settings the config gives, by their name there (controller.qp_*)
SOLVER_CONFIG_KEYS: dict[str, str] = {"eps": "qp_eps", "max_iter": "qp_max_iter", "time_limit": "qp_time_limit",
                                      "margin": "qp_margin"}
#: ε of Algorithm 1 (sets.epsilon, mrpi.epsilon) and λ_t of Ω_t (sets.lambda_t, tracking.lambda_t)
EPSILON = Bound(0.0, 1.0, lo_open=True, hi_open=True)
LAMBDA_T = Bound(0.0, 1.0, lo_open=True, hi_open=True)
