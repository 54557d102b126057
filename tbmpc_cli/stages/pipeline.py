"""``tbmpc run``: every stage of docs/design.md §1 in order into one build folder.

A stage is skipped when nothing it depends on changed: the key of a stage is
the sha256 of each input file (directories hashed file by file), the digest of
the config sections it reads (noted while it runs: :class:`SectionsRead`) and the tool version; its record
(``BUILD/.run/STAGE.json``, written only after all its outputs) also holds the
inputs' modification times, so a touched input re-runs the stage (as make
would) and, since the stage rewrites its outputs, everything after it. A stage
whose outputs are missing or were changed since it ran is run again. Every
stage writes its artifacts atomically and its record last, so a run killed in
the middle of a stage leaves the earlier artifacts valid and the next run
resumes at that stage.

Before any stage runs, every output of every stage goes through the output
guard (:func:`tbmpc_cli.core.artifacts.guard_outputs`): no log or config the run
reads may be one of them (e.g. a ``run.validation.log`` pointing at
``BUILD/replay.json``), and each must be a regular file or absent. The default
build folder ``build/NAME`` needs a ``name`` without a path separator or
``..``, so that it stays inside ``build/``.

The simulated validation flight (no ``run.validation.log``) is written in the format of the
first identification log (:func:`validation_format`), so that the replay reads it with the
reader, serialisation and time sources the identification logs were read with: a ROS 1 bag
gives ``validation.bag``, a ROS 1 MCAP ``validation.mcap`` in ROS 1 serialisation, anything
else (ROS 2 MCAP, a ROS 2 bag directory, a PX4 ULog, which the simulator writes as px4_msgs)
``validation.mcap`` in ROS 2 CDR.
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from tbmpc_cli import __version__
from tbmpc_cli.core.artifacts import Output, atomic_path, guard_outputs, out_dir, out_file, sha256_file
from tbmpc_cli.core.config import Config, check_name
from tbmpc_cli.core.errors import CheckFailed, ConfigError
from tbmpc_cli.stages.progress import progress_bar

Say = Callable[[str], None]


@dataclass
class Context:
    cfg: Config
    build: Path
    logs: list[Path]
    validation_log: Path
    say: Say
    warn: Say
    progress: bool = False

    def p(self, name: str) -> Path:
        return self.build / name


@dataclass
class Stage:
    name: str
    inputs: Callable[[Context], list[Path]]
    outputs: Callable[[Context], list[Path]]
    run: Callable[[Context], str]


@dataclass
class StageReport:
    name: str
    status: str  # "ran" or "skipped"
    seconds: float
    summary: str = ""


@dataclass
class RunResult:
    build: Path
    stages: list[StageReport] = field(default_factory=list)

    @property
    def report(self) -> Path:
        return self.build / "report.md"


# --------------------------------------------------------------------------- the stages


def _ingest(c: Context) -> str:
    from tbmpc_cli.stages.ingest import run_ingest

    with progress_bar("reading logs", c.progress) as progress:
        ds = run_ingest(c.logs, c.cfg, c.p("dataset.npz"), progress=progress, warn=c.warn)
    return f"{len(ds.t)} samples, {int(ds.valid.sum())} valid, from {len(c.logs)} log(s)"


def _sweep(c: Context) -> str:
    from tbmpc_cli.stages.sweep import run_sweep

    with progress_bar("sweep", c.progress) as progress:
        r = run_sweep([c.p("dataset.npz")], c.cfg, c.p("sweep.json"), model_out=c.p("model.json"),
                      plot=c.p("heatmap.png"), jobs=c.cfg.run.jobs, warn=c.warn, progress=progress)
    m = r.chosen.model
    return f"alpha = {m.alpha:.4g}, beta = {m.beta:.4g} chosen of {len(r.sweep.cells)} cells"


def _holdout(c: Context) -> list[Path]:
    """A recorded validation log (run.validation.log) is the hull's holdout: its residuals are counted
    against W for the coverage figure, never used for W (a simulated one is flown after the hull)."""
    return [c.validation_log] if c.cfg.run.validation.log else []


def _hull(c: Context) -> str:
    from tbmpc_cli.stages.hull import run_hull

    d = run_hull([c.p("dataset.npz")], c.p("model.json"), c.p("disturbance.json"), cfg=c.cfg, holdout=_holdout(c),
                 warn=c.warn)
    cov = d.coverage or {}
    pred = cov.get("predicted_outside")
    held = cov.get("holdout")
    return (f"W: {len(d.W.vertices)} vertices from {d.n_points} residuals"
            + (f", predicted {100 * pred:.3f} % outside" if pred is not None else "")
            + (f", holdout {held['outside']}/{held['n']} outside" if held else ""))


def _sets(c: Context) -> str:
    from tbmpc_cli.stages.sets import run_sets

    d = run_sets(c.p("model.json"), c.p("disturbance.json"), c.cfg, c.p("sets.json"))
    return f"s = {d.mrpi.s}, alpha = {d.mrpi.alpha:.2e}, MOAS {len(d.Xf0.h)} rows"


def _export(c: Context) -> str:
    from tbmpc_cli.stages.export import export_controller

    export_controller(c.p("sets.json"), c.cfg, c.p("controller.json"), c_code=c.p("c") if _c_code(c.cfg) else None)
    return "controller.json" + (" and C code in c/" if _c_code(c.cfg) else "")


def _c_code(cfg: Config) -> bool:
    """run.c_code, for the solver the C code is generated for (DAQP)."""
    return cfg.run.c_code and cfg.controller.solver == "daqp"


def validation_format(logs: Sequence[Path]) -> tuple[str, str]:
    """(``tbmpc simulate`` format, file suffix) of the simulated validation flight: the format of the first
    identification log, told by its first bytes (a ROS 1 bag's ``#ROSBAG V2.0``; an MCAP's header record,
    whose profile says ``ros1`` or ``ros2``); "mcap" for anything else (module docstring)."""
    from tbmpc_cli.logs.mcapfile import MAGIC as MCAP_MAGIC
    from tbmpc_cli.logs.reader import BAG1_MAGIC

    if not logs or not Path(logs[0]).is_file():
        return "mcap", ".mcap"
    try:
        with open(logs[0], "rb") as fh:
            head = fh.read(64)
    except OSError:
        return "mcap", ".mcap"
    if head.startswith(BAG1_MAGIC):
        return "bag", ".bag"
    # MCAP: magic, then the header record: opcode 0x01, u64 length, profile (u32 length + UTF-8)
    if head.startswith(MCAP_MAGIC) and len(head) >= 21 and head[8] == 0x01:
        n = int.from_bytes(head[17:21], "little")
        if head[21:21 + n] == b"ros1":
            return "mcap-ros1", ".mcap"
    return "mcap", ".mcap"


def _simulate(c: Context) -> str:
    from tbmpc_cli.stages.simulate import simulate_to_log

    v = c.cfg.run.validation
    fmt, _ = validation_format(c.logs)
    with progress_bar("simulating", c.progress) as progress:
        if v.plant == "rotorpy":  # a plant whose dynamics the identification did not write
            from tbmpc_cli.stages.fly import PlantOptions, fly_controller, parse_wind

            kind, args = parse_wind(v.wind)
            r = fly_controller(c.cfg, c.p("controller.json"), "rotorpy", c.validation_log, duration=v.duration, fmt=fmt,
                               options=PlantOptions(vehicle=v.vehicle, wind=kind, wind_args=args, seed=v.seed),
                               progress=progress)
            return (f"validation flight on RotorPy ({v.vehicle}, {fmt}), seed {v.seed}, {v.duration:g} s: "
                    f"fallbacks {r.summary['fallbacks']}, worst tube excess {r.summary['worst_tube_excess']:.3g}")
        s = simulate_to_log(c.cfg, "validation", v.seed, v.duration, c.validation_log, fmt=fmt,
                            controller=c.p("controller.json"), progress=progress)
    return (f"validation flight ({fmt}), seed {v.seed}, {v.duration:g} s"
            + (f": {s['summary']}" if "summary" in s else ""))


def _replay(c: Context) -> str:
    from tbmpc_cli.stages.replay import run_replay

    r = run_replay(c.validation_log, c.p("controller.json"), c.cfg, c.p("replay.json"),
                   figures=c.p("figures"), on_warning=c.warn)
    return (", ".join(f"{k} {s.inside}/{s.total}" for k, s in r.sections.items())
            + f"; verdict {'PASS' if r.ok else 'FAIL'}")


def _report(c: Context) -> str:
    from tbmpc_cli.stages.report import write_report

    write_report(c.build, c.p("report.md"), c.p("report.html"))
    return f"{c.p('report.md')} and {c.p('report.html')}"


#: what each output file of a stage holds (for the output guard: suffix and message)
_KINDS = {".npz": "the dataset", ".json": "an artifact", ".png": "an image", ".md": "the Markdown report",
          ".html": "the HTML report", ".mcap": "the validation log",
          ".bag": "the validation log"}


def _guard(c: Context, stages: list["Stage"]) -> None:
    """Every output of ``stages`` through the output guard, with the run's logs and config as inputs."""
    from tbmpc_cli.stages.replay import figure_names

    outs: list[Output | None] = []
    for stage in stages:
        for p in stage.outputs(c):
            if p.name == "c":
                outs.append(out_dir(p, "build", "the C code", marker="tbmpc_controller.h"))
            elif p.name == "figures":
                outs.append(out_dir(p, "build", "the figures", files=figure_names("png")))
            else:
                outs.append(out_file(p, "build", p.suffix, _KINDS.get(p.suffix, "an output")))
    inputs = [*c.logs, *_holdout(c), c.cfg.path]
    guard_outputs(outs, inputs)


