"""The float32 C law: its rounding as a disturbance the tube is designed for (docs/design.md §3, *C code*).

The float32 C controller (:mod:`.codegen` with ``precision="float32"``) keeps its own nominal state
X̄_k and applies U_k = fl(Ū_k + K (X_k − X̄_k)), then X̄_{k+1} = fl(A X̄_k + B Ū_k). With the plant
X⁺ = A X + B U + w, the error e = X − X̄ obeys

    e⁺ = A_K e + w + B ρ_k − η_k,

ρ_k the rounding of the applied input (the state's conversion to float, the sum, the clip) and η_k that
of the nominal update (float arithmetic and the constants A, B rounded to float). So Z must be robustly
invariant for W ⊕ B [−ρ̄, ρ̄] ⊕ [−η̄, η̄], and X̄_k ∈ X̄, Ū_k ∈ Ū must hold exactly — which the C plan
check gives: it accepts a plan only when its rows, computed in float, lie inside the untightened sets
by the a-priori bound of their rounding (:func:`tbmpc_cli.controller.codegen.plan_check_error`, which
includes η̄), and the float32 export tightens the QP by a margin of at least 3 × that bound.

The design takes the brief's larger, measured quantity for B's direction: δ bounds |u₃₂ − u₆₄|, the
float32 C law's input against the double-precision law (the Python runtime) at the same nominal state,
measured on a dense sample of the reachable states and waypoints (:func:`delta_sample`: X̄_0 uniform
in X̄'s box — those in the N-step domain of attraction — × r uniform in the admissible range, the
measured state X̄ + e with e in Z, a few warm-started steps each) and multiplied by
:data:`DELTA_FACTOR`; δ ≥ ρ̄ (:func:`input_rounding`, a priori) is checked. W is then enlarged
(:func:`enlarge_w`) to W' ⊇ W ⊕ B [−δ, δ] ⊕ [−η̄, η̄] and the whole design (Z, X̄, Ū, X̄f(0), Ω_t)
is computed again from W' (:func:`tbmpc_cli.sets.design.design_sets`); δ is measured again on the new
design and must stay below the δ it was designed for (else the round is repeated with the new δ, at
most :data:`MAX_ROUNDS` times). Rounding bounds by Higham, *Accuracy and Stability of Numerical
Algorithms*, 2nd ed., SIAM 2002, Lemma 3.1 (γ_k = k u / (1 − k u), u = 2⁻²⁴).
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from tbmpc_cli.controller import ControllerError
from tbmpc_cli.controller.codegen import U32, _gamma, c_sources, plan_check_error
from tbmpc_cli.controller.condensed import condense_design
from tbmpc_cli.controller.runtime import TubeMPC
from tbmpc_cli.controller.settings import controller_design
from tbmpc_cli.core.config import ConstraintsConfig, ControllerConfig, SetsConfig
from tbmpc_cli.core.design import CCode, TubeDesign
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.core.polytope import Polytope

#: δ = DELTA_FACTOR × the largest |u₃₂ − u₆₄| found on the sample
DELTA_FACTOR = 2.0
#: the sample of :func:`delta_sample`: (X̄_0, r) pairs and warm-started steps after each reset
SAMPLES = 2000
STEPS_PER_SAMPLE = 4
#: closed-loop trajectories of the sample (lockstep with the runtime, the same measured states): from a
#: reached pair toward its waypoint, then a far jump to the range's other end — the steps that ride the
#: bounds of X̄ and Ū, where the law's kinks are
TRAJECTORIES = 100
TRAJECTORY_STEPS = 60
#: rounds of (measure δ, enlarge W, design) until the measured δ is below the designed one
MAX_ROUNDS = 3
#: the float32 QP margin is at least this multiple of the plan check's rounding bound, rounded up
MARGIN_FACTOR = 3.0


def nominal_rounding(art: TubeDesign, u: float = U32) -> np.ndarray:
    """η̄: per component, a bound of |fl(A₃₂ X̄ + B₃₂ Ū) − (A X̄ + B Ū)| over X̄ ⊕ margin and Ū ⊕ margin —
    a sum of four products, each constant rounded once (γ_5 of Higham, Lemma 3.1)."""
    m = art.solver.margin
    xmax = np.maximum(np.abs(art.x_lo), np.abs(art.x_hi)) + m
    umax = max(abs(art.u_lo), abs(art.u_hi)) + m
    return _gamma(5, u) * (np.abs(art.A) @ xmax + np.abs(art.B[:, 0]) * umax)


def input_rounding(art: TubeDesign, u: float = U32) -> float:
    """ρ̄: a bound of |fl(Ū + K (X − X̄)) − (Ū + K (X − X̄))| with X − X̄ ∈ Z and X within X: the state
    rounded to float (u |X|), the difference (u |e|), then a sum of four products with K rounded
    (γ_5); clipping to U only moves U toward the exact value's side of U."""
    hz = np.abs(art.z_axis_support()).max(axis=0)
    xmax = np.maximum(np.abs(art.X.support(np.eye(3))), np.abs(art.X.support(-np.eye(3))))
    k = np.abs(art.K[0])
    umax = max(abs(art.u_lo), abs(art.u_hi))
    e_err = u * xmax + u * (hz + u * xmax)
    return float(k @ e_err * (1 + _gamma(5, u)) + _gamma(5, u) * (umax + k @ hz))


