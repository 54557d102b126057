"""One tube design, from ``tbmpc sets`` to the deployed controller: :class:`TubeDesign`.

The offline design of the paper (§3, §5.1; docs/design.md §3): the model (2)
(A, B, τ), the feedback K of (6) with A_K = A + B K, the QP (10) weights Q, R,
P and horizon N, the constraint sets X, U of (3), the disturbance set W, the
tube Z (its generators, :class:`tbmpc_cli.core.tube.MRPI`, and an outer
polytope), the tightened sets X̄ = X ⊖ Z (H = [I; −I]) and Ū = U ⊖ K Z
(H = [[1], [−1]]) with condition (8) row by row, the terminal set X̄f(0) (MOAS
of Gilbert & Tan 1991) with its support values on the rows of X̄ and Ū, and the
terminal set for tracking Ω_t (:class:`TrackingSet`, Limon et al. 2008/2010).

The online law's settings ride along with defaults — ``law`` (``tracking`` or
``paper``), the offset weight ``T``, the ``axes`` it drives and the QP
``solver`` — so the same object is what ``sets.json`` holds (the design) and
what ``controller.json`` holds (the design and these settings). The sets are
computed by :func:`tbmpc_cli.sets.design.design_sets`; the files are read and
written by :mod:`tbmpc_cli.stages.sets` and :mod:`tbmpc_cli.stages.export`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.tube import MRPI

#: the online laws: Limon et al. 2010 (default) and the paper's QP (10) with λ X̄f(0) ⊕ {X_r}
LAWS = ("tracking", "paper")
#: the online QP solvers (:mod:`tbmpc_cli.controller.solvers`)
SOLVERS = ("daqp", "osqp")
STATE_NAMES = ("position", "velocity", "angle")
#: the arithmetic of the generated C law (docs/design.md §3, C code)
PRECISIONS = ("float64", "float32")


@dataclass(frozen=True)
class SolverSettings:
    """The online QP's solver: ``name`` is ``daqp`` (exact dual active set, the default) or ``osqp``;
    ``eps``, ``rho``, ``sigma``, ``alpha`` (OSQP's relaxation α_ADMM, docs/design.md §8), ``scaling`` and
    ``check_termination`` are OSQP's (Stellato et al. 2020; ρ adapted, no polishing); ``max_iter``,
    ``time_limit`` and ``margin`` apply to both."""

    name: str = "daqp"
    eps: float = 1.0e-6
    max_iter: int = 4000
    #: seconds per step's solve (step() only: reset and set_reference are never timed); 0 disables;
    #: the C code has no clock
    time_limit: float = 0.004
    #: tightening of X̄, Ū and X̄f inside the QP (absolute, same units as the constraints)
    margin: float = 1.0e-5
    rho: float = 0.1
    sigma: float = 1.0e-6
    alpha: float = 1.6
    scaling: int = 10
    check_termination: int = 5


@dataclass
class TrackingSet:
    """Ω_t ⊂ R^{n+1} over (x̄_N, θ), with the steady-state map M_θ and the admissible θ range
    (:mod:`tbmpc_cli.sets.tracking`)."""

    #: (n + m,): (x̄_s, ū_s) = M_θ θ
    Mtheta: np.ndarray
    lambda_t: float
    omega: Polytope
    #: determination index of Gilbert & Tan's algorithm
    index: int
    theta_lo: float
    theta_hi: float

    @property
    def Mx(self) -> np.ndarray:
        return self.Mtheta[:-1]

    @property
    def Mu(self) -> float:
        return float(self.Mtheta[-1])


@dataclass
class CCode:
    """The arithmetic of the generated C law and, for float32, what its rounding is given in the tube
    (docs/design.md §3, *C code*; :mod:`tbmpc_cli.controller.precision`).

    The float32 law's input differs from the double law's by at most ``delta`` (``delta_measured``, the
    largest |u₃₂ − u₆₄| over ``samples`` reachable states and waypoints, times ``delta_factor``), and its
    nominal update X̄⁺ = A X̄ + B Ū rounds by at most ``eta`` per component (a priori, Higham's γ₄): the
    design's ``W`` contains ``W_data`` ⊕ B [−δ, δ] ⊕ [−η, η] (``W`` is W_data ⊕ B [−δ, δ] scaled about
    ``center`` by 1 + ``eta_scale``), so Z, X̄, Ū and both terminal sets are those of the enlarged W.
    ``cost``: X̄ and the waypoint range of the double-precision design beside this one's."""

    precision: str = "float64"
    delta: float = 0.0
    delta_measured: float = 0.0
    #: the largest |u₃₂ − u₆₄| on the sample of this (enlarged) design's own C law: ≤ delta
    delta_verified: float = 0.0
    delta_factor: float = 2.0
    samples: int = 0
    eta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    eta_scale: float = 0.0
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: W as identified (with vertices), before the float32 enlargement
    W_data: Polytope | None = None
    #: {"Xbar_float64": {"lower", "upper"}, "waypoints_float64": [lo, hi]} and the same of this design
    cost: dict[str, Any] = field(default_factory=dict)


@dataclass
class TubeDesign:
    """The tube design (module docstring); paper symbols, one law shared by ``axes``."""

    tau: float
    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3, 1)
    K: np.ndarray  # (1, 3)
    AK: np.ndarray  # (3, 3)
    Q: np.ndarray  # (3, 3)
    R: np.ndarray  # (1, 1)
    N: int
    P: np.ndarray  # (3, 3)
    X: Polytope
    U: Polytope
    W: Polytope
    #: Z by its generators (Raković et al. 2005): exact support values and membership
    mrpi: MRPI
    #: Z's outer polytope (each face an exact support value)
    Z: Polytope
    Xbar: Polytope
    Ubar: Polytope
    Xf0: Polytope
    xf0_support_xbar: np.ndarray  # h_{X̄f(0)}(rows of X̄), (6,)
    xf0_support_ubar: np.ndarray  # h_{K X̄f(0)}(rows of Ū), (2,)
    moas_index: int
    tracking: TrackingSet
    #: condition (8), one entry per row of X then U: name, bound, support, tightened, slack
    condition8: list[dict[str, Any]] = field(default_factory=list)
    #: the slack condition (8) requires of every row
    margin: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    #: the provenance recorded in the file it was loaded from (``inputs``: path and sha256), else empty
    inputs: list[dict[str, Any]] = field(default_factory=list, compare=False, repr=False)
    # ------------------------------------------------ the online law (controller.json)
    axes: tuple[str, ...] = ("x", "y")
    #: "tracking" (Limon et al. 2010) or "paper" (QP (10) with λ X̄f(0) ⊕ {X_r})
    law: str = "tracking"
    #: offset weight of the tracking law, V_O = T (θ − r)²
    T: float = 1000.0
    solver: SolverSettings = field(default_factory=SolverSettings)
    #: the generated C law's arithmetic and the enlargement of W it needs (controller.json key
    #: ``c_code``; None: float64, W as identified)
    c_code: CCode | None = None

    # ------------------------------------------------------------------ derived

    @property
    def feasible(self) -> bool:
        """Condition (8) holds on every row (and X̄, Ū are not empty)."""
        return bool(np.all(self.x_lo < self.x_hi) and self.u_lo < self.u_hi
                    and all(r["slack"] >= self.margin for r in self.condition8))

    def tightest_row(self) -> dict[str, Any] | None:
        """The row of condition (8) with the least slack (None without rows)."""
        return min(self.condition8, key=lambda r: r["slack"]) if self.condition8 else None

    @property
    def x_lo(self) -> np.ndarray:
        """Lower bounds of X̄ (H = [I; −I]: h = [hi; −lo])."""
        return -self.Xbar.h[3:]

    @property
    def x_hi(self) -> np.ndarray:
        return self.Xbar.h[:3].copy()

    @property
    def u_lo(self) -> float:
        return float(-self.Ubar.h[1])

    @property
    def u_hi(self) -> float:
        return float(self.Ubar.h[0])

    def z_axis_support(self) -> np.ndarray:
        """h_Z(e_j) and h_Z(−e_j): (2, 3)."""
        n = self.A.shape[0]
        return np.vstack([self.mrpi.support(np.eye(n)), self.mrpi.support(-np.eye(n))])

    def terminal_lambda(self, x_r: np.ndarray, u_r: float = 0.0) -> float:
        """λ(X_r) = min over rows of (ḡ_i − H_i X_r) / h_{X̄f(0)}(H_i) and (ū_j − H_u,j U_r) / h_{K X̄f(0)}(H_u,j),
        the largest λ with λ X̄f(0) ⊕ {X_r} ⊆ X̄ and λ K X̄f(0) ⊆ Ū (docs/design.md §3); rows with a
        non-positive support do not bound λ. Negative when X_r ∉ X̄ (not admissible)."""
        x_r = np.asarray(x_r, dtype=float)
        num = np.r_[self.Xbar.h - self.Xbar.H @ x_r, self.Ubar.h - self.Ubar.H.ravel() * u_r]
        den = np.r_[self.xf0_support_xbar, self.xf0_support_ubar]
        if np.any(num < 0):
            return float(np.min(num))  # outside X̄ / Ū
        pos = den > 1e-12
        return float(np.min(num[pos] / den[pos])) if pos.any() else float("inf")

    @property
    def waypoint_range(self) -> tuple[float, float]:
        """Admissible waypoints of the law: [θ_lo, θ_hi] (tracking: steady states in λ_t (X̄ × Ū)) or the
        position range of X̄ (paper, where a waypoint must also be reachable within N steps)."""
        if self.law == "tracking":
            return self.tracking.theta_lo, self.tracking.theta_hi
        return float(self.x_lo[0]), float(self.x_hi[0])

    def without_time_limit(self) -> "TubeDesign":
        """The same law with the solver's wall-clock limit off, for simulated time (a simulated flight
        and a replayed nominal trajectory must not depend on the machine's load)."""
        return replace(self, solver=replace(self.solver, time_limit=0.0))

    def summary(self) -> dict[str, Any]:
        """The figures ``tbmpc sets`` prints (JSON-ready)."""
        hz = self.z_axis_support()
        return {
            "mrpi": {"epsilon": self.mrpi.epsilon, "s": self.mrpi.s, "alpha": self.mrpi.alpha},
            "Z_support": {"plus": hz[0].tolist(), "minus": hz[1].tolist()},
            "KZ_support": float(self.mrpi.support(self.K.ravel())),
            "Xbar": {"lower": self.x_lo.tolist(), "upper": self.x_hi.tolist()},
            "Ubar": float(min(self.Ubar.h)),
            "moas": {"index": self.moas_index, "rows": int(len(self.Xf0.h))},
            "Omega_t": {"index": self.tracking.index, "rows": int(len(self.tracking.omega.h)),
                        "lambda_t": self.tracking.lambda_t,
                        "waypoints": [self.tracking.theta_lo, self.tracking.theta_hi]},
            "eig_AK": [complex(e).__repr__() for e in np.linalg.eigvals(self.AK)],
            "feasible": self.feasible,
            "timings": self.timings,
        }
