"""The tube design in JSON: the one codec of ``sets.json`` and ``controller.json``.

Both files hold a :class:`tbmpc_cli.core.design.TubeDesign` (docs/design.md
§2); ``controller.json`` adds the online law's settings (``axes``, ``law``,
``T``, ``solver``). Each file has its own schema, writer and loader
(:mod:`.sets`, :mod:`.export`); the keys and their checks are here, once.

Reading refuses, naming the file and key, in this order (cheap before costly):

1. a truncated file, NaN/Inf, wrong shapes, and sizes beyond the bounds of
   :mod:`tbmpc_cli.core.limits` — rows of a polytope and W's vertices before any
   product is formed, then the horizon N, s, the generator count s × |vert W| and
   its product with Z's faces, Z's directions, the determination indices, the
   weights Q, R, T and the solver's settings (:func:`check_bounds`);
2. content that is inconsistent (:func:`check_design`): A_K ≠ A + B K, P not the
   Lyapunov solution of docs/design.md §3, A_K not Schur, X, U, X̄, Ū not in the
   [I; −I] form the runtime relies on;
3. the math of the design (:mod:`tbmpc_cli.sets.verify`): X, U and W one
   polytope in H and vertices, Z's faces the support values of its generators on
   its directions, Z robustly invariant, X̄ = X ⊖ Z and Ū = U ⊖ K Z with
   condition (8)'s rows, both terminal sets inside the constraints, invariant and
   irredundant, X̄f(0) holding the origin and Ω_t the steady states of both ends
   of the re-derived waypoint range — since a checksum is no protection against
   a deliberate edit: the loaders run :func:`verify_design`; then the supports the
   file states for outside readers (``Z_support_axes``, ``KZ_support``);
4. an online QP DAQP could not set up (:func:`check_qp`): its condensed Hessian
   not positive definite or conditioned beyond
   :data:`~tbmpc_cli.core.limits.MAX_QP_CONDITION` (blamed on T when the inputs'
   block alone is fine), or a row whose bounds cross once every set is tightened
   by the solver's margin — refused naming the key, never a failure when a
   controller is built.

Vertices are written for X, U and W only (support values use them); vertices a
file lists for X̄, Ū, Z, X̄f(0) or Ω_t are dropped on load, never used. The writer
of ``controller.json`` runs only the cheap part, :func:`check_design` (steps 1,
2 and 4 and the law's settings), on a design that was computed or already
re-verified when it was loaded; :func:`design_payload` runs step 1, so no writer
writes a file its loader would refuse for its size.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, Callable

import numpy as np

from tbmpc_cli.controller.condensed import condense_design
from tbmpc_cli.core import limits
from tbmpc_cli.core.artifacts import Artifact, check_array
from tbmpc_cli.core.design import LAWS, PRECISIONS, SOLVERS, CCode, SolverSettings, TrackingSet, TubeDesign
from tbmpc_cli.core.errors import ArtifactError, SetsError, TbmpcError
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.tube import MRPI
from tbmpc_cli.sets.verify import (
    verify_outer,
    verify_terminal,
    verify_tightening,
    verify_tracking,
    verify_tube,
    verify_vertices,
)

#: polytopes of the design, with their dimension
POLYTOPES: dict[str, int] = {"X": 3, "U": 1, "W": 3, "Z": 3, "Xbar": 3, "Ubar": 1, "Xf0": 3}
#: the polytopes written with their vertices (support values use them; :func:`verify_design` checks them)
WITH_VERTICES = ("X", "U", "W")
#: the keys controller.json adds to the design (``c_code``: optional, the C law's precision and what its
#: float32 rounding added to W; docs/design.md §3, C code)
LAW_KEYS = ("axes", "law", "T", "solver", "c_code")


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


def design_payload(d: TubeDesign, with_law: bool, where: str = "the design") -> dict[str, Any]:
    """The document of ``sets.json`` (``with_law=False``) or ``controller.json`` (``True``); a design
    beyond the bounds of :mod:`tbmpc_cli.core.limits` is refused (:class:`SetsError` naming ``where``
    and the key), since its loader would refuse the file."""
    check_bounds(d, where, SetsError)
    mr = d.mrpi
    doc: dict[str, Any] = {
        "tau": d.tau,
        **{k: getattr(d, k) for k in ("A", "B", "K", "AK", "Q", "R")},
        "N": d.N,
        "P": d.P,
        **{k: getattr(d, k).to_dict(with_vertices=k in WITH_VERTICES) for k in POLYTOPES},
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
        if d.c_code is not None:
            doc["c_code"] = c_code_payload(d.c_code)
    return doc


def c_code_payload(c: CCode) -> dict[str, Any]:
    """The ``c_code`` mapping of controller.json (:class:`CCode`): the precision and, for float32, δ, how it
    was measured, η̄, the enlargement (center, scale), the W as identified (with vertices) and the cost."""
    doc: dict[str, Any] = {"precision": c.precision}
    if c.precision == "float32":
        assert c.W_data is not None
        doc.update(delta=c.delta, delta_measured=c.delta_measured, delta_verified=c.delta_verified,
                   delta_factor=c.delta_factor, samples=c.samples, eta=np.asarray(c.eta).tolist(),
                   eta_scale=c.eta_scale, center=np.asarray(c.center).tolist(),
                   W_data=c.W_data.to_dict(with_vertices=True), cost=c.cost)
    return doc


# --------------------------------------------------------------------------- reading


#: the most rows of each polytope (Z: its directions; the terminal sets: their vertices are enumerated)
MAX_ROWS: dict[str, tuple[int, str]] = {
    "Z": (2 * 3 + 2 + limits.MAX_DIRECTIONS, "8 + MAX_DIRECTIONS"),
    "Xf0": (limits.MAX_TERMINAL_ROWS, "MAX_TERMINAL_ROWS"),
    "Omega_t": (limits.MAX_TERMINAL_ROWS, "MAX_TERMINAL_ROWS"),
}


def _polytope(raw: Any, where: str, dim: int, trusted_vertices: bool, key: str) -> Polytope:
    """Parse the polytope ``key``, its size bounded first (rows: :data:`MAX_ROWS`, else MAX_SET_ROWS;
    vertices ≤ MAX_W_VERTICES; before any product is formed); the vertices are kept only where they are
    written (``trusted_vertices``: X, U, W; :func:`verify_design` checks them), else dropped."""
    if isinstance(raw, dict):
        rows, rows_name = MAX_ROWS.get(key, (limits.MAX_SET_ROWS, "MAX_SET_ROWS"))
        for part, cap, name in (("H", rows, rows_name), ("vertices", limits.MAX_W_VERTICES, "MAX_W_VERTICES")):
            n = len(raw[part]) if isinstance(raw.get(part), list) else 0
            if n > cap:
                raise SetsError(f"{where}: '{part}' has {n} rows, above {cap} ({name}); regenerate the file")
        if not trusted_vertices and "vertices" in raw:
            raw = {k: v for k, v in raw.items() if k != "vertices"}
    with np.errstate(all="ignore"):  # a row of 1e300s overflows its norm: refused just below
        P = Polytope.from_dict(raw, where, dim=dim)
    unit = np.abs(np.linalg.norm(P.H, axis=1) - 1.0) <= 1e-9
    if not unit.all():
        raise SetsError(f"{where}: 'H': row {int(np.argmin(unit))} cannot be normalised (its entries overflow); "
                        "regenerate the file")
    return P


def _count(raw: Any, where: str, key: str) -> int:
    """An integer >= 0 at ``key`` of the mapping ``raw``."""
    v = raw.get(key) if isinstance(raw, dict) else None
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise SetsError(f"{where} '{key}': must be an integer >= 0; regenerate the file")
    return v


def _tracking(d: Any, where: str) -> TrackingSet:
    """Parse the ``tracking`` mapping (shapes and types; the math is checked by :func:`verify_design`)."""
    if not isinstance(d, dict):
        raise SetsError(f"{where}: expected a mapping with Mtheta, lambda_t, Omega_t, index, waypoints")
    try:
        Mt = check_array(d["Mtheta"], (4,), lambda m: SetsError(f"{where} 'Mtheta': {m}"))
        lam = d["lambda_t"]
        wp = check_array(d["waypoints"], (2,), lambda m: SetsError(f"{where} 'waypoints': {m}"))
        omega = _polytope(d["Omega_t"], f"{where} 'Omega_t'", 4, trusted_vertices=False, key="Omega_t")
    except KeyError as err:
        raise SetsError(f"{where}: missing key {err}; regenerate the file") from err
    idx = _count(d, where, "index")
    if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not limits.LAMBDA_T.holds(lam):
        raise SetsError(f"{where} 'lambda_t': must be a number {limits.LAMBDA_T.text()}")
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
        bad = limits.SOLVER_BOUNDS[name].problem(v)  # before float(): an integer of 400 digits is refused here
        if bad:
            raise doc.error("solver", f"setting '{name}' {bad}")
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
        return _polytope(art.mapping(key), f"{where} '{key}'", POLYTOPES[key], trusted_vertices=key in WITH_VERTICES,
                         key=key)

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
    except (KeyError, TypeError, ValueError, OverflowError) as err:
        raise art.error("mrpi", f"needs s, alpha, epsilon, M, scale, n_directions ({err})") from err
    if isinstance(s, bool) or not isinstance(s, int) or isinstance(n_dir, bool) or not isinstance(n_dir, int):
        raise art.error("mrpi", "'s' and 'n_directions' must be integers")
    if not (s >= 1 and 0 <= alpha < 1 and limits.EPSILON.holds(eps) and np.isfinite(M) and M >= 0
            and np.all(scale > 0)):
        raise art.error("mrpi", f"needs s >= 1, 0 <= alpha < 1, epsilon {limits.EPSILON.text()}, a finite M >= 0 "
                                "and a positive scale")
    mr = MRPI(AK=AK, W=W, s=s, alpha=alpha, epsilon=eps, scale=scale, M=M, extra_directions=K, n_directions=n_dir)
    sup = art.mapping("Xf0_support")
    rows = art["condition8"]
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise art.error("condition8", "expected a list of rows (mappings); regenerate the file")
    law: dict[str, Any] = {}
    if with_law:
        axes = art["axes"]
        if not isinstance(axes, list) or not all(isinstance(a, str) for a in axes):
            raise art.error("axes", "expected a list of axis names")
        law = dict(axes=tuple(axes), law=art["law"] if isinstance(art["law"], str) else "",
                   T=art.number("T", positive=True), solver=_solver(art))
        if "c_code" in art:
            law["c_code"] = _c_code(art)
    moas = art.mapping("moas")
    d = TubeDesign(
        tau=art.number("tau", positive=True), A=A, B=B, K=K, AK=AK, Q=Q, R=R, N=art.integer("N", minimum=1), P=P,
        X=poly("X"), U=poly("U"), W=W, mrpi=mr, Z=poly("Z"), Xbar=poly("Xbar"), Ubar=poly("Ubar"), Xf0=poly("Xf0"),
        xf0_support_xbar=art.array("Xf0_support", (6,), value=sup.get("Xbar")),
        xf0_support_ubar=art.array("Xf0_support", (2,), value=sup.get("Ubar")),
        moas_index=_count(moas, f"{where} 'moas'", "index"),
        tracking=_tracking(art["tracking"], f"{where} 'tracking'"),
        condition8=rows,
        margin=art.number("condition8_margin") if "condition8_margin" in art else 0.0,
        timings=_timings(art),
        inputs=recorded_inputs(art),
        **law,
    )
    if _count(moas, f"{where} 'moas'", "rows") != len(d.Xf0.h):
        raise art.error("moas", f"'rows' is {moas['rows']} but X̄f(0) has {len(d.Xf0.h)} rows; regenerate the file")
    if not d.margin >= 0:
        raise art.error("condition8_margin", "must be >= 0")
    verify_design(d, str(art.path), error)
    verify_summaries(art, d, error)
    verify_c_code(d, str(art.path), error)
    return d


def _c_code(art: Artifact) -> CCode:
    """Parse ``c_code`` (types, shapes, sizes; :func:`verify_c_code` checks it against the design)."""
    raw = art.mapping("c_code")
    prec = raw.get("precision")
    if prec not in PRECISIONS:
        raise art.error("c_code", f"'precision' must be one of {', '.join(PRECISIONS)}, got {prec!r}")
    if prec == "float64":
        return CCode(precision="float64")
    nums: dict[str, float] = {}
    for k in ("delta", "delta_measured", "delta_verified", "delta_factor", "eta_scale"):
        v = raw.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            raise art.error("c_code", f"'{k}' must be a finite number >= 0")
        nums[k] = float(v)
    n = raw.get("samples")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise art.error("c_code", "'samples' must be an integer >= 1")
    eta = art.array("c_code", (3,), value=raw.get("eta"))
    center = art.array("c_code", (3,), value=raw.get("center"))
    W_data = _polytope(raw.get("W_data"), f"{art.path}: key 'c_code' 'W_data'", 3, trusted_vertices=True, key="W")
    if W_data.vertices is None:
        raise art.error("c_code", "'W_data' needs 'vertices'")
    cost = raw.get("cost")
    if not isinstance(cost, dict):
        raise art.error("c_code", "'cost' must be a mapping (float64, float32: Xbar, Ubar, waypoints)")
    return CCode(precision="float32", delta=nums["delta"], delta_measured=nums["delta_measured"],
                 delta_verified=nums["delta_verified"], delta_factor=nums["delta_factor"], samples=n,
                 eta=eta, eta_scale=nums["eta_scale"], center=center, W_data=W_data, cost=cost)


def verify_c_code(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """A float32 ``c_code`` (docs/design.md §3, C code) is the design's: δ ≥ its factor × the measured δ, and
    ≥ the verified one and the a-priori input rounding ρ̄; η̄ ≥ the a-priori nominal rounding of this
    design; W ⊇ W_data ⊕ B [−δ, δ] ⊕ [−η̄, η̄] (every sum of a vertex, ±B δ and a corner of the box in W);
    W_data one polytope in H and vertices; the QP's margin at least 3 × the float32 plan check's
    rounding bound; and the cost's float32 X̄, Ū and waypoint range those of this design."""
    c = d.c_code
    if c is None or c.precision != "float32":
        return
    from tbmpc_cli.controller.codegen import plan_check_error
    from tbmpc_cli.controller.precision import contains_enlargement, input_rounding, nominal_rounding

    def fail(msg: str) -> TbmpcError:
        return error(f"{where}: key 'c_code': {msg}; export the controller again")

    if not (c.delta > 0 and c.delta >= c.delta_factor * c.delta_measured * (1 - 1e-12) and c.delta_factor >= 1
            and c.delta_verified <= c.delta):
        raise fail(f"delta {c.delta:.3g} must be > 0, >= delta_factor (>= 1) × delta_measured and >= delta_verified")
    rho = input_rounding(d)
    if not c.delta >= rho:
        raise fail(f"delta {c.delta:.3g} is below the a-priori rounding of the float32 input ({rho:.3g})")
    eta = nominal_rounding(d)
    if not np.all(c.eta >= eta * (1 - 1e-9)):
        raise fail(f"eta {np.asarray(c.eta).tolist()} is below the a-priori rounding of the nominal update "
                   f"{eta.tolist()} of this design")
    try:
        verify_vertices(c.W_data, where, "c_code")
    except SetsError as err:
        raise error(str(err)) from err
    excess = contains_enlargement(d.W, c.W_data, d.B, c.delta, c.eta)
    if excess > 1e-12:
        raise fail(f"W does not contain W_data ⊕ B·[−δ, δ] ⊕ [−η, η] (by {excess:.3g}): the tube is not designed "
                   "for the float32 rounding")
    qp = condense_design(d)
    err = plan_check_error(d, qp)
    if not d.solver.margin >= 3.0 * err:
        raise fail(f"the solver's margin {d.solver.margin:g} is below 3 × the float32 plan check's rounding "
                   f"bound {err:.3g}")
    own = c.cost.get("float32") if isinstance(c.cost, dict) else None
    try:
        got = np.r_[own["Xbar"]["lower"], own["Xbar"]["upper"], own["Ubar"], own["waypoints"]].astype(float)
        other = c.cost["float64"]
        base = np.r_[other["Xbar"]["lower"], other["Xbar"]["upper"], other["Ubar"], other["waypoints"]].astype(float)
    except (KeyError, TypeError, ValueError) as e:
        raise fail(f"'cost' needs float64 and float32 with Xbar (lower, upper), Ubar and waypoints ({e})") from e
    want = np.r_[d.x_lo, d.x_hi, d.u_lo, d.u_hi, *d.waypoint_range]
    if got.shape != want.shape or base.shape != want.shape or not np.all(np.isfinite(base)) \
            or not np.allclose(got, want, rtol=1e-9, atol=1e-12):
        raise fail("'cost' float32 is not this design's X̄, Ū and waypoint range")


