"""The tube design in JSON: the one codec of ``sets.json`` and ``controller.json``.

Both files hold a :class:`tbmpc_cli.core.design.TubeDesign` (docs/design.md
§2); ``controller.json`` adds the online law's settings (``axes``, ``law``,
``T``, ``solver``). Each file has its own schema, writer and loader
(:mod:`.sets`, :mod:`.export`); the keys and their checks are here, once.

Reading refuses, naming the file and key: a truncated file, NaN/Inf, wrong
shapes, and content that is inconsistent (A_K ≠ A + B K, P not the Lyapunov
solution of docs/design.md §3, A_K not Schur, X̄/Ū not in the [I; −I] form the
runtime relies on, Z's faces not the support values of its generators) — and
the math of the design is re-verified (:mod:`tbmpc_cli.sets.verify`: X̄ ⊆
X ⊖ Z, Ū ⊆ U ⊖ K Z, both terminal sets inside the constraints and invariant),
since a checksum is no protection against a deliberate edit: the loaders run
:func:`verify_design`. The writer of ``controller.json`` runs only the cheap part,
:func:`check_design` (the cross-checks and the law's settings), on a design
that was computed or already re-verified when it was loaded.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, Callable

import numpy as np

from tbmpc_cli.core.artifacts import Artifact, check_array
from tbmpc_cli.core.config import QP_SETTINGS
from tbmpc_cli.core.design import LAWS, SOLVERS, SolverSettings, TrackingSet, TubeDesign
from tbmpc_cli.core.errors import ArtifactError, SetsError, TbmpcError
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.tube import MRPI
from tbmpc_cli.sets.verify import verify_terminal, verify_tightening, verify_tracking, verify_tube

#: polytopes of the design, with their dimension
POLYTOPES: dict[str, int] = {"X": 3, "U": 1, "W": 3, "Z": 3, "Xbar": 3, "Ubar": 1, "Xf0": 3}
#: the keys controller.json adds to the design
LAW_KEYS = ("axes", "law", "T", "solver")


# --------------------------------------------------------------------------- writing


def tracking_payload(ts: TrackingSet) -> dict[str, Any]:
    """The ``tracking`` mapping."""
    return {
        "Mtheta": ts.Mtheta.tolist(),
        "lambda_t": ts.lambda_t,
        "Omega_t": ts.omega.to_dict(with_vertices=False),
        "index": ts.index,
        "waypoints": [ts.theta_lo, ts.theta_hi],
    }


def design_payload(d: TubeDesign, with_law: bool) -> dict[str, Any]:
    """The document of ``sets.json`` (``with_law=False``) or ``controller.json`` (``True``)."""
    mr = d.mrpi
    doc: dict[str, Any] = {
        "tau": d.tau,
        **{k: getattr(d, k) for k in ("A", "B", "K", "AK", "Q", "R")},
        "N": d.N,
        "P": d.P,
        **{k: getattr(d, k).to_dict(with_vertices=k != "Xf0") for k in POLYTOPES},
        "mrpi": {"epsilon": mr.epsilon, "s": mr.s, "alpha": mr.alpha, "M": mr.M, "scale": mr.scale,
                 "n_directions": mr.n_directions},
        "Z_support_axes": d.z_axis_support(),
        "KZ_support": [float(mr.support(d.K.ravel())), float(mr.support(-d.K.ravel()))],
        "Xf0_support": {"Xbar": d.xf0_support_xbar, "Ubar": d.xf0_support_ubar},
        "moas": {"index": d.moas_index, "rows": len(d.Xf0.h)},
        "tracking": tracking_payload(d.tracking),
        "condition8": d.condition8,
        "condition8_margin": d.margin,
        "feasible": d.feasible,
        "timings": d.timings,
    }
    if with_law:
        doc.update(axes=list(d.axes), law=d.law, T=d.T, solver=asdict(d.solver))
    return doc


# --------------------------------------------------------------------------- reading


def _tracking(d: Any, where: str) -> TrackingSet:
    """Parse the ``tracking`` mapping (shapes and types; the math is checked by :func:`verify_design`)."""
    if not isinstance(d, dict):
        raise SetsError(f"{where}: expected a mapping with Mtheta, lambda_t, Omega_t, index, waypoints")
    try:
        Mt = check_array(d["Mtheta"], (4,), lambda m: SetsError(f"{where} 'Mtheta': {m}"))
        lam = d["lambda_t"]
        idx = d["index"]
        wp = check_array(d["waypoints"], (2,), lambda m: SetsError(f"{where} 'waypoints': {m}"))
        omega = Polytope.from_dict(d["Omega_t"], f"{where} 'Omega_t'", dim=4)
    except KeyError as err:
        raise SetsError(f"{where}: missing key {err}; regenerate the file") from err
    if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not 0 < lam < 1:
        raise SetsError(f"{where} 'lambda_t': must be a number in (0, 1)")
    if isinstance(idx, bool) or not isinstance(idx, int) or idx < 0:
        raise SetsError(f"{where} 'index': must be an integer >= 0")
    if not wp[0] < wp[1]:
        raise SetsError(f"{where} 'waypoints': expected [lower, upper] with lower < upper")
    return TrackingSet(Mtheta=Mt, lambda_t=float(lam), omega=omega, index=idx, theta_lo=float(wp[0]),
                       theta_hi=float(wp[1]))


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


def recorded_inputs(art: Artifact) -> list[dict[str, Any]]:
    """The provenance an artifact records (``inputs``: path and sha256 of what it was made from)."""
    raw = art.get("inputs")
    return [i for i in raw if isinstance(i, dict)] if isinstance(raw, list) else []


def design_from(art: Artifact, with_law: bool, error: Callable[[str], TbmpcError] = ArtifactError) -> TubeDesign:
    """The design of a loaded ``sets.json`` / ``controller.json`` (``with_law``), checked by
    :func:`verify_design`; every problem names the file and the key."""
    where = f"{art.path}: key"

    def poly(key: str) -> Polytope:
        return Polytope.from_dict(art.mapping(key), f"{where} '{key}'", dim=POLYTOPES[key])

    A, AK, P, Q = (art.array(k, (3, 3)) for k in ("A", "AK", "P", "Q"))
    B, K, R = art.array("B", (3, 1)), art.array("K", (1, 3)), art.array("R", (1, 1))
    W = poly("W")
    if W.vertices is None:
        raise art.error("W", "needs 'vertices'")
    m = art.mapping("mrpi")
    try:
        s, alpha, eps = m["s"], float(m["alpha"]), float(m["epsilon"])
        scale = art.array("mrpi", (3,), value=m["scale"])
        M, n_dir = float(m["M"]), m["n_directions"]
    except (KeyError, TypeError, ValueError) as err:
        raise art.error("mrpi", f"needs s, alpha, epsilon, M, scale, n_directions ({err})") from err
    if isinstance(s, bool) or not isinstance(s, int) or isinstance(n_dir, bool) or not isinstance(n_dir, int):
        raise art.error("mrpi", "'s' and 'n_directions' must be integers")
    if not (s >= 1 and 0 <= alpha < 1 and np.isfinite([eps, M]).all() and np.all(scale > 0)):
        raise art.error("mrpi", "needs s >= 1, 0 <= alpha < 1, finite epsilon and M, and a positive scale")
    mr = MRPI(AK=AK, W=W, s=s, alpha=alpha, epsilon=eps, scale=scale, M=M, extra_directions=K, n_directions=n_dir)
    sup = art.mapping("Xf0_support")
    rows = art["condition8"]
    law: dict[str, Any] = {}
    if with_law:
        axes = art["axes"]
        if not isinstance(axes, list) or not all(isinstance(a, str) for a in axes):
            raise art.error("axes", "expected a list of axis names")
        law = dict(axes=tuple(axes), law=art["law"] if isinstance(art["law"], str) else "",
                   T=art.number("T", positive=True), solver=_solver(art))
    d = TubeDesign(
        tau=art.number("tau", positive=True), A=A, B=B, K=K, AK=AK, Q=Q, R=R, N=art.integer("N", minimum=1), P=P,
        X=poly("X"), U=poly("U"), W=W, mrpi=mr, Z=poly("Z"), Xbar=poly("Xbar"), Ubar=poly("Ubar"), Xf0=poly("Xf0"),
        xf0_support_xbar=art.array("Xf0_support", (6,), value=sup.get("Xbar")),
        xf0_support_ubar=art.array("Xf0_support", (2,), value=sup.get("Ubar")),
        moas_index=int(art.mapping("moas").get("index", -1)),
        tracking=_tracking(art["tracking"], f"{where} 'tracking'"),
        condition8=[r for r in rows if isinstance(r, dict)] if isinstance(rows, list) else [],
        margin=art.number("condition8_margin") if "condition8_margin" in art else 0.0,
        timings=dict(art.doc.get("timings") or {}),
        inputs=recorded_inputs(art),
        **law,
    )
    verify_design(d, str(art.path), error)
    return d


def check_design(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """The cheap cross-checks the runtime relies on (module docstring) and the online law's settings,
    small matrices only: what :func:`tbmpc_cli.stages.export.save_controller` checks before writing, on a
    design whose sets are either computed or already re-verified on load. Raise ``error`` naming ``where``
    and the key."""

    def fail(key: str, msg: str) -> TbmpcError:
        return error(f"{where}: key '{key}': {msg}")

    if not d.tau > 0:
        raise fail("tau", "must be > 0")
    if d.N < 1:
        raise fail("N", "the horizon must be >= 1")
    if not d.axes or any(a not in ("x", "y") for a in d.axes) or len(set(d.axes)) != len(d.axes):
        raise fail("axes", "expected distinct axes from [x, y]")
    scale = 1.0 + np.abs(d.A).max() + np.abs(d.B).max() * np.abs(d.K).max()
    if np.abs(d.A + d.B @ d.K - d.AK).max() > 1e-9 * scale:
        raise fail("AK", "is not A + B K; the file is inconsistent, regenerate it")
    rho = float(np.max(np.abs(np.linalg.eigvals(d.AK))))
    if not rho < 1:
        raise fail("K", f"A + B K is not Schur (spectral radius {rho:.4f}); the tube does not exist")
    for key in ("Q", "P"):
        M = getattr(d, key)
        if np.abs(M - M.T).max() > 1e-9 * (1 + np.abs(M).max()) or np.linalg.eigvalsh(M).min() <= 0:
            raise fail(key, "must be symmetric positive definite")
    if not d.R[0, 0] > 0:
        raise fail("R", "must be > 0")
    lyap = d.AK.T @ d.P @ d.AK - d.P + d.Q + d.K.T @ d.R @ d.K
    if np.abs(lyap).max() > 1e-6 * (1 + np.abs(d.P).max()):
        raise fail("P", "does not solve A_Kᵀ P A_K − P + Q + Kᵀ R K = 0 (docs/design.md §3); regenerate it")
    box3 = np.vstack([np.eye(3), -np.eye(3)])
    if d.Xbar.H.shape != (6, 3) or np.abs(d.Xbar.H - box3).max() > 1e-12:
        raise fail("Xbar", "expected a box with H = [I; −I] (upper bounds first)")
    if d.Ubar.H.shape != (2, 1) or np.abs(d.Ubar.H - np.array([[1.0], [-1.0]])).max() > 1e-12:
        raise fail("Ubar", "expected an interval with H = [[1], [−1]]")
    if np.any(d.x_lo >= d.x_hi) or not d.u_lo < d.u_hi:
        raise fail("Xbar", "X̄ or Ū is empty: condition (8) fails; the design is infeasible")
    lam0 = d.terminal_lambda(np.zeros(3))
    if not lam0 >= 1 - 1e-6:
        raise fail("Xf0", f"X̄f(0) is not inside X̄ and Ū (λ(0) = {lam0:.4g} < 1); regenerate sets.json")
    if d.law not in LAWS:
        raise fail("law", f"expected one of {', '.join(LAWS)}, got {d.law!r}")
    if not (d.T > 0 and np.isfinite(d.T)):
        raise fail("T", "the offset weight must be a finite number > 0")
    s = d.solver
    if s.name not in SOLVERS:
        raise fail("solver", f"'name' must be one of {', '.join(SOLVERS)}, got {s.name!r}")
    for name, (_, ok, msg) in QP_SETTINGS.items():  # the config's bounds (controller.qp_*)
        if not ok(getattr(s, name)):
            raise fail("solver", f"setting '{name}' {msg}, got {getattr(s, name)!r}")
    if not (s.rho > 0 and s.sigma > 0 and 0 < s.alpha < 2 and s.scaling >= 0 and s.check_termination >= 1):
        raise fail("solver", "rho > 0, sigma > 0, 0 < alpha < 2, scaling >= 0, check_termination >= 1 are required")


def verify_design(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """What a loader checks: :func:`check_design`, then the design's math from Z's generators (module
    docstring; :mod:`tbmpc_cli.sets.verify`), since a checksum is no protection against a deliberate edit."""
    check_design(d, where, error)
    if not np.allclose(d.mrpi.support(d.Z.H), d.Z.h, rtol=1e-9, atol=1e-12):
        raise error(f"{where}: key 'Z': faces are not the support values of (1−α)⁻¹ ⊕ A_K^i W; regenerate the file")
    try:  # the math of the design, not its checksum (tbmpc_cli.sets.verify)
        verify_tube(d.mrpi, where)
        verify_tightening(d.mrpi, d.K, d.X, d.U, d.Xbar, d.Ubar, where)
        verify_terminal(d.AK, d.K, d.Xbar, d.Ubar, d.Xf0, d.xf0_support_xbar, d.xf0_support_ubar, where)
        verify_tracking(d.A, d.B, d.K, d.Xbar, d.Ubar, d.tracking, where)
    except SetsError as err:
        raise error(str(err)) from err
