"""``tbmpc report``: the numbers a reader of the paper looks for, beside the paper's, with the
figures — as Markdown and as a self-contained HTML page (images embedded as data URIs).

It reads a build directory with fixed file names (docs/design.md §1–2):

========================  ==========================================  =========
file                      content                                     needed
========================  ==========================================  =========
``sets.json``             A, B, K, W, mRPI (s, α, ε), Z, X̄, Ū, MOAS   required
``replay.json``           the four containment sections of §2         optional*
``model.json``            A, B, α, β, samples, residual RMS           optional
``sweep.json``            (α, β) grid cells and the chosen cell       optional
``heatmap.png``           the sweep's heat-map                        optional
``disturbance.json``      W and the residuals it was made from        optional
``controller.json``       N, Q, R, τ of the online law                optional
``figures/*.png``         Figs. 1–4 of the replay (or ``*.svg``)      optional
========================  ==========================================  =========

A missing or unreadable optional file is stated in the report; a missing or
corrupt required one is an error (exit 2) naming the file. (*) Without
``replay.json`` the report is of the design only (a build from real logs before
any validation flight), and says so at the top; a ``replay.json`` that is there
but corrupt is still an error, since it would misstate the validation. The provenance
recorded in each artifact (``inputs``: path and sha256) is compared with the
files of the build directory, and a stale artifact (made from another version
of a file that is now in the directory) is stated too.

The paper's values (AR.Drone 2.0 paper, §4–5; docs/design.md §3) are shown where
the paper gives them. The support values of Z implied by the paper's X̄ and
Ū (h_Z = bound of X − bound of X̄) and the MOAS of the paper's X̄, Ū (Gilbert &
Tan 1991; determination index 28, 68 rows, computed independently, docs/design.md
§4) are shown as derived references and labelled so.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from tbmpc_cli.core import paper
from tbmpc_cli.core.artifacts import (
    Artifact,
    atomic_paths,
    describe_os_error,
    guard_outputs,
    load_json_artifact,
    out_dir,
    out_file,
    sha256_file,
)
from tbmpc_cli.core.errors import TbmpcError
from tbmpc_cli.replay.data import SECTIONS, SERIES_KEYS, AxisTrace, Section
from tbmpc_cli.stages.export import SCHEMA as CONTROLLER_SCHEMA
from tbmpc_cli.stages.sets import SCHEMA as SETS_SCHEMA, load_sets
from tbmpc_cli.core.design import TubeDesign

REPLAY_SCHEMA = "tbmpc.replay/1"
MAX_IMAGE_BYTES = 32 << 20
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: events listed per section (all are counted)
MAX_EVENTS_LISTED = 12

#: the paper's values (tbmpc_cli.core.paper), under the names of the report's rows
PAPER = {"A": paper.A, "B": paper.B, "alpha": paper.ALPHA, "beta": paper.BETA, "tau": paper.TAU, "K": paper.K,
         "Q": paper.Q, "R": paper.R, "N": paper.N, "Xbar_lo": paper.XBAR_LO, "Xbar_hi": paper.XBAR_HI,
         "Ubar": paper.UBAR}
#: derived from the paper's X and X̄ and computed for its X̄, Ū (tbmpc_cli.core.paper)
DERIVED = {"hZ": paper.HZ_IMPLIED, "hKZ": paper.HKZ_IMPLIED, "moas_index": paper.MOAS_INDEX,
           "moas_rows": paper.MOAS_ROWS}
STATES = ("position [m]", "velocity [m/s]", "angle [rad]")
SECTION_TITLES = {
    "disturbance": "disturbance W_k^m ∈ W",
    "tube": "tube X_k − X̄_k ∈ Z",
    "state_constraints": "state X_k ∈ X",
    "input_constraints": "input U_k ∈ U",
}
FIGURE_CAPTIONS = {
    "fig1_disturbance": "Fig. 1. Disturbance set W used for the design and the disturbance realisations of the validation flight (x and y).",
    "fig2_tube": "Fig. 2. Invariant set Z and the error trajectory X − X̄ of the validation flight (x and y).",
    "fig3_trajectory": "Fig. 3. Horizontal (x, y) trajectory of the validation flight, the waypoints and the flight zone.",
    "fig4_x": "Fig. 4. Position, speed, angle and input over time, axis x: real and nominal, with the real and tightened constraints.",
    "fig4_y": "Fig. 4 (y). The same for axis y.",
}


class ReportError(TbmpcError):
    """The report cannot be made (a required artifact is missing or corrupt, the output is unwritable)."""


# --------------------------------------------------------------------------- document model


@dataclass
class Heading:
    level: int
    text: str


@dataclass
class Para:
    text: str


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]


@dataclass
class Image:
    path: Path
    caption: str


Block = Heading | Para | Table | Image


# --------------------------------------------------------------------------- formatting


def fnum(v: Any, digits: int = 4) -> str:
    """A number (or None) for a table cell."""
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}g}"


def fmat(M: Any, digits: int = 4) -> str:
    """A matrix as ``[a b; c d]`` (rows separated by ``;``)."""
    A = np.atleast_2d(np.asarray(M, dtype=float))
    return "[" + "; ".join(" ".join(fnum(v, digits) for v in row) for row in A) + "]"


def fbox(lo: Sequence[float], hi: Sequence[float], digits: int = 4) -> str:
    names = ("x", "v", "φ")
    return ", ".join(f"{fnum(a, digits)} ≤ {n} ≤ {fnum(b, digits)}" for n, a, b in zip(names, lo, hi))


# --------------------------------------------------------------------------- reading the build


@dataclass
class ReplaySummary:
    """``replay.json`` as the report needs it."""

    sections: dict[str, Section]
    tolerance: float | None
    log: str
    axes: list[str]
    inputs: list[dict[str, str]]
    #: where X̄ came from ("logged" / "rebuilt" ...) and the logged-vs-rebuilt difference, when recorded
    nominal_source: str = ""
    rebuild_max_diff: float | None = None
    #: observed vs predicted fraction of residuals outside W (replay.json ``coverage``), when recorded
    coverage: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        return all(s.ok for s in self.sections.values())


def _section(art: Artifact, key: str) -> Section:
    raw = art.mapping(key)

    def fail(msg: str) -> ReportError:
        return ReportError(f"{art.path}: key '{key}': {msg}; regenerate it with tbmpc replay")

    vals: dict[str, Any] = {}
    for name in ("total", "inside"):
        v = raw.get(name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise fail(f"'{name}' must be a non-negative integer")
        vals[name] = v
    if vals["inside"] > vals["total"]:
        raise fail("'inside' exceeds 'total'")
    mx = raw.get("max_excess")
    if isinstance(mx, bool) or not isinstance(mx, (int, float)) or not np.isfinite(mx):
        raise fail("'max_excess' must be a finite number")
    events = raw.get("events")
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise fail("'events' must be a list of {axis, k, t, excess}")
    for e in events:
        if not isinstance(e.get("axis"), str) or not all(
            isinstance(e.get(n), (int, float)) and not isinstance(e.get(n), bool) for n in ("k", "t", "excess")
        ):
            raise fail("every event needs 'axis' (text) and numbers 'k', 't', 'excess'")
    return Section(total=vals["total"], inside=vals["inside"], max_excess=float(mx), events=events)


def load_replay_summary(path: str | Path) -> ReplaySummary:
    """Read ``replay.json`` (schema ``tbmpc.replay/1``, docs/design.md §2) strictly; errors name the file and key."""
    art = load_json_artifact(path, REPLAY_SCHEMA)
    sections = {k: _section(art, k) for k in SECTIONS}
    tol = art.get("tolerance")
    tolerance = float(tol) if isinstance(tol, (int, float)) and not isinstance(tol, bool) else None
    axes = art.get("axes")
    log = art.get("log")
    inputs = art.get("inputs")
    nom = art.get("nominal") if isinstance(art.get("nominal"), dict) else {}
    diff = nom.get("rebuild_max_diff")
    cov = art.get("coverage")
    return ReplaySummary(
        coverage=cov if isinstance(cov, dict) else None,
        nominal_source=str(nom.get("source", "")),
        rebuild_max_diff=float(diff) if isinstance(diff, (int, float)) and not isinstance(diff, bool) else None,
        sections=sections,
        tolerance=tolerance,
        log=str(log) if log is not None else "",
        axes=[str(a) for a in axes] if isinstance(axes, list) else [],
        inputs=[i for i in inputs if isinstance(i, dict)] if isinstance(inputs, list) else [],
    )


def traces_from_replay(path: str | Path) -> dict[str, AxisTrace]:
    """The per-axis :class:`AxisTrace` stored under ``series`` in ``replay.json`` (written by
    ``tbmpc replay``), shape-checked; X̄, Ū and the reference are NaN again where not controlled
    (JSON has no NaN: the file holds 0 there)."""
    art = load_json_artifact(path, REPLAY_SCHEMA)
    raw = art.get("series")
    if not isinstance(raw, dict) or not raw:
        raise ReportError(f"{art.path}: key 'series': missing or empty; rerun tbmpc replay (it stores the flight's arrays)")
    traces: dict[str, AxisTrace] = {}
    for axis, ser in raw.items():
        key = f"series.{axis}"
        if not isinstance(ser, dict):
            raise art.error(key, "expected a mapping of arrays")
        missing = [k for k in SERIES_KEYS if k not in ser]
        if missing:
            raise art.error(key, f"missing array '{missing[0]}'")
        t = art.array(f"{key}.t", (None,), value=ser["t"])
        n = len(t)
        arr = lambda k, shape: art.array(f"{key}.{k}", shape, value=ser[k])  # noqa: E731
        w = ser["W_meas"]
        W_meas = np.zeros((0, 3)) if isinstance(w, list) and not w else arr("W_meas", (None, 3))
        W_kf = np.zeros(0) if isinstance(ser["W_k"], list) and not ser["W_k"] else arr("W_k", (len(W_meas),))
        if W_kf.shape != (len(W_meas),) or np.any(W_kf != np.round(W_kf)):
            raise art.error(f"{key}.W_k", f"expected {len(W_meas)} integer grid indices (one per row of W_meas)")
        W_k = W_kf.astype(int)
        masks = {}
        for k in ("controlled", "checked"):
            m = ser[k]
            if not isinstance(m, list) or len(m) != n or not all(isinstance(v, bool) for v in m):
                raise art.error(f"{key}.{k}", f"expected {n} booleans")
            masks[k] = np.array(m, dtype=bool)
        if np.any(W_k < 0) or np.any(W_k >= max(n - 1, 0)):
            raise art.error(f"{key}.W_k", f"grid indices must lie in [0, {n - 2}]")
        ctl = masks["controlled"]
        traces[str(axis)] = AxisTrace(
            t=t, X=arr("X", (n, 3)), U=arr("U", (n,)),
            Xbar=np.where(ctl[:, None], arr("Xbar", (n, 3)), np.nan), Ubar=np.where(ctl, arr("Ubar", (n,)), np.nan),
            reference=np.where(ctl, arr("reference", (n,)), np.nan), controlled=ctl, checked=masks["checked"],
            W_meas=W_meas, W_k=W_k,
        )
    return traces


def redraw_figures(build_dir: str | Path, folder: str | Path) -> dict[str, Path]:
    """Figs. 1–4 drawn again from ``replay.json``'s series and ``controller.json`` of ``build_dir``."""
    from tbmpc_cli.stages.export import load_controller
    from tbmpc_cli.replay.figures import draw_figures

    root = Path(build_dir)
    traces = _required(root / "replay.json", traces_from_replay, "tbmpc replay")
    art = _required(root / "controller.json", load_controller, "tbmpc export")
    return draw_figures(traces, art, folder)


