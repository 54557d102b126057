"""``tbmpc ingest``: flight logs -> ``dataset.npz`` + ``dataset.json`` (schema ``tbmpc.dataset/1``).

:func:`ingest_logs` reads each log (refusing a FIFO or device before opening it,
hashing it on another thread, the wanted topics only: :mod:`tbmpc_cli.logs.reader`)
and extracts its streams by the config's ``log`` section; the cleaning, the τ grid,
the states and the flags are :mod:`tbmpc_cli.logs.resample`'s (its docstring has
the steps). :func:`save_dataset` and :func:`load_dataset` are the dataset's one
writer and one loader.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from tbmpc_cli.core.artifacts import (
    ArtifactError,
    load_json_artifact,
    load_npz,
    sha256_file,
    write_json_artifact,
    write_npz_artifact,
)
from tbmpc_cli.core.config import Config
from tbmpc_cli.logs import delay as D
from tbmpc_cli.logs.dataset import AXES, Dataset
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.extract import extract_command, extract_fields, extract_flag, extract_pose, extract_velocity
from tbmpc_cli.logs.reader import RawLog, read_log, refuse_time_mode, require_regular
from tbmpc_cli.logs.resample import Extracted, IngestSettings, clock_offsets, concatenate, resample
from tbmpc_cli.logs.states import wxyz_to_xyzw

Warn = Optional[Callable[[str], None]]


def ingest_settings(cfg: Config) -> IngestSettings:
    """What ingesting takes from the config (:class:`tbmpc_cli.logs.resample.IngestSettings`)."""
    return IngestSettings(log=cfg.log, tau=cfg.tau, axes=tuple(cfg.axes), config_path=cfg.path,
                          log_digest=cfg.section_digest("log", "tau", "axes"))


def ingest_logs(paths: Sequence[str | Path], cfg: Config, *, recover: bool = False,
                progress: Optional[Callable[[float], None]] = None, on_warning: Warn = None,
                estimate_delay: bool = False, read: Optional[Sequence[tuple[RawLog, str]]] = None) -> Dataset:
    """Ingest ``paths`` (MCAP files, ULog files, ROS 1 bags, ROS 2 bag directories) with ``cfg.log`` into a
    Dataset. ``estimate_delay``: estimate the input delay from the tilt row and apply it (``meta["input_delay"]``).
    ``progress`` is called with the fraction of the logs' bytes read (the progress protocol of every
    long stage, :mod:`tbmpc_cli.stages.progress`). ``read``: the logs already read, with their sha256
    (:func:`read_hashed`, one per path, holding at least the configured topics: ``tbmpc inspect``
    checks its suggestion with the logs it read), which are not read again."""
    if not paths:
        raise LogError("no log given; pass one or more .mcap/.ulg/.bag files or ROS 2 bag directories")
    warnings: list[str] = []

    def warn(msg: str) -> None:
        warnings.append(msg)
        if on_warning is not None:
            on_warning(msg)

    logs = []
    seen: dict[str, Path] = {}
    for i, path in enumerate(paths):
        done = None
        if progress is not None:  # fraction over the logs: log i counts from i/n to (i + 1)/n
            def done(read: int, total: int, i: int = i) -> None:
                progress((i + (read / total if total else 1.0)) / len(paths))
        raw, sha = read[i] if read is not None else read_hashed(Path(path), configured_topics(cfg),
                                                                 recover=recover, progress=done)
        if sha in seen:  # one flight twice would count its pairs twice (and W's folds as independent)
            raise LogError(f"{path}: the same log as {seen[sha]} (sha256 {sha[:12]}); give each flight once")
        seen[sha] = Path(path)
        logs.append(_extract_one(Path(path), raw, sha, cfg, warn))
    if progress is not None:
        progress(1.0)
    opts = ingest_settings(cfg)
    configured = cfg.log.command.delay
    buffered: list[str] = []
    parts = [resample(e, opts, configured, buffered.append) for e in logs]
    delay_meta: dict[str, Any] = {"delay_s": configured, "source": "log.command.delay", "configured_s": configured}
    if estimate_delay:
        est = D.estimate([p["tilt_rows"] for p in parts], cfg.tau, configured)
        delay_meta["estimate"] = est
        if est["delay_s"] is None:
            warn(f"delay estimate: none ({est['note']}); kept log.command.delay = {configured} s")
        else:
            delay_meta.update({"delay_s": est["delay_s"], "source": "estimated"})
            if est["delay_s"] != configured:
                buffered = []
                parts = [resample(e, opts, est["delay_s"], buffered.append) for e in logs]
    for w in buffered:
        warn(w)
    return concatenate(parts, opts, warnings, warn, delay_meta)


def _topic_error(path: Path, raw: RawLog, topic: str, key: str, cfg: Config) -> LogError:
    listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(raw.topics.items())) or "none"
    where = f" in {cfg.path}" if cfg.path else ""
    return LogError(f"{path}: topic '{topic}' ({key}) is not in the log; set {key}{where} to one of: {listing}")


def configured_topics(cfg: Config) -> set[str]:
    """The topics the config's ``log`` section ingests."""
    return {t for t, _ in _roles(cfg).values()}


