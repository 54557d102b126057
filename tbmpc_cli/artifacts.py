"""The artifact layer: versioned JSON/NPZ files that stages exchange (DESIGN.md §2).

Every JSON artifact is a mapping with

* ``schema`` — e.g. ``"tbmpc.model/1"``; a loader names the schema it expects;
* ``created_by`` — ``"tbmpc <version>"``;
* ``inputs`` — ``[{"path": ..., "sha256": ...}]`` for each file it was made from;
* ``checksum`` — sha256 of the canonical JSON of the document without this key,
  so a file edited by hand (or damaged) is refused on load.

Writes are atomic (temp file in the same folder, fsync, rename): a failed
command never leaves a partial file and never overwrites a good one. Loads are
defensive: size cap, strict JSON (NaN/Infinity refused), schema, checksum, and
typed getters that check shape and finiteness and name the file and key.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from tbmpc_cli import __version__
from tbmpc_cli.errors import ArtifactError

MAX_ARTIFACT_BYTES = 256 << 20
CREATED_BY = f"tbmpc {__version__}"


# --------------------------------------------------------------------------- hashing


def sha256_file(path: str | Path) -> str:
    """sha256 of a file, or of a directory (e.g. a ROS 2 bag): every file by sorted relative path."""
    p = Path(path)
    h = hashlib.sha256()
    if p.is_dir():
        for f in sorted(q for q in p.rglob("*") if q.is_file()):
            h.update(str(f.relative_to(p)).encode() + b"\0")
            h.update(bytes.fromhex(sha256_file(f)))
        return h.hexdigest()
    with open(p, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def input_record(paths: Sequence[str | Path], known: Mapping[str, str] | None = None) -> list[dict[str, str]]:
    """The ``inputs`` entry of an artifact: path and sha256 of each input file (a hash already
    computed for a path, given in ``known``, is reused rather than computed again)."""
    known = known or {}
    return [{"path": str(p), "sha256": known.get(str(p)) or sha256_file(p)} for p in paths]


def _canonical(doc: Mapping[str, Any]) -> bytes:
    body = {k: v for k, v in doc.items() if k != "checksum"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def to_jsonable(value: Any) -> Any:
    """numpy arrays and scalars to plain lists and numbers (recursively)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    return value