@dataclass
class Build:
    """What was found in the build directory. ``optional[name]`` is the loaded artifact (``Artifact``)
    or None; ``missing[name]`` says why an optional file is not used."""

    folder: Path
    sets: TubeDesign
    sets_doc: Artifact
    #: None: no replay.json, a design-only report
    replay: ReplaySummary | None
    optional: dict[str, Artifact | None] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    images: dict[str, Path] = field(default_factory=dict)
    stale: list[str] = field(default_factory=list)


OPTIONAL_JSON = {
    "model.json": "tbmpc.model/1",
    "sweep.json": "tbmpc.sweep/1",
    "disturbance.json": "tbmpc.disturbance/1",
    "controller.json": CONTROLLER_SCHEMA,
}


def _check_optional(name: str, path: Path) -> None:
    """Shapes and finiteness of an optional artifact, by the loader of the stage that reads it
    (a hand-written file without a checksum, or a re-signed one, is refused as that stage would)."""
    if name == "model.json":
        from tbmpc_cli.stages.identify import load_model

        load_model(path)
    elif name == "disturbance.json":
        from tbmpc_cli.stages.hull import load_disturbance

        load_disturbance(path)
    elif name == "controller.json":
        from tbmpc_cli.stages.export import load_controller

        load_controller(path)


