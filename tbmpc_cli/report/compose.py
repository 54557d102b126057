"""The report's sections, in the paper's order, from a :class:`Build` of loaded artifacts.

The first screen says what the checks rest on: the verdict (the guarantee, and W's coverage
test, :func:`tbmpc_cli.replay.checks.judge`), whether the validation flight was simulated and
with which plant, and what the build is compared with. Each section shows the build's numbers
beside the paper's (AR.Drone 2.0 paper, §4–5; docs/design.md §3, :mod:`tbmpc_cli.core.paper`)
only when the build is the paper's configuration (:func:`paper_configuration`: its τ, K, Q, R and
constraints, U a fraction of the tilt limit); otherwise the paper's columns are left out and the
build is set against its own logs (held-out errors, W's coverage, the sweep's feasible cells). The support
values of Z implied by the paper's X̄ and Ū (h_Z = bound of X − bound of X̄) and the MOAS of
the paper's X̄, Ū (Gilbert & Tan 1991; determination index 28, 68 rows, computed
independently, docs/design.md §4) are shown as derived references and labelled so.

Nothing here reads a file or names a command: what the build directory holds, and the words
for the steps that make a missing artifact (:class:`Wording`), come from the report stage.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tbmpc_cli.core import paper
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.replay.checks import COVERAGE_SIGNIFICANCE, GUARANTEE, Verdict, flight_sentence, judge
from tbmpc_cli.replay.data import SECTIONS, ReplayRecord
from tbmpc_cli.report.document import Block, Heading, Image, Para, Table, fbox, fmat, fnum

#: events listed per section (all are counted)
MAX_EVENTS_LISTED = 12

#: the paper's values (tbmpc_cli.core.paper), under the names of the report's rows
PAPER = {"A": paper.A, "B": paper.B, "alpha": paper.ALPHA, "beta": paper.BETA, "tau": paper.TAU, "K": paper.K,
         "Q": paper.Q, "R": paper.R, "N": paper.N, "X_lo": paper.X_LO, "X_hi": paper.X_HI, "U": paper.U_MAX,
         "Xbar_lo": paper.XBAR_LO, "Xbar_hi": paper.XBAR_HI, "Ubar": paper.UBAR}
#: derived from the paper's X and X̄ and computed for its X̄, Ū (tbmpc_cli.core.paper)
DERIVED = {"hZ": paper.HZ_IMPLIED, "hKZ": paper.HKZ_IMPLIED, "moas_index": paper.MOAS_INDEX,
           "moas_rows": paper.MOAS_ROWS, "rho_AK": float(np.max(np.abs(paper.AK_EIGENVALUES)))}
STATES = ("position [m]", "velocity [m/s]", "angle [rad]")
SECTION_TITLES = {
    "disturbance": "disturbance W_k^m ∈ W",
    "tube": "tube X_k − X̄_k ∈ Z",
    "state_constraints": "state X_k ∈ X",
    "input_constraints": "input U_k ∈ U",
}
FIGURE_CAPTIONS = {
    "fig1_disturbance": "Fig. 1. Disturbance set W used for the design and the disturbance realisations of the validation flight (x and y), projected on (position, velocity) and (velocity, angle); crosses: outside W in 3-D.",
    "fig2_tube": "Fig. 2. Invariant set Z and the error trajectory X − X̄ of the validation flight (x and y), on the same projections; crosses: outside Z.",
    "fig3_trajectory": "Fig. 3. Horizontal (x, y) trajectory of the validation flight, the waypoints and the flight zone.",
    "fig4_x": "Fig. 4. Position, speed, angle and input over time, axis x: real and nominal, with the real and tightened constraints.",
    "fig4_y": "Fig. 4 (y). The same for axis y.",
}


@dataclass(frozen=True)
class Wording:
    """How the report names the steps that make what is missing; the report stage gives the
    command-line wording (:data:`tbmpc_cli.stages.report.WORDING`)."""

    #: the sentence after "No validation flight: replay.json is not in the build directory."
    fly: str = "Fly the controller, replay the log of that flight and make the report again."
    #: appended to "FAIL: at least one check is violated"
    gate: str = ""
    #: what draws Figs. 1–4
    figures: str = "the replay"
    #: what states the predicted share of residuals outside W
    hull: str = "the hull stage"


@dataclass
class Build:
    """What the report shows, loaded from the build directory by the report stage. An optional
    artifact that is None is not used; ``missing[name]`` says why."""

    #: the build directory's name (the title)
    title: str
    #: the design of sets.json
    sets: TubeDesign
    #: replay.json; None: no validation flight, a design-only report
    replay: ReplayRecord | None
    model: LinearModel | None = None
    #: sweep.json as loaded (``cells``, ``best``), shown as it is
    sweep: Mapping[str, Any] | None = None
    #: disturbance.json as loaded (``n_points``, ``coverage``)
    disturbance: Mapping[str, Any] | None = None
    #: the design and online law of controller.json
    controller: TubeDesign | None = None
    missing: dict[str, str] = field(default_factory=dict)
    #: located, checked images by stem (heatmap, terminal_sets, fig1_disturbance, ...)
    images: dict[str, Path] = field(default_factory=dict)
    stale: list[str] = field(default_factory=list)
    wording: Wording = field(default_factory=Wording)
    #: replay.json ``flight``: the validation log's format, command type, metadata, simulated or not
    flight: Mapping[str, Any] | None = None
    #: the message types of the command topics of the identification logs (dataset.json), then of the validation log
    command_types: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> Verdict | None:
        """The replay's verdict (:func:`tbmpc_cli.replay.checks.judge` of replay.json), None without a replay."""
        return None if self.replay is None else judge(self.replay.sections, self.replay.coverage)


