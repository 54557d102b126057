"""``tbmpc replay``: ingest a validation log, rebuild or read the nominal trajectory, run the
four checks (:mod:`tbmpc_cli.replay.checks`), write ``replay.json`` and the figures.

``replay.json`` (schema ``tbmpc.replay/1``) holds the four sections of docs/design.md §2
(``disturbance``, ``tube``, ``state_constraints``, ``input_constraints``), the
``tolerance``, the ``log``, the ``axes``, ``nominal`` (its source and, when the log
has it, the largest difference between the logged and the rebuilt nominal
trajectory), and ``series``: per axis the arrays of :class:`tbmpc_cli.replay.data.AxisTrace`, so
that figures and reports are redrawn from the file alone. ``coverage``: the observed
fraction of the flight's residuals outside W next to the fraction ``tbmpc hull``
predicted for it (the disturbance.json the controller was made from, found through
the artifacts' provenance; None when it is not found). ``alignment``: how the
waypoints and nominal states were put on the grid (:mod:`tbmpc_cli.replay.nominal`,
*Clocks*): the grid's clock (the command topic's time source, its median of log time
minus time used, its range), per topic its time source, range, median, the shift
applied, the rule and how many messages fell on a grid step; the waypoints' frame ids
and ``control_yaw``. ``verdict`` (:func:`tbmpc_cli.replay.checks.judge`): the guarantee (X, U and
the tube: any sample outside fails) and W's coverage test (the runs of residuals outside W against the
stated coverage, one-sided binomial); ``ok`` is the verdict's, and so is the exit code of ``tbmpc
replay``. ``flight`` (:func:`flight_record`): the validation log's format, command topic and type,
metadata, and whether the flight was simulated, with the plant's parameters. Its one writer is
:func:`run_replay`, its one loader :func:`load_replay` (a :class:`~tbmpc_cli.replay.data.ReplayRecord`).

A replay never passes on nothing: a log in which no sample is both valid and
under control (every sample flagged, no nominal, ...) or that leaves a check
without a single sample is refused (exit 2) with the reason (the flag counts
of ingest), never reported as "0/0 inside"; so is one whose waypoints or nominal
states, on the grid's clock, fall on no grid step (naming the topics, their time
sources and ranges, the grid's, and the key that fixes it). Logged nominal rows holding NaN or
Inf (the runtime's ``nominal_input`` is NaN before its first step) mark their
grid steps as not controlled, with a warning. When the replay fails, a figures
folder it created is removed again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from tbmpc_cli.core.artifacts import Artifact, load_json_artifact, write_json_artifact
from tbmpc_cli.core.config import Config, SimulateConfig
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.stages.export import load_controller, require_config_constraints
from tbmpc_cli.stages.hull import stated_coverage
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.stages.ingest import configured_topics, ingest_logs, read_hashed
from tbmpc_cli.logs.reader import RawLog
from tbmpc_cli.replay.checks import TOLERANCE, Verdict, check_flight, disturbances, judge
from tbmpc_cli.replay.data import FIGURES, SECTIONS, SERIES_KEYS, AxisTrace, ReplayRecord, Section
from tbmpc_cli.replay.errors import ReplayError
from tbmpc_cli.replay.nominal import (
    NOMINAL_TOPIC,
    REFERENCE_TOPIC,
    GridClock,
    Nominal,
    TopicClock,
    align,
    logged_nominal,
    message_times,
    onto_grid_clock,
    rebuild_nominal,
    waypoints_in_control_frame,
)

SCHEMA = "tbmpc.replay/1"
Warn = Optional[Callable[[str], None]]


@dataclass
class ReplayResult:
    sections: dict[str, Section]
    traces: dict[str, AxisTrace]
    nominal_source: str
    rebuild_max_diff: float | None
    figures: dict[str, Path] = field(default_factory=dict)
    #: observed vs predicted fraction of residuals outside W (:func:`coverage_summary`)
    coverage: dict[str, Any] | None = None
    #: how the waypoints and nominal states were put on the grid's clock and frame (replay.json ``alignment``)
    alignment: dict[str, Any] | None = None

    #: the validation log: its format, command topic and type, metadata, and whether it was simulated (:func:`flight_record`)
    flight: dict[str, Any] | None = None

    @property
    def verdict(self) -> Verdict:
        """The guarantee and W's coverage test (:func:`tbmpc_cli.replay.checks.judge`)."""
        return judge(self.sections, self.coverage)

    @property
    def ok(self) -> bool:
        """The guarantee holds and W's coverage test does not fail (the exit code's 0)."""
        return self.verdict.ok

    def summary(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "verdict": self.verdict.to_dict(),
            "flight": self.flight,
            "nominal": {"source": self.nominal_source, "rebuild_max_diff": self.rebuild_max_diff},
            **{k: {"total": s.total, "inside": s.inside, "max_excess": s.max_excess, "events": len(s.events)}
               for k, s in self.sections.items()},
            "figures": {k: str(v) for k, v in self.figures.items()},
            "coverage": self.coverage,
            "alignment": self.alignment,
        }