def _required(path: Path, load: Callable[[Path], Any], what: str) -> Any:
    if not path.is_file():
        raise ReportError(f"{path}: required file not found; run {what} first (or point tbmpc report at the build directory)")
    try:
        return load(path)
    except ReportError:
        raise
    except TbmpcError as err:
        raise ReportError(f"{err} (required by tbmpc report)") from err
    except (KeyError, TypeError, ValueError, IndexError) as err:  # malformed content the loader did not name
        raise ReportError(f"{path}: malformed content ({type(err).__name__}: {err}); regenerate it with {what}") from err


def _image(path: Path) -> str | None:
    """None when ``path`` is a usable PNG (or SVG, by suffix), else why not."""
    try:
        size = path.stat().st_size
        if size > MAX_IMAGE_BYTES:
            return f"larger than {MAX_IMAGE_BYTES >> 20} MiB"
        with open(path, "rb") as fh:
            head = fh.read(512)
    except OSError as err:
        return f"unreadable ({err.strerror})"
    if path.suffix == ".svg":
        return None if b"<svg" in head else "not an SVG file"
    return None if head.startswith(PNG_MAGIC) else "not a PNG file"


def _mime(path: Path) -> str:
    return "image/svg+xml" if path.suffix == ".svg" else "image/png"


def _stale(folder: Path, name: str, inputs: Any) -> list[str]:
    """Of the ``inputs`` recorded in artifact ``name``, those that are files of this build directory
    with another sha256 now."""
    notes = []
    for rec in inputs if isinstance(inputs, list) else []:
        if not isinstance(rec, dict) or not isinstance(rec.get("path"), str):
            continue
        local = folder / Path(rec["path"]).name
        if Path(rec["path"]).name in OPTIONAL_JSON or local.name in ("sets.json", "replay.json"):
            if local.is_file() and sha256_file(local) != rec.get("sha256"):
                notes.append(f"{name}: was made from another version of {local.name} (sha256 differs): rebuild {name}")
    return notes