# --------------------------------------------------------------------------- what the report compares with


def input_unit(msgtype: str) -> str:
    """U's unit from the command's message type (docs/design.md §5, starter config): "fraction" (of the
    tilt limit) for a Twist, "rad" for an attitude set-point, else "field" (the field's own unit)."""
    name = msgtype.rsplit("/", 1)[-1]
    if name in ("Twist", "TwistStamped"):
        return "fraction"
    if "AttitudeSetpoint" in name or "attitude_setpoint" in msgtype:
        return "rad"
    return "field"


def paper_configuration(b: Build) -> tuple[bool, list[str]]:
    """Whether the paper's columns mean something for this build: its τ, K, Q, R and constraints X, U
    equal the paper's (§5.1) and U is a fraction of the tilt limit (a Twist command). Returns the answer
    and what differs (or, when it holds, what could not be checked)."""
    d, ctl = b.sets, b.controller
    Q, R = (ctl.Q, ctl.R) if ctl is not None else (d.Q, d.R)
    differs = []
    if abs(d.tau - PAPER["tau"]) > 1e-12:
        differs.append(f"τ = {fnum(d.tau)} s (paper {fnum(PAPER['tau'])})")
    if not np.allclose(np.asarray(d.K, float).ravel(), PAPER["K"].ravel(), rtol=0, atol=1e-9):
        differs.append(f"K = {fmat(d.K)} (paper {fmat(PAPER['K'])})")
    if not np.allclose(np.asarray(Q, float), PAPER["Q"], rtol=0, atol=1e-9) or abs(float(np.asarray(R).ravel()[0]) - PAPER["R"]) > 1e-9:
        differs.append("Q, R are not the paper's")
    X_lo, X_hi = -d.X.h[3:], d.X.h[:3]
    if (len(d.X.h) != 6 or not np.allclose(X_lo, PAPER["X_lo"], rtol=0, atol=1e-9)
            or not np.allclose(X_hi, PAPER["X_hi"], rtol=0, atol=1e-9)
            or not np.allclose(d.U.h, PAPER["U"], rtol=0, atol=1e-9)):
        differs.append(f"constraints X = {fbox(X_lo, X_hi)}, |u| ≤ {fnum(float(d.U.h[0]))} (paper "
                       f"{fbox(PAPER['X_lo'], PAPER['X_hi'])}, |u| ≤ {fnum(PAPER['U'])})")
    units = sorted({input_unit(t) for t in b.command_types})
    notes = []
    if not units:
        notes.append("U's unit is not recorded (no dataset.json or replay.json names the command type): taken as the paper's")
    elif units != ["fraction"]:
        differs.append(f"U is in '{', '.join(units)}' ({', '.join(sorted(set(b.command_types)))}), "
                       "not a fraction of the tilt limit")
    return (not differs, notes if not differs else differs)


def _table(b: Build, header: list[str], rows: list[list[str]], paper_columns: tuple[int, ...] = (2,)) -> Table:
    """A table with its paper columns (by index) only when the build is the paper's configuration."""
    if paper_configuration(b)[0]:
        return Table(header, rows)
    keep = [i for i in range(len(header)) if i not in paper_columns]
    return Table([header[i] for i in keep], [[r[i] for i in keep if i < len(r)] for r in rows])


# --------------------------------------------------------------------------- the sections


