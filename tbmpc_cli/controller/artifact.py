"""``controller.json`` (schema ``tbmpc.controller/2``): everything the online law needs.

docs/design.md §2: the model (A, B, τ), the feedback K and A_K = A + B K, the QP
(10) weights Q, R, P and horizon N, the constraint sets X, U, the disturbance
set W, the tube Z (outer polytope plus the ε-outer mRPI parameters
``{epsilon, s, alpha}`` of Raković et al. 2005), the tightened sets
X̄ = X ⊖ Z (H = [I; −I]) and Ū = U ⊖ K Z (H = [[1], [−1]]), the terminal set
X̄f(0) (MOAS of Gilbert & Tan 1991) and its support values on the rows of X̄
and Ū, from which λ(X_r) has a closed form, the tracking set Ω_t with the
steady-state map M_θ and the admissible waypoint range (Limon et al. 2008/2010,
:mod:`tbmpc_cli.sets.tracking`), the online law (``tracking`` or ``paper``)
with its offset weight T, and the solver settings of the online QP — plus
provenance (the sets and config files).

Loading refuses, naming the file and key: a wrong or unknown schema, a
truncated file, NaN/Inf, wrong shapes, a missing or mismatching checksum,
and content that is inconsistent (A_K ≠ A + B K, P not the Lyapunov solution
of §3, A_K not Schur, X̄/Ū not in the [I; −I] form the runtime relies on) —
and the math of the design is re-verified (:mod:`tbmpc_cli.sets.verify`: X̄ ⊆
X ⊖ Z, Ū ⊆ U ⊖ K Z, both terminal sets inside the constraints and invariant),
since a checksum is no protection against a deliberate edit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tbmpc_cli.core.artifacts import Artifact, load_json_artifact, write_json_artifact
from tbmpc_cli.core.config import Config, ControllerConfig
from tbmpc_cli.controller import ControllerError
from tbmpc_cli.core.errors import DesignError, TbmpcError
from tbmpc_cli.controller.condensed import LAWS, CondensedQP, condense
from tbmpc_cli.controller.solvers import SOLVERS
from tbmpc_cli.sets.design import SetsDesign, terminal_lambda
from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.tube import MRPI
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.sets.tracking import TrackingSet, tracking_from_payload, tracking_payload
from tbmpc_cli.sets.verify import verify_terminal, verify_tightening, verify_tracking

SCHEMA = "tbmpc.controller/2"
#: earlier schemas, refused with a message naming what changed
OLD_SCHEMAS = {"tbmpc.controller/1": "before the tracking law (Ω_t, M_θ, T) and the DAQP solver"}

#: polytopes stored in controller.json, with their dimension
POLYTOPES: dict[str, int] = {"X": 3, "U": 1, "W": 3, "Z": 3, "Xbar": 3, "Ubar": 1, "Xf0": 3}


@dataclass(frozen=True)
class SolverSettings:
    """The online QP's solver (:mod:`.solvers`): ``name`` is ``daqp`` (exact dual active set, the
    default) or ``osqp``; ``eps``, ``rho``, ``sigma``, ``alpha``, ``scaling`` and ``check_termination``
    are OSQP's (Stellato et al. 2020; ρ adapted, no polishing), ``max_iter``, ``time_limit`` and
    ``margin`` apply to both."""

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
class ControllerArtifact:
    """The contents of ``controller.json`` (paper symbols; one law shared by ``axes``)."""

    tau: float
    axes: tuple[str, ...]
    N: int
    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3, 1)
    K: np.ndarray  # (1, 3)
    AK: np.ndarray  # (3, 3)
    Q: np.ndarray  # (3, 3)
    R: np.ndarray  # (1, 1)
    P: np.ndarray  # (3, 3)
    X: Polytope
    U: Polytope
    W: Polytope
    Z: Polytope
    Xbar: Polytope
    Ubar: Polytope
    Xf0: Polytope
    xf0_support_xbar: np.ndarray  # h_{X̄f(0)}(rows of X̄), (6,)
    xf0_support_ubar: np.ndarray  # h_{K X̄f(0)}(rows of Ū), (2,)
    mrpi: dict[str, Any]  # {"epsilon", "s", "alpha", "M", "scale" (3,), "n_directions"} of Raković 2005 Alg. 1
    tracking: TrackingSet
    moas_index: int = 0
    #: the online law: "tracking" (Limon et al. 2010) or "paper" (QP (10) with λ X̄f(0) ⊕ {X_r})
    law: str = "tracking"
    #: offset weight of the tracking law, V_O = T (θ − r)²
    T: float = 1000.0
    solver: SolverSettings = field(default_factory=SolverSettings)

    # ------------------------------------------------------------------ derived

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

    def terminal_lambda(self, x_r: np.ndarray) -> float:
        """λ(X_r) of docs/design.md §3 in closed form from the stored support values
        (:func:`tbmpc_cli.sets.design.terminal_lambda`; U_r = 0); negative when X_r ∉ X̄."""
        return terminal_lambda(self, x_r)  # type: ignore[arg-type]  # same attributes as SetsDesign

    @property
    def waypoint_range(self) -> tuple[float, float]:
        """Admissible waypoints of the law: [θ_lo, θ_hi] (tracking: steady states in λ_t (X̄ × Ū)) or the
        position range of X̄ (paper, where a waypoint must also be reachable within N steps)."""
        if self.law == "tracking":
            return self.tracking.theta_lo, self.tracking.theta_hi
        return float(self.x_lo[0]), float(self.x_hi[0])

    def condensed(self) -> CondensedQP:
        """The nominal QP of this artifact's law in condensed form (:mod:`.condensed`)."""
        return condense(
            self.law, A=self.A, B=self.B, K=self.K, Q=self.Q, R=float(self.R[0, 0]), P=self.P, N=self.N,
            x_lo=self.x_lo, x_hi=self.x_hi, u_lo=self.u_lo, u_hi=self.u_hi, margin=self.solver.margin,
            Hf=self.Xf0.H, hf=self.Xf0.h, Homega=self.tracking.omega.H, homega=self.tracking.omega.h,
            Mtheta=self.tracking.Mtheta, T=self.T,
        )

    def without_time_limit(self) -> "ControllerArtifact":
        """The same law with OSQP's wall-clock limit off, for simulated time (a simulated flight
        and a replayed nominal trajectory must not depend on the machine's load)."""
        return replace(self, solver=replace(self.solver, time_limit=0.0))

    def tube(self) -> MRPI:
        """The ε-outer mRPI set Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W, for exact support values and membership."""
        m = self.mrpi
        return MRPI(
            AK=self.AK, W=self.W, s=int(m["s"]), alpha=float(m["alpha"]), epsilon=float(m["epsilon"]),
            scale=np.asarray(m["scale"], dtype=float), M=float(m["M"]), extra_directions=self.K,
            n_directions=int(m["n_directions"]),
        )

    # ------------------------------------------------------------------ (de)serialisation

    def payload(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "tau": self.tau,
            "axes": list(self.axes),
            "N": self.N,
            **{k: getattr(self, k) for k in ("A", "B", "K", "AK", "Q", "R", "P")},
            **{k: getattr(self, k).to_dict() for k in POLYTOPES},
            "xf0_support_xbar": self.xf0_support_xbar,
            "xf0_support_ubar": self.xf0_support_ubar,
            "mrpi": dict(self.mrpi),
            "moas_index": self.moas_index,
            "tracking": tracking_payload(self.tracking),
            "law": self.law,
            "T": self.T,
            "solver": asdict(self.solver),
        }
        return doc

    def validate(self, where: str) -> None:
        """Cross-checks the runtime relies on; raise :class:`ControllerError` naming ``where`` and the key."""

        def fail(key: str, msg: str) -> ControllerError:
            return ControllerError(f"{where}: key '{key}': {msg}")

        if not self.tau > 0:
            raise fail("tau", "must be > 0")
        if self.N < 1:
            raise fail("N", "the horizon must be >= 1")
        if not self.axes or any(a not in ("x", "y") for a in self.axes) or len(set(self.axes)) != len(self.axes):
            raise fail("axes", "expected distinct axes from [x, y]")
        scale = 1.0 + np.abs(self.A).max() + np.abs(self.B).max() * np.abs(self.K).max()
        if np.abs(self.A + self.B @ self.K - self.AK).max() > 1e-9 * scale:
            raise fail("AK", "is not A + B K; the file is inconsistent, regenerate it with tbmpc export")
        rho = float(np.max(np.abs(np.linalg.eigvals(self.AK))))
        if not rho < 1:
            raise fail("K", f"A + B K is not Schur (spectral radius {rho:.4f}); the tube does not exist")
        for key in ("Q", "P"):
            M = getattr(self, key)
            if np.abs(M - M.T).max() > 1e-9 * (1 + np.abs(M).max()) or np.linalg.eigvalsh(M).min() <= 0:
                raise fail(key, "must be symmetric positive definite")
        if not self.R[0, 0] > 0:
            raise fail("R", "must be > 0")
        lyap = self.AK.T @ self.P @ self.AK - self.P + self.Q + self.K.T @ self.R @ self.K
        if np.abs(lyap).max() > 1e-6 * (1 + np.abs(self.P).max()):
            raise fail("P", "does not solve A_Kᵀ P A_K − P + Q + Kᵀ R K = 0 (docs/design.md §3); regenerate it")
        box3 = np.vstack([np.eye(3), -np.eye(3)])
        if self.Xbar.H.shape != (6, 3) or np.abs(self.Xbar.H - box3).max() > 1e-12:
            raise fail("Xbar", "expected a box with H = [I; −I] (upper bounds first)")
        if self.Ubar.H.shape != (2, 1) or np.abs(self.Ubar.H - np.array([[1.0], [-1.0]])).max() > 1e-12:
            raise fail("Ubar", "expected an interval with H = [[1], [−1]]")
        if np.any(self.x_lo >= self.x_hi) or not self.u_lo < self.u_hi:
            raise fail("Xbar", "X̄ or Ū is empty: condition (8) fails; the design is infeasible")
        if self.xf0_support_xbar.shape != (6,):
            raise fail("xf0_support_xbar", f"expected 6 values (rows of X̄), got {self.xf0_support_xbar.shape}")
        if self.xf0_support_ubar.shape != (2,):
            raise fail("xf0_support_ubar", f"expected 2 values (rows of Ū), got {self.xf0_support_ubar.shape}")
        lam0 = self.terminal_lambda(np.zeros(3))
        if not lam0 >= 1 - 1e-6:
            raise fail("Xf0", f"X̄f(0) is not inside X̄ and Ū (λ(0) = {lam0:.4g} < 1); regenerate sets.json")
        for key in ("epsilon", "s", "alpha", "M", "n_directions"):
            v = self.mrpi.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise fail("mrpi", f"needs a finite number '{key}'")
        if not (self.mrpi["s"] >= 1 and 0 <= self.mrpi["alpha"] < 1):
            raise fail("mrpi", "needs s >= 1 and 0 <= alpha < 1")
        scale = np.asarray(self.mrpi.get("scale"), dtype=float)
        if scale.shape != (3,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise fail("mrpi", "needs 'scale': 3 positive numbers")
        if self.law not in LAWS:
            raise fail("law", f"expected one of {', '.join(LAWS)}, got {self.law!r}")
        if not (self.T > 0 and np.isfinite(self.T)):
            raise fail("T", "the offset weight must be a finite number > 0")
        try:  # the math of the design, not its checksum (tbmpc_cli.sets.verify)
            verify_tightening(self.tube(), self.K, self.X, self.U, self.Xbar, self.Ubar, where)
            verify_terminal(self.AK, self.K, self.Xbar, self.Ubar, self.Xf0, where)
            verify_tracking(self.A, self.B, self.K, self.Xbar, self.Ubar, self.tracking, where)
        except SetsError as err:
            raise ControllerError(str(err)) from err
        s = self.solver
        if s.name not in SOLVERS:
            raise fail("solver", f"'name' must be one of {', '.join(SOLVERS)}, got {s.name!r}")
        if not (0 < s.eps < 1e-2 and s.max_iter >= 1 and s.time_limit >= 0 and 0 <= s.margin < 1e-2):
            raise fail("solver", "eps in (0, 0.01), max_iter >= 1, time_limit >= 0, margin in [0, 0.01) are required")
        if not (s.rho > 0 and s.sigma > 0 and 0 < s.alpha < 2 and s.scaling >= 0 and s.check_termination >= 1):
            raise fail("solver", "rho > 0, sigma > 0, 0 < alpha < 2, scaling >= 0, check_termination >= 1 are required")


# --------------------------------------------------------------------------- build from the sets design


def _same(a: Any, b: Any, tol: float = 1e-9) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.size == b.size and bool(np.all(np.abs(a.ravel() - b.ravel()) <= tol * (1 + np.abs(b.ravel()))))


def from_design(design: SetsDesign, cfg: Config, where: str = "sets.json") -> ControllerArtifact:
    """Assemble the controller from a :class:`tbmpc_cli.sets.design.SetsDesign` and the
    pipeline config (N, τ, axes and the OSQP settings come from ``cfg.controller``).

    Refuses (``ControllerError``, exit 2) a design made with another K, Q, R or
    other constraints than the config, and (``DesignError``, exit 1) a design
    for which condition (8) fails.
    """
    c = cfg.controller
    cfg_name = cfg.path or "config"
    if not bool(getattr(design, "feasible", False)):
        raise DesignError(f"{where}: condition (8) fails (Z ⊄ X or K Z ⊄ U); there is no controller to export")
    tau = float(getattr(design, "tau", cfg.tau))
    if abs(tau - cfg.tau) > 1e-12:  # A, B (and so every set) are for the design's sampling period
        raise ControllerError(f"{where}: key 'tau' is {tau:g} s but {cfg_name} key 'tau' is {cfg.tau:g} s; "
                              "rerun tbmpc identify and tbmpc sets with this config")
    checks = {"K": (design.K, c.K), "Q": (np.diag(np.asarray(design.Q, dtype=float)), c.Q), "R": (design.R, c.R)}
    for key, (found, want) in checks.items():
        if not _same(found, want):
            raise ControllerError(
                f"{where}: was designed with {key} = {np.asarray(found).ravel().tolist()} but {cfg_name} "
                f"key 'controller.{key}' is {np.asarray(want, dtype=float).ravel().tolist()}; rerun tbmpc sets with this config"
            )
    k = cfg.constraints
    X_cfg = Polytope.from_box([k.position[0], -k.velocity, -k.angle], [k.position[1], k.velocity, k.angle])
    if not (_same(design.X.support(X_cfg.H), X_cfg.h) and _same(design.U.support(np.array([[1.0], [-1.0]])), [k.input, k.input])):
        raise ControllerError(
            f"{where}: its constraint sets X, U differ from {cfg_name} key 'constraints'; rerun tbmpc sets with this config"
        )
    return controller_artifact(design, c, tuple(cfg.axes), where)


def controller_artifact(design: SetsDesign, controller: ControllerConfig, axes: Sequence[str] = ("x", "y"),
                        where: str = "design") -> ControllerArtifact:
    """The controller of ``design`` with the online law's settings of ``controller`` (law, T, N, solver),
    for ``axes``: no file and no pipeline config needed (docs/design.md §3). The design's τ, K, Q, R and
    sets are taken as they are; :func:`from_design` first checks them against a config."""
    c = controller
    if not design.feasible:
        raise DesignError(f"{where}: condition (8) fails (Z ⊄ X or K Z ⊄ U); there is no controller to export")
    mrpi = design.mrpi
    art = ControllerArtifact(
        tau=float(design.tau),
        axes=tuple(axes),
        N=int(c.N),
        A=np.asarray(design.A, dtype=float).reshape(3, 3),
        B=np.asarray(design.B, dtype=float).reshape(3, 1),
        K=np.asarray(design.K, dtype=float).reshape(1, 3),
        AK=np.asarray(design.AK, dtype=float).reshape(3, 3),
        Q=np.asarray(design.Q, dtype=float).reshape(3, 3),
        R=np.asarray(design.R, dtype=float).reshape(1, 1),
        P=np.asarray(design.P, dtype=float).reshape(3, 3),
        X=design.X,
        U=design.U,
        W=design.W,
        Z=design.Z,
        Xbar=design.Xbar,
        Ubar=design.Ubar,
        Xf0=design.Xf0,
        xf0_support_xbar=np.asarray(design.xf0_support_xbar, dtype=float).ravel(),
        xf0_support_ubar=np.asarray(design.xf0_support_ubar, dtype=float).ravel(),
        mrpi={
            "epsilon": float(mrpi.epsilon), "s": int(mrpi.s), "alpha": float(mrpi.alpha), "M": float(mrpi.M),
            "scale": np.asarray(mrpi.scale, dtype=float).ravel().tolist(), "n_directions": int(mrpi.n_directions),
        },
        moas_index=int(getattr(design, "moas_index", 0)),
        tracking=design.tracking,
        law=c.law,
        T=float(c.T),
        solver=SolverSettings(name=c.solver, eps=c.qp_eps, max_iter=c.qp_max_iter, time_limit=c.qp_time_limit,
                              margin=c.qp_margin),
    )
    art.validate(where)
    return art


# --------------------------------------------------------------------------- files


def save_controller(path: str | Path, art: ControllerArtifact, inputs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Validate and write ``controller.json`` atomically; return the document written."""
    art.validate(str(path))
    return write_json_artifact(path, SCHEMA, art.payload(), inputs)


def _solver(doc: Artifact) -> SolverSettings:
    raw = doc.mapping("solver")
    names = SolverSettings.__dataclass_fields__
    unknown = sorted(set(raw) - set(names))
    if unknown:
        raise doc.error("solver", f"unknown setting '{unknown[0]}' (allowed: {', '.join(names)})")
    kwargs: dict[str, Any] = {}
    for name, f in names.items():
        if name not in raw:
            raise doc.error("solver", f"missing setting '{name}'")
        v = raw[name]
        if f.type in ("str", str):
            if not isinstance(v, str):
                raise doc.error("solver", f"setting '{name}' must be a string")
            kwargs[name] = v
            continue
        typ = int if f.type in ("int", int) else float
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (typ is int and not isinstance(v, int)):
            raise doc.error("solver", f"setting '{name}' must be {'an integer' if typ is int else 'a number'}")
        if not np.isfinite(v):
            raise doc.error("solver", f"setting '{name}' is not finite")
        kwargs[name] = typ(v)
    return SolverSettings(**kwargs)


def load_controller(path: str | Path) -> ControllerArtifact:
    """Load and check ``controller.json``; every problem is a :class:`ControllerError` naming file and key."""
    try:
        doc = load_json_artifact(path, [SCHEMA, *OLD_SCHEMAS])
        if doc.schema in OLD_SCHEMAS:
            raise ControllerError(f"{path}: schema '{doc.schema}' was written by an earlier tbmpc "
                                  f"({OLD_SCHEMAS[doc.schema]}); this version reads '{SCHEMA}': "
                                  "export the controller again from a sets.json of this version")
        if "checksum" not in doc:
            raise ControllerError(f"{path}: missing key 'checksum'; a controller must be written by tbmpc export")
        polys = {}
        for key, dim in POLYTOPES.items():
            polys[key] = Polytope.from_dict(doc.mapping(key), where=f"{path}: key '{key}'", dim=dim)
        raw_axes = doc["axes"]
        if not isinstance(raw_axes, list) or not all(isinstance(a, str) for a in raw_axes):
            raise doc.error("axes", "expected a list of axis names")
        mrpi = doc.mapping("mrpi")
        art = ControllerArtifact(
            tau=doc.number("tau", positive=True),
            axes=tuple(raw_axes),
            N=doc.integer("N", minimum=1),
            A=doc.array("A", (3, 3)),
            B=doc.array("B", (3, 1)),
            K=doc.array("K", (1, 3)),
            AK=doc.array("AK", (3, 3)),
            Q=doc.array("Q", (3, 3)),
            R=doc.array("R", (1, 1)),
            P=doc.array("P", (3, 3)),
            xf0_support_xbar=doc.array("xf0_support_xbar", (6,)),
            xf0_support_ubar=doc.array("xf0_support_ubar", (2,)),
            mrpi={k: mrpi.get(k) for k in ("epsilon", "s", "alpha", "M", "scale", "n_directions")},
            moas_index=doc.integer("moas_index", minimum=0),
            tracking=tracking_from_payload(doc.mapping("tracking"), f"{path}: key 'tracking'"),
            law=doc["law"] if isinstance(doc["law"], str) else "",
            T=doc.number("T", positive=True),
            solver=_solver(doc),
            **polys,
        )
    except ControllerError:
        raise
    except TbmpcError as err:  # ArtifactError / SetsError from the frame: already names file and key
        raise ControllerError(str(err)) from err
    art.validate(str(path))
    return art