def read_build(folder: str | Path, figures: str | Path | None = None) -> Build:
    """Load everything the report shows from ``folder`` (see the module docstring); the figures
    from ``figures`` (default ``folder/figures``)."""
    root = Path(folder)
    if not root.is_dir():
        raise ReportError(f"{root}: not a directory; give the build directory (with sets.json and replay.json)")
    sets = _required(root / "sets.json", load_sets, "tbmpc sets")
    sets_doc = load_json_artifact(root / "sets.json", SETS_SCHEMA)
    replay_path = root / "replay.json"
    replay = (_required(replay_path, load_replay_summary, "tbmpc replay")
              if replay_path.exists() or replay_path.is_symlink() else None)
    b = Build(folder=root, sets=sets, sets_doc=sets_doc, replay=replay)
    if replay is None:
        b.missing["replay.json"] = "not in the build directory: design only, no validation flight (run tbmpc replay)"
    for name, schema in OPTIONAL_JSON.items():
        p = root / name
        if not p.is_file():
            b.optional[name] = None
            b.missing[name] = "unreadable: a directory, not a file" if p.is_dir() else "not in the build directory"
            continue
        try:
            b.optional[name] = load_json_artifact(p, schema)
            _check_optional(name, p)
        except TbmpcError as err:
            b.optional[name] = None
            b.missing[name] = f"unreadable: {err}"
    candidates = {"heatmap": root / "heatmap.png"}
    fig_dir = Path(figures) if figures is not None else root / "figures"
    for stem in FIGURE_CAPTIONS:  # PNG, or SVG when tbmpc replay --svg drew them
        png, svg = fig_dir / f"{stem}.png", fig_dir / f"{stem}.svg"
        candidates[stem] = svg if svg.is_file() and not png.is_file() else png
    if fig_dir.is_dir():
        for p in sorted([*fig_dir.glob("*.png"), *fig_dir.glob("*.svg")]):
            candidates.setdefault(p.stem, p)
    for stem, p in candidates.items():
        name = p.name if stem == "heatmap" else f"figures/{p.name}"
        if not p.is_file():
            b.missing[name] = "not in the build directory" if stem == "heatmap" or figures is None else f"not in {fig_dir}"
            continue
        why = _image(p)
        if why:
            b.missing[name] = why
        else:
            b.images[stem] = p
    b.stale = _stale(root, "sets.json", sets_doc.get("inputs"))
    if replay is not None:  # its recorded inputs, not the file parsed a second time
        b.stale += _stale(root, "replay.json", replay.inputs)
    for name, doc in b.optional.items():
        b.stale += _stale(root, name, doc.get("inputs") if doc is not None else None)
    return b


# --------------------------------------------------------------------------- composing


def _getarr(doc: Artifact | None, key: str, shape: Sequence[int | None]) -> np.ndarray | None:
    if doc is None or key not in doc:
        return None
    try:
        return doc.array(key, shape)
    except TbmpcError:
        return None


def _getnum(doc: Artifact | None, key: str) -> float | None:
    if doc is None:
        return None
    v = doc.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) else None


