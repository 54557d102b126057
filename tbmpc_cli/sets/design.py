"""The offline TBMPC design of the paper (§3, §5.1) and ``sets.json``.

Given the model (2) (A, B), the gain K of (6), the disturbance set W and the
constraints (3):

1. A_K = A + B K must be Schur (error dynamics (7));
2. Z: the ε-outer mRPI approximation (Raković et al. 2005, :mod:`.mrpi`), ε
   applied to states scaled by the constraint half-ranges;
3. tightening by support values, never an explicit Z:
   X̄ = X ⊖ Z = {H x <= h − h_Z(H_i)},  Ū = U ⊖ K Z = {±u <= u_max − h_Z(±Kᵀ)};
4. condition (8), Z ⊆ X and K Z ⊆ U, i.e. h_Z(H_i) <= h_i − margin per row;
   failing it is an infeasible design (exit 1) naming the row and the excess;
5. P from the Lyapunov equation A_Kᵀ P A_K − P + Q + Kᵀ R K = 0 (docs/design.md §3;
   the paper's text says Riccati but prints this equation);
6. the terminal set X̄f(0): the MOAS of x⁺ = A_K x under x ∈ X̄, K x ∈ Ū
   (Gilbert & Tan 1991, :mod:`.moas`), with its support values in the rows of
   X̄ and Ū stored so that λ(X_r) has a closed form online (:func:`terminal_lambda`);
7. the terminal set for tracking Ω_t over (x̄, θ) and the admissible waypoint range
   (Limon et al. 2008/2010, :mod:`.tracking`).

Both terminal sets are computed, so that either online law can be exported from
one ``sets.json`` (``controller.law``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from tbmpc_cli.core.artifacts import load_json_artifact, sha256_file, write_json_artifact
from tbmpc_cli.core.config import Config, ConstraintsConfig, ControllerConfig, SetsConfig
from tbmpc_cli.core.model import LinearModel, load_model
from tbmpc_cli.core.errors import InfeasibleDesign, SetsError
from tbmpc_cli.sets.moas import moas
from tbmpc_cli.core.tube import MRPI, require_schur
from tbmpc_cli.sets.mrpi import mrpi_outer
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.sets.tracking import TrackingSet, tracking_from_payload, tracking_payload, tracking_set
from tbmpc_cli.sets.verify import verify_terminal, verify_tightening, verify_tracking

SCHEMA = "tbmpc.sets/2"
#: the schema before the tracking set Ω_t was added: refused with a message naming the change
OLD_SCHEMAS = {"tbmpc.sets/1": "before the tracking law's terminal set Ω_t"}
STATE_NAMES = ("position", "velocity", "angle")


# --------------------------------------------------------------------------- pieces


def constraint_sets(c: ConstraintsConfig) -> tuple[Polytope, Polytope, list[str], list[str]]:
    """X and U of (3) as polytopes with rows [I; −I] (upper bounds first) and row names."""
    lo, hi = c.position
    X = Polytope.from_box([lo, -c.velocity, -c.angle], [hi, c.velocity, c.angle])
    U = Polytope.from_box([-c.input], [c.input])
    x_names = [f"{s} <= {b:g}" for s, b in zip(STATE_NAMES, X.h[:3])] + [
        f"{s} >= {-b:g}" for s, b in zip(STATE_NAMES, X.h[3:])
    ]
    u_names = [f"input <= {c.input:g}", f"input >= {-c.input:g}"]
    return X, U, x_names, u_names


def state_scale(c: ConstraintsConfig) -> np.ndarray:
    """Half-ranges of the state constraints: ε is applied to x / scale (see :mod:`.mrpi`)."""
    lo, hi = c.position
    return np.array([(hi - lo) / 2.0, c.velocity, c.angle])


def lyapunov_P(AK: np.ndarray, Q: np.ndarray, K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """P solving A_Kᵀ P A_K − P + Q + Kᵀ R K = 0 (requires A_K Schur)."""
    require_schur(AK)
    P = solve_discrete_lyapunov(AK.T, Q + K.T @ R @ K)
    return 0.5 * (P + P.T)


@dataclass
class Tightening:
    """X̄, Ū and the condition (8) row by row."""

    Xbar: Polytope
    Ubar: Polytope
    #: one entry per row of X then U: name, bound h_i, support h_Z (or h_KZ), tightened bound, slack h_i − h_Z
    rows: list[dict[str, Any]]
    margin: float

    @property
    def feasible(self) -> bool:
        return all(r["slack"] >= self.margin for r in self.rows)

    def worst(self) -> dict[str, Any]:
        return min(self.rows, key=lambda r: r["slack"])

    def failure(self) -> str:
        """One line naming every failing row of condition (8) and by how much."""
        bad = [r for r in self.rows if r["slack"] < self.margin]
        parts = [f"'{r['name']}' by {self.margin - r['slack']:.4g} (support of Z {r['support']:.4g})" for r in bad]
        empty = ""
        if self.Xbar.is_empty():
            empty = "X̄ = X ⊖ Z is empty; "
        elif self.Ubar.h.sum() < 0:
            empty = "Ū = U ⊖ KZ is empty; "
        return (
            f"condition (8) fails: {empty}Z exceeds the constraints on {', '.join(parts)}; "
            "reduce W (identification, α/β), change K, or relax the constraints"
        )


def tighten(
    Z: MRPI, K: np.ndarray, X: Polytope, U: Polytope, x_names: Sequence[str], u_names: Sequence[str], margin: float
) -> Tightening:
    """X̄ = X ⊖ Z and Ū = U ⊖ KZ by one support value per row; condition (8) with ``margin``."""
    hz_x = Z.support(X.H)
    hz_u = Z.support(U.H @ K)  # h_{KZ}(d) = h_Z(Kᵀ d)
    rows = [
        {"name": n, "bound": float(b), "support": float(s), "tightened": float(b - s), "slack": float(b - s)}
        for n, b, s in zip([*x_names, *u_names], np.r_[X.h, U.h], np.r_[hz_x, hz_u])
    ]
    return Tightening(Xbar=X.pontryagin(hz_x), Ubar=U.pontryagin(hz_u), rows=rows, margin=margin)


# --------------------------------------------------------------------------- the design


@dataclass
class SetsDesign:
    tau: float
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray  # (1, 3)
    AK: np.ndarray
    Q: np.ndarray
    R: np.ndarray  # (1, 1)
    N: int
    P: np.ndarray
    X: Polytope
    U: Polytope
    W: Polytope
    mrpi: MRPI
    Z: Polytope
    Xbar: Polytope
    Ubar: Polytope
    Xf0: Polytope
    xf0_support_xbar: np.ndarray
    xf0_support_ubar: np.ndarray
    moas_index: int
    tightening: Tightening
    tracking: TrackingSet
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.tightening.feasible

    def z_axis_support(self) -> np.ndarray:
        """h_Z(e_j) and h_Z(−e_j): (2, 3)."""
        n = self.A.shape[0]
        return np.vstack([self.mrpi.support(np.eye(n)), self.mrpi.support(-np.eye(n))])

    def summary(self) -> dict[str, Any]:
        hz = self.z_axis_support()
        return {
            "mrpi": {"epsilon": self.mrpi.epsilon, "s": self.mrpi.s, "alpha": self.mrpi.alpha},
            "Z_support": {"plus": hz[0].tolist(), "minus": hz[1].tolist()},
            "KZ_support": float(self.mrpi.support(self.K.ravel())),
            "Xbar": {"lower": (-self.Xbar.h[3:]).tolist(), "upper": self.Xbar.h[:3].tolist()},
            "Ubar": float(min(self.Ubar.h)),
            "moas": {"index": self.moas_index, "rows": int(len(self.Xf0.h))},
            "Omega_t": {"index": self.tracking.index, "rows": int(len(self.tracking.omega.h)),
                        "lambda_t": self.tracking.lambda_t,
                        "waypoints": [self.tracking.theta_lo, self.tracking.theta_hi]},
            "eig_AK": [complex(e).__repr__() for e in np.linalg.eigvals(self.AK)],
            "feasible": self.feasible,
            "timings": self.timings,
        }


def design_sets(
    model: LinearModel, W: Polytope, controller: ControllerConfig, constraints: ConstraintsConfig,
    sets: SetsConfig = SetsConfig(),
) -> SetsDesign:
    """The full offline design (module docstring). Raises :class:`SetsError` (exit 2) for bad
    input (non-Schur A_K, W without the origin inside) and :class:`InfeasibleDesign` (exit 1) when
    condition (8) fails."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    A, B = model.A, model.B.reshape(3, 1)
    K = np.asarray(controller.K, dtype=float).reshape(1, 3)
    if W.dim != 3:
        raise SetsError(f"W lives in R^{W.dim}; the model's state has 3 components")
    AK = A + B @ K
    require_schur(AK, "A_K = A + B K (controller.K with the model's A, B)")
    X, U, x_names, u_names = constraint_sets(constraints)

    Z = mrpi_outer(
        AK,
        W,
        sets.epsilon,
        scale=state_scale(constraints),
        max_s=sets.max_s,
        extra_directions=K,
        n_directions=sets.directions,
    )
    timings["mrpi"] = time.perf_counter() - t0
    t = time.perf_counter()
    tight = tighten(Z, K, X, U, x_names, u_names, sets.margin)
    Zo = Z.outer
    timings["tightening"] = time.perf_counter() - t
    if not tight.feasible:
        raise InfeasibleDesign(tight.failure())

    Q = np.diag(controller.Q)
    R = np.array([[controller.R]])
    P = lyapunov_P(AK, Q, K, R)

    t = time.perf_counter()
    C = np.vstack([tight.Xbar.H, tight.Ubar.H @ K])
    c = np.concatenate([tight.Xbar.h, tight.Ubar.h])
    mo = moas(AK, C, c, max_iter=sets.moas_max_iter)
    timings["moas"] = time.perf_counter() - t
    Xf0 = mo.set
    t = time.perf_counter()
    track = tracking_set(A, B, K, tight.Xbar, tight.Ubar, sets.lambda_t, max_iter=sets.moas_max_iter)
    timings["omega_t"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    return SetsDesign(
        tau=model.tau,
        A=A,
        B=B,
        K=K,
        AK=AK,
        Q=Q,
        R=R,
        N=controller.N,
        P=P,
        X=X,
        U=U,
        W=Z.W,
        mrpi=Z,
        Z=Zo,
        Xbar=tight.Xbar,
        Ubar=tight.Ubar,
        Xf0=Xf0,
        xf0_support_xbar=Xf0.support(tight.Xbar.H),
        xf0_support_ubar=Xf0.support(tight.Ubar.H @ K),
        moas_index=mo.index,
        tightening=tight,
        tracking=track,
        timings=timings,
    )


def terminal_lambda(d: SetsDesign, x_r: np.ndarray, u_r: float = 0.0) -> float:
    """λ(X_r) = min over rows of (ḡ_i − H_i X_r) / h_{X̄f(0)}(H_i) and (ū_j − H_u,j U_r) / h_{K X̄f(0)}(H_u,j),
    the largest λ with λ X̄f(0) ⊕ {X_r} ⊆ X̄ and λ K X̄f(0) ⊆ Ū (docs/design.md §3); rows with a
    non-positive support do not bound λ. Negative when X_r ∉ X̄ (not admissible)."""
    x_r = np.asarray(x_r, dtype=float)
    num = np.r_[d.Xbar.h - d.Xbar.H @ x_r, d.Ubar.h - d.Ubar.H.ravel() * u_r]
    den = np.r_[d.xf0_support_xbar, d.xf0_support_ubar]
    if np.any(num < 0):
        return float(np.min(num))  # outside X̄ / Ū
    pos = den > 1e-12
    return float(np.min(num[pos] / den[pos])) if pos.any() else float("inf")


# --------------------------------------------------------------------------- sets.json


def save_sets(path: str | Path, d: SetsDesign, inputs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Write ``sets.json`` (keys of docs/design.md §2 plus what the controller and replay need)."""
    payload = {
        "tau": d.tau,
        "A": d.A,
        "B": d.B,
        "K": d.K,
        "AK": d.AK,
        "Q": d.Q,
        "R": d.R,
        "N": d.N,
        "P": d.P,
        "X": d.X.to_dict(),
        "U": d.U.to_dict(),
        "W": d.W.to_dict(),
        "mrpi": {
            "epsilon": d.mrpi.epsilon,
            "s": d.mrpi.s,
            "alpha": d.mrpi.alpha,
            "M": d.mrpi.M,
            "scale": d.mrpi.scale,
            "n_directions": d.mrpi.n_directions,
        },
        "Z": d.Z.to_dict(),
        "Z_support_axes": d.z_axis_support(),
        "KZ_support": [float(d.mrpi.support(d.K.ravel())), float(d.mrpi.support(-d.K.ravel()))],
        "Xbar": d.Xbar.to_dict(),
        "Ubar": d.Ubar.to_dict(),
        "Xf0": d.Xf0.to_dict(with_vertices=False),
        "Xf0_support": {"Xbar": d.xf0_support_xbar, "Ubar": d.xf0_support_ubar},
        "moas": {"index": d.moas_index, "rows": len(d.Xf0.h)},
        "tracking": tracking_payload(d.tracking),
        "condition8": d.tightening.rows,
        "feasible": d.feasible,
        "timings": d.timings,
    }
    return write_json_artifact(path, SCHEMA, payload, inputs)


def load_sets(path: str | Path) -> SetsDesign:
    """Load ``sets.json`` and rebuild the design; Z's stored faces are re-derived from the
    generators (A_K, W, s, α) and a mismatch is refused; the tightening and both terminal sets are
    re-verified (:mod:`.verify`); a file of an older schema is refused naming the change."""
    art = load_json_artifact(path, [SCHEMA, *OLD_SCHEMAS])
    if art.schema in OLD_SCHEMAS:
        raise SetsError(f"{art.path}: schema '{art.schema}' was written by an earlier tbmpc ({OLD_SCHEMAS[art.schema]}); "
                        f"this version reads '{SCHEMA}': rerun tbmpc sets")
    where = f"{art.path}: key"

    def poly(key: str, dim: int) -> Polytope:
        return Polytope.from_dict(art[key], f"{where} '{key}'", dim=dim)

    A, AK, P, Q = (art.array(k, (3, 3)) for k in ("A", "AK", "P", "Q"))
    B = art.array("B", (3, 1))
    K = art.array("K", (1, 3))
    R = art.array("R", (1, 1))
    if not np.allclose(AK, A + B @ K, atol=1e-9):
        raise art.error("AK", "does not equal A + B K; the file is inconsistent, regenerate it")
    W = poly("W", 3)
    if W.vertices is None:
        raise art.error("W", "needs 'vertices'")
    m = art.mapping("mrpi")
    try:
        s, alpha, eps = int(m["s"]), float(m["alpha"]), float(m["epsilon"])
        scale = art.array("mrpi", (3,), value=m["scale"])
    except (KeyError, TypeError, ValueError) as err:
        raise art.error("mrpi", f"needs s, alpha, epsilon, scale ({err})") from err
    if not (s >= 1 and 0 <= alpha < 1):
        raise art.error("mrpi", "needs s >= 1 and 0 <= alpha < 1")
    mr = MRPI(AK=AK, W=W, s=s, alpha=alpha, epsilon=eps, scale=scale, M=float(m.get("M", 0.0)),
              extra_directions=K, n_directions=int(m.get("n_directions", 200)))
    Zo = poly("Z", 3)
    if not np.allclose(mr.support(Zo.H), Zo.h, rtol=1e-9, atol=1e-12):
        raise art.error("Z", "faces are not the support values of (1−α)⁻¹ ⊕ A_K^i W; regenerate the file")
    X, U = poly("X", 3), poly("U", 1)
    Xbar, Ubar, Xf0 = poly("Xbar", 3), poly("Ubar", 1), poly("Xf0", 3)
    sup = art.mapping("Xf0_support")
    xs = art.array("Xf0_support", (len(Xbar.h),), value=sup.get("Xbar"))
    us = art.array("Xf0_support", (len(Ubar.h),), value=sup.get("Ubar"))
    rows = art["condition8"]
    tight = Tightening(Xbar=Xbar, Ubar=Ubar, rows=rows if isinstance(rows, list) else [], margin=0.0)
    track = tracking_from_payload(art["tracking"], f"{where} 'tracking'")
    verify_tightening(mr, K, X, U, Xbar, Ubar, str(art.path))
    verify_terminal(AK, K, Xbar, Ubar, Xf0, str(art.path))
    verify_tracking(A, B, K, Xbar, Ubar, track, str(art.path))
    return SetsDesign(
        tau=art.number("tau", positive=True), A=A, B=B, K=K, AK=AK, Q=Q, R=R,
        N=art.integer("N", minimum=1), P=P, X=X, U=U, W=W, mrpi=mr, Z=Zo, Xbar=Xbar, Ubar=Ubar, Xf0=Xf0,
        xf0_support_xbar=xs, xf0_support_ubar=us, moas_index=int(art.mapping("moas").get("index", -1)),
        tightening=tight, tracking=track, timings=dict(art.doc.get("timings", {})),
    )


def _require_same_model(model_path: str | Path, disturbance_path: str | Path) -> None:
    """W is the hull of one model's residuals W_k = X_{k+1} − A X_k − B U_k (paper (11)): refuse a
    disturbance.json whose provenance (``inputs``: the model is its only ``.json`` input, beside
    datasets and the config) records a model other than ``model_path``. A hand-written W without
    provenance is taken as it is."""
    recorded = [i for i in load_json_artifact(disturbance_path, "tbmpc.disturbance/1").get("inputs") or []
                if isinstance(i, dict) and str(i.get("path", "")).endswith(".json")]
    if recorded and sha256_file(model_path) not in {i.get("sha256") for i in recorded}:
        raise SetsError(
            f"{disturbance_path}: W was made from the residuals of another model ({recorded[-1].get('path')}, "
            f"since changed or replaced), not {model_path}; rerun tbmpc hull with this model"
        )


def build_sets(model_path: str | Path, disturbance_path: str | Path, cfg: Config, out_path: str | Path) -> SetsDesign:
    """``tbmpc sets``: load model.json and disturbance.json, design, write sets.json atomically
    (nothing is written when the design fails)."""
    from tbmpc_cli.ident.disturbance import load_disturbance  # W's file format lives with its producer

    model = load_model(model_path)
    if abs(model.tau - cfg.tau) > 1e-12:
        raise SetsError(f"{model_path}: key 'tau' is {model.tau:g} s but the config's tau is {cfg.tau:g} s; re-identify")
    W = load_disturbance(disturbance_path)
    _require_same_model(model_path, disturbance_path)
    design = design_sets(model, W, cfg.controller, cfg.constraints, cfg.sets)
    inputs = [model_path, disturbance_path] + ([cfg.path] if cfg.path else [])
    save_sets(out_path, design, inputs)
    return design