def _roles(cfg: Config) -> dict[str, tuple[str, str]]:
    lc = cfg.log
    roles: dict[str, tuple[str, str]] = {}
    if lc.pose is not None:
        roles["pose"] = (lc.pose.topic, "log.pose")
    else:
        assert lc.position is not None and lc.attitude is not None
        roles["position"] = (lc.position.topic, "log.position")
        roles["attitude"] = (lc.attitude.topic, "log.attitude")
    roles["command"] = (lc.command.topic, "log.command")
    if lc.velocity is not None:
        roles["velocity"] = (lc.velocity.topic, "log.velocity")
    if lc.airborne.enabled and lc.airborne.landed_topic is not None:
        roles["landed"] = (lc.airborne.landed_topic, "log.airborne.landed_topic")
    return roles


def run_ingest(paths: Sequence[str | Path], cfg: Config, out: str | Path, *, recover: bool = False,
               estimate_delay: bool = False, progress: Optional[Callable[[float], None]] = None,
               warn: Warn = None) -> Dataset:
    """``tbmpc ingest``: :func:`ingest_logs`, then ``dataset.npz`` + ``dataset.json`` written with the config
    file and the logs as the dataset's provenance."""
    ds = ingest_logs(paths, cfg, recover=recover, progress=progress, on_warning=warn, estimate_delay=estimate_delay)
    config = [cfg.path] if cfg.path and Path(cfg.path).is_file() else []
    save_dataset(out, ds, inputs=[*config, *paths])
    return ds


def read_hashed(path: Path, wanted: set[str], *, recover: bool = False,
                progress: Optional[Callable[[int, int], None]] = None) -> tuple[RawLog, str]:
    """(the ``wanted`` topics of the log at ``path``, its sha256): :func:`tbmpc_cli.logs.reader.read_log`
    with the log hashed on the other core meanwhile (refused first if it is a FIFO or a device)."""
    require_regular(path)
    stop = threading.Event()
    with ThreadPoolExecutor(max_workers=1) as pool:
        digest = pool.submit(sha256_file, path, stop)
        try:
            raw = read_log(path, wanted, recover=recover, progress=progress)
        except BaseException:
            stop.set()  # the reader failed: the hashing thread stops with it
            raise
        return raw, digest.result()


def _extract_one(path: Path, raw: RawLog, sha: str, cfg: Config, warn: Callable[[str], None]) -> Extracted:
    lc = cfg.log
    roles = _roles(cfg)
    for w in raw.warnings:
        warn(w)
    refuse_time_mode(raw, lc.time)
    for role, (topic, key) in roles.items():
        where = key if key.endswith("_topic") else f"{key}.topic"
        if topic not in raw.topics:
            raise _topic_error(path, raw, topic, where, cfg)
        tm = raw.messages.get(topic)
        if tm is None or tm.count == 0:
            raise LogError(f"{path}: topic '{topic}' ({where}) has 0 messages; the {role} stream was not recorded")
    msgs = raw.messages
    cmd_fields = {a: getattr(lc.command, a) for a in ("x", "y")}  # both: the control frame rotates the pair
    ex = Extracted(path, raw, sha, extract_command(path, msgs[lc.command.topic], lc.time, cmd_fields,
                                                   lc.command.scale, "log.command"))
    if lc.pose is not None:
        ex.pose = extract_pose(path, msgs[lc.pose.topic], lc.time, "log.pose")
    else:
        assert lc.position is not None and lc.attitude is not None
        pc = lc.position
        ex.position = extract_fields(path, msgs[pc.topic], lc.time, {"x": pc.x, "y": pc.y, "z": pc.z}, "log.position",
                                     {"x": 1, "y": 1, "z": 1})
        ex.attitude = extract_fields(path, msgs[lc.attitude.topic], lc.time, {"q": lc.attitude.q}, "log.attitude", {"q": 4})
        ex.attitude.values = wxyz_to_xyzw(ex.attitude.values)
    if lc.velocity is not None:
        vc = lc.velocity
        if vc.x is None:
            ex.velocity = extract_velocity(path, msgs[vc.topic], lc.time, "log.velocity")
        else:
            ex.velocity = extract_fields(path, msgs[vc.topic], lc.time, {"x": vc.x, "y": vc.y, "z": vc.z},
                                         "log.velocity", {"x": 1, "y": 1, "z": 1})
    ab = lc.airborne
    if ab.enabled and ab.landed_topic is not None:
        ex.landed = extract_flag(path, msgs[ab.landed_topic], lc.time, ab.landed_field, "log.airborne.landed_field")
    ex.clock = clock_offsets(ex, ingest_settings(cfg), warn)
    return ex