def figure_names(fmt: str = "png") -> tuple[str, ...]:
    """The file names the figures of a replay may take in the figures folder."""
    return tuple(f"{stem}.{fmt}" for stem in FIGURES)


def _decode(raw, topic: str) -> tuple[np.ndarray, list[Any]]:
    tm = raw.messages.get(topic)
    if tm is None or not tm.data:
        return np.zeros(0, dtype=np.int64), []
    return np.asarray(tm.log_ns, dtype=np.int64), [tm.decode(b) for b in tm.data]


def nominal_on_grid(log: Path, raw: RawLog, ds: Dataset, art: TubeDesign, axes: tuple[str, ...],
                    warn: Warn = None, *, time_mode: str = "header",
                    control_yaw: float = 0.0) -> tuple[Nominal, float | None, dict[str, Any]]:
    """The nominal trajectory on the dataset grid, logged or rebuilt (:mod:`tbmpc_cli.replay.nominal`), and the
    alignment used (replay.json ``alignment``). The waypoints and nominal states are put on the grid's clock
    (:func:`tbmpc_cli.replay.nominal.onto_grid_clock`: their header stamps per ``time_mode``, i.e. ``log.time``, or
    log times, mapped through the log's receive clock) and the waypoints into the control frame of yaw
    ``control_yaw``. Logged rows with NaN or Inf leave their grid steps uncontrolled (a warning says how many).
    ``raw``: the log as read for ``ds``, with the nominal and reference topics."""
    src = ds.meta["sources"][0]
    K = len(ds.t)
    grid = GridClock.from_source(src, float(ds.t[-1]) if K else 0.0)
    rel = lambda ns: (ns - grid.start_ns) * 1e-9  # noqa: E731

    ref_log_ns, ref_msgs = _decode(raw, REFERENCE_TOPIC)
    if not ref_msgs:
        raise ReplayError(f"{log}: topic '{REFERENCE_TOPIC}' is missing or empty; a validation log flown with "
                          "tbmpc's controller logs the waypoint there (tbmpc simulate --controller ...)")
    frame_ids = [str(m.header.frame_id) for m in ref_msgs]
    xy = waypoints_in_control_frame(np.array([[m.point.x, m.point.y] for m in ref_msgs], dtype=float), frame_ids,
                                    float(src.get("yaw", 0.0)), control_yaw)
    ref_t, ref_src = message_times(ref_msgs, ref_log_ns, time_mode)
    ref_ns, ref_clock = onto_grid_clock(REFERENCE_TOPIC, ref_t, ref_log_ns, ref_src, grid)
    ridx = align(ds.t, rel(ref_ns), ds.tau, REFERENCE_TOPIC)
    clocks = {REFERENCE_TOPIC: dataclasses.replace(ref_clock, on_grid=int((ridx >= 0).sum()))}
    reference = {a: np.full(K, np.nan) for a in axes}
    for a in axes:
        reference[a][ridx[ridx >= 0]] = xy[ridx >= 0, 0 if a == "x" else 1]

    nom_log_ns, nom_msgs = _decode(raw, NOMINAL_TOPIC)
    nidx = np.zeros(0, dtype=int)
    if nom_msgs:
        nom_t, nom_src = message_times(nom_msgs, nom_log_ns, time_mode)
        nom_ns, nom_clock = onto_grid_clock(NOMINAL_TOPIC, nom_t, nom_log_ns, nom_src, grid)
        nidx = align(ds.t, rel(nom_ns), ds.tau, NOMINAL_TOPIC)
        clocks[NOMINAL_TOPIC] = dataclasses.replace(nom_clock, on_grid=int((nidx >= 0).sum()))
    _require_overlap(log, grid, clocks, time_mode, ds.tau)
    alignment = {
        "clock": "log (receive) time: a topic's times t become t + median(log − t) − m_g on the grid's clock, "
                 "m_g = the grid's median(log − time used); a topic on the grid's own time source is taken as it is",
        "grid": grid.to_dict(),
        "topics": {t: c.to_dict() for t, c in clocks.items()},
        "waypoint_frames": sorted(set(frame_ids)),
        "control_yaw": control_yaw,
    }

    flags = ds.extra.get("flags", np.zeros(K, dtype=np.int64))
    X0 = {a: ds.X[a].copy() for a in axes}  # X̄_0 at phase starts: the measured state unless logged
    if nom_msgs:
        rows = [np.asarray(m.data, dtype=float).ravel() for m in nom_msgs]
        if len({len(r) for r in rows}) != 1:
            raise ReplayError(f"topic '{NOMINAL_TOPIC}': messages of different lengths "
                              f"({sorted({len(r) for r in rows})}); expected 8 numbers per message (X̄x, X̄y, Ūx, Ūy)")
        data = np.array(rows)
        Xbar, Ubar, controlled = logged_nominal(K, nidx, data, axes)
        finite = np.logical_and.reduce([np.isfinite(Xbar[a]).all(axis=1) & np.isfinite(Ubar[a]) for a in axes])
        bad = controlled & ~finite
        if bad.any():
            controlled &= finite
            if warn is not None:
                warn(f"{log}: topic '{NOMINAL_TOPIC}': {int(bad.sum())} message(s) hold NaN or Inf (the runtime's "
                     "nominal_input is NaN before its first step); those grid steps are not checked")
        for a in axes:
            X0[a][controlled] = Xbar[a][controlled]
        source = "logged"
    else:
        controlled = np.zeros(K, dtype=bool)
        controlled[ridx[ridx >= 0]] = True
        controlled &= (flags & F.AUTO_HOVER) == 0  # the runtime is paused while the drone hovers
        source = "rebuilt"
    diff: float | None = None
    rebuilt = {a: rebuild_nominal(art, a, reference[a], controlled, X0[a]) for a in axes}
    if source == "logged":
        diff = max(float(np.nanmax(np.abs(rebuilt[a][0][controlled] - Xbar[a][controlled]), initial=0.0)) for a in axes)
        diff = max(diff, max(float(np.nanmax(np.abs(rebuilt[a][1][controlled] - Ubar[a][controlled]), initial=0.0)) for a in axes))
    else:
        Xbar = {a: rebuilt[a][0] for a in axes}
        Ubar = {a: rebuilt[a][1] for a in axes}
    return Nominal(Xbar=Xbar, Ubar=Ubar, reference=reference, controlled=controlled, source=source), diff, alignment