def _files(*names: str) -> Callable[[Context], list[Path]]:
    return lambda c: [c.p(n) for n in names]


STAGES: list[Stage] = [
    Stage("ingest", lambda c: list(c.logs), _files("dataset.npz", "dataset.json"), _ingest),
    Stage("sweep", _files("dataset.npz"), _files("sweep.json", "model.json", "heatmap.png"), _sweep),
    Stage("hull", lambda c: [c.p("dataset.npz"), c.p("model.json"), *_holdout(c)],
          _files("disturbance.json"), _hull),
    Stage("sets", _files("model.json", "disturbance.json"),
          _files("sets.json"), _sets),
    Stage("export", _files("sets.json"),
          lambda c: [c.p("controller.json")] + ([c.p("c")] if _c_code(c.cfg) else []), _export),
    Stage("simulate", _files("controller.json"),
          lambda c: [c.validation_log], _simulate),
    Stage("replay", lambda c: [c.validation_log, c.p("controller.json")],
          _files("replay.json", "figures"), _replay),
    Stage("report", _files("model.json", "sweep.json", "heatmap.png", "disturbance.json", "sets.json",
                               "controller.json", "replay.json", "figures"),
          _files("report.md", "report.html", "terminal_sets.png"), _report),
]
STAGE_NAMES = [s.name for s in STAGES]