def model_blocks(b: Build) -> list[Block]:
    model = b.optional.get("model.json")
    A = _getarr(model, "A", (3, 3))
    B = _getarr(model, "B", (None, None))
    src = "model.json"
    if A is None:
        A, B, src = b.sets.A, b.sets.B, "sets.json"
    B = np.asarray(B, dtype=float).reshape(3, 1) if B is not None and np.size(B) == 3 else b.sets.B
    rows = [
        ["A", fmat(A), fmat(PAPER["A"]), fnum(np.abs(A - PAPER["A"]).max())],
        ["B", fmat(B.T) + "ᵀ", fmat(PAPER["B"].T) + "ᵀ", fnum(np.abs(B - PAPER["B"]).max())],
    ]
    alpha, beta = _getnum(model, "alpha"), _getnum(model, "beta")
    rows.append(["α (bound on a_v)", fnum(alpha), fnum(PAPER["alpha"]), fnum(None if alpha is None else abs(alpha - PAPER["alpha"]))])
    rows.append(["β (bound on a_φ)", fnum(beta), fnum(PAPER["beta"]), fnum(None if beta is None else abs(beta - PAPER["beta"]))])
    rows.append(["τ [s]", fnum(b.sets.tau), fnum(PAPER["tau"]), fnum(abs(b.sets.tau - PAPER["tau"]))])
    if model is not None:
        rows.append(["samples used", fnum(model.get("n_samples")), "—", ""])
        rms = _getarr(model, "residual_rms", (3,))
        if rms is not None:
            rows.append(["residual RMS (x, v, φ)", fmat(rms[None, :]), "—", ""])
    eig = np.linalg.eigvals(b.sets.AK)
    rows.append(["spectral radius of A_K", fnum(float(np.max(np.abs(eig))), 5), "0.956 (A_K of the paper's A, B, K)", ""])
    out: list[Block] = [Heading(2, "Identified model (paper §4, problem (12))"),
                        Table(["quantity", "this build", "paper", "|difference|"], rows)]
    note = f"A and B are read from {src}."
    if src != "model.json":
        note += f" model.json: {b.missing.get('model.json', 'not used')}."
    out.append(Para(note))
    return out


def sweep_blocks(b: Build) -> list[Block]:
    sweep = b.optional.get("sweep.json")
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
            ["chosen (α, β)", "none" if best is None else f"({fnum(best.get('alpha'))}, {fnum(best.get('beta'))})", "(0.97, 0.97)"],
            ["width of Z on position h_Z(e₁) + h_Z(−e₁) [m]", fnum(width), "1.0 (implied by the paper's X̄)"],
        ]
        out.append(Table(["quantity", "this build", "paper"], rows))
        out.append(Para("Criterion: the smallest projection of the mRPI outer approximation on position "
                        "among the cells where condition (8) holds (the paper compares the 100th outer approximations)."))
    if "heatmap" in b.images:
        out.append(Image(b.images["heatmap"], "The sweep's heat-map: width of Z on position over the (α, β) grid."))
    else:
        out.append(Para(f"No heat-map: heatmap.png {b.missing.get('heatmap.png', 'not in the build directory')}."))
    return out


def disturbance_blocks(b: Build) -> list[Block]:
    W = b.sets.W
    dist = b.optional.get("disturbance.json")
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
    out: list[Block] = [Heading(2, "Disturbance set W = conv{W_k} (paper §4)"), Table(["quantity", "this build", "paper"], rows)]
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
        Table(["quantity", "this build", "paper"], rows),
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
        ["X", fbox(X_lo, X_hi), fbox([-0.6, -1.0, -0.3], [1.8, 1.0, 0.3])],
        ["X̄ = X ⊖ Z", fbox(x_lo, x_hi, 3), fbox(PAPER["Xbar_lo"], PAPER["Xbar_hi"], 3)],
        ["U", f"|u| ≤ {fnum(float(d.U.h[0]))}", "|u| ≤ 0.56"],
        ["Ū = U ⊖ K Z", f"{fnum(u_lo, 3)} ≤ u ≤ {fnum(u_hi, 3)}", f"|u| ≤ {PAPER['Ubar']}"],
        ["max |X̄ bound − paper|", fnum(max(np.abs(x_lo - PAPER["Xbar_lo"]).max(), np.abs(x_hi - PAPER["Xbar_hi"]).max())), ""],
        ["max |Ū bound − paper|", fnum(max(abs(u_hi - PAPER["Ubar"]), abs(-u_lo - PAPER["Ubar"]))), ""],
    ]
    cond = [r for r in d.condition8 if "slack" in r]
    feasible = bool(b.sets_doc.get("feasible", True))
    worst = min(cond, key=lambda r: r["slack"]) if cond else None
    rows.append(["condition (8): Z ⊆ X, K Z ⊆ U", "holds" if feasible else "FAILS", "holds"])
    if worst is not None:
        rows.append(["tightest row (slack)", f"{worst.get('name', '?')} ({fnum(worst['slack'])})", ""])
    rows.append(["MOAS X̄f(0): irredundant rows", fnum(len(d.Xf0.h)), f"{DERIVED['moas_rows']} (computed for the paper's X̄, Ū)"])
    rows.append(["MOAS determination index", fnum(d.moas_index), f"{DERIVED['moas_index']} (computed for the paper's X̄, Ū)"])
    return [Heading(2, "Tightened constraints and terminal set (paper §5.1)"), Table(["set", "this build", "paper"], rows)]