def enlarge_w(W: Polytope, B: np.ndarray, delta: float, eta: np.ndarray) -> tuple[Polytope, np.ndarray, float]:
    """W' ⊇ W ⊕ B [−δ, δ] ⊕ [−η, η] as a V-polytope: the vertices of W ± B δ (the Minkowski sum of
    V-polytopes), hulled, then scaled about c (the mean of W's vertices, inside W) by 1 + t with
    t = max_i |H_i| η / (h_i − H_i c), the gauge of the box [−η, η] in W − c: for a convex K ∋ c,
    K ⊕ t (K − c) = c + (1 + t)(K − c), and [−η, η] ⊆ t (W − c) ⊆ t (W ⊕ B[−δ,δ] − c). The box adds no
    vertices. Returns (W', c, t)."""
    V = np.asarray(W.vertices, dtype=float)
    b = np.asarray(B, dtype=float).reshape(-1)
    c = V.mean(axis=0)
    room = W.h - W.H @ c
    if not np.all(room > 0):
        raise ControllerError("cannot enlarge W for the float32 law: the mean of its vertices is not inside it")
    t = float(np.max(np.abs(W.H) @ np.asarray(eta, dtype=float) / room))
    pts = np.vstack([V + delta * b, V - delta * b])
    K = Polytope.from_points(pts)
    Vk = np.asarray(K.vertices, dtype=float)
    return Polytope.from_points(c + (1.0 + t) * (Vk - c)), c, t


def contains_enlargement(Wp: Polytope, W_data: Polytope, B: np.ndarray, delta: float, eta: np.ndarray,
                         tol: float = 1e-12) -> float:
    """The largest excess max_i (H'_i p − h'_i) over the points p = v ± B δ + σ ∘ η (v a vertex of W_data,
    σ ∈ {±1}³) — whose hull is W_data ⊕ B [−δ, δ] ⊕ [−η, η] — scaled by the rows' size: ≤ ``tol`` when
    W' contains it (what the loader of controller.json checks)."""
    V = np.asarray(W_data.vertices, dtype=float)
    b = np.asarray(B, dtype=float).reshape(-1)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    pts = (np.vstack([V + delta * b, V - delta * b])[:, None, :] + signs[None, :, :] * np.asarray(eta)).reshape(-1, 3)
    scale = 1.0 + float(np.abs(Wp.h).max())
    return float(((pts @ Wp.H.T) - Wp.h).max() / scale)


# ------------------------------------------------------------------ the C law against the runtime


@dataclass
class DeltaSample:
    """The float32 C law against the double law (:func:`delta_sample`)."""

    #: the largest |u₃₂ − u₆₄| over the steps both accepted
    max_du: float
    #: (X̄_0, r) pairs tried, and those the double law accepted (the domain of attraction)
    pairs: int
    accepted: int
    #: steps compared
    steps: int
    #: resets one law accepted and the other refused (at the edge of the domain of attraction)
    refusals_differ: int
    #: fallbacks of the C law and of the runtime over the compared steps
    fallbacks_c: int
    fallbacks_py: int
    #: DAQP's most iterations in one C step (all its rounds), and in one runtime step
    max_iter_c: int
    max_iter_py: int