def _require_overlap(log: Path, grid: GridClock, clocks: dict[str, TopicClock], time_mode: str, tau: float) -> None:
    """Refuse (one line) a log whose waypoints or nominal states, on the grid's clock, fall on no grid step:
    name the topics, their time sources and ranges, the grid's, and the key that fixes it — ``log.time: log``
    when their receive times do overlap the grid's span on the receive clock (a clock that is not a constant
    offset from the receive time), ``log.command.clock_offset`` when that moved the grid; none when even
    their receive times lie outside the flight."""
    missing = [c for c in clocks.values() if c.on_grid == 0]
    if not missing:
        return
    g0, g1 = grid.log_range_s()
    received = any(c.log_range_s[0] <= g1 + tau and c.log_range_s[1] >= g0 - tau for c in missing)
    if grid.clock_offset_s:
        fix = (f"log.command.clock_offset = {grid.clock_offset_s:g} s puts the grid on another clock than the "
               "log's receive time; correct it")
    elif received and time_mode == "header":
        fix = ("their receive times do overlap the flight, so a clock is not a constant offset from the receive "
               "time: set log.time: log to read every topic on the log's receive time")
    elif received:
        fix = "their receive times overlap the grid but no message lands within τ/4 of a grid time: is τ the controller's period?"
    else:
        fix = (f"even their receive times lie outside the states' ({g0:.3f}..{g1:.3f} s), so no clock setting "
               "aligns them: replay the log the validation flight was recorded in")
    what = "; ".join(c.describe() for c in missing)
    raise ReplayError(
        f"{log}: no message of {what} falls on a grid step of the states ({grid.time_source} times of "
        f"'{grid.topic or 'the command topic'}', {grid.start_ns * 1e-9:.3f}..{grid.end_ns * 1e-9:.3f} s); {fix}"
    )