def controller_blocks(b: Build) -> list[Block]:
    d = b.sets
    ctl = b.optional.get("controller.json")
    N = ctl.get("N") if ctl is not None else d.N
    rows = [
        ["K", fmat(d.K), fmat(PAPER["K"])],
        ["Q", "diag" + fmat(np.diag(d.Q)[None, :]), "diag" + fmat(np.diag(PAPER["Q"])[None, :])],
        ["R", fnum(float(d.R[0, 0])), fnum(PAPER["R"])],
        ["N", fnum(N), fnum(PAPER["N"])],
        ["P (Lyapunov A_Kᵀ P A_K − P + Q + Kᵀ R K = 0)", fmat(d.P, 5), "— (not printed)"],
    ]
    out: list[Block] = [Heading(2, "Online law (paper §5.1, QP (10))"), Table(["quantity", "this build", "paper"], rows)]
    if ctl is None:
        out.append(Para(f"controller.json {b.missing.get('controller.json', '')}; N is read from sets.json."))
    return out


def laws_blocks(b: Build) -> list[Block]:
    """The tracking law beside the paper law: admissible waypoints, terminal sets, jumps accepted."""
    d = b.sets
    ts = d.tracking
    doc = b.optional.get("controller.json")
    law = doc.get("law") if doc is not None else None
    rows = [
        ["admissible waypoints [m]", f"[{fnum(ts.theta_lo)}, {fnum(ts.theta_hi)}]: steady states in λ_t (X̄ × Ū), "
         f"λ_t = {fnum(ts.lambda_t)}; accepted without a solve",
         f"[{fnum(-d.Xbar.h[3])}, {fnum(d.Xbar.h[0])}] (X̄) and only if QP (10) is feasible from the nominal state"],
        ["terminal set", f"Ω_t over (x̄, θ): {len(ts.omega.h)} rows, determination index {ts.index}",
         f"λ X̄f(0) ⊕ {{X_r}}: {len(d.Xf0.h)} rows, determination index {d.moas_index}"],
    ]
    path = b.folder / "controller.json"
    if doc is not None:
        from tbmpc_cli.stages.export import load_controller
        from tbmpc_cli.controller.compare import law_acceptance

        try:
            art = load_controller(path)
        except TbmpcError as err:
            rows.append(["jumps accepted from rest", f"not computed ({err})", ""])
        else:
            acc = {name: law_acceptance(art, name) for name in ("tracking", "paper")}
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
                Para("No validation flight: replay.json is not in the build directory. Fly the controller (or "
                     "tbmpc simulate --scenario validation), then tbmpc replay LOG --controller controller.json "
                     "--out replay.json, and run tbmpc report again.")]
    rows = []
    for key in SECTIONS:
        s = r.sections[key]
        pct = 100.0 * s.inside / s.total if s.total else float("nan")
        rows.append([SECTION_TITLES[key], f"{s.inside}/{s.total}", f"{pct:.2f} %" if s.total else "—",
                     fnum(s.max_excess), fnum(len(s.events)), "all inside" if key != "input_constraints" else "satisfied"])
    verdict = "PASS: every check holds." if r.ok else "FAIL: at least one check is violated (tbmpc replay exits 1)."
    tol = f"; membership tolerance {fnum(r.tolerance)}" if r.tolerance is not None else ""
    if r.nominal_source:
        tol += f"; nominal trajectory: {r.nominal_source}"
    if r.rebuild_max_diff is not None:
        tol += f" (rebuilt vs logged: max difference {r.rebuild_max_diff:.2e})"
    out: list[Block] = [
        Heading(2, "Validation flight: containment (paper §5.2)"),
        Para(f"Log: {r.log or '(not recorded)'}; axes: {', '.join(r.axes) or '(not recorded)'}{tol}. {verdict}"),
        Table(["check", "inside/total", "share", "max excess", "events", "paper"], rows),
        Para(_coverage_sentence(b)),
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


def _coverage_sentence(b: Build) -> str:
    """Observed fraction of the flight's residuals outside W next to the one predicted by tbmpc hull."""
    s = b.replay.sections["disturbance"]
    n, out = s.total, s.total - s.inside
    cov = b.replay.coverage or {}
    pred, by = cov.get("predicted_outside"), cov.get("predicted_by") or "leave one out"
    dist = b.optional.get("disturbance.json")
    stated = dist.get("coverage") if dist is not None else None
    if pred is None and isinstance(stated, dict):  # a replay.json without it: the build's disturbance.json
        pred = stated.get("predicted_outside")
        block = stated.get("block")
        by = f"leave one {block.get('by')} out" if isinstance(block, dict) else "leave one out"
    observed = f"{out} of {n} ({_pct(out / n)})" if n else "—"
    predicted = f"{_pct(pred)} ({by} estimate of tbmpc hull)" if pred is not None else "not stated (no coverage in disturbance.json)"
    return f"Residuals of this flight outside W: observed {observed}; predicted {predicted}."


def figure_blocks(b: Build) -> list[Block]:
    out: list[Block] = [Heading(2, "Figures (paper Figs. 1–4)")]
    if b.replay is None and not any(stem in b.images for stem in FIGURE_CAPTIONS):
        out.append(Para("No figures: Figs. 1–4 show a validation flight (tbmpc replay --figures)."))
        return out
    for stem, caption in FIGURE_CAPTIONS.items():
        if stem in b.images:
            out.append(Image(b.images[stem], caption))
        else:
            why = b.missing.get(f"figures/{stem}.png", "not drawn")
            out.append(Para(f"{caption.split('. ')[0]}: figures/{stem}.png {why} (draw it with tbmpc replay --figures)."))
    for stem, p in b.images.items():
        if stem not in FIGURE_CAPTIONS and stem not in ("heatmap", "terminal_sets"):
            out.append(Image(p, f"{stem}"))
    return out


def compose(b: Build) -> list[Block]:
    """The report as blocks, in the paper's order."""
    if b.replay is None:
        verdict = ("Design only: no validation flight (replay.json is not in the build directory); the model, W, "
                   "the tube and the tightened sets below are not checked against a flight.")
    else:
        verdict = (f"Validation: {'PASS' if b.replay.ok else 'FAIL'} — "
                   + "; ".join(f"{k.replace('_', ' ')} {s.inside}/{s.total}" for k, s in b.replay.sections.items())
                   + ".")
    blocks: list[Block] = [
        Heading(1, f"TBMPC build report: {b.folder.resolve().name}"),
        Para(verdict + " Paper: AR.Drone 2.0 horizontal dynamics, tube-based MPC (values from §4–5)."),
    ]
    for part in (model_blocks, sweep_blocks, disturbance_blocks, tube_blocks, tightening_blocks, controller_blocks,
                 laws_blocks, replay_blocks, figure_blocks):
        blocks += part(b)
    notes = [f"{name}: {why}" for name, why in b.missing.items()] + b.stale
    blocks.append(Heading(2, "Artifacts not used or stale"))
    blocks.append(Table(["file", "status"], [n.split(": ", 1) if ": " in n else [n, ""] for n in notes])
                  if notes else Para("None: every artifact was found and is consistent with its inputs."))
    return blocks


# --------------------------------------------------------------------------- rendering


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: Sequence[Block], base: Path) -> str:
    """Markdown; images are linked relative to ``base`` (the folder of report.md)."""
    lines: list[str] = []
    for blk in blocks:
        if isinstance(blk, Heading):
            lines += ["#" * blk.level + " " + blk.text, ""]
        elif isinstance(blk, Para):
            lines += [blk.text, ""]
        elif isinstance(blk, Table):
            lines.append("| " + " | ".join(_md_cell(h) for h in blk.header) + " |")
            lines.append("|" + "|".join("---" for _ in blk.header) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in blk.rows]
            lines.append("")
        elif isinstance(blk, Image):
            rel = Path(os.path.relpath(blk.path.resolve(), base.resolve())).as_posix()
            lines += [f"![{blk.caption}]({rel})", "", f"*{blk.caption}*", ""]
    return "\n".join(lines)


