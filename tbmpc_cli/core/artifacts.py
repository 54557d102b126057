"""The artifact layer: versioned JSON/NPZ files that stages exchange (docs/design.md §2).

Every JSON artifact is a mapping with

* ``schema`` — e.g. ``"tbmpc.model/1"``; a loader names the schema it expects;
* ``created_by`` — ``"tbmpc <version>"``;
* ``inputs`` — ``[{"path": ..., "sha256": ...}]`` for each file it was made from;
* ``checksum`` — sha256 of the canonical JSON of the document without this key,
  so a file edited by hand (or damaged) is refused on load.

Writes are atomic (temp file in the same folder, fsync, rename): a failed
command never leaves a partial file and never overwrites a good one. Loads are
defensive: size cap, strict JSON (NaN/Infinity refused, nesting and integer
length bounded), schema, checksum, and typed getters that check shape and
finiteness and name the file and key.

The output guard (:func:`guard_outputs`) is what every command runs before it
computes anything: an output path must not be any input of the command (the
same inode, so also through symbolic and hard links), must be absent or a
regular file (a folder for folder outputs), must end in the suffix of what is
written there, and no two outputs may be the same file. :func:`atomic_path`
repeats the regular-file rule for every writer: nothing but a regular file is
ever replaced. A write that fails on the disk (full, quota, read-only) becomes
one :class:`ArtifactError` line naming the file; the temporary file and any
folder the write created are removed. Temporary files are named
``.NAME.PID-XXXX.tmp``; one left behind by a killed process (``kill -9``) is
removed by the next write of the same target.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import threading
import json
import os
import shutil
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from tbmpc_cli import __version__
from tbmpc_cli.core.errors import ArtifactError

MAX_ARTIFACT_BYTES = 256 << 20
CREATED_BY = f"tbmpc {__version__}"
#: errno values of a write that failed on the disk, not in tbmpc: one line and exit 2
DISK_ERRNOS = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EFBIG, errno.EROFS,
                                    errno.EIO, errno.EACCES, errno.EPERM) if e is not None)


# --------------------------------------------------------------------------- hashing


def sha256_file(path: str | Path, stop: threading.Event | None = None) -> str:
    """sha256 of a file, or of a directory (e.g. a ROS 2 bag): every file by sorted relative path.
    With ``stop`` (hashing beside a reader, in a thread): "" as soon as it is set."""
    p = Path(path)
    h = hashlib.sha256()
    if p.is_dir():
        for f in sorted(q for q in p.rglob("*") if q.is_file()):
            h.update(str(f.relative_to(p)).encode() + b"\0")
            sub = sha256_file(f, stop)
            if not sub:
                return ""
            h.update(bytes.fromhex(sub))
        return h.hexdigest()
    with open(p, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            if stop is not None and stop.is_set():
                return ""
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


def describe_os_error(err: OSError) -> str:
    """A short reason for a failed write: the strerror, or for :class:`shutil.Error` (a copy of
    many files) the first file's reason and how many failed, never the whole list."""
    if isinstance(err, shutil.Error) and err.args and isinstance(err.args[0], list) and err.args[0]:
        entries = err.args[0]
        first = entries[0]
        why = str(first[-1]) if isinstance(first, tuple) else str(first)
        why = why.split("] ", 1)[-1].split(":", 1)[0] if why.startswith("[Errno") else why
        return why[:120] + (f" (and {len(entries) - 1} more files)" if len(entries) > 1 else "")
    if err.errno == errno.ENOSPC:
        return "no space left on the device"
    if err.errno == getattr(errno, "EDQUOT", -1):
        return "disk quota exceeded"
    return err.strerror or type(err).__name__


def is_disk_error(err: BaseException) -> bool:
    """A write error of the environment (full disk, quota, read-only, permission), not a bug."""
    return isinstance(err, shutil.Error) or (isinstance(err, OSError) and err.errno in DISK_ERRNOS)


