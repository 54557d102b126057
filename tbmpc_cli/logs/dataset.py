"""The ingested dataset: ``dataset.npz`` (arrays) + ``dataset.json`` (metadata), docs/design.md §2.

Arrays on the uniform τ grid: for each axis ``a``: ``X_a`` (K×3: position,
velocity, tilt) and ``U_a`` (K); shared ``t`` (K, seconds from the grid start),
``segment`` (K, int, a new id after every gap) and ``valid`` (K, bool: usable
for identification). A residual k uses samples k and k+1 only when both are
valid and in the same segment (:meth:`Dataset.pair_mask`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tbmpc_cli.core.artifacts import (
    ArtifactError,
    load_json_artifact,
    load_npz,
    sha256_file,
    write_json_artifact,
    write_npz_artifact,
)

SCHEMA = "tbmpc.dataset/1"
AXES = ("x", "y")


@dataclass
class Dataset:
    t: np.ndarray
    segment: np.ndarray
    valid: np.ndarray
    X: dict[str, np.ndarray]
    U: dict[str, np.ndarray]
    tau: float
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    #: further (K,) arrays saved beside the standard keys, e.g. ``flags`` (bitmask, tbmpc_cli.logs.flags)
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        where = str(self.path) if self.path else "dataset"
        if self.segment.shape != (n,) or self.valid.shape != (n,):
            raise ArtifactError(f"{where}: 't', 'segment' and 'valid' must have the same length")
        if not self.X:
            raise ArtifactError(f"{where}: no axis arrays (X_x/U_x, X_y/U_y)")
        for a in self.X:
            if self.X[a].shape != (n, 3):
                raise ArtifactError(f"{where}: 'X_{a}' must be {n}×3, got {self.X[a].shape}")
            if self.U[a].shape != (n,):
                raise ArtifactError(f"{where}: 'U_{a}' must have length {n}, got {self.U[a].shape}")
            if not (np.all(np.isfinite(self.X[a])) and np.all(np.isfinite(self.U[a]))):
                raise ArtifactError(f"{where}: 'X_{a}' or 'U_{a}' contains NaN or Inf")

    @property
    def axes(self) -> list[str]:
        return [a for a in AXES if a in self.X]

    def pair_mask(self) -> np.ndarray:
        """(K−1,) bool: residual k (samples k, k+1) is usable."""
        return self.valid[:-1] & self.valid[1:] & (self.segment[:-1] == self.segment[1:])

    def pairs(self, axes: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stacked usable one-step pairs over ``axes``: (X_k (m×3), U_k (m,), X_{k+1} (m×3))."""
        mask = self.pair_mask()
        xs, us, xn = [], [], []
        for a in axes or self.axes:
            xs.append(self.X[a][:-1][mask])
            us.append(self.U[a][:-1][mask])
            xn.append(self.X[a][1:][mask])
        return np.vstack(xs), np.concatenate(us), np.vstack(xn)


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
    return Dataset(
        t=np.asarray(z["t"], dtype=float),
        segment=np.asarray(z["segment"]).astype(np.int64),
        valid=np.asarray(z["valid"]).astype(bool),
        X=X,
        U=U,
        tau=tau,
        meta=meta,
        path=p,
        extra=extra,
    )