# --------------------------------------------------------------------------- caching


def _record_path(c: Context, stage: Stage) -> Path:
    return c.build / ".run" / f"{stage.name}.json"


#: the config's top-level sections (its YAML keys)
CONFIG_SECTIONS = frozenset(f.name for f in dataclasses.fields(Config)) - {"path", "raw"}


class SectionsRead:
    """The config as one stage sees it: every attribute passes through, and the top-level sections
    the stage reads are noted in ``read``. The cache keys on exactly those sections, so no list of
    what each stage reads is kept by hand (a stage that starts to read a section is keyed on it at
    its next run)."""

    def __init__(self, cfg: Config) -> None:
        self._cfg = cfg
        self.read: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        if name in CONFIG_SECTIONS:
            self.read.add(name)
        return getattr(self._cfg, name)


def _state(c: Context, stage: Stage, sections: Sequence[str]) -> dict:
    inputs = {}
    for p in stage.inputs(c):
        if not p.exists():
            raise ConfigError(f"stage '{stage.name}': input {p} is missing; rerun with --from {stage.name} or an earlier stage")
        inputs[_name(c, p)] = {"sha256": sha256_file(p), "mtime_ns": _mtime(p)}
    key = hashlib.sha256(json.dumps({
        "version": __version__,
        "inputs": {k: v["sha256"] for k, v in inputs.items()},
        "sections": sorted(sections),
        "config": c.cfg.section_digest(*sorted(sections)),
    }, sort_keys=True).encode()).hexdigest()
    return {"key": key, "inputs": inputs, "sections": sorted(sections)}