def model_blocks(b: Build) -> list[Block]:
    model = b.model
    if model is not None:
        A, B, src = model.A, model.B, "model.json"
    else:
        A, B, src = b.sets.A, b.sets.B, "sets.json"
    B = np.asarray(B, dtype=float).reshape(3, 1)
    rows = [
        ["A", fmat(A), fmat(PAPER["A"]), fnum(np.abs(A - PAPER["A"]).max())],
        ["B", fmat(B.T) + "ᵀ", fmat(PAPER["B"].T) + "ᵀ", fnum(np.abs(B - PAPER["B"]).max())],
    ]
    alpha = _num(model.alpha) if model is not None else None
    beta = _num(model.beta) if model is not None else None
    rows.append(["α (bound on a_v)", fnum(alpha), fnum(PAPER["alpha"]), fnum(None if alpha is None else abs(alpha - PAPER["alpha"]))])
    rows.append(["β (bound on a_φ)", fnum(beta), fnum(PAPER["beta"]), fnum(None if beta is None else abs(beta - PAPER["beta"]))])
    rows.append(["τ [s]", fnum(b.sets.tau), fnum(PAPER["tau"]), fnum(abs(b.sets.tau - PAPER["tau"]))])
    if model is not None:
        rows.append(["samples used", fnum(model.n_samples), "—", ""])
        if model.residual_rms is not None:
            rows.append(["residual RMS (x, v, φ)", fmat(np.asarray(model.residual_rms)[None, :]), "—", ""])
        rows += [[name, value, "—", ""] for name, value in held_out_rows(model)]
    eig = np.linalg.eigvals(b.sets.AK)
    rows.append(["spectral radius of A_K", fnum(float(np.max(np.abs(eig))), 5),
                 f"{fnum(DERIVED['rho_AK'], 3)} (A_K of the paper's A, B, K)", ""])
    out: list[Block] = [Heading(2, "Identified model (paper §4, problem (12))"),
                        _table(b, ["quantity", "this build", "paper", "|difference|"], rows, (2, 3))]
    note = f"A and B are read from {src}."
    if src != "model.json":
        note += f" model.json: {b.missing.get('model.json', 'not used')}."
    out.append(Para(note))
    if model is not None:
        out += trim_blocks(model)
    return out


def trim_blocks(model: LinearModel) -> list[Block]:
    """The trim intercepts (kept in W) and how the tilt's credit splits between a_vφ and b_v, with the
    held-out n-step error with b_v free and with b_v = 0 (tbmpc_cli.ident.identify)."""
    out: list[Block] = []
    trim = model.extra.get("trim", {})
    per_axis = trim.get("per_axis", {})
    if per_axis:
        rows = [[a, fmat(np.asarray(t["c"])[None, :]), fnum(t["hover_tilt_rad"], 4),
                 fmat(np.asarray(t["shift_over_W_half_width"])[None, :])] for a, t in per_axis.items()]
        out += [Heading(3, "Trim"),
                Table(["axis", "c (x, v, φ)", "hover tilt −c_v/a_vφ [rad]", "|c| / half-width of W"], rows),
                Para("A and B are fitted with one intercept per axis and row (a hover tilt bias, a steady wind), so "
                     "they are not biased by it. The law does not use the intercepts: they stay in the residuals, so W "
                     "contains them and the tube's guarantee holds as for any other disturbance; the last column is "
                     "what the trim costs in W.")]
    vi = model.extra.get("velocity_input")
    if vi:
        free, zero = vi.get("multi_step_rms_b_v_free"), vi.get("multi_step_rms_b_v_zero")
        rows = [["a_vφ / (gτ)", fnum(vi["a_vphi_over_g_tau"], 3)], ["b_v / (gτ)", fnum(vi["b_v_over_g_tau"], 3)],
                ["b_v in this model", "free" if vi["b_v_free"] else "fixed at 0"]]
        if free is not None and zero is not None:
            h = vi["horizon"]
            rows += [[f"held-out {h}-step RMS, b_v free (x, v, φ)", fmat(np.asarray(free)[None, :])],
                     [f"held-out {h}-step RMS, b_v = 0 (x, v, φ)", fmat(np.asarray(zero)[None, :])]]
        out += [Heading(3, "Tilt to velocity: a_vφ and b_v"), Table(["quantity", "value"], rows),
                Para("A zero-order hold on the tilt predicts b_v ≈ b_φ/2 of a_vφ's scale; a larger b_v means the command "
                     "predicts the tilt a few steps later (an attitude-loop lag). Choose b_v = 0 "
                     "(identification.velocity_input: false) when it predicts as well on the held-out data.")]
    return out