# --------------------------------------------------------------------------- atomic writes


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path, *, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it over ``path``.

    On any exception the temporary file (or directory) is removed and ``path``
    is left as it was.
    """
    target = Path(path)
    if target.exists() and target.is_dir() != directory:
        what = "a directory" if target.is_dir() else "a file"
        raise ArtifactError(f"{target}: is {what}; give another output path (nothing was written)")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        if directory:
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
            shutil.rmtree(tmp)  # the writer creates it (rosbags refuses an existing directory)
        else:
            fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            os.close(fd)
            tmp = Path(name)
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; artifacts get the usual mode
    except OSError as err:  # a parent that is a file, no permission, ...
        blocker = next((q for q in target.parents if q.exists() and not q.is_dir()), None)
        why = f"{blocker} is a file, not a folder" if blocker is not None else err.strerror or str(err)
        raise ArtifactError(f"{target}: cannot write here ({why}); give another output path") from err
    try:
        yield tmp
        if directory:
            if target.exists():
                old = target.with_name(f".{target.name}.old")
                shutil.rmtree(old, ignore_errors=True)
                target.rename(old)
                tmp.rename(target)
                shutil.rmtree(old, ignore_errors=True)
            else:
                tmp.rename(target)
        else:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, target)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise


def write_json_artifact(
    path: str | Path,
    schema: str,
    payload: Mapping[str, Any],
    inputs: Sequence[str | Path] = (),
    known_sha256: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Write ``payload`` with the artifact header atomically; return the document written."""
    doc: dict[str, Any] = {"schema": schema, "created_by": CREATED_BY, "inputs": input_record(inputs, known_sha256)}
    doc.update(to_jsonable(dict(payload)))
    try:
        doc["checksum"] = hashlib.sha256(_canonical(doc)).hexdigest()
    except ValueError as err:  # NaN or Inf in the payload: a bug upstream, never written
        raise ArtifactError(f"{path}: refusing to write an artifact with NaN or Inf ({err})") from err
    text = json.dumps(doc, indent=1, allow_nan=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return doc


def write_npz_artifact(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write arrays to ``.npz`` atomically (never pickled: object arrays are refused)."""
    for key, arr in arrays.items():
        if np.asarray(arr).dtype == object:
            raise ArtifactError(f"{path}: array '{key}' has dtype object; refusing to pickle")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})


# --------------------------------------------------------------------------- loading


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


class Artifact(Mapping[str, Any]):
    """A loaded, schema-checked JSON artifact with typed getters naming file and key."""

    def __init__(self, path: Path, doc: dict[str, Any]):
        self.path = path
        self.doc = doc

    def __getitem__(self, key: str) -> Any:
        if key not in self.doc:
            raise ArtifactError(f"{self.path}: missing key '{key}'; regenerate the file with the stage that makes it")
        return self.doc[key]

    def __contains__(self, key: object) -> bool:
        return key in self.doc

    def get(self, key: str, default: Any = None) -> Any:
        return self.doc.get(key, default)

    def __iter__(self):
        return iter(self.doc)

    def __len__(self) -> int:
        return len(self.doc)

    @property
    def schema(self) -> str:
        return self.doc["schema"]

    def error(self, key: str, msg: str) -> ArtifactError:
        return ArtifactError(f"{self.path}: key '{key}': {msg}")

    def array(self, key: str, shape: Sequence[int | None] | None = None, value: Any = None) -> np.ndarray:
        """A finite float array at ``key`` (or the given ``value`` reported as ``key``), shape-checked
        (``None`` in ``shape`` is any length)."""
        raw = self[key] if value is None else value
        return check_array(raw, shape, lambda msg: self.error(key, msg))

    def number(self, key: str, *, positive: bool = False) -> float:
        raw = self[key]
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise self.error(key, f"expected a number, got {type(raw).__name__}")
        if positive and not raw > 0:
            raise self.error(key, "must be > 0")
        return float(raw)

    def integer(self, key: str, *, minimum: int | None = None) -> int:
        raw = self[key]
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.error(key, f"expected an integer, got {type(raw).__name__}")
        if minimum is not None and raw < minimum:
            raise self.error(key, f"must be >= {minimum}")
        return raw

    def mapping(self, key: str) -> dict[str, Any]:
        raw = self[key]
        if not isinstance(raw, dict):
            raise self.error(key, f"expected a mapping, got {type(raw).__name__}")
        return raw


def check_array(raw: Any, shape: Sequence[int | None] | None, fail) -> np.ndarray:
    """Convert ``raw`` to a finite float array and check its shape; ``fail(msg)`` makes the error."""
    try:
        arr = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise fail("expected a numeric array (nested lists of numbers)") from None
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, arr.shape))
        if not ok:
            want = "×".join("n" if s is None else str(s) for s in shape)
            raise fail(f"expected shape {want}, got {'×'.join(map(str, arr.shape)) or 'scalar'}")
    if not np.all(np.isfinite(arr)):
        raise fail("contains NaN or Inf")
    return arr


def load_json_artifact(path: str | Path, schema: str | Sequence[str]) -> Artifact:
    """Load a JSON artifact and check size, strict JSON, ``schema`` (a name or names) and checksum.

    Raises :class:`ArtifactError` with the file and the problem. A document
    without ``checksum`` is accepted (hand-written inputs, see the README); one
    whose checksum does not match its content is refused.
    """
    p = Path(path)
    schemas = [schema] if isinstance(schema, str) else list(schema)
    if not p.is_file():
        raise ArtifactError(f"{p}: file not found")
    if p.stat().st_size > MAX_ARTIFACT_BYTES:
        raise ArtifactError(f"{p}: larger than {MAX_ARTIFACT_BYTES >> 20} MiB; not a tbmpc artifact")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError) as err:
        raise ArtifactError(f"{p}: not valid JSON ({err}); the file is truncated or damaged, regenerate it") from err
    if not isinstance(doc, dict):
        raise ArtifactError(f"{p}: expected a JSON object at the top level")
    found = doc.get("schema")
    if found not in schemas:
        if isinstance(found, str) and found.split("/")[0] in {s.split("/")[0] for s in schemas}:
            raise ArtifactError(f"{p}: schema '{found}' is not supported (expected {' or '.join(schemas)}); regenerate it")
        raise ArtifactError(f"{p}: key 'schema': expected {' or '.join(schemas)}, got {found!r}; wrong file?")
    if "checksum" in doc:
        try:
            actual = hashlib.sha256(_canonical(doc)).hexdigest()
        except ValueError as err:  # a number JSON reads as inf (e.g. 1e999) cannot match a checksum
            raise ArtifactError(
                f"{p}: holds a number out of the float range (e.g. 1e999); the file is edited or damaged, regenerate it"
            ) from err
        if actual != doc["checksum"]:
            raise ArtifactError(f"{p}: content does not match its recorded checksum (edited or damaged); regenerate it")
    return Artifact(p, doc)


def load_npz(path: str | Path, required: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Load an ``.npz`` safely (``allow_pickle=False``) and check that ``required`` keys exist."""
    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"{p}: file not found")
    if p.stat().st_size > MAX_ARTIFACT_BYTES * 4:
        raise ArtifactError(f"{p}: larger than {MAX_ARTIFACT_BYTES * 4 >> 20} MiB")
    try:
        with np.load(p, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except Exception as err:  # zipfile.BadZipFile, ValueError (pickled), OSError, EOFError
        raise ArtifactError(f"{p}: not a readable .npz ({err}); regenerate it") from err
    missing = [k for k in required if k not in out]
    if missing:
        raise ArtifactError(f"{p}: missing array '{missing[0]}'; regenerate it")
    return out