def sample_pairs(art: TubeDesign, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(X̄_0, r): X̄_0 uniform in X̄'s box, r uniform in the admissible range."""
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(art.x_lo, art.x_hi, size=(n, 3))
    lo, hi = art.waypoint_range
    return x0, rng.uniform(lo, hi, size=n)


def tube_points(art: TubeDesign, n: int, seed: int) -> np.ndarray:
    """n points of Z (uniform in Z's axis box, kept when inside Z's outer polytope and Z itself)."""
    rng = np.random.default_rng(seed)
    hz = art.z_axis_support()
    out: list[np.ndarray] = []
    while len(out) < n:
        e = rng.uniform(-hz[1], hz[0], size=(4 * n, 3))
        e = e[np.all(e @ art.Z.H.T <= art.Z.h, axis=1)]
        out.extend(e)
    return np.array(out[:n])


def delta_commands(art: TubeDesign, n: int = SAMPLES, steps: int = STEPS_PER_SAMPLE, seed: int = 0,
                   trajectories: int = TRAJECTORIES) -> tuple[list[str], list[tuple[int, np.ndarray | None]]]:
    """The driver commands of the δ sample and the double law's answers: per pair a reset at X̄_0 with r
    and ``steps`` steps at X̄_k + e (e ∈ Z); then the states of ``trajectories`` closed loops of the
    runtime (:data:`TRAJECTORIES`, 2 × :data:`TRAJECTORY_STEPS` steps from the first accepted pairs, the
    waypoint jumping to the far end of the range half-way), each as a reset at its nominal state X̄_k
    and one step at X̄_k + e: the law compared at the same state, not two nominal trajectories side by
    side. The answers (per reset: accepted or not, then per step [U, fallback, iterations]) are
    :class:`TubeMPC`'s."""
    x0s, rs = sample_pairs(art, n, seed)
    es = tube_points(art, n * steps + trajectories * 2 * TRAJECTORY_STEPS, seed + 1)
    ctl = TubeMPC(art, axis=art.axes[0])
    cmds: list[str] = []
    answers: list[tuple[int, np.ndarray | None]] = []
    lo, hi = art.waypoint_range
    n_e = n * steps
    reached: list[int] = []
    for i, (x0, r) in enumerate(zip(x0s, rs)):
        cmds.append("reset %r %r %r %r" % (*map(float, x0), float(r)))
        try:
            ctl.reset(x0, reference=float(r))
        except ValueError:
            answers.append((0, None))
            xb = x0
            for j in range(steps):  # the C law may accept it: its steps are sent, not compared
                cmds.append("step %r %r %r" % tuple(map(float, xb + es[i * steps + j])))
            continue
        rows = []
        for j in range(steps):
            x = ctl.nominal_state + es[i * steps + j]
            cmds.append("step %r %r %r" % tuple(map(float, x)))
            u = ctl.step(x)
            rows.append([u, float(ctl.last.fallback), float(ctl.last.iterations)])
        answers.append((1, np.array(rows)))
        reached.append(i)
    for j, i in enumerate(reached[:trajectories]):
        x0, r = x0s[i], float(rs[i])
        ctl.reset(x0, reference=r)
        for k in range(2 * TRAJECTORY_STEPS):
            if k == TRAJECTORY_STEPS:
                r = lo + 0.005 * (hi - lo) if r > 0.5 * (lo + hi) else hi - 0.005 * (hi - lo)
                ctl.set_reference(r)
            xb = ctl.nominal_state
            x = xb + es[n_e + j * 2 * TRAJECTORY_STEPS + k]
            # the law at this reached state: a reset there (the QP's optimum does not depend on the
            # solver's path) and one step, beside the runtime's warm-started step of the trajectory
            cmds.append("reset %r %r %r %r" % (*map(float, xb), r))
            cmds.append("step %r %r %r" % tuple(map(float, x)))
            u = ctl.step(x)
            answers.append((1, np.array([[u, float(ctl.last.fallback), float(ctl.last.iterations)]])))
    return cmds, answers


def run_driver(driver: Path | Sequence[str], cmds: list[str], axis: str = "x", timeout: float = 600.0) -> list[list[str]]:
    """The driver's answer lines (split) to ``cmds``; ``driver`` is its path or a command line
    (e.g. qemu-arm -L ... tbmpc_driver)."""
    argv = [str(driver)] if isinstance(driver, (str, Path)) else [str(a) for a in driver]
    r = subprocess.run([*argv, axis], input="\n".join(cmds) + "\n", capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise ControllerError(f"the C driver failed (exit {r.returncode}): {r.stderr.strip()[-500:]}")
    return [ln.split() for ln in r.stdout.splitlines()]


def compare_sample(lines: list[list[str]], answers: list[tuple[int, np.ndarray | None]], steps: int) -> DeltaSample:
    """:class:`DeltaSample` of the driver's ``lines`` against the runtime's ``answers``."""
    it = iter(ln for ln in lines if ln[0] != "ref")
    max_du, n_steps, differ, fb_c, fb_py, it_c, it_py, acc = 0.0, 0, 0, 0, 0, 0, 0, 0
    for ok_py, rows in answers:
        reset = next(it)
        ok_c = reset[1] == "0"
        step_lines = [next(it) for _ in range(steps if rows is None else len(rows))]
        if ok_c != bool(ok_py):
            differ += 1
        if not (ok_c and ok_py):
            continue
        acc += 1
        assert rows is not None
        c = np.array([[float(ln[2]), float(ln[7]), float(ln[8])] for ln in step_lines])
        max_du = max(max_du, float(np.abs(c[:, 0] - rows[:, 0]).max()))
        n_steps += len(c)
        fb_c += int(c[:, 1].sum())
        fb_py += int(rows[:, 1].sum())
        it_c = max(it_c, int(c[:, 2].max()))
        it_py = max(it_py, int(rows[:, 2].max()))
    accepted_py = sum(a for a, _ in answers)
    return DeltaSample(max_du=max_du, pairs=len(answers), accepted=accepted_py, steps=n_steps, refusals_differ=differ,
                       fallbacks_c=fb_c, fallbacks_py=fb_py, max_iter_c=it_c, max_iter_py=it_py)


def build_c(art: TubeDesign, folder: Path, precision: str, cc: str | None = None, cflags: str = "-O2",
            make: str | None = None, daqp_from: Path | None = None) -> Path:
    """Generate ``art``'s C code in ``precision`` into ``folder`` and build it with its Makefile; the driver.
    DAQP's objects (which depend on the precision and flags, not on the law) may come from an earlier
    build of ``daqp_from``."""
    make = make or shutil.which("make")
    cc = cc or shutil.which("cc") or shutil.which("gcc")
    if make is None or cc is None:
        raise ControllerError("the float32 C law needs a C compiler and make to measure δ "
                              "(its difference to the double law); install them, or export in float64")
    folder.mkdir(parents=True, exist_ok=True)
    for rel, data in c_sources(art, precision).items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)
    if daqp_from is not None:
        for o in (daqp_from / "daqp" / "src").glob("*.o"):
            shutil.copy2(o, folder / "daqp" / "src" / o.name)
    r = subprocess.run([make, "-s", "-j2", f"CC={cc}", f"CFLAGS={cflags}", "tbmpc_driver"], cwd=folder,
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise ControllerError(f"building the float32 C law failed: {r.stderr.strip()[-800:]}")
    return folder / "tbmpc_driver"


def measure_delta(art: TubeDesign, driver: Path | Sequence[str], n: int = SAMPLES, steps: int = STEPS_PER_SAMPLE,
                  seed: int = 0) -> DeltaSample:
    """The δ sample (:func:`delta_commands`) flown by ``driver`` against the runtime."""
    cmds, answers = delta_commands(art, n, steps, seed, trajectories=min(TRAJECTORIES, max(1, n // 10)))
    return compare_sample(run_driver(driver, cmds, art.axes[0]), answers, steps)


def float32_margin(art: TubeDesign) -> float:
    """The QP margin of the float32 law: at least :data:`MARGIN_FACTOR` × the plan check's rounding bound
    (:func:`tbmpc_cli.controller.codegen.plan_check_error`), rounded up to one significant digit."""
    need = MARGIN_FACTOR * plan_check_error(art, condense_design(art)) * 1.0001
    exp = np.floor(np.log10(need))
    need = float(np.ceil(need / 10 ** exp) * 10 ** exp)
    return max(float(art.solver.margin), need)


def _with_margin(art: TubeDesign) -> TubeDesign:
    m = float32_margin(art)
    # the bound depends on the margin only through X̄ ⊕ margin: a second pass settles it
    art = replace(art, solver=replace(art.solver, margin=m))
    return replace(art, solver=replace(art.solver, margin=float32_margin(art)))


def float32_design(
    art: TubeDesign, controller: ControllerConfig, constraints: ConstraintsConfig, sets: SetsConfig,
    axes: Sequence[str], *, samples: int = SAMPLES, cc: str | None = None, seed: int = 0,
    progress: Callable[[float], None] | None = None, design: Callable[..., TubeDesign] | None = None,
) -> tuple[TubeDesign, DeltaSample]:
    """The float32 controller of the double-precision controller ``art`` (module docstring): δ measured,
    W enlarged, the design recomputed from the enlarged W with ``controller``, ``constraints`` and
    ``sets``, δ measured again on it; returns the design (with :class:`CCode` in ``c_code``) and the
    last sample. Raises :class:`ControllerError` when δ does not settle in :data:`MAX_ROUNDS` rounds or
    the enlarged design fails condition (8)."""
    from tbmpc_cli.core.errors import InfeasibleDesign
    from tbmpc_cli.sets.design import design_sets

    design = design or design_sets
    model = LinearModel(tau=float(art.tau), A=np.asarray(art.A, dtype=float), B=np.asarray(art.B, dtype=float))
    W_data = art.W
    timing = dataclasses.replace(art.solver, time_limit=0.0)  # δ is measured without the wall clock
    base = _with_margin(replace(art, solver=timing, c_code=CCode(precision="float32")))
    cost_64 = {"Xbar": {"lower": art.x_lo.tolist(), "upper": art.x_hi.tolist()},
               "Ubar": [art.u_lo, art.u_hi], "waypoints": list(art.waypoint_range)}
    with tempfile.TemporaryDirectory(prefix="tbmpc-f32-") as tmp:
        sample = measure_delta(base, build_c(base, Path(tmp) / "r0", "float32", cc), samples, seed=seed)
        if progress:
            progress(1 / (MAX_ROUNDS + 1))
        current = art
        for k in range(MAX_ROUNDS):
            measured = sample.max_du
            rho = input_rounding(current)
            delta = max(DELTA_FACTOR * measured, 2 * rho)
            eta = nominal_rounding(current)
            Wp, center, t = enlarge_w(W_data, art.B, delta, eta)
            try:
                d = design(model, Wp, controller, constraints, sets)
            except InfeasibleDesign as err:
                raise ControllerError(f"the float32 law's tube (W enlarged by B·[−δ, δ], δ = {delta:.3g}, and the "
                                      f"nominal rounding) fails condition (8): {err}; export in float64") from err
            d = controller_design(d, controller, axes)
            d = _with_margin(replace(d, solver=replace(d.solver, time_limit=0.0), c_code=CCode(precision="float32")))
            sample = measure_delta(d, build_c(d, Path(tmp) / f"r{k + 1}", "float32", cc, daqp_from=Path(tmp) / "r0"),
                                   samples, seed=seed)
            if progress:
                progress((k + 2) / (MAX_ROUNDS + 1))
            eta_d = nominal_rounding(d)
            if sample.max_du <= delta and np.all(eta_d <= eta) and input_rounding(d) <= delta:
                cost = {"float64": cost_64,
                        "float32": {"Xbar": {"lower": d.x_lo.tolist(), "upper": d.x_hi.tolist()},
                                    "Ubar": [d.u_lo, d.u_hi], "waypoints": list(d.waypoint_range)}}
                cc_info = CCode(precision="float32", delta=float(delta), delta_measured=float(measured),
                                delta_verified=float(sample.max_du), delta_factor=DELTA_FACTOR, samples=int(samples), eta=np.asarray(eta, dtype=float),
                                eta_scale=float(t), center=np.asarray(center, dtype=float), W_data=W_data, cost=cost)
                out = replace(d, solver=replace(d.solver, time_limit=art.solver.time_limit), c_code=cc_info)
                return out, sample
            current = d
    raise ControllerError(f"the float32 law's δ did not settle in {MAX_ROUNDS} rounds (last measured "
                          f"{sample.max_du:.3g} > δ {delta:.3g}); export in float64")
