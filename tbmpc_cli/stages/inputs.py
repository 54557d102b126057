"""The inputs of identification and of ``tbmpc hull``: datasets (``.npz``) and logs (ingested on the fly), pooled.

``LOG-or-DATASET...`` arguments are told apart by suffix: ``.npz`` is a dataset
written by ``tbmpc ingest``; anything else is a flight log handed to
:func:`tbmpc_cli.stages.ingest.ingest_logs`. Several inputs are concatenated into
one :class:`~tbmpc_cli.logs.dataset.Dataset` with disjoint segment ids, so no
one-step pair ever straddles two files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from tbmpc_cli.core.config import Config
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.sweep import HullOptions
from tbmpc_cli.logs.dataset import AXES, Dataset
from tbmpc_cli.stages.ingest import load_dataset


def is_dataset(path: str | Path) -> bool:
    return Path(path).suffix.lower() == ".npz"


def load_inputs(paths: Sequence[str | Path], cfg: Config | None, warn: Callable[[str], None] | None = None) -> Dataset:
    """Load datasets and ingest logs (needs ``cfg``; ingest warnings go to ``warn``); return them pooled."""
    if not paths:
        raise IdentError("no input given; pass one or more flight logs or dataset .npz files")
    datasets = [load_dataset(p) for p in paths if is_dataset(p)]
    logs = [Path(p) for p in paths if not is_dataset(p)]
    if logs:
        if cfg is None:
            raise IdentError(f"{logs[0]}: not a dataset (.npz); this command reads datasets — run `tbmpc ingest` first")
        from tbmpc_cli.stages.ingest import ingest_logs
        datasets.append(ingest_logs(logs, cfg, on_warning=warn))
    ds = concat_datasets(datasets)
    if cfg is not None and abs(ds.tau - cfg.tau) > 1e-9 * max(1.0, cfg.tau):
        where = ds.path or paths[0]
        raise IdentError(
            f"{where}: the data are sampled at τ = {ds.tau:g} s but the config {cfg.path or ''} says tau = {cfg.tau:g} s; "
            "re-ingest the logs with this config"
        )
    return ds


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