def _timings(art: Artifact) -> dict[str, float]:
    """The stage timings a file records (seconds by part; informational, but typed)."""
    raw = art.get("timings") or {}
    if not isinstance(raw, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw.values()):
        raise art.error("timings", "expected a mapping of part -> seconds; regenerate the file")
    return {str(k): float(v) for k, v in raw.items()}


def check_bounds(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """The bounds of :mod:`tbmpc_cli.core.limits` on what sizes the load and the online QP (module
    docstring, step 1): nothing here forms a product of the sets. Raise ``error`` naming ``where`` and the key."""

    def fail(key: str, msg: str) -> TbmpcError:
        return error(f"{where}: key '{key}': {msg}")

    for key, what, value, bound in (("N", "the horizon", d.N, limits.HORIZON),
                                    ("mrpi", "'s'", d.mrpi.s, limits.MRPI_S),
                                    ("mrpi", "'n_directions'", d.mrpi.n_directions, limits.DIRECTIONS),
                                    ("moas", "the determination index", d.moas_index, limits.MOAS_INDEX),
                                    ("tracking", "the determination index of Ω_t", d.tracking.index, limits.MOAS_INDEX)):
        bad = bound.problem(value)
        if bad:
            raise fail(key, f"{what} {bad}; regenerate the file")
    for key, P in (("X", d.X), ("U", d.U), ("W", d.W), ("Z", d.Z), ("Xbar", d.Xbar), ("Ubar", d.Ubar),
                   ("Xf0", d.Xf0), ("tracking", d.tracking.omega)):
        cap, name = MAX_ROWS.get("Omega_t" if key == "tracking" else key, (limits.MAX_SET_ROWS, "MAX_SET_ROWS"))
        if len(P.h) > cap:
            raise fail(key, f"{len(P.h)} rows, above {cap} ({name}); regenerate the file")
    n_v = 0 if d.W.vertices is None else len(d.W.vertices)
    if n_v > limits.MAX_W_VERTICES:
        raise fail("W", f"{n_v} vertices, above {limits.MAX_W_VERTICES} (MAX_W_VERTICES)")
    gens = d.mrpi.s * n_v
    remedy = "a design this size is not loaded (raise sets.epsilon or lower sets.max_s or sets.directions, or shrink W)"
    if gens > limits.MAX_TUBE_GENERATORS:
        raise fail("mrpi", f"Z has s × |vertices of W| = {d.mrpi.s} × {n_v} = {gens:,} generators, above "
                           f"{limits.MAX_TUBE_GENERATORS:,} (MAX_TUBE_GENERATORS); {remedy}")
    if (len(d.Z.h) + 8) * gens > limits.MAX_TUBE_PRODUCTS:
        raise fail("mrpi", f"Z's {len(d.Z.h)} faces over its {gens:,} generators take "
                           f"{(len(d.Z.h) + 8) * gens:,} products, above {limits.MAX_TUBE_PRODUCTS:,} "
                           f"(MAX_TUBE_PRODUCTS); {remedy}")
    for key in ("Q", "R"):
        M = getattr(d, key)
        ev = np.linalg.eigvalsh(0.5 * (M + M.T))
        bad = limits.WEIGHT.problem(float(ev.min())) or limits.WEIGHT.problem(float(ev.max()))
        if bad:
            raise fail(key, f"the weights (eigenvalues) {bad}")
    bad = limits.OFFSET_WEIGHT.problem(d.T)
    if bad:
        raise fail("T", f"the offset weight {bad}")
    for name, bound in limits.SOLVER_BOUNDS.items():
        bad = bound.problem(getattr(d.solver, name))
        if bad:
            raise fail("solver", f"setting '{name}' {bad}")


def check_design(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError, *,
                 qp: bool = True) -> None:
    """The cheap cross-checks the runtime relies on (module docstring, steps 1 and 2) and the online
    law's settings, small matrices only: what :func:`tbmpc_cli.stages.export.save_controller` checks before
    writing, on a design whose sets are either computed or already re-verified on load. ``qp``: with
    :func:`check_qp` (a loader runs it after the math, once M_θ and the terminal sets are verified).
    Raise ``error`` naming ``where`` and the key."""

    def fail(key: str, msg: str) -> TbmpcError:
        return error(f"{where}: key '{key}': {msg}")

    check_bounds(d, where, error)
    if not d.tau > 0:
        raise fail("tau", "must be > 0")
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
    box1 = np.array([[1.0], [-1.0]])
    for key, P, box, what in (("X", d.X, box3, "a box"), ("Xbar", d.Xbar, box3, "a box"),
                              ("U", d.U, box1, "an interval"), ("Ubar", d.Ubar, box1, "an interval")):
        if P.H.shape != box.shape or np.abs(P.H - box).max() > 1e-12:
            raise fail(key, f"expected {what} with H = {'[I; −I]' if box is box3 else '[[1], [−1]]'} (upper bounds first)")
    if np.any(d.x_lo >= d.x_hi) or not d.u_lo < d.u_hi:
        raise fail("Xbar", "X̄ or Ū is empty: condition (8) fails; the design is infeasible")
    lam0 = d.terminal_lambda(np.zeros(3))
    if not lam0 >= 1 - 1e-6:
        raise fail("Xf0", f"X̄f(0) is not inside X̄ and Ū (λ(0) = {lam0:.4g} < 1); regenerate sets.json")
    if d.law not in LAWS:
        raise fail("law", f"expected one of {', '.join(LAWS)}, got {d.law!r}")
    if d.solver.name not in SOLVERS:
        raise fail("solver", f"'name' must be one of {', '.join(SOLVERS)}, got {d.solver.name!r}")
    if qp:
        check_qp(d, where, error)


def check_qp(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """The online QP of ``d``'s law can be set up (:func:`tbmpc_cli.controller.condensed.condense_design`,
    what the runtime solves): its Hessian H is positive definite with cond(H) ≤ MAX_QP_CONDITION
    (eigenvalues; when the inputs' block alone is within it, T is to blame), and every row's lower bound
    lies below its upper bound once the sets are tightened by the solver's margin. A DAQP setup that would
    fail is refused here, naming the key, instead of failing when a controller is built."""
    with np.errstate(all="ignore"):
        qp = condense_design(d)
    ev = np.linalg.eigvalsh(qp.H) if np.isfinite(qp.H).all() else np.array([0.0])
    cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
    if not cond <= limits.MAX_QP_CONDITION:
        block = np.linalg.eigvalsh(qp.H[: d.N, : d.N])
        inputs_ok = block[0] > 0 and block[-1] / block[0] <= limits.MAX_QP_CONDITION
        key = "T" if d.law == "tracking" and inputs_ok else "Q"
        what = "the offset weight T" if key == "T" else "the weights Q and R"
        raise error(f"{where}: key '{key}': the online QP's Hessian has condition number {cond:.3g}, above "
                    f"{limits.MAX_QP_CONDITION:g} (MAX_QP_CONDITION): {what} span too many orders of magnitude "
                    "for the solver; choose weights closer to each other")
    crossed = np.flatnonzero(qp.b_lo0 > qp.b_hi0)
    if len(crossed):
        i = int(crossed[0])
        n_states = 3 * (d.N - 1)
        key, name = (("Ubar", "Ū") if i < d.N else ("Xbar", "X̄") if i < d.N + n_states
                     else ("tracking", "Ω_t") if d.law == "tracking" else ("Xf0", "X̄f(0)"))
        raise error(f"{where}: key '{key}': {name} is thinner than twice the solver's margin "
                    f"{d.solver.margin:g} along a row (the online QP tightens every set by it, and that row's "
                    "bounds cross); regenerate the file")


def verify_design(d: TubeDesign, where: str, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """What a loader checks: :func:`check_design`, then the design's math from Z's generators (module
    docstring, step 3; :mod:`tbmpc_cli.sets.verify`), since a checksum is no protection against a deliberate edit,
    and last the online QP (:func:`check_qp`) of the verified sets."""
    check_design(d, where, error, qp=False)
    try:  # the math of the design, not its checksum (tbmpc_cli.sets.verify)
        for key in ("X", "U"):
            verify_vertices(getattr(d, key), where, key)
        hull = verify_vertices(d.W, where, "W")
        verify_outer(d.mrpi, d.Z, where)
        verify_tube(d.mrpi, where, hull=hull)
        verify_tightening(d.mrpi, d.K, d.X, d.U, d.Xbar, d.Ubar, where, condition8=d.condition8)
        verify_terminal(d.AK, d.K, d.Xbar, d.Ubar, d.Xf0, d.xf0_support_xbar, d.xf0_support_ubar, where)
        verify_tracking(d.A, d.B, d.K, d.Xbar, d.Ubar, d.tracking, where)
    except SetsError as err:
        raise error(str(err)) from err
    check_qp(d, where, error)


def verify_summaries(art: Artifact, d: TubeDesign, error: Callable[[str], TbmpcError] = ArtifactError) -> None:
    """The support values a file states for outside readers (``Z_support_axes``: h_Z(±e_j), ``KZ_support``:
    h_Z(±Kᵀ)) are those of its verified Z."""
    derived = {"Z_support_axes": d.z_axis_support(),
               "KZ_support": np.array([d.mrpi.support(d.K.ravel()), d.mrpi.support(-d.K.ravel())])}
    for key, want in derived.items():
        got = art.array(key, want.shape)
        if not np.allclose(got, want, rtol=1e-9, atol=1e-12):
            raise error(f"{art.path}: key '{key}': not the support values of Z (from 'mrpi' and 'W'); the file was "
                        "edited, regenerate it")
