"""``tbmpc report``: read a build directory, compose the report (:mod:`tbmpc_cli.report`) and
write it as Markdown and as a self-contained HTML page (images embedded as data URIs).

The build directory has fixed file names (docs/design.md §1–2); each artifact is read once,
by the loader of the stage that writes it:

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
``dataset.json``          the command topics' types (U's unit)        optional
``figures/*.png``         Figs. 1–4 of the replay (or ``*.svg``)      optional
========================  ==========================================  =========

A missing or unreadable optional file is stated in the report; a missing or
corrupt required one is an error (exit 2) naming the file. (*) Without
``replay.json`` the report is of the design only (a build from real logs before
any validation flight), and says so at the top; a ``replay.json`` that is there
but corrupt is still an error, since it would misstate the validation. With
``--redraw``, Figs. 1–4 are drawn again from replay.json's series and
controller.json, which are then required. The provenance recorded in each
artifact (``inputs``: path and sha256) is compared with the files of the build
directory, and a stale artifact (made from another version of a file that is
now in the directory) is stated too. The report shows the paper's values beside
the build's only for the paper's configuration (:func:`tbmpc_cli.report.compose.paper_configuration`,
which needs U's unit: the command types of ``dataset.json`` and of replay.json's ``flight``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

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
from tbmpc_cli.replay.errors import ReplayError
from tbmpc_cli.report import ReportError
from tbmpc_cli.report.compose import FIGURE_CAPTIONS, Build, Wording, compose, terminal_sets_figure
from tbmpc_cli.report.document import Image, render_html, render_markdown
from tbmpc_cli.stages.export import load_controller
from tbmpc_cli.stages.hull import load_disturbance
from tbmpc_cli.stages.identify import load_model
from tbmpc_cli.stages.ingest import SCHEMA as DATASET_SCHEMA
from tbmpc_cli.stages.replay import figure_names, load_replay
from tbmpc_cli.stages.sets import load_sets
from tbmpc_cli.stages.sweep import load_sweep

MAX_IMAGE_BYTES = 32 << 20
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: the report's words for the commands that make what is missing
WORDING = Wording(
    fly="Fly the controller (or tbmpc simulate --scenario validation), then tbmpc replay LOG --controller "
        "controller.json --out replay.json, and run tbmpc report again.",
    gate=" (tbmpc replay exits 1)",
    figures="tbmpc replay --figures",
    hull="tbmpc hull",
)


#: the optional JSON artifacts, each read once by its stage's loader
OPTIONAL_JSON: dict[str, Callable[[Path], Any]] = {
    "model.json": load_model,
    "sweep.json": load_sweep,
    "disturbance.json": load_disturbance,
    "controller.json": load_controller,
}


def _inputs(loaded: Any) -> Any:
    """The provenance a loaded artifact records (``inputs``)."""
    return loaded.get("inputs") if isinstance(loaded, Artifact) else loaded.inputs


@dataclass
class ReportResult:
    markdown: Path
    html: Path | None
    #: the replay's verdict; None for a design-only report (no replay.json)
    ok: bool | None
    missing: dict[str, str]
    stale: list[str]
    #: why the replay's verdict fails (:meth:`tbmpc_cli.replay.checks.Verdict.reasons`; [] when it passes)
    reasons: list[str] = field(default_factory=list)
    #: whether the validation flight was simulated (replay.json ``flight``); None: not recorded or no replay
    simulated: bool | None = None

    @property
    def design_only(self) -> bool:
        return self.ok is None

    def summary(self) -> dict[str, Any]:
        return {"markdown": str(self.markdown), "html": None if self.html is None else str(self.html),
                "replay_ok": self.ok, "design_only": self.design_only, "reasons": self.reasons,
                "simulated": self.simulated, "missing": self.missing, "stale": self.stale}


def _required(path: Path, load: Callable[[Path], Any], what: str) -> Any:
    if not path.is_file():
        raise ReportError(f"{path}: required file not found; run {what} first (or point tbmpc report at the build directory)")
    try:
        return load(path)
    except (ReportError, ReplayError):  # already says how to regenerate the file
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


def read_build(folder: str | Path, figures: str | Path | None = None, *, redraw: bool = False) -> Build:
    """Load everything the report shows from ``folder`` (module docstring), each artifact once; the
    figures from ``figures`` (default ``folder/figures``). With ``redraw``, Figs. 1–4 are first drawn
    into ``figures`` from replay.json's series and controller.json (both then required)."""
    root = Path(folder)
    if not root.is_dir():
        raise ReportError(f"{root}: not a directory; give the build directory (with sets.json and replay.json)")
    replay_path = root / "replay.json"
    loaded: dict[str, Any] = {}
    if redraw:  # the flight's arrays and the design they are drawn with
        replay = _required(replay_path, load_replay, "tbmpc replay")
        loaded["controller.json"] = _required(root / "controller.json", load_controller, "tbmpc export")
    sets = _required(root / "sets.json", load_sets, "tbmpc sets")
    if not redraw:
        replay = (_required(replay_path, lambda p: load_replay(p, series=False), "tbmpc replay")
                  if replay_path.exists() or replay_path.is_symlink() else None)
    b = Build(title=root.resolve().name, sets=sets, replay=replay, wording=WORDING,
              flight=getattr(replay, "flight", None) if replay is not None else None)
    b.command_types = command_types(root / "dataset.json", b.flight)
    if replay is None:
        b.missing["replay.json"] = "not in the build directory: design only, no validation flight (run tbmpc replay)"
    for name, read in OPTIONAL_JSON.items():
        p = root / name
        if name in loaded:
            continue
        if not p.is_file():
            b.missing[name] = "unreadable: a directory, not a file" if p.is_dir() else "not in the build directory"
            continue
        try:
            loaded[name] = read(p)
        except TbmpcError as err:
            b.missing[name] = f"unreadable: {err}"
    b.model, b.sweep, b.controller = loaded.get("model.json"), loaded.get("sweep.json"), loaded.get("controller.json")
    b.disturbance = loaded["disturbance.json"].doc if "disturbance.json" in loaded else None
    fig_dir = Path(figures) if figures is not None else root / "figures"
    if redraw:
        from tbmpc_cli.stages.figures import draw_figures

        draw_figures(replay.traces, b.controller, fig_dir)
    _find_images(b, root, fig_dir, default=figures is None)
    b.stale = _stale(root, "sets.json", sets.inputs)
    if replay is not None:
        b.stale += _stale(root, "replay.json", replay.inputs)
    for name in OPTIONAL_JSON:
        if name in loaded:
            b.stale += _stale(root, name, _inputs(loaded[name]))
    return b