def held_out_rows(model: LinearModel) -> list[tuple[str, str]]:
    """The identification's errors on data it was not fitted on: model.json ``validation`` (one-step and
    n-step RMS on the held-out segment) when loaded, else the held-out n-step RMS of ``velocity_input``."""
    val = model.extra.get("validation")
    if isinstance(val, Mapping) and val.get("multi_step_rms") is not None:
        split = f" ({val['split']})" if isinstance(val.get("split"), str) else ""
        out = []
        if val.get("one_step_rms") is not None:
            out.append((f"held-out one-step RMS (x, v, φ){split}", fmat(np.asarray(val["one_step_rms"])[None, :])))
        out.append((f"held-out {val.get('horizon', '?')}-step RMS (x, v, φ){split}",
                    fmat(np.asarray(val["multi_step_rms"])[None, :])))
        return out
    vi = model.extra.get("velocity_input")
    if isinstance(vi, Mapping) and vi.get("multi_step_rms_b_v_free" if vi.get("b_v_free", True) else "multi_step_rms_b_v_zero") is not None:
        key = "multi_step_rms_b_v_free" if vi.get("b_v_free", True) else "multi_step_rms_b_v_zero"
        return [(f"held-out {vi.get('horizon', '?')}-step RMS (x, v, φ)", fmat(np.asarray(vi[key])[None, :]))]
    return []


def _num(v: Any) -> float | None:
    return float(v) if _isnum(v) else None


def sweep_blocks(b: Build) -> list[Block]:
    sweep = b.sweep
    out: list[Block] = [Heading(2, "α/β sweep (paper §4)")]
    if sweep is None:
        out.append(Para(f"No sweep: sweep.json {b.missing.get('sweep.json', 'not in the build directory')}."))
    else:
        cells = sweep.get("cells") if isinstance(sweep.get("cells"), list) else []
        feas = [c for c in cells if isinstance(c, dict) and c.get("feasible") is True]
        best = sweep.get("best") if isinstance(sweep.get("best"), dict) else None
        width = None
        if best is not None:
            for c in feas:
                if c.get("alpha") == best.get("alpha") and c.get("beta") == best.get("beta"):
                    width = c.get("z_position_width")
        rows = [
            ["cells (feasible)", f"{len(cells)} ({len(feas)})", "—"],
            ["chosen (α, β)", "none" if best is None else f"({fnum(best.get('alpha'))}, {fnum(best.get('beta'))})",
             f"({fnum(PAPER['alpha'])}, {fnum(PAPER['beta'])})"],
            ["width of Z on position h_Z(e₁) + h_Z(−e₁) [m]", fnum(width),
             f"{2 * DERIVED['hZ'][0]:.1f} (implied by the paper's X̄)"],
        ]
        out.append(_table(b, ["quantity", "this build", "paper"], rows))
        out.append(Para("Criterion: the smallest projection of the mRPI outer approximation on position "
                        "among the cells where condition (8) holds (the paper compares the 100th outer approximations)."))
    if "heatmap" in b.images:
        out.append(Image(b.images["heatmap"], "The sweep's heat-map: width of Z on position over the (α, β) grid."))
    else:
        out.append(Para(f"No heat-map: heatmap.png {b.missing.get('heatmap.png', 'not in the build directory')}."))
    return out


def disturbance_blocks(b: Build) -> list[Block]:
    W = b.sets.W
    dist = b.disturbance
    V = W.vertices if W.vertices is not None else W.vertex_enumeration()
    lo, hi = V.min(axis=0), V.max(axis=0)
    rows = [
        ["vertices of W", fnum(len(V)), "— (Fig. 1 only)"],
        ["facets of W", fnum(len(W.h)), "—"],
        ["bounding box of W", fbox(lo, hi), "—"],
    ]
    if dist is not None:
        rows.insert(1, ["residuals W_k it was made from", fnum(dist.get("n_points")), "—"])
        rows += coverage_rows(dist.get("coverage"))
    out: list[Block] = [Heading(2, "Disturbance set W = conv{W_k} (paper §4)"),
                        _table(b, ["quantity", "this build", "paper"], rows)]
    if W.note:
        out.append(Para(f"Note on W: {W.note}."))
    if dist is None:
        out.append(Para(f"W is read from sets.json; disturbance.json {b.missing.get('disturbance.json', '')}."))
    return out


def _pct(x: Any) -> str:
    return f"{100 * x:.3f} %" if _isnum(x) else "—"


def _count(part: Any, key: str) -> str:
    """"k of n (f %)" of a {n, KEY, KEY_fraction} mapping of disturbance.json's coverage."""
    if not isinstance(part, dict) or not isinstance(part.get(key), int) or not isinstance(part.get("n"), int):
        return "—"
    return f"{part[key]} of {part['n']} ({_pct(part.get(f'{key}_fraction'))})"