def build_traces(ds: Dataset, art: TubeDesign, nom: Nominal, axes: tuple[str, ...]) -> dict[str, AxisTrace]:
    checked = nom.controlled & ds.valid
    pair = checked[:-1] & checked[1:] & (ds.segment[:-1] == ds.segment[1:])
    traces = {}
    for a in axes:
        W, k = disturbances(ds.X[a], ds.U[a], art.A, art.B, pair)
        traces[a] = AxisTrace(t=ds.t, X=ds.X[a], U=ds.U[a], Xbar=nom.Xbar[a], Ubar=nom.Ubar[a],
                              reference=nom.reference[a], controlled=nom.controlled, checked=checked, W_meas=W, W_k=k)
    return traces


def _series(tr: AxisTrace) -> dict[str, Any]:
    """The arrays of a trace for JSON: X̄, Ū and the reference are 0 where not controlled
    (``controlled`` says where they hold), since JSON has no NaN."""
    return {k: np.nan_to_num(np.asarray(getattr(tr, k), dtype=float), nan=0.0) if k in ("Xbar", "Ubar", "reference")
            else getattr(tr, k) for k in SERIES_KEYS}


def run_replay(
    log: str | Path,
    controller: str | Path,
    cfg: Config,
    out: str | Path,
    *,
    figures: str | Path | None = None,
    fmt: str = "png",
    tol: float = TOLERANCE,
    on_warning: Warn = None,
    progress: Optional[Callable[[float], None]] = None,
) -> ReplayResult:
    """Replay ``log`` against ``controller`` and write ``replay.json`` (and figures); ``progress`` gets the
    fraction of the log read."""
    log = Path(log)
    art = load_controller(controller)
    if abs(art.tau - cfg.tau) > 1e-12:
        raise ReplayError(f"{controller}: tau {art.tau:g} s differs from the config's tau {cfg.tau:g} s")
    require_config_constraints(art, cfg, str(controller))
    # one read of the log for the dataset and for the logged nominal trajectory and waypoints
    done = (lambda read, total: progress(read / total if total else 1.0)) if progress is not None else None
    raw, sha = read_hashed(log, configured_topics(cfg) | {NOMINAL_TOPIC, REFERENCE_TOPIC}, progress=done)
    ds = ingest_logs([log], cfg, on_warning=on_warning, progress=progress, read=[(raw, sha)])
    axes = tuple(a for a in cfg.axes if a in ds.X)
    try:
        nom, diff, alignment = nominal_on_grid(log, raw, ds, art, axes, on_warning, time_mode=cfg.log.time,
                                               control_yaw=cfg.log.control_yaw)
    except ReplayError as err:  # errors about a topic of the log: name the log too
        if str(err).startswith(str(log)):
            raise
        raise ReplayError(f"{log}: {err}") from err
    if not nom.controlled.any():
        raise ReplayError(f"{log}: no grid step carries a nominal state or waypoint; not a validation flight")
    traces = build_traces(ds, art, nom, axes)
    _require_something_checked(log, ds, nom, traces)
    sections = check_flight(traces, art.W, art.mrpi, art.X, art.U, tol)
    result = ReplayResult(sections=sections, traces=traces, nominal_source=nom.source, rebuild_max_diff=diff,
                          coverage=coverage_summary(sections["disturbance"], controller), alignment=alignment,
                          flight=flight_record(raw, ds, cfg))
    payload = {
        "verdict": result.verdict.to_dict(),
        "flight": result.flight,
        "coverage": result.coverage,
        **{name: sections[name].to_dict() for name in SECTIONS},
        "tolerance": tol,
        "log": str(log),
        "axes": list(axes),
        "ok": result.ok,
        "nominal": {"source": nom.source, "rebuild_max_diff": diff},
        "alignment": alignment,
        "series": {a: _series(tr) for a, tr in traces.items()},
    }
    fig_dir = Path(figures) if figures is not None else None
    made = fig_dir is not None and not fig_dir.exists()
    try:
        if fig_dir is not None:
            from tbmpc_cli.stages.figures import draw_figures

            result.figures = draw_figures(traces, art, fig_dir, fmt=fmt)
        write_json_artifact(out, SCHEMA, payload, inputs=[log, controller, *([cfg.path] if cfg.path else [])])
    except BaseException:
        if made and fig_dir is not None and fig_dir.is_dir():  # no empty or half-filled figures folder
            for name in figure_names(fmt):
                (fig_dir / name).unlink(missing_ok=True)
            try:
                fig_dir.rmdir()
            except OSError:
                pass
        raise
    return result