def command_types(dataset_json: Path, flight: Any) -> list[str]:
    """The message types of the command topics: of the identification logs (``dataset.json``'s
    ``sources``, when it is there and loads) and of the validation log (replay.json ``flight``). They say
    U's unit (:func:`tbmpc_cli.report.compose.input_unit`), which decides whether the paper's values are
    shown beside the build's."""
    types: list[str] = []
    if dataset_json.is_file():
        try:
            doc = load_json_artifact(dataset_json, DATASET_SCHEMA)
        except TbmpcError:
            doc = None
        sources = doc.get("sources") if doc is not None else None
        for src in sources if isinstance(sources, list) else []:
            cmd = (src.get("topics") or {}).get("command") if isinstance(src, dict) and isinstance(src.get("topics"), dict) else None
            if isinstance(cmd, dict) and isinstance(cmd.get("type"), str):
                types.append(cmd["type"])
    cmd = flight.get("command") if isinstance(flight, dict) else None
    if isinstance(cmd, dict) and isinstance(cmd.get("type"), str):
        types.append(cmd["type"])
    return types


def _find_images(b: Build, root: Path, fig_dir: Path, default: bool) -> None:
    """The heat-map and the figures of ``fig_dir`` into ``b.images``; what is not usable into ``b.missing``."""
    candidates = {"heatmap": root / "heatmap.png"}
    for stem in FIGURE_CAPTIONS:  # PNG, or SVG when tbmpc replay --svg drew them
        png, svg = fig_dir / f"{stem}.png", fig_dir / f"{stem}.svg"
        candidates[stem] = svg if svg.is_file() and not png.is_file() else png
    if fig_dir.is_dir():
        for p in sorted([*fig_dir.glob("*.png"), *fig_dir.glob("*.svg")]):
            candidates.setdefault(p.stem, p)
    for stem, p in candidates.items():
        name = p.name if stem == "heatmap" else f"figures/{p.name}"
        if not p.is_file():
            b.missing[name] = "not in the build directory" if stem == "heatmap" or default else f"not in {fig_dir}"
            continue
        why = _image(p)
        if why:
            b.missing[name] = why
        else:
            b.images[stem] = p


def _terminal_sets_figure(b: Build, root: Path):
    from tbmpc_cli.replay.figures import FigureError

    try:
        return terminal_sets_figure(b.sets)
    except FigureError as err:
        raise ReportError(f"{root / 'sets.json'}: cannot draw the terminal sets ({err})") from err


def report_inputs(build_dir: Path, redraw: bool) -> list[Path]:
    """What the report reads from the build directory (the figures only when they are not redrawn)."""
    found = [build_dir / n for n in ("sets.json", "replay.json", *OPTIONAL_JSON, "dataset.json", "heatmap.png")]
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
    md_path = Path(out) if out is not None else Path(build_dir) / "report.md"
    html_path = (Path(html_out) if html_out is not None else md_path.with_suffix(".html")) if html_page else None
    fig_path = md_path.parent / "terminal_sets.png"
    fig_dir = md_path.parent / "figures" if redraw else None
    guard_outputs([out_file(md_path, "--out", (".md", ".markdown"), "the Markdown report"),
                   out_file(html_path, "--html", (".html", ".htm"), "the HTML report"),
                   out_file(fig_path, "--out", ".png", "the terminal-sets figure"),
                   out_dir(fig_dir, "--redraw", "the figures", files=figure_names("png"))],
                  report_inputs(Path(build_dir), redraw))  # also refuses the two pages being one file
    b = read_build(build_dir, fig_dir, redraw=redraw)
    b.images["terminal_sets"] = fig_path
    figure = _terminal_sets_figure(b, Path(build_dir))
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
            images = {blk.path: (tmps[0] if blk.path == fig_path else blk.path).read_bytes()
                      for blk in blocks if isinstance(blk, Image)}  # the figure from its temporary file
            texts[html_path] = render_html(blocks, images)
        for path, tmp in zip(pages, tmps[1:]):
            try:
                tmp.write_text(texts[path], encoding="utf-8")
            except OSError as err:
                raise ReportError(f"{path}: cannot write the report ({describe_os_error(err)})") from err
    v = b.verdict
    simulated = b.flight.get("simulated") if isinstance(b.flight, dict) else None
    return ReportResult(markdown=md_path, html=html_path, ok=None if v is None else v.ok,
                        missing=b.missing, stale=b.stale, reasons=[] if v is None else v.reasons(),
                        simulated=simulated if isinstance(simulated, bool) else None)