def coverage_rows(cov: Any) -> list[list[str]]:
    """Rows of the W table from disturbance.json ``coverage`` (tbmpc_cli.ident.coverage): W, then the plain hull."""
    if not isinstance(cov, dict):
        return []
    rows = [["outside the hull of the others, leave one out (= vertices / n, Efron 1965)",
             f"{_pct(cov.get('loo_outside'))} plain hull; {_pct(cov.get('loo_outside_W'))} W", "—"]]
    block = cov.get("block")
    if isinstance(block, dict):
        rows.append([f"outside, leave one {block.get('by', '?')} out ({block.get('folds', '?')} folds)",
                     f"{_count(block, 'outside')} W; {_count(block, 'plain_outside')} plain hull", "—"])
    held = cov.get("holdout")
    if isinstance(held, dict):
        rows.append(["outside, holdout (never used for W)",
                     f"{_count(held, 'outside')} W; {_count(held, 'plain_outside')} plain hull", "—"])
    inf = cov.get("inflation")
    margin = inf.get("margin") if isinstance(inf, dict) else None
    if isinstance(margin, list) and len(margin) == 3 and all(_isnum(v) for v in margin):
        theta, target = inf.get("theta"), cov.get("target")
        how = f"coverage {fnum(target)}: θ = {fnum(theta)} × σ" if _isnum(theta) and _isnum(target) else "explicit"
        rows.append([f"margin box of W ({inf.get('method', '?')})", f"{fbox([-v for v in margin], margin)} ({how})",
                     "W refined by hand with TBMPC flights"])
    return rows


