"""The embedded C controller: the law of :class:`tbmpc_cli.controller.runtime.TubeMPC` in C, on DAQP.

``c_sources(art)`` gives the files of the C controller, by relative path (written into a folder,
atomically, by :func:`tbmpc_cli.stages.export.generate_c_code`):

* ``tbmpc_data.h`` — the constants of the law, as exact C99 hexadecimal floats: the condensed QP
  of the exported law (:mod:`.condensed`: H, F, F_r, G, S, S_r, L_λ, b_lo,0, b_hi,0, the margin),
  the rows Φ_{N−1}, Γ_{N−1} of the prediction that the fallback needs, M_θ, A, B, K, U, Z's outer
  polytope (for ``tube_excess``), X̄, Ū and the support values of X̄f(0) (λ(X_r) of the paper law in
  closed form), the admissible waypoint range and DAQP's settings; the QP's rows in DAQP's order,
  in tiers (:func:`daqp_rows`: the rows that bind in a nominal profile of the law first);
* ``tbmpc_controller.{c,h}`` — the online law, mirroring :class:`TubeMPC` line by line (reset,
  set_reference, step, the exact plan check, the fallback, clipping to U, ``tube_excess`` and the
  guards: step before reset, a non-finite state, step after a refused reset); its solve defers
  the later tiers of rows until one of them is violated, and reaches the runtime's optimum by its
  own path;
* ``tbmpc_driver.c`` — a command-line driver (``reset``/``ref``/``step``/``range`` lines on stdin,
  one flushed answer line each; a bench mode times the steps), used by the tests and the benchmark;
* ``daqp/`` — DAQP 0.11.0's C library (MIT licence; the version of the Python package ``daqp``
  that the runtime uses, unchanged);
* ``Makefile`` — ``make`` builds ``libtbmpc.a`` and ``tbmpc_driver`` with ``$(CC)``; ``tbmpc_config.mk``
  (generated) gives it the precision's flags (``-DDAQP_SINGLE_PRECISION`` for float32);
  ``make nm-check`` links ``tbmpc_static_check.c`` with section garbage collection and fails when it
  references malloc, calloc, realloc or free.

Precision (``art.c_code.precision``, :class:`tbmpc_cli.core.design.CCode`; docs/design.md §3, *C code*):
``float64`` writes the constants as exact C99 hexadecimal doubles; ``float32`` rounds each to the
nearest float (``np.float32``, written exactly as a hexadecimal float literal), builds DAQP in single
precision with tolerances for its epsilon (:data:`FLOAT32_DAQP`), and checks a plan against the
untightened sets *less* the a-priori bound of the check's own rounding (:func:`plan_check_error`), so
that a float32 plan that passes lies inside them exactly. The memory is static (``TBMPC_STATIC``, every
DAQP array in the ``tbmpc_t``, no heap) by default for float32, and selectable for both.

The C sources are package data (``tbmpc_cli/controller/c/``); only ``tbmpc_data.h`` is generated.
Each axis gets its own ``tbmpc_t`` (its own DAQP workspace; the paper law also a probe workspace
for the trial solves of ``set_reference``), so the axes' warm starts stay independent.
C code is generated for the default solver, DAQP, only (``controller.solver: daqp``).
"""

from __future__ import annotations

from importlib import resources
from typing import TYPE_CHECKING

import numpy as np

from tbmpc_cli.controller import ControllerError
from tbmpc_cli.core.design import PRECISIONS, TubeDesign
from tbmpc_cli.controller.condensed import CondensedQP, INF, condense_design
from tbmpc_cli.controller.runtime import CHECK_TOL, LAMBDA_MIN
from tbmpc_cli.controller.solvers import DAQP_DUAL_TOL, DAQP_PRIMAL_TOL, DaqpSolver

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

#: the package-data folder with the C sources and DAQP
SOURCES = "c"
REFUSE_SOLVER = "C code is generated for controller.solver: daqp"


#: DAQP's tolerances of a float32 build (DAQP's defaults, constants.h, are for double precision: ε_64 =
#: 2.2e-16; these are set for ε_32 = 1.19e-7, about 10–100 ε_32 relative to the problem's unit scale)
FLOAT32_DAQP = {"primal_tol": 1e-6, "dual_tol": 1e-7, "zero_tol": 1e-7, "pivot_tol": 1e-5,
                "progress_tol": 1e-7, "sing_tol": 1e-6, "refactor_tol": 1e-5}
#: the unit roundoff of IEEE single precision, 2⁻²⁴
U32 = 2.0 ** -24


