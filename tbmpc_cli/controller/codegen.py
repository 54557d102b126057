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
* ``Makefile`` — ``make`` builds ``libtbmpc.a`` and ``tbmpc_driver`` with ``$(CC)``.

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
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.controller.condensed import CondensedQP, INF, condense_design
from tbmpc_cli.controller.runtime import CHECK_TOL, LAMBDA_MIN
from tbmpc_cli.controller.solvers import DAQP_DUAL_TOL, DAQP_PRIMAL_TOL, DaqpSolver

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

#: the package-data folder with the C sources and DAQP
SOURCES = "c"
REFUSE_SOLVER = "C code is generated for controller.solver: daqp"


def _hex(v: float) -> str:
    v = float(v)
    if not np.isfinite(v):
        raise ControllerError(f"cannot write the C code: a constant of the law is not finite ({v!r})")
    return v.hex()


def _array(name: str, values: np.ndarray) -> str:
    flat = np.asarray(values, dtype=float).ravel()
    body = ",\n  ".join(", ".join(_hex(v) for v in flat[i : i + 4]) for i in range(0, len(flat), 4))
    return f"static const double {name}[{max(len(flat), 1)}] = {{\n  {body or '0.0'}\n}};\n"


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


def data_header(art: TubeDesign, qp: CondensedQP) -> str:
    """``tbmpc_data.h``: dimensions and settings as macros; the arrays (row-major) only where
    ``TBMPC_DATA_ARRAYS`` is defined (tbmpc_controller.c), so that other files see the macros.
    The arrays indexed by the QP's rows (S, S_r, L_λ, b_lo,0, b_hi,0 and G as ``TBMPC_G_DAQP``) are
    in DAQP's row order (:func:`daqp_rows`): the simple bounds, then row ``TBMPC_ROWS[i]`` of G as
    DAQP's general row i; ``TBMPC_TIER_END`` ends its tiers."""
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
        f"#define TBMPC_PRIMAL_TOL {_hex(DAQP_PRIMAL_TOL)}",
        f"#define TBMPC_DUAL_TOL {_hex(DAQP_DUAL_TOL)}",
        f"#define TBMPC_MARGIN {_hex(qp.margin)}",
        f"#define TBMPC_CHECK_TOL {_hex(CHECK_TOL)}",
        f"#define TBMPC_LAMBDA_MIN {_hex(LAMBDA_MIN)}",
        f"#define TBMPC_INF {_hex(INF)}",
        f"#define TBMPC_U_LO {_hex(-art.U.h[1])}",
        f"#define TBMPC_U_HI {_hex(art.U.h[0])}",
        f"#define TBMPC_R_LO {_hex(r_lo)}",
        f"#define TBMPC_R_HI {_hex(r_hi)}",
        "#ifdef TBMPC_DATA_ARRAYS",
        _array("TBMPC_H", qp.H),
        _array("TBMPC_F", qp.F),
        _array("TBMPC_FR", qp.Fr),
        _int_array("TBMPC_ROWS", rows),
        _int_array("TBMPC_TIER_END", ends),
        _array("TBMPC_G_DAQP", qp.G[rows]),
        _array("TBMPC_S", qp.S[order]),
        _array("TBMPC_SR", qp.Sr[order]),
        _array("TBMPC_LLAM", qp.Llam[order]),
        _array("TBMPC_BLO0", qp.b_lo0[order]),
        _array("TBMPC_BHI0", qp.b_hi0[order]),
        _array("TBMPC_PHIN", PhiN),
        _array("TBMPC_GAMN", GamN),
        _array("TBMPC_MTHETA", qp.Mtheta),
        _array("TBMPC_HTERM", Hterm),
        _array("TBMPC_HTHETA", Htheta),
        _array("TBMPC_A", art.A),
        _array("TBMPC_B", art.B[:, 0]),
        _array("TBMPC_K", art.K[0]),
        _array("TBMPC_ZH", art.Z.H),
        _array("TBMPC_ZHV", art.Z.h),
        _array("TBMPC_XBAR_H", art.Xbar.H),
        _array("TBMPC_XBAR_HV", art.Xbar.h),
        _array("TBMPC_UBAR_H", art.Ubar.H.ravel()),
        _array("TBMPC_UBAR_HV", art.Ubar.h),
        _array("TBMPC_SUP_X", art.xf0_support_xbar),
        _array("TBMPC_SUP_U", art.xf0_support_ubar),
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


def c_sources(art: TubeDesign) -> dict[str, bytes]:
    """The embedded C controller of ``art`` (module docstring): each file's contents by its path
    relative to the folder, the package-data sources and the generated ``tbmpc_data.h``. Refuses
    (:class:`ControllerError`) a controller whose solver is not DAQP."""
    if art.solver.name != "daqp":
        raise ControllerError(f"{REFUSE_SOLVER} (this controller uses {art.solver.name}); "
                              "set controller.solver: daqp, or export without the C code")
    files = _package_files(resources.files("tbmpc_cli.controller").joinpath(SOURCES))
    files["tbmpc_data.h"] = data_header(art, condense_design(art)).encode("utf-8")
    return dict(sorted(files.items()))