def _pid_alive(pid: int) -> bool:
    """False only when no process ``pid`` exists (another user's process, or a pid out of range, counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        pass
    return True


def _remove_stale_temps(target: Path) -> None:
    """Remove ``.NAME.PID-*.tmp`` beside ``target`` left by a process that no longer runs (killed
    while writing), and a ``.NAME.old`` of an interrupted folder swap (put back when ``target`` is
    missing, since it then holds the last complete output)."""
    parent = target.parent
    if not parent.is_dir():
        return
    prefix = f".{target.name}."
    try:
        names = [q for q in parent.iterdir() if q.name.startswith(prefix)]
    except OSError:
        return
    for q in names:
        rest = q.name[len(prefix):]
        if rest == "old":
            with contextlib.suppress(OSError):
                if not target.exists() and not target.is_symlink():
                    q.rename(target)
                else:
                    _remove(q)
            continue
        if not rest.endswith(".tmp"):
            continue
        pid = rest.split("-", 1)[0]
        if pid.isdigit() and not _pid_alive(int(pid)) and int(pid) != os.getpid():
            with contextlib.suppress(OSError):
                _remove(q)


def _remove(q: Path) -> None:
    """Remove a file, a link or a whole folder."""
    if q.is_dir() and not q.is_symlink():
        shutil.rmtree(q)
    else:
        q.unlink()


def _cannot_write_here(name: str, target: Path, err: OSError) -> ArtifactError:
    """The error for a ``target`` that cannot be made: names the parent that is a file, if one is."""
    blocker = next((q for q in target.parents if q.exists() and not q.is_dir()), None)
    why = f"{blocker} is a file, not a folder" if blocker is not None else describe_os_error(err)
    return ArtifactError(f"{name}: cannot write here ({why}); give another output path")


def _refuse_non_regular(target: Path, directory: bool, option: str = "") -> None:
    """An existing ``target`` must be a regular file (``directory``: a folder); never replace a
    device node, FIFO, socket or a folder with a file (or a file with a folder)."""
    name = f"{option} {target}" if option else str(target)
    try:
        st = os.stat(target)
    except FileNotFoundError:
        if target.is_symlink():
            raise ArtifactError(f"{name}: is a broken symbolic link; remove it or give another output path "
                                "(nothing was written)") from None
        return
    except OSError as err:  # ENOTDIR: a parent is a file
        raise _cannot_write_here(name, target, err) from err
    if stat.S_ISDIR(st.st_mode):
        if not directory:
            raise ArtifactError(f"{name}: is a directory; give another output path, a file name (nothing was written)")
        return
    if directory:
        raise ArtifactError(f"{name}: is a file; give another output path, a folder (nothing was written)")
    if not stat.S_ISREG(st.st_mode):
        kind = ("a device node" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                else "not a regular file")
        raise ArtifactError(f"{name}: is {kind}; tbmpc replaces only regular files, give another output path "
                            "(nothing was written)")


@contextlib.contextmanager
def atomic_path(path: str | Path, *, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it over ``path``.

    On any exception the temporary file (or directory) is removed, every folder
    this call created for it is removed again, and ``path`` is left as it was.
    An existing ``path`` must be a regular file (``directory``: a folder). A
    write that fails on the disk (ENOSPC, EDQUOT, EROFS, ...) is re-raised as
    one :class:`ArtifactError` naming ``path``.
    """
    target = Path(path)
    _refuse_non_regular(target, directory)
    created: list[Path] = []  # folders made here, deepest first
    try:
        missing = [q for q in [target.parent, *target.parent.parents] if not q.exists()]
        target.parent.mkdir(parents=True, exist_ok=True)
        created = missing
        _remove_stale_temps(target)
        prefix = f".{target.name}.{os.getpid()}-"
        if directory:
            tmp = Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=target.parent))
            shutil.rmtree(tmp)  # the writer creates it (rosbags refuses an existing directory)
        else:
            fd, name = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=target.parent)
            os.close(fd)
            tmp = Path(name)
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; artifacts get the usual mode
    except OSError as err:  # a parent that is a file, no permission, a full disk ...
        _remove_created(created)
        raise _cannot_write_here(str(target), target, err) from err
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
    except BaseException as err:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        _remove_created(created)
        if is_disk_error(err):
            raise ArtifactError(f"{target}: cannot write ({describe_os_error(err)}); "  # type: ignore[arg-type]
                                "nothing was written, free space or give another output path") from err
        raise