_CSS = (
    "body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0 1em}td,th{border:1px solid #bbb;padding:0.25em 0.6em;text-align:left}"
    "th{background:#eee}figure{margin:1em 0}img{max-width:100%}figcaption{font-style:italic;font-size:0.9em}"
)


def render_html(blocks: Sequence[Block]) -> str:
    """A self-contained HTML page: images embedded as base64 ``data:`` URIs (PNG or SVG)."""
    e = html.escape
    title = next((b.text for b in blocks if isinstance(b, Heading)), "TBMPC report")
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{e(title)}</title>"
             f"<style>{_CSS}</style></head><body>"]
    for blk in blocks:
        if isinstance(blk, Heading):
            parts.append(f"<h{blk.level}>{e(blk.text)}</h{blk.level}>")
        elif isinstance(blk, Para):
            parts.append(f"<p>{e(blk.text)}</p>")
        elif isinstance(blk, Table):
            head = "".join(f"<th>{e(h)}</th>" for h in blk.header)
            body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in blk.rows)
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(blk, Image):
            data = base64.b64encode(blk.path.read_bytes()).decode("ascii")
            parts.append(f"<figure><img alt=\"{e(blk.caption)}\" src=\"data:{_mime(blk.path)};base64,{data}\">"
                         f"<figcaption>{e(blk.caption)}</figcaption></figure>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


# --------------------------------------------------------------------------- the stage


@dataclass
class ReportResult:
    markdown: Path
    html: Path | None
    #: the replay's verdict; None for a design-only report (no replay.json)
    ok: bool | None
    missing: dict[str, str]
    stale: list[str]

    @property
    def design_only(self) -> bool:
        return self.ok is None

    def summary(self) -> dict[str, Any]:
        return {"markdown": str(self.markdown), "html": None if self.html is None else str(self.html),
                "replay_ok": self.ok, "design_only": self.design_only, "missing": self.missing, "stale": self.stale}


def _terminal_sets_figure(b: Build):
    """The terminal sets of both laws (:func:`tbmpc_cli.replay.figures.fig_terminal_sets`)."""
    from tbmpc_cli.replay.figures import FigureError, fig_terminal_sets

    d, ts = b.sets, b.sets.tracking
    try:
        return fig_terminal_sets(d.Xbar, d.Xf0, ts.omega, (ts.theta_lo, ts.theta_hi))
    except FigureError as err:
        raise ReportError(f"{b.folder / 'sets.json'}: cannot draw the terminal sets ({err})") from err


def report_inputs(build_dir: Path, redraw: bool) -> list[Path]:
    """What the report reads from the build directory (the figures only when they are not redrawn)."""
    found = [build_dir / n for n in ("sets.json", "replay.json", *OPTIONAL_JSON, "heatmap.png")]
    if not redraw and (build_dir / "figures").is_dir():
        found += sorted(q for q in (build_dir / "figures").iterdir() if q.suffix in (".png", ".svg"))
    return found


def write_report(build_dir: str | Path, out: str | Path | None = None, html_out: str | Path | None = None,
                 *, html_page: bool = True, redraw: bool = False) -> ReportResult:
    """``tbmpc report``: read ``build_dir``, write ``out`` (default ``build_dir/report.md``) and, unless
    ``html_page`` is False, ``html_out`` (default: ``out`` with ``.html``). Both are rendered before
    either is written, and each is written atomically. With ``redraw``, Figs. 1–4 are first drawn
    again from replay.json's series into ``figures/`` beside ``out`` and the report shows those.
    Every output goes through :func:`tbmpc_cli.core.artifacts.guard_outputs` before anything is read."""
    from tbmpc_cli.stages.replay import figure_names

    md_path = Path(out) if out is not None else Path(build_dir) / "report.md"
    html_path = (Path(html_out) if html_out is not None else md_path.with_suffix(".html")) if html_page else None
    fig_path = md_path.parent / "terminal_sets.png"
    fig_dir = md_path.parent / "figures" if redraw else None
    guard_outputs([out_file(md_path, "--out", (".md", ".markdown"), "the Markdown report"),
                   out_file(html_path, "--html", (".html", ".htm"), "the HTML report"),
                   out_file(fig_path, "--out", ".png", "the terminal-sets figure"),
                   out_dir(fig_dir, "--redraw", "the figures", files=figure_names("png"))],
                  report_inputs(Path(build_dir), redraw))  # also refuses the two pages being one file
    if fig_dir is not None:
        redraw_figures(build_dir, fig_dir)
    b = read_build(build_dir, fig_dir)
    b.images["terminal_sets"] = fig_path
    figure = _terminal_sets_figure(b)
    blocks = compose(b)
    md_text = render_markdown(blocks, md_path.parent)
    pages = [path for path in (md_path, html_path) if path is not None]
    # the figure and both pages to their temporary files first, renamed only when all are complete:
    # a failed write (a full disk) leaves none of them new beside the old ones
    with atomic_paths(fig_path, *pages) as tmps:
        try:
            figure.savefig(tmps[0], format="png")
        except OSError as err:
            raise ReportError(f"{fig_path}: cannot write the figure ({describe_os_error(err)})") from err
        texts = {md_path: md_text}
        if html_path is not None:  # the page embeds the figure from its temporary file
            texts[html_path] = render_html([dataclasses.replace(blk, path=tmps[0])
                                            if isinstance(blk, Image) and blk.path == fig_path else blk
                                            for blk in blocks])
        for path, tmp in zip(pages, tmps[1:]):
            try:
                tmp.write_text(texts[path], encoding="utf-8")
            except OSError as err:
                raise ReportError(f"{path}: cannot write the report ({describe_os_error(err)})") from err
    return ReportResult(markdown=md_path, html=html_path, ok=None if b.replay is None else b.replay.ok,
                        missing=b.missing, stale=b.stale)