def _require_something_checked(log: Path, ds: Dataset, nom: Nominal, traces: dict[str, AxisTrace]) -> None:
    """Refuse a replay that would pass on nothing: no valid sample under control, or no usable
    pair for the disturbance check (module docstring)."""
    checked = sum(int(tr.checked.sum()) for tr in traces.values())
    pairs = sum(len(tr.W_k) for tr in traces.values())
    if checked and pairs:
        return
    n_valid, n_ctl = int(ds.valid.sum()), int(nom.controlled.sum())
    flags = np.asarray(ds.extra.get("flags", np.zeros(len(ds.t), dtype=np.int64)))
    ctl_flags = flags[nom.controlled] if n_ctl else flags
    why = F.why_unusable(ctl_flags) or "no sample is flagged"
    if not checked:
        raise ReplayError(
            f"{log}: no sample to check: {n_valid} of {len(ds.t)} grid samples are valid and {n_ctl} under control, "
            f"none both (under control: {why}); the log holds no usable validation flight"
        )
    raise ReplayError(
        f"{log}: no two consecutive checked samples ({checked} checked; under control: {why}), so the disturbance "
        "check has nothing to check; the log holds no usable validation flight"
    )


def coverage_summary(disturbance: Section, controller: str | Path) -> dict[str, Any]:
    """The flight's residuals outside W (observed) next to the fraction ``tbmpc hull`` stated for W
    (``predicted_outside``: its leave-one-log/segment-out estimate; None when not found)."""
    n, out = disturbance.total, disturbance.total - disturbance.inside
    stated = stated_coverage(controller)
    cov = stated[0] if stated else {}
    pred = cov.get("predicted_outside")
    block = cov.get("block") if isinstance(cov.get("block"), dict) else {}
    return {
        "n": n,
        "outside": out,
        "observed_outside": out / n if n else None,
        "predicted_outside": float(pred) if isinstance(pred, (int, float)) and not isinstance(pred, bool) else None,
        "predicted_by": f"leave one {block['by']} out" if isinstance(block.get("by"), str) else None,
        "target": cov.get("target") if isinstance(cov.get("target"), (int, float)) else None,
        "disturbance": str(stated[1]) if stated else None,
    }


#: the topic of the simulator's truth (tbmpc_cli.logs.record): a log that has it was simulated
SIM_TRUTH_TOPIC = "/sim/truth"


def flight_record(raw: RawLog, ds: Dataset, cfg: Config) -> dict[str, Any]:
    """What the validation log says about itself (replay.json ``flight``): its format, the command topic
    and its message type, its metadata as ingest kept it (bounded, docs/design.md §5), and ``simulated``:
    tbmpc's simulator wrote it (metadata ``tbmpc.simulator``, or the truth topic ``/sim/truth`` in a format
    without metadata). A simulated log names the config it was flown from and the sha256 of that config's
    ``tau``, ``controller`` and ``simulate`` sections (``tbmpc.config``, ``tbmpc.config_sha256``); when the
    digest is this config's, ``plant.parameters`` is this config's ``simulate`` section (every key) and
    ``plant.non_default`` those keys not at the simulator's defaults; otherwise the parameters are not
    known here (None) and ``plant.note`` says why."""
    src = ds.meta["sources"][0]
    meta = {str(k): str(v) for k, v in (src.get("metadata") or {}).items()}
    cmd = (src.get("topics") or {}).get("command") or {}

    def md(key: str) -> str | None:
        return meta.get(f"tbmpc.{key}", meta.get(key))

    simulator = md("simulator")
    evidence = ("metadata tbmpc.simulator" if simulator is not None else
                f"topic {SIM_TRUTH_TOPIC}" if SIM_TRUTH_TOPIC in raw.topics else None)
    out: dict[str, Any] = {
        "format": str(src.get("format", raw.format)),
        "command": {"topic": cmd.get("topic"), "type": cmd.get("type")},
        "metadata": meta,
        "simulated": evidence is not None,
        "evidence": evidence,
    }
    if evidence is None:
        return out
    out["simulator"] = simulator or "tbmpc (version not recorded)"
    out["run"] = {k: md(k) for k in ("scenario", "seed", "duration", "yaw", "policy") if md(k) is not None}
    digest, named = md("config_sha256"), md("config")
    plant: dict[str, Any] = {"config": named, "config_sha256": digest, "parameters": None, "non_default": None}
    if digest and digest == cfg.section_digest("tau", "controller", "simulate"):
        params = _jsonable(dataclasses.asdict(cfg.simulate))
        defaults = _jsonable(dataclasses.asdict(SimulateConfig()))
        plant.update(parameters=params, non_default={k: v for k, v in params.items() if defaults.get(k) != v},
                     note=f"this config's simulate section ({cfg.path or 'the config'}; the digest the log records)")
    elif digest:
        plant["note"] = (f"simulated from {named or 'another config'}, whose tau, controller and simulate sections "
                         "are not this config's (sha256 differs): the plant's parameters are not known here")
    else:
        plant["note"] = "the log does not record the config it was simulated from: the plant's parameters are not known"
    out["plant"] = plant
    return out