def _name(c: Context, p: Path) -> str:
    """A file's name in a record: relative to the build folder when inside it (a moved or copied
    build folder keeps its cache), else as given."""
    try:
        return str(p.resolve().relative_to(c.build.resolve()))
    except ValueError:
        return str(p)


def _mtime(p: Path) -> int:
    if p.is_dir():
        return max([p.stat().st_mtime_ns] + [q.stat().st_mtime_ns for q in p.rglob("*")])
    return p.stat().st_mtime_ns


def _read_record(c: Context, stage: Stage) -> dict | None:
    """The stage's record of its last run (None when there is none or it is unreadable)."""
    rec_path = _record_path(c, stage)
    if not rec_path.is_file():
        return None
    try:
        rec = json.loads(rec_path.read_text())
    except ValueError:
        return None
    sections = rec.get("sections") if isinstance(rec, dict) else None
    if not (isinstance(sections, list) and all(isinstance(s, str) and s in CONFIG_SECTIONS for s in sections)):
        return None
    return rec


def _up_to_date(c: Context, stage: Stage, state: dict, rec: dict) -> bool:
    if rec.get("key") != state["key"]:
        return False
    if any(rec.get("inputs", {}).get(k, {}).get("mtime_ns") != v["mtime_ns"] for k, v in state["inputs"].items()):
        return False  # touched: re-run, as make would
    outputs = rec.get("outputs", {})
    return all(p.exists() and outputs.get(_name(c, p)) == sha256_file(p) for p in stage.outputs(c))


def _write_record(c: Context, stage: Stage, state: dict) -> None:
    rec = {**state, "outputs": {_name(c, p): sha256_file(p) for p in stage.outputs(c) if p.exists()}}
    path = _record_path(c, stage)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(rec, indent=1))


# --------------------------------------------------------------------------- the run


def resolve_logs(patterns: Sequence[str], where: str = "run.logs") -> list[Path]:
    """The logs of ``run.logs``, by one rule (README: ``run:``): an entry that exists (a file, or a ROS 2
    bag folder) is that path, taken literally even when its name holds glob characters; any other
    entry holding ``*``, ``?`` or ``[`` is a glob pattern, expanded in sorted order (a literal name
    with such characters is written as its ``glob.escape``, a pattern that matches only that name:
    what ``tbmpc inspect --write-config`` writes); any other entry must exist. A pattern that matches
    nothing, or a log that two entries name, is refused with the entry (relative paths are relative
    to the current directory)."""
    found: list[Path] = []
    seen: dict[str, tuple[int, str]] = {}
    for i, pat in enumerate(patterns):
        key = f"{where}[{i}]"
        if Path(pat).exists():
            hits = [pat]
        elif glob.has_magic(pat):
            hits = sorted(glob.glob(pat))
        else:
            raise ConfigError(f"key '{key}': {pat} does not exist (paths are relative to the current directory); "
                              "give a log file, a ROS 2 bag folder or a glob pattern")
        if not hits:
            raise ConfigError(f"key '{key}': no log matches the pattern '{pat}' (relative to the current directory; "
                              "a literal name with *, ? or [ is written glob.escape'd, e.g. flight[[]1].mcap)")
        for h in hits:
            real = os.path.realpath(h)
            if real in seen:
                j, first = seen[real]
                raise ConfigError(f"key '{key}': '{pat}' names {h}, which '{first}' ({where}[{j}]) names already; "
                                  "list each log once (a log counted twice looks like two flights that agree)")
            seen[real] = (i, pat)
            found.append(Path(h))
    return found