def _gamma(k: int, u: float = U32) -> float:
    """γ_k = k u / (1 − k u): the bound of the relative rounding error of a k-term sum of products
    (Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., 2002, Lemma 3.1)."""
    return k * u / (1.0 - k * u)


def _hex(v: float, precision: str = "float64") -> str:
    v = float(v)
    if precision == "float32":
        with np.errstate(over="ignore"):
            f = float(np.float32(v))
        if not np.isfinite(f):
            raise ControllerError(f"cannot write the C code in float32: a constant of the law ({v!r}) is beyond "
                                  "the range of a float")
        return f.hex() + "f"
    if not np.isfinite(v):
        raise ControllerError(f"cannot write the C code: a constant of the law is not finite ({v!r})")
    return v.hex()


def _array(name: str, values: np.ndarray, precision: str = "float64") -> str:
    flat = np.asarray(values, dtype=float).ravel()
    body = ",\n  ".join(", ".join(_hex(v, precision) for v in flat[i : i + 4]) for i in range(0, len(flat), 4))
    ctype = "float" if precision == "float32" else "double"
    return f"static const {ctype} {name}[{max(len(flat), 1)}] = {{\n  {body or '0'}\n}};\n"


def plan_check_error(art: TubeDesign, qp: CondensedQP, u: float = U32) -> float:
    """An a-priori bound of the rounding error of the C plan check (tbmpc_controller.c: plan_rows,
    solve's bounds) in unit roundoff ``u``, over every row, plus that of the nominal update, so that a
    plan that passes keeps the stored (rounded) nominal state inside X̄.

    By Higham's γ_k (:func:`_gamma`; each constant also rounded once, hence γ_5 for a sum of four
    products), the propagation ξ_{k+1} = A ξ_k + B u_k computed in floating point has
    ê_{k+1} ≤ |A| ê_k + γ_5 (|A| |ξ_k| + |B| |u_k|) per component, and a terminal row H ξ_N (+ H_θ θ)
    adds γ_5 (|H| |ξ_N| + |H_θ| |θ|) to |H| ê_N. |ξ_k| = |Γ_k U| is bounded by |Φ_k| x̄_max + x̄_max
    (ξ_k + Φ_k X̄_0 lies in X̄ within the margin when the earlier rows passed), |u_k| by max |Ū| and |θ|
    by the waypoint range's largest magnitude. The bound b + S X̄_0 (+ S_r r + L_λ λ) is a sum of six
    products: γ_7 (|b| + |S| x̄_max + |S_r| |r| + |L_λ|). The nominal update X̄⁺ = A X̄ + B Ū rounds by
    γ_5 (|A| x̄_max + |B| ū_max). The sum of the largest of each, doubled (the slack of the check is a
    rounded float too), is returned."""
    N = qp.N
    xmax = np.maximum(np.abs(art.x_lo), np.abs(art.x_hi)) + qp.margin
    umax = max(abs(art.u_lo), abs(art.u_hi)) + qp.margin
    lo_w, hi_w = art.waypoint_range
    thmax = max(abs(lo_w), abs(hi_w))
    A = np.asarray(art.A, dtype=float)
    absA, absB = np.abs(A), np.abs(np.asarray(art.B, dtype=float)[:, 0])
    g4 = _gamma(5, u)
    e, xi, Phi = np.zeros(3), np.zeros(3), np.eye(3)  # the error bound, the bound of |ξ_k|, Φ_k = A^k
    worst = 0.0
    for k in range(N):
        e = absA @ e + g4 * (absA @ xi + absB * umax)  # ξ_{k+1} from ξ_k
        Phi = A @ Phi
        xi = np.abs(Phi) @ xmax + xmax
        if k < N - 1:
            worst = max(worst, float(e.max()))
    if len(qp.Hterm):
        Ht, Hth = np.abs(qp.Hterm), np.abs(qp.Htheta)
        worst = max(worst, float((Ht @ e + g4 * (Ht @ xi + Hth * thmax)).max()))
    finite = np.abs(np.r_[qp.b_lo0, qp.b_hi0])
    bnd = float(finite[finite < INF / 2].max())
    bound_err = _gamma(7, u) * (bnd + float((np.abs(qp.S) @ xmax).max()) + thmax * float(np.abs(qp.Sr).max())
                                + float(np.abs(qp.Llam).max()))
    nominal = g4 * float((absA @ xmax + absB * umax).max())
    return 2.0 * (worst + bound_err + nominal)


#: the nominal manoeuvre that orders DAQP's rows (:func:`daqp_rows`): far waypoint jumps across the
#: admissible range, alternately up and down, and the steps simulated after each
PROFILE_JUMPS = 4
PROFILE_STEPS = 100
#: a row is active in the profile when the optimum lies within this of its bound (relative)
PROFILE_ACTIVE_TOL = 1e-8