def _jsonable(v: Any) -> Any:
    """Tuples as lists, recursively (a dataclass's asdict for JSON and for comparison with a loaded file)."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def load_replay(path: str | Path, *, series: bool = True) -> ReplayRecord:
    """``replay.json``'s one loader: schema and checksum, the four sections strictly (counts, the
    worst excess, every event) and, with ``series``, the per-axis traces shape-checked, X̄, Ū and the
    reference NaN again where not controlled (JSON has no NaN: the file holds 0 there). Every
    problem names the file and the key."""
    art = load_json_artifact(path, SCHEMA)
    sections = {k: _section(art, k) for k in SECTIONS}
    tol = art.get("tolerance")
    axes, log, inputs = art.get("axes"), art.get("log"), art.get("inputs")
    nom = art.get("nominal") if isinstance(art.get("nominal"), dict) else {}
    diff = nom.get("rebuild_max_diff")
    cov = art.get("coverage")
    flight = art.get("flight")
    return ReplayRecord(
        flight=flight if isinstance(flight, dict) else None,
        sections=sections,
        tolerance=float(tol) if _isnum(tol) else None,
        log=str(log) if log is not None else "",
        axes=[str(a) for a in axes] if isinstance(axes, list) else [],
        inputs=[i for i in inputs if isinstance(i, dict)] if isinstance(inputs, list) else [],
        nominal_source=str(nom.get("source", "")),
        rebuild_max_diff=float(diff) if _isnum(diff) else None,
        coverage=cov if isinstance(cov, dict) else None,
        alignment=art.get("alignment") if isinstance(art.get("alignment"), dict) else None,
        traces=_traces(art) if series else None,
    )


def _isnum(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _section(art: Artifact, key: str) -> Section:
    raw = art.mapping(key)

    def fail(msg: str) -> ReplayError:
        return ReplayError(f"{art.path}: key '{key}': {msg}; regenerate it with tbmpc replay")

    vals: dict[str, Any] = {}
    for name in ("total", "inside"):
        v = raw.get(name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise fail(f"'{name}' must be a non-negative integer")
        vals[name] = v
    if vals["inside"] > vals["total"]:
        raise fail("'inside' exceeds 'total'")
    mx = raw.get("max_excess")
    if not _isnum(mx) or not np.isfinite(mx):
        raise fail("'max_excess' must be a finite number")
    events = raw.get("events")
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise fail("'events' must be a list of {axis, k, t, excess}")
    for e in events:
        if not isinstance(e.get("axis"), str) or not all(_isnum(e.get(n)) for n in ("k", "t", "excess")):
            raise fail("every event needs 'axis' (text) and numbers 'k', 't', 'excess'")
    return Section(total=vals["total"], inside=vals["inside"], max_excess=float(mx), events=events)


def _traces(art: Artifact) -> dict[str, AxisTrace]:
    """The :class:`AxisTrace` of each axis stored under ``series`` (keys :data:`SERIES_KEYS`)."""
    raw = art.get("series")
    if not isinstance(raw, dict) or not raw:
        raise ReplayError(f"{art.path}: key 'series': missing or empty; rerun tbmpc replay (it stores the flight's arrays)")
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