def _refuse_training_validation(validation: Path, logs: Sequence[Path]) -> None:
    """A recorded validation flight is the hull's holdout and replay's test: refuse one that is also an
    identification log, by path or by content (sha256, compared only for logs of its size)."""
    size = _tree_size(validation)
    for p in logs:
        same = os.path.realpath(p) == os.path.realpath(validation)
        if not same and validation.is_file() and p.is_file() and _tree_size(p) == size:
            same = sha256_file(p) == sha256_file(validation)
        if same:
            raise ConfigError(f"key 'run.validation.log': {validation} is the identification log {p} (run.logs); "
                              "a validation flight must be one W was not made from: give another flight, or remove "
                              "the key to simulate one with the controller")


def _tree_size(p: Path) -> int:
    return p.stat().st_size if p.is_file() else -1


def run_pipeline(
    cfg: Config,
    build: str | Path | None = None,
    *,
    start: str | None = None,
    say: Say = print,
    warn: Say = print,
    progress: bool = False,
) -> RunResult:
    """Run every stage (skipping the up-to-date ones) from ``start`` on. Raises
    :class:`CheckFailed` (exit 1) at the end when the replay found a violation."""
    if start is not None and start not in STAGE_NAMES:
        raise ConfigError(f"--from {start}: unknown stage; use one of {', '.join(STAGE_NAMES)}")
    if build is None:
        check_name(cfg.name)
    build = Path(build) if build is not None else Path("build") / cfg.name
    if build.exists() and not build.is_dir():
        raise ConfigError(f"--build {build}: is a file; give a folder for the build (default build/{cfg.name})")
    v = cfg.run.validation
    if v.log and not Path(v.log).exists():
        raise ConfigError(f"key 'run.validation.log': {v.log} does not exist; give a recorded validation flight "
                          "or remove the key to simulate one with the controller")
    logs = resolve_logs(cfg.run.logs)
    if v.log:
        _refuse_training_validation(Path(v.log), logs)
    ctx = Context(cfg=cfg, build=build, logs=logs, say=say, warn=warn, progress=progress,
                  validation_log=Path(v.log) if v.log else build / f"validation{validation_format(logs)[1]}")
    stages = [s for s in STAGES if not (s.name == "simulate" and v.log)]
    _guard(ctx, stages)
    try:
        build.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--build {build}: cannot create the build folder ({err.strerror})") from err
    forced = False
    result = RunResult(build=build)
    for stage in stages:
        forced |= stage.name == start
        t = time.perf_counter()
        rec = None if forced else _read_record(ctx, stage)
        if rec is not None and _up_to_date(ctx, stage, _state(ctx, stage, rec["sections"]), rec):
            result.stages.append(StageReport(stage.name, "skipped", time.perf_counter() - t))
            say(f"{stage.name:<9} skipped (inputs unchanged)")
            continue
        say(f"{stage.name:<9} running ...")
        seen = SectionsRead(cfg)
        summary = stage.run(dataclasses.replace(ctx, cfg=seen))  # type: ignore[arg-type]
        _write_record(ctx, stage, _state(ctx, stage, seen.read))
        dt = time.perf_counter() - t
        result.stages.append(StageReport(stage.name, "ran", dt, summary))
        say(f"{stage.name:<9} done in {dt:.1f} s: {summary}")
    say(f"report: {result.report}")
    from tbmpc_cli.stages.replay import load_replay

    replay = load_replay(build / "replay.json", series=False)
    verdict = replay.verdict  # the guarantee and W's coverage test (docs/design.md §3, the verdict)
    if not verdict.ok:  # also when the replay stage was skipped: the gate holds on every run
        raise CheckFailed(f"the validation flight fails: {'; '.join(verdict.reasons())} "
                          f"(see {build / 'replay.json'} and {result.report})")
    return result