def _remove_created(created: Sequence[Path]) -> None:
    """Remove the folders a failed write made (``created`` deepest first; only while empty)."""
    for q in created:
        try:
            q.rmdir()
        except OSError:
            break


@contextlib.contextmanager
def atomic_paths(*paths: str | Path) -> Iterator[list[Path]]:
    """:func:`atomic_path` for several files that belong together (e.g. report.md and report.html):
    every file is written to its temporary name first, and only when all of them are complete are
    they renamed into place, so a failure leaves none of the new files."""
    with contextlib.ExitStack() as stack:
        yield [stack.enter_context(atomic_path(p)) for p in paths]


# --------------------------------------------------------------------------- the output guard


@dataclass(frozen=True)
class Output:
    """One path a command writes, as :func:`guard_outputs` checks it.

    ``kind`` is ``"file"`` (one file, replaced by an atomic rename), ``"dir"`` (a folder
    replaced as a whole: the C code, a ROS 2 bag; an existing non-empty folder is replaced
    only when it holds ``marker``, i.e. tbmpc wrote it) or ``"into"`` (a folder the command
    writes the files ``files`` into, e.g. the figures). ``suffixes`` (lower case, with the
    dot) are the names allowed for a file; ``what`` says what is written there (for the message).
    """

    path: Path
    #: the command-line option (or config key) that named the path, for the messages
    option: str
    suffixes: tuple[str, ...] = ()
    what: str = ""
    kind: str = "file"
    marker: str | None = None
    files: tuple[str, ...] = ()


def out_file(path: str | Path | None, option: str, suffixes: str | Sequence[str], what: str) -> Output | None:
    """An :class:`Output` for a file (None for an option that was not given)."""
    if path is None:
        return None
    sfx = (suffixes,) if isinstance(suffixes, str) else tuple(suffixes)
    return Output(Path(path), option, tuple(x.lower() for x in sfx), what)


def out_dir(path: str | Path | None, option: str, what: str, *, marker: str | None = None,
            files: Sequence[str] = ()) -> Output | None:
    """An :class:`Output` for a folder: replaced as a whole (``marker``) or written into (``files``)."""
    if path is None:
        return None
    return Output(Path(path), option, (), what, "into" if files else "dir", marker, tuple(files))