def _profile(art: TubeDesign, qp: CondensedQP) -> np.ndarray:
    """Which rows of G are active at some optimum of the nominal law (no disturbance) over far
    waypoint jumps across the admissible range (:data:`PROFILE_JUMPS`, :data:`PROFILE_STEPS` steps
    each, from rest in the middle). A jump the law cannot take (the paper law's QP infeasible) is
    halved, up to five times, and otherwise skipped."""
    solver = DaqpSolver(qp, max_iter=int(art.solver.max_iter))
    lo_w, hi_w = art.waypoint_range
    inset = 0.01 * (hi_w - lo_w)
    ends = (hi_w - inset, lo_w + inset)
    A, B = np.asarray(art.A, dtype=float), np.asarray(art.B, dtype=float)[:, 0]
    x = np.array([0.5 * (lo_w + hi_w), 0.0, 0.0])
    active = np.zeros(qp.m - qp.ms, dtype=bool)
    for j in range(PROFILE_JUMPS):
        r, terms = ends[j % 2], None
        for _ in range(6):
            lam = art.terminal_lambda(np.array([r, 0.0, 0.0])) if qp.law == "paper" else 0.0
            if qp.law != "paper" or lam > LAMBDA_MIN:
                fr, lo_r, hi_r = qp.reference_terms(r, lam)
                lo, hi = qp.bounds(x, lo_r, hi_r)
                if solver.solve(qp.F @ x + fr, lo, hi).ok:
                    terms = (fr, lo_r, hi_r)
                    break
            r = 0.5 * (r + x[0])
        if terms is None:
            continue
        fr, lo_r, hi_r = terms
        for _ in range(PROFILE_STEPS):
            lo, hi = qp.bounds(x, lo_r, hi_r)
            sol = solver.solve(qp.F @ x + fr, lo, hi)
            if not sol.ok:
                break
            gz = qp.G @ sol.z
            lo_g, hi_g = lo[qp.ms :], hi[qp.ms :]
            tol = PROFILE_ACTIVE_TOL * (1.0 + np.abs(gz))
            active |= (np.abs(gz - hi_g) <= tol) | (np.abs(gz - lo_g) <= tol)
            x = A @ x + B * float(sol.z[0])
    return active


def daqp_rows(art: TubeDesign, qp: CondensedQP) -> tuple[np.ndarray, list[int]]:
    """DAQP's order of the rows of G (the row of G of each of DAQP's general rows) and the ends of
    its tiers, in DAQP's rows (the simple bounds first; the last end is m).

    The C solve (tbmpc_controller.c: solve) gives DAQP the rows of the first tier, and later tiers
    only when one of their rows is violated at that optimum: the result is the QP's optimum whatever
    the order, which decides only how many rows each of DAQP's iterations handles (its M u is over
    the rows it is given). The nominal state evolves without disturbance, so the online QPs are
    those of the nominal law; the order follows its :func:`_profile`: tier 1 — the state rows active
    in the profile; tier 2 — the terminal rows active in it and the other state rows of the same
    state components; tier 3 — the rest (rows that never bound)."""
    active = _profile(art, qp)
    n_state = 3 * (qp.N - 1)
    g = np.arange(qp.m - qp.ms)
    state = g < n_state
    comps = [c for c in range(3) if active[:n_state][c::3].any()]
    tier1 = g[active & state]
    tier2 = g[(active & ~state) | (state & ~active & np.isin(g % 3, comps))]
    tier3 = g[~np.isin(g, tier1) & ~np.isin(g, tier2)]
    rows = np.concatenate([tier1, tier2, tier3])
    ends = [qp.ms + len(tier1)]
    for t in (tier2, tier3):
        if len(t):
            ends.append(ends[-1] + len(t))
    if ends[-1] != qp.m:
        ends.append(qp.m)
    return rows, ends


def _int_array(name: str, values) -> str:
    flat = [int(v) for v in np.asarray(values).ravel()]
    body = ",\n  ".join(", ".join(str(v) for v in flat[i : i + 12]) for i in range(0, len(flat), 12))
    return f"static const int {name}[{max(len(flat), 1)}] = {{\n  {body or '0'}\n}};\n"


def precision_of(art: TubeDesign) -> str:
    """The arithmetic of ``art``'s C law: ``art.c_code.precision`` (``float64`` without it)."""
    return art.c_code.precision if art.c_code is not None else "float64"