def _isnum(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and bool(np.isfinite(x))


def tube_blocks(b: Build) -> list[Block]:
    d = b.sets
    hz = d.z_axis_support()
    hkz = float(d.mrpi.support(d.K.ravel()))
    implied = DERIVED["hZ"]
    rows = [
        ["s (number of terms)", fnum(d.mrpi.s), "—"],
        ["α (Raković 2005, α°(s) ≤ ε/(ε + M(s)))", fnum(d.mrpi.alpha), "—"],
        ["ε (∞-norm on scaled states)", fnum(d.mrpi.epsilon), "—"],
    ]
    for j, name in enumerate(STATES):
        rows.append([f"h_Z(±e) {name}", f"{fnum(hz[0, j])} / {fnum(hz[1, j])}", f"{fnum(implied[j])} (implied by X̄)"])
    rows.append(["h_KZ", fnum(hkz), f"{fnum(DERIVED['hKZ'])} (implied by Ū)"])
    out: list[Block] = [
        Heading(2, "Tube Z: ε-outer mRPI approximation (Raković et al. 2005, Alg. 1)"),
        _table(b, ["quantity", "this build", "paper"], rows),
        Para("Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W with A_K = A + B K; support values are exact, the plotted Z is its "
             f"outer polytope over {len(d.Z.h)} directions."),
    ]
    return out


def tightening_blocks(b: Build) -> list[Block]:
    d = b.sets
    x_lo, x_hi = -d.Xbar.h[3:], d.Xbar.h[:3]
    u_hi, u_lo = float(d.Ubar.h[0]), -float(d.Ubar.h[1])
    X_lo, X_hi = -d.X.h[3:], d.X.h[:3]
    rows = [
        ["X", fbox(X_lo, X_hi), fbox(PAPER["X_lo"], PAPER["X_hi"])],
        ["X̄ = X ⊖ Z", fbox(x_lo, x_hi, 3), fbox(PAPER["Xbar_lo"], PAPER["Xbar_hi"], 3)],
        ["U", f"|u| ≤ {fnum(float(d.U.h[0]))}", f"|u| ≤ {fnum(PAPER['U'])}"],
        ["Ū = U ⊖ K Z", f"{fnum(u_lo, 3)} ≤ u ≤ {fnum(u_hi, 3)}", f"|u| ≤ {PAPER['Ubar']}"],
        ["max |X̄ bound − paper|", fnum(max(np.abs(x_lo - PAPER["Xbar_lo"]).max(), np.abs(x_hi - PAPER["Xbar_hi"]).max())), ""],
        ["max |Ū bound − paper|", fnum(max(abs(u_hi - PAPER["Ubar"]), abs(-u_lo - PAPER["Ubar"]))), ""],
    ]
    worst = min((r for r in d.condition8 if "slack" in r), key=lambda r: r["slack"], default=None)
    rows.append(["condition (8): Z ⊆ X, K Z ⊆ U", "holds" if d.feasible else "FAILS", "holds"])
    if worst is not None:
        rows.append(["tightest row (slack)", f"{worst.get('name', '?')} ({fnum(worst['slack'])})", ""])
    rows.append(["MOAS X̄f(0): irredundant rows", fnum(len(d.Xf0.h)), f"{DERIVED['moas_rows']} (computed for the paper's X̄, Ū)"])
    rows.append(["MOAS determination index", fnum(d.moas_index), f"{DERIVED['moas_index']} (computed for the paper's X̄, Ū)"])
    return [Heading(2, "Tightened constraints and terminal set (paper §5.1)"), _table(b, ["set", "this build", "paper"], rows)]


def controller_blocks(b: Build) -> list[Block]:
    d = b.sets
    ctl = b.controller
    N = ctl.N if ctl is not None else d.N
    rows = [
        ["K", fmat(d.K), fmat(PAPER["K"])],
        ["Q", "diag" + fmat(np.diag(d.Q)[None, :]), "diag" + fmat(np.diag(PAPER["Q"])[None, :])],
        ["R", fnum(float(d.R[0, 0])), fnum(PAPER["R"])],
        ["N", fnum(N), fnum(PAPER["N"])],
        ["P (Lyapunov A_Kᵀ P A_K − P + Q + Kᵀ R K = 0)", fmat(d.P, 5), "— (not printed)"],
    ]
    out: list[Block] = [Heading(2, "Online law (paper §5.1, QP (10))"), _table(b, ["quantity", "this build", "paper"], rows)]
    if ctl is None:
        out.append(Para(f"controller.json {b.missing.get('controller.json', '')}; N is read from sets.json."))
    return out


def laws_blocks(b: Build) -> list[Block]:
    """The tracking law beside the paper law: admissible waypoints, terminal sets, jumps accepted."""
    d = b.sets
    ts = d.tracking
    ctl = b.controller
    law = ctl.law if ctl is not None else None
    rows = [
        ["admissible waypoints [m]", f"[{fnum(ts.theta_lo)}, {fnum(ts.theta_hi)}]: steady states in λ_t (X̄ × Ū), "
         f"λ_t = {fnum(ts.lambda_t)}; accepted without a solve",
         f"[{fnum(-d.Xbar.h[3])}, {fnum(d.Xbar.h[0])}] (X̄) and only if QP (10) is feasible from the nominal state"],
        ["terminal set", f"Ω_t over (x̄, θ): {len(ts.omega.h)} rows, determination index {ts.index}",
         f"λ X̄f(0) ⊕ {{X_r}}: {len(d.Xf0.h)} rows, determination index {d.moas_index}"],
    ]
    if ctl is not None:
        from tbmpc_cli.controller.compare import law_acceptance

        acc = {name: law_acceptance(ctl, name) for name in ("tracking", "paper")}
        rows.append(["jumps accepted from rest (13 × 13 points of the range)",
                     *(f"{a.accepted}/{a.asked} (longest {fnum(a.longest, 3)} m)" for a in acc.values())])
    out: list[Block] = [
        Heading(2, "Online law: tube MPC for tracking beside the paper law"),
        Para(f"controller.json flies the {law or '(unknown: no controller.json)'} law. Tracking: Limon et al., "
             "J. Process Control 20 (2010), an artificial steady state θ with offset cost T (θ − r)² and the "
             "terminal set Ω_t, with the same tube Z and tightened sets X̄, Ū as the paper law."),
        Table(["", "tracking", "paper law (QP (10))"], rows),
    ]
    if "terminal_sets" in b.images:
        out.append(Image(b.images["terminal_sets"], "Terminal sets: Ω_t projected on x̄ (tracking) beside X̄f(0) "
                                                   "(paper law at λ = 1), inside X̄, with the admissible waypoints."))
    return out


def replay_blocks(b: Build) -> list[Block]:
    r = b.replay
    if r is None:
        return [Heading(2, "Validation flight: containment (paper §5.2)"),
                Para(f"No validation flight: replay.json is not in the build directory. {b.wording.fly}")]
    v = b.verdict
    assert v is not None
    rows = []
    for key in SECTIONS:
        s = r.sections[key]
        pct = 100.0 * s.inside / s.total if s.total else float("nan")
        role = "guarantee: any sample outside fails" if key in GUARANTEE else "W's coverage: tested below"
        rows.append([SECTION_TITLES[key], f"{s.inside}/{s.total}", f"{pct:.2f} %" if s.total else "—",
                     fnum(s.max_excess), fnum(len(s.events)), role,
                     "all inside" if key != "input_constraints" else "satisfied"])
    verdict = ("PASS: the guarantee holds and the residuals outside W are consistent with W's coverage." if v.ok
               else f"FAIL: {'; '.join(v.reasons())}{b.wording.gate}.")
    tol = f"; membership tolerance {fnum(r.tolerance)}" if r.tolerance is not None else ""
    if r.nominal_source:
        tol += f"; nominal trajectory: {r.nominal_source}"
    if r.rebuild_max_diff is not None:
        tol += f" (rebuilt vs logged: max difference {r.rebuild_max_diff:.2e})"
    out: list[Block] = [
        Heading(2, "Validation flight: containment (paper §5.2)"),
        Para(f"Log: {r.log or '(not recorded)'}; axes: {', '.join(r.axes) or '(not recorded)'}{tol}. {verdict}"),
        _table(b, ["check", "inside/total", "share", "max excess", "events", "counts as", "paper"], rows, (6,)),
        Para(f"Guarantee (X, U and the tube Z): {v.guarantee_sentence()}."),
        Para(f"Coverage of W: {v.coverage.sentence()}. {COVERAGE_NOTE}"),
        Para(coverage_sentence(b)),
    ]
    for key in SECTIONS:
        s = r.sections[key]
        if not s.events:
            continue
        ev = [[str(e["axis"]), fnum(e["k"]), fnum(e["t"]), fnum(e["excess"])] for e in s.events[:MAX_EVENTS_LISTED]]
        more = f" (first {MAX_EVENTS_LISTED} of {len(s.events)})" if len(s.events) > MAX_EVENTS_LISTED else ""
        out.append(Para(f"Events, {SECTION_TITLES[key]}{more}:"))
        out.append(Table(["axis", "k", "t [s]", "excess"], ev))
    return out


#: how the coverage test reads (docs/design.md §2, replay.json ``verdict``)
COVERAGE_NOTE = (f"W is the hull of finitely many residuals, stated to hold a fraction of them, so a residual outside "
                 f"it is not a failure by itself; the test fails when the flight has more than that fraction allows "
                 f"at significance {COVERAGE_SIGNIFICANCE:g} (H0: P(outside) ≤ 1 − coverage; a run of consecutive "
                 f"residuals outside counts as one event, since residuals are correlated in time).")


def coverage_sentence(b: Build) -> str:
    """Observed fraction of the flight's residuals outside W next to the one predicted for W
    (replay.json's ``coverage``, else the build's disturbance.json)."""
    s = b.replay.sections["disturbance"]
    n, out = s.total, s.total - s.inside
    cov = b.replay.coverage or {}
    pred, by = cov.get("predicted_outside"), cov.get("predicted_by") or "leave one out"
    dist = b.disturbance
    stated = dist.get("coverage") if dist is not None else None
    if pred is None and isinstance(stated, dict):  # a replay.json without it: the build's disturbance.json
        pred = stated.get("predicted_outside")
        block = stated.get("block")
        by = f"leave one {block.get('by')} out" if isinstance(block, dict) else "leave one out"
    observed = f"{out} of {n} ({_pct(out / n)})" if n else "—"
    predicted = (f"{_pct(pred)} ({by} estimate of {b.wording.hull})" if pred is not None
                 else "not stated (no coverage in disturbance.json)")
    return f"Residuals of this flight outside W: observed {observed}; predicted {predicted}."


def figure_blocks(b: Build) -> list[Block]:
    out: list[Block] = [Heading(2, "Figures (paper Figs. 1–4)")]
    if b.replay is None and not any(stem in b.images for stem in FIGURE_CAPTIONS):
        out.append(Para(f"No figures: Figs. 1–4 show a validation flight ({b.wording.figures})."))
        return out
    for stem, caption in FIGURE_CAPTIONS.items():
        if stem in b.images:
            out.append(Image(b.images[stem], caption))
        else:
            why = b.missing.get(f"figures/{stem}.png", "not drawn")
            out.append(Para(f"{caption.split('. ')[0]}: figures/{stem}.png {why} (draw it with {b.wording.figures})."))
    for stem, p in b.images.items():
        if stem not in FIGURE_CAPTIONS and stem not in ("heatmap", "terminal_sets"):
            out.append(Image(p, f"{stem}"))
    return out


def verdict_line(b: Build) -> str:
    """The report's first line: design only, or the verdict with the guarantee and the coverage test."""
    v = b.verdict
    if v is None:
        return ("Design only: no validation flight (replay.json is not in the build directory); the model, W, "
                "the tube and the tightened sets below are not checked against a flight.")
    c = v.coverage
    return (f"Validation: {'PASS' if v.ok else 'FAIL'} — guarantee (X, U, tube: any sample outside fails) "
            + ("held: " if v.guarantee_ok else "FAILED: ")
            + ", ".join(f"{k.replace('_', ' ')} {v.sections[k].inside}/{v.sections[k].total}" for k in GUARANTEE)
            + f"; W's coverage {'consistent' if c.consistent else 'FAILED'}: {c.outside} of {c.n} residuals outside W "
            f"({c.runs} run(s)), allowed fraction {c.allowed:.3g} ({c.basis}), one-sided binomial p = {c.p_value:.3g} "
            f"{'≥' if c.consistent else '<'} {c.significance:g}.")


def comparison_sentence(b: Build) -> str:
    """What the build is compared with: the paper (its configuration) or the user's own logs."""
    same, notes = paper_configuration(b)
    if same:
        return ("Compared with the paper (AR.Drone 2.0, values of §4–5): this build has the paper's τ, K, Q, R and "
                "constraints, U a fraction of the tilt limit" + (f" ({'; '.join(notes)})" if notes else "") + ".")
    return ("Compared with your own logs, not with the paper: the paper's columns are left out because this build is "
            "not the paper's configuration (" + "; ".join(notes) + "), so its AR.Drone numbers would not mean "
            "anything here. What the design rests on is below.")


def basis_blocks(b: Build) -> list[Block]:
    """The first screen's table: what each check rests on, from this build's own artifacts."""
    rows: list[list[str]] = []
    if b.replay is None:
        rows.append(["validation flight", "none", "nothing is checked against a flight yet"])
    else:
        fl = b.flight or {}
        if fl.get("simulated"):
            rows.append(["validation flight", f"SIMULATED ({fl.get('simulator', 'tbmpc')})",
                         "the verdict holds for the simulated plant, not for a vehicle"])
        elif fl:
            cmd = fl.get("command") if isinstance(fl.get("command"), Mapping) else {}
            rows.append(["validation flight", f"recorded log ({fl.get('format', '?')}, {cmd.get('type', '?')})",
                         "the verdict is about this flight of the vehicle"])
        else:
            rows.append(["validation flight", "not recorded (replay.json from before the flight record)",
                         "simulated or flown: unknown"])
    model = b.model
    if model is not None:
        held = held_out_rows(model)
        rows.append(["identification", f"{model.n_samples} samples; " + "; ".join(f"{n}: {v}" for n, v in held),
                     "errors on data the fit did not see" if held else "no held-out error recorded"])
    dist = b.disturbance
    cov = dist.get("coverage") if dist is not None else None
    if isinstance(cov, dict):
        rows.append(["W's coverage", f"stated {fnum(cov.get('target'))}; predicted outside {_pct(cov.get('predicted_outside'))}",
                     "the fraction of residuals W holds, estimated leaving logs or segments out"])
    if b.sweep is not None:
        cells = b.sweep.get("cells") if isinstance(b.sweep.get("cells"), list) else []
        feas = sum(1 for c in cells if isinstance(c, dict) and c.get("feasible") is True)
        rows.append(["α/β sweep", f"{feas} of {len(cells)} cells feasible", "condition (8) over the grid"])
    worst = min((r for r in b.sets.condition8 if "slack" in r), key=lambda r: r["slack"], default=None)
    rows.append(["condition (8)", ("holds" if b.sets.feasible else "FAILS")
                 + (f"; tightest row {worst.get('name', '?')} (slack {fnum(worst['slack'])})" if worst else ""),
                 "X̄ = X ⊖ Z and Ū = U ⊖ K Z are not empty"])
    return [Heading(2, "What the checks rest on"), Table(["", "this build", "meaning"], rows)]


def compose(b: Build) -> list[Block]:
    """The report as blocks: the first screen (verdict, what the validation flight was, what the build is
    compared with, what the checks rest on), then the sections in the paper's order."""
    blocks: list[Block] = [Heading(1, f"TBMPC build report: {b.title}"), Para(verdict_line(b))]
    flown = flight_sentence(b.flight) if b.replay is not None else None
    if flown:
        blocks.append(Para(f"Validation flight: {flown}."))
    blocks.append(Para(comparison_sentence(b)))
    blocks += basis_blocks(b)
    for part in (model_blocks, sweep_blocks, disturbance_blocks, tube_blocks, tightening_blocks, controller_blocks,
                 laws_blocks, replay_blocks, figure_blocks):
        blocks += part(b)
    notes = [f"{name}: {why}" for name, why in b.missing.items()] + b.stale
    blocks.append(Heading(2, "Artifacts not used or stale"))
    blocks.append(Table(["file", "status"], [n.split(": ", 1) if ": " in n else [n, ""] for n in notes])
                  if notes else Para("None: every artifact was found and is consistent with its inputs."))
    return blocks


def terminal_sets_figure(d: TubeDesign):
    """The terminal sets of both laws (:func:`tbmpc_cli.replay.figures.fig_terminal_sets`); a
    :class:`tbmpc_cli.replay.figures.FigureError` when they cannot be drawn."""
    from tbmpc_cli.replay.figures import fig_terminal_sets

    ts = d.tracking
    return fig_terminal_sets(d.Xbar, d.Xf0, ts.omega, (ts.theta_lo, ts.theta_hi))