def _identity(p: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(p)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _inside(p: Path, folder: Path) -> bool:
    try:
        Path(os.path.realpath(p)).relative_to(os.path.realpath(folder))
    except ValueError:
        return False
    return True


def guard_outputs(outputs: Iterable[Output | None], inputs: Iterable[str | Path | None], *,
                  descriptions: bool = True) -> None:
    """Refuse, before anything is computed, an output that would destroy or misplace something
    (the module docstring): any input of the command (same inode, through links; a folder output
    holding an input), an existing path that is not a regular file (a folder for folder outputs),
    a file name whose suffix is not that of what is written, a folder tbmpc did not write that a
    folder output would replace, and two outputs naming the same file. With ``descriptions``, the
    ``.json`` beside an input ``.npz`` (a dataset's description, read with it) is an input too. Raises
    :class:`ArtifactError` (exit 2) naming the option and the path; nothing has been written then."""
    outs = [o for o in outputs if o is not None]
    ins = [Path(p) for p in inputs if p is not None]
    if descriptions:
        ins += [p.with_suffix(".json") for p in ins if p.suffix == ".npz"]
    by_id: dict[tuple[int, int], Path] = {}
    for p in ins:
        ident = _identity(p)
        if ident is not None:
            by_id.setdefault(ident, p)
        if p.is_dir():  # a ROS 2 bag: its files are inputs too
            for q in p.rglob("*"):
                ident = _identity(q)
                if ident is not None and q.is_file():
                    by_id.setdefault(ident, q)
    files: list[tuple[Output, Path]] = []
    for o in outs:
        name = f"{o.option} {o.path}"
        if o.kind == "file":
            if o.suffixes and o.path.suffix.lower() not in o.suffixes:
                raise ArtifactError(f"{name}: {o.what} is written there, so the name must end in "
                                    f"{' or '.join(o.suffixes)}; give such a name (nothing was written)")
            _refuse_non_regular(o.path, False, o.option)
            files.append((o, o.path))
            continue
        _refuse_non_regular(o.path, True, o.option)
        ident = _identity(o.path)
        if ident is not None and ident in by_id:
            raise ArtifactError(f"{name}: is the input {by_id[ident]}; give another folder (nothing was written)")
        if o.kind == "dir":
            holds = next((p for p in ins if _inside(p, o.path)), None)
            if holds is not None:
                raise ArtifactError(f"{name}: holds the input {holds}, which replacing the folder would delete; "
                                    "give another folder (nothing was written)")
            if o.path.is_dir() and o.marker and not (o.path / o.marker).exists() and any(o.path.iterdir()):
                raise ArtifactError(f"{name}: is a folder tbmpc did not write (no {o.marker} in it) and would be "
                                    f"replaced as a whole by {o.what}; give a new or empty folder (nothing was written)")
        else:
            for f in o.files:
                q = o.path / f
                _refuse_non_regular(q, False, o.option)
                files.append((o, q))
    seen: dict[Any, tuple[Output, Path]] = {}
    for o, q in files:
        ident = _identity(q)
        if ident is not None and ident in by_id:
            raise ArtifactError(f"{o.option} {q}: is the input {by_id[ident]}"
                                f"{'' if str(by_id[ident]) == str(q) else ' (the same file)'}; writing "
                                f"{o.what} there would destroy it, give another output path (nothing was written)")
        for key in (os.path.realpath(q), ident):
            if key is None:
                continue
            if key in seen and seen[key][0] is not o:
                other, oq = seen[key]
                raise ArtifactError(f"{o.option} {q} and {other.option} {oq} are the same file; give each output "
                                    "its own path (nothing was written)")
            seen[key] = (o, q)


def write_json_artifact(
    path: str | Path,
    schema: str,
    payload: Mapping[str, Any],
    inputs: Sequence[str | Path] = (),
    known_sha256: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Write ``payload`` with the artifact header atomically; return the document written."""
    guard_outputs([Output(Path(path), "output", what="an artifact")], inputs, descriptions=False)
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
        try:
            value = float(raw)
        except OverflowError:
            raise self.error(key, "is out of the float range") from None
        if not np.isfinite(value):
            raise self.error(key, "must be finite")
        if positive and not value > 0:
            raise self.error(key, "must be > 0")
        return value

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
    except OverflowError:  # an integer beyond the float range (e.g. 10**400)
        raise fail("holds a number out of the float range") from None
    except (TypeError, ValueError, RecursionError):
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
    except RecursionError as err:  # [[[[...]]]] deeper than the parser's stack
        raise ArtifactError(f"{p}: JSON nested too deeply; not a tbmpc artifact (regenerate it)") from err
    except (UnicodeDecodeError, ValueError) as err:  # also an integer of more than 4300 digits
        raise ArtifactError(f"{p}: not valid JSON ({str(err)[:160]}); the file is truncated or damaged, "
                            "regenerate it") from err
    except OSError as err:
        raise ArtifactError(f"{p}: cannot read ({describe_os_error(err)})") from err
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