def check_slack(art: TubeDesign, qp: CondensedQP, precision: str) -> float:
    """The slack of the C plan check beyond the QP's tightened bounds: margin + CHECK_TOL in float64
    (the Python runtime's); in float32 margin − :func:`plan_check_error` (a plan passes only when its
    rows, computed in float, lie that far inside the untightened sets, so that their exact values lie
    inside them). Refused (:class:`ControllerError`) when the margin does not leave twice the error."""
    if precision != "float32":
        return qp.margin + CHECK_TOL
    err = plan_check_error(art, qp)
    if not qp.margin >= 3.0 * err:
        raise ControllerError(
            f"cannot write the C code in float32: the QP's margin {qp.margin:g} is below 3 × the float32 "
            f"rounding bound of the plan check ({err:.3g}); raise controller.qp_margin to at least {3 * err:.2g}")
    return qp.margin - err


def data_header(art: TubeDesign, qp: CondensedQP, precision: str | None = None) -> str:
    """``tbmpc_data.h``: dimensions and settings as macros; the arrays (row-major) only where
    ``TBMPC_DATA_ARRAYS`` is defined (tbmpc_controller.c), so that other files see the macros.
    The arrays indexed by the QP's rows (S, S_r, L_λ, b_lo,0, b_hi,0 and G as ``TBMPC_G_DAQP``) are
    in DAQP's row order (:func:`daqp_rows`): the simple bounds, then row ``TBMPC_ROWS[i]`` of G as
    DAQP's general row i; ``TBMPC_TIER_END`` ends its tiers. ``precision`` (default:
    :func:`precision_of`) writes the law's constants as doubles or floats (module docstring); the
    waypoint range stays double (the interface's admissibility test)."""
    prec = precision or precision_of(art)
    if prec not in PRECISIONS:
        raise ControllerError(f"precision {prec!r}: expected one of {', '.join(PRECISIONS)}")
    f32 = prec == "float32"

    def lit(v: float) -> str:
        return _hex(v, prec)

    def arr(name: str, values) -> str:
        return _array(name, values, prec)

    daqp_tol = [f"#define TBMPC_{k.upper()} {lit(v)}" for k, v in FLOAT32_DAQP.items()
                if k not in ("primal_tol", "dual_tol")] if f32 else []
    primal, dual = (FLOAT32_DAQP["primal_tol"], FLOAT32_DAQP["dual_tol"]) if f32 else (DAQP_PRIMAL_TOL, DAQP_DUAL_TOL)
    slack = check_slack(art, qp, prec)
    N = art.N
    PhiN, GamN = qp.tail_prediction()  # the fallback's (tbmpc_controller.c: fallback_plan)
    # the terminal rows of G in state form, [H_x Γ_N, H_θ] (Ω_t) or H_f Γ_N (X̄f(0)): the C plan check
    # forms G z by the propagation these rows stand for (tbmpc_controller.c: plan_rows)
    Hterm, Htheta = qp.Hterm, qp.Htheta
    rows, ends = daqp_rows(art, qp)
    order = np.concatenate([np.arange(qp.ms), qp.ms + rows])  # DAQP's row i is the QP's row order[i]
    r_lo, r_hi = art.waypoint_range
    axes = ", ".join(f'"{a}"' for a in art.axes)
    lines = [
        "/* tbmpc: constants of the Tube-Based MPC law (generated by tbmpc; do not edit).",
        f" * law {art.law}, N = {N}, tau = {art.tau:g} s, axes {', '.join(art.axes)}; matrices row-major. */",
        "#ifndef TBMPC_DATA_H",
        "#define TBMPC_DATA_H",
        f"#define TBMPC_FLOAT32 {1 if f32 else 0}",
        f'#define TBMPC_PRECISION "{prec}"',
        "/* every DAQP array in the tbmpc_t, no heap (tbmpc_controller.h); -DTBMPC_STATIC=0/1 overrides */",
        f"#define TBMPC_STATIC_DEFAULT {1 if f32 else 0}",
        f"#define TBMPC_LAW_TRACKING {1 if art.law == 'tracking' else 0}",
        f'#define TBMPC_LAW "{art.law}"',
        f"#define TBMPC_AXES {{{axes}}}",
        f"#define TBMPC_N {N}",
        f"#define TBMPC_NZ {qp.nz}",
        f"#define TBMPC_M {qp.m}",
        f"#define TBMPC_MS {qp.ms}",
        f"#define TBMPC_NTERM {qp.n_term}",
        f"#define TBMPC_NTIERS {len(ends)}",
        f"#define TBMPC_NZH {len(art.Z.h)}",
        f"#define TBMPC_TAU {_hex(art.tau)}",
        f"#define TBMPC_MAX_ITER {int(art.solver.max_iter)}",
        f"#define TBMPC_PRIMAL_TOL {lit(primal)}",
        f"#define TBMPC_DUAL_TOL {lit(dual)}",
        *daqp_tol,
        f"#define TBMPC_MARGIN {lit(qp.margin)}",
        f"#define TBMPC_CHECK_TOL {lit(CHECK_TOL)}",
        "/* a plan passes when its rows lie within this of the QP's tightened bounds (codegen.check_slack) */",
        ("#define TBMPC_CHECK_SLACK (TBMPC_MARGIN + TBMPC_CHECK_TOL)" if not f32
         else f"#define TBMPC_CHECK_SLACK {lit(slack)}"),
        f"#define TBMPC_LAMBDA_MIN {lit(LAMBDA_MIN)}",
        f"#define TBMPC_INF {lit(INF)}",
        f"#define TBMPC_U_LO {lit(-art.U.h[1])}",
        f"#define TBMPC_U_HI {lit(art.U.h[0])}",
        f"#define TBMPC_R_LO {_hex(r_lo)}",
        f"#define TBMPC_R_HI {_hex(r_hi)}",
        "#ifdef TBMPC_DATA_ARRAYS",
        arr("TBMPC_H", qp.H),
        arr("TBMPC_F", qp.F),
        arr("TBMPC_FR", qp.Fr),
        _int_array("TBMPC_ROWS", rows),
        _int_array("TBMPC_TIER_END", ends),
        arr("TBMPC_G_DAQP", qp.G[rows]),
        arr("TBMPC_S", qp.S[order]),
        arr("TBMPC_SR", qp.Sr[order]),
        arr("TBMPC_LLAM", qp.Llam[order]),
        arr("TBMPC_BLO0", qp.b_lo0[order]),
        arr("TBMPC_BHI0", qp.b_hi0[order]),
        arr("TBMPC_PHIN", PhiN),
        arr("TBMPC_GAMN", GamN),
        arr("TBMPC_MTHETA", qp.Mtheta),
        arr("TBMPC_HTERM", Hterm),
        arr("TBMPC_HTHETA", Htheta),
        arr("TBMPC_A", art.A),
        arr("TBMPC_B", art.B[:, 0]),
        arr("TBMPC_K", art.K[0]),
        arr("TBMPC_ZH", art.Z.H),
        arr("TBMPC_ZHV", art.Z.h),
        arr("TBMPC_XBAR_H", art.Xbar.H),
        arr("TBMPC_XBAR_HV", art.Xbar.h),
        arr("TBMPC_UBAR_H", art.Ubar.H.ravel()),
        arr("TBMPC_UBAR_HV", art.Ubar.h),
        arr("TBMPC_SUP_X", art.xf0_support_xbar),
        arr("TBMPC_SUP_U", art.xf0_support_ubar),
        "#endif /* TBMPC_DATA_ARRAYS */",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _package_files(src: "Traversable", prefix: str = "") -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    for item in src.iterdir():
        if item.name.startswith((".", "__")) or item.name.endswith(".o"):
            continue
        if item.is_dir():
            files.update(_package_files(item, f"{prefix}{item.name}/"))
        else:
            files[f"{prefix}{item.name}"] = item.read_bytes()
    return files


def config_mk(precision: str) -> str:
    """``tbmpc_config.mk``: the flags the Makefile adds for this precision (DAQP's single-precision
    build for float32)."""
    defs = "-DDAQP_SINGLE_PRECISION" if precision == "float32" else ""
    return ("# generated by tbmpc: the arithmetic of this controller (tbmpc_data.h: TBMPC_PRECISION)\n"
            f"TBMPC_PRECISION = {precision}\nTBMPC_DEFS = {defs}\n")


def c_sources(art: TubeDesign, precision: str | None = None) -> dict[str, bytes]:
    """The embedded C controller of ``art`` (module docstring): each file's contents by its path
    relative to the folder, the package-data sources and the generated ``tbmpc_data.h`` and
    ``tbmpc_config.mk``, in ``precision`` (default: :func:`precision_of`). Refuses
    (:class:`ControllerError`) a controller whose solver is not DAQP."""
    if art.solver.name != "daqp":
        raise ControllerError(f"{REFUSE_SOLVER} (this controller uses {art.solver.name}); "
                              "set controller.solver: daqp, or export without the C code")
    prec = precision or precision_of(art)
    files = _package_files(resources.files("tbmpc_cli.controller").joinpath(SOURCES))
    files["tbmpc_data.h"] = data_header(art, condense_design(art), prec).encode("utf-8")
    files["tbmpc_config.mk"] = config_mk(prec).encode("utf-8")
    return dict(sorted(files.items()))