# --------------------------------------------------------------------------- dataset.npz + dataset.json


SCHEMA = "tbmpc.dataset/1"


def json_path(npz_path: str | Path) -> Path:
    return Path(npz_path).with_suffix(".json")


def save_dataset(path: str | Path, ds: Dataset, inputs: Sequence[str | Path] = ()) -> None:
    """Write ``dataset.npz`` and ``dataset.json`` (atomically each; the JSON last)."""
    arrays: dict[str, np.ndarray] = {
        "t": ds.t.astype(float),
        "segment": ds.segment.astype(np.int64),
        "valid": ds.valid.astype(bool),
        "tau": np.array(ds.tau),
    }
    for a in ds.axes:
        arrays[f"X_{a}"] = ds.X[a].astype(float)
        arrays[f"U_{a}"] = ds.U[a].astype(float)
    for key, arr in ds.extra.items():
        arrays.setdefault(key, np.asarray(arr))
    write_npz_artifact(path, arrays)
    meta = dict(ds.meta)
    meta.update({"tau": ds.tau, "axes": ds.axes, "n_samples": int(len(ds.t)), "npz": Path(path).name})
    # the logs were hashed by ingest (meta["sources"]): do not read gigabytes twice
    known = {str(src["path"]): src["sha256"] for src in meta.get("sources", []) if "path" in src and "sha256" in src}
    write_json_artifact(json_path(path), SCHEMA, meta, inputs=[*inputs, path], known_sha256=known)


def _require_described(p: Path, meta: dict[str, Any]) -> None:
    """``dataset.json`` records the sha256 of the ``.npz`` it describes (an ``inputs`` entry named as
    its ``npz`` key): refuse it beside another one (a swapped or re-written ``.npz``)."""
    name = meta.get("npz")
    recorded = [i for i in meta.get("inputs") or [] if isinstance(i, dict) and Path(str(i.get("path", ""))).name == name]
    if recorded and recorded[-1].get("sha256") != sha256_file(p):
        raise ArtifactError(
            f"{json_path(p)}: describes another {name} than {p} (sha256 differs); ingest again, "
            f"or delete the stale {json_path(p).name}"
        )


def load_dataset(path: str | Path) -> Dataset:
    """Load and check a dataset; ``dataset.json`` beside it is read when present."""
    p = Path(path)
    z = load_npz(p, required=("t", "segment", "valid"))
    X, U = {}, {}
    for a in AXES:
        if f"X_{a}" in z:
            if f"U_{a}" not in z:
                raise ArtifactError(f"{p}: has 'X_{a}' but no 'U_{a}'")
            X[a] = np.asarray(z[f"X_{a}"], dtype=float)
            U[a] = np.asarray(z[f"U_{a}"], dtype=float)
    meta: dict[str, Any] = {}
    if json_path(p).is_file():
        meta = dict(load_json_artifact(json_path(p), SCHEMA).doc)
        _require_described(p, meta)
    if "tau" in z:
        tau = float(z["tau"])
    elif "tau" in meta:
        tau = float(meta["tau"])
    else:
        t = np.asarray(z["t"], dtype=float)
        tau = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if not tau > 0:
        raise ArtifactError(f"{p}: cannot tell the sampling period τ (array 'tau' missing or not > 0)")
    standard = {"t", "segment", "valid", "tau", *(f"{k}_{a}" for k in "XU" for a in AXES)}
    extra = {k: v for k, v in z.items() if k not in standard and v.shape == np.shape(z["t"])}
    return Dataset(t=np.asarray(z["t"], dtype=float), segment=np.asarray(z["segment"]).astype(np.int64),
                   valid=np.asarray(z["valid"]).astype(bool), X=X, U=U, tau=tau, meta=meta, path=p, extra=extra)
