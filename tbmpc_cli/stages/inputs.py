"""The inputs of identification and of ``tbmpc hull``: datasets (``.npz``) and logs (ingested on the fly), pooled.

``LOG-or-DATASET...`` arguments are told apart by suffix: ``.npz`` is a dataset
written by ``tbmpc ingest``; anything else is a flight log handed to
:func:`tbmpc_cli.stages.ingest.ingest_logs`. Several inputs are concatenated into
one :class:`~tbmpc_cli.logs.dataset.Dataset` with disjoint segment ids, so no
one-step pair ever straddles two files.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from tbmpc_cli.core.artifacts import sha256_file
from tbmpc_cli.core.config import Config
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.sweep import HullOptions
from tbmpc_cli.logs.dataset import AXES, Dataset
from tbmpc_cli.stages.ingest import load_dataset


def is_dataset(path: str | Path) -> bool:
    return Path(path).suffix.lower() == ".npz"


@dataclass(frozen=True)
class Source:
    """One thing an input was made from, by content: ``input`` (the argument), ``name`` (the log, the
    dataset file or its arrays) and ``sha256``."""

    input: str
    name: str
    sha256: str


def dataset_sources(ds: Dataset) -> list[Source]:
    """What a loaded dataset was made from: each log that ``dataset.json`` records (``sources``: path
    and sha256), the ``.npz`` file itself, and its arrays (sha256 of t, segment, valid, X and U per
    axis: a copy of the data re-saved under another name)."""
    where = str(ds.path or "dataset")
    out = []
    for src in ds.meta.get("sources") or [] if isinstance(ds.meta, dict) else []:
        if isinstance(src, dict) and isinstance(src.get("sha256"), str):
            out.append(Source(where, f"the log {src.get('path', '?')}", src["sha256"]))
    if ds.path is not None and Path(ds.path).is_file():
        out.append(Source(where, f"the dataset {ds.path}", sha256_file(ds.path)))
    h = hashlib.sha256()
    for arr in (ds.t, ds.segment, ds.valid, *(v for a in ds.axes for v in (ds.X[a], ds.U[a]))):
        a = np.ascontiguousarray(arr)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    out.append(Source(where, f"the arrays of {where}", h.hexdigest()))
    return out


def load_inputs(paths: Sequence[str | Path], cfg: Config | None, warn: Callable[[str], None] | None = None) -> Dataset:
    """Load datasets and ingest logs (needs ``cfg``; ingest warnings go to ``warn``); return them pooled."""
    return load_inputs_with_sources(paths, cfg, warn)[0]


def load_inputs_with_sources(paths: Sequence[str | Path], cfg: Config | None,
                             warn: Callable[[str], None] | None = None) -> tuple[Dataset, list[Source]]:
    """:func:`load_inputs`, and what the inputs were made from (:class:`Source`: the logs by the sha256
    that ingest recorded, each dataset file and its arrays). A log (or dataset) that two inputs hold
    is refused: pooled twice it would look like two flights that agree, and leaving one log out
    would still leave it in."""
    if not paths:
        raise IdentError("no input given; pass one or more flight logs or dataset .npz files")
    at = [i for i, p in enumerate(paths) if is_dataset(p)]
    datasets = [load_dataset(paths[i]) for i in at]
    sources = [(i, s) for i, d in zip(at, datasets) for s in dataset_sources(d)]
    log_at = [i for i, p in enumerate(paths) if not is_dataset(p)]
    if log_at:
        if cfg is None:
            raise IdentError(f"{paths[log_at[0]]}: not a dataset (.npz); this command reads datasets — run `tbmpc ingest` first")
        from tbmpc_cli.stages.ingest import ingest_logs
        ingested = ingest_logs([Path(paths[i]) for i in log_at], cfg, on_warning=warn)
        datasets.append(ingested)
        for i, src in zip(log_at, ingested.meta.get("sources") or []):
            if isinstance(src, dict) and isinstance(src.get("sha256"), str):
                sources.append((i, Source(str(paths[i]), f"the log {paths[i]}", src["sha256"])))
    first: dict[str, tuple[int, Source]] = {}
    for i, s in sources:
        j, f = first.setdefault(s.sha256, (i, s))
        if j != i:
            same = "" if f.name == s.name else f" ({f.name})"
            raise IdentError(f"{s.input}: holds {s.name}, which {f.input} holds already{same}, sha256 "
                             f"{s.sha256[:12]}; give each flight once")
    ds = concat_datasets(datasets)
    if cfg is not None and abs(ds.tau - cfg.tau) > 1e-9 * max(1.0, cfg.tau):
        where = ds.path or paths[0]
        raise IdentError(
            f"{where}: the data are sampled at τ = {ds.tau:g} s but the config {cfg.path or ''} says tau = {cfg.tau:g} s; "
            "re-ingest the logs with this config"
        )
    return ds, [s for _, s in sources]


def refuse_shared_sources(train: Sequence[Source], held: Sequence[Source]) -> None:
    """Refuse a holdout made (wholly or in part) of what W is made from, by content (sha256): its
    residuals would be counted against a hull that holds them."""
    known = {s.sha256: s for s in train}
    for h in held:
        t = known.get(h.sha256)
        if t is not None:
            same = h.name if h.name == t.name else f"{h.name} (= {t.name})"
            raise IdentError(f"holdout {h.input}: holds {same} of the training input {t.input} (sha256 "
                             f"{h.sha256[:12]}); a holdout must be a flight W is not made from: give another "
                             "log or dataset")


def concat_datasets(datasets: Sequence[Dataset]) -> Dataset:
    """Pool datasets with the same τ and axes; segment ids are offset so files never join."""
    if len(datasets) == 1:
        return datasets[0]
    first = datasets[0]
    for ds in datasets[1:]:
        if abs(ds.tau - first.tau) > 1e-9 * max(1.0, first.tau):
            raise IdentError(f"{ds.path}: τ = {ds.tau:g} s differs from {first.path} (τ = {first.tau:g} s); ingest all inputs with one config")
        if ds.axes != first.axes:
            raise IdentError(f"{ds.path}: axes {ds.axes} differ from {first.path} ({first.axes}); ingest all inputs with one config")
    segs, offset = [], 0
    for ds in datasets:
        seg = ds.segment - (ds.segment.min() if len(ds.segment) else 0)
        segs.append(seg + offset)
        offset += int(seg.max()) + 1 if len(seg) else 0
    return Dataset(
        t=np.concatenate([ds.t for ds in datasets]),
        segment=np.concatenate(segs),
        valid=np.concatenate([ds.valid for ds in datasets]),
        X={a: np.vstack([ds.X[a] for ds in datasets]) for a in first.axes},
        U={a: np.concatenate([ds.U[a] for ds in datasets]) for a in first.axes},
        tau=first.tau,
        meta={"sources": [str(ds.path) for ds in datasets]},
        path=None,
    )


def select_axes(ds: Dataset, cfg: Config | None, axis: str | None) -> list[str]:
    """The axes whose data are pooled: ``axis`` alone, else the config's axes present in the data."""
    where = ds.path or "dataset"
    if axis is not None:
        if axis not in AXES:
            raise IdentError(f"--axis {axis!r}: expected x or y")
        if axis not in ds.X:
            raise IdentError(f"{where}: has no data for axis '{axis}' (it has {', '.join(ds.axes)})")
        return [axis]
    wanted = list(cfg.axes) if cfg is not None else ds.axes
    axes = [a for a in wanted if a in ds.X]
    if not axes:
        raise IdentError(f"{where}: none of the configured axes {wanted} is in the data (it has {', '.join(ds.axes)})")
    return axes


def provenance(inputs: Sequence[str | Path], cfg: Config | None) -> list[str | Path]:
    """The inputs of an artifact's provenance: the input files and the config file."""
    return [*inputs, *([cfg.path] if cfg is not None and cfg.path and Path(cfg.path).is_file() else [])]


def hull_options(
    cfg: Config, trim_quantile: float | None = None, inflate: Sequence[float] | None = None, coverage: float | None = None
) -> HullOptions:
    """How W is made, from ``identification`` in the config; an explicit ``inflate`` overrides the
    config's coverage and vice versa."""
    ic = cfg.identification
    q = ic.trim_quantile if trim_quantile is None else float(trim_quantile)
    m = ic.inflate if inflate is None else tuple(float(v) for v in np.broadcast_to(np.asarray(inflate, float), (3,)))
    p = coverage if coverage is not None else (ic.coverage if inflate is None else None)
    if coverage is not None and inflate is None:
        m = (0.0, 0.0, 0.0)
    return HullOptions(trim_quantile=q, inflate=tuple(m), coverage=p)  # type: ignore[arg-type]
