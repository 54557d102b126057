"""Tampered or mismatched artifacts for every stage input (docs/design.md §2).

Each stage's input artifact — made by the real stages on the bundled logs
(:func:`robustness_helpers.pristine_build`) — is damaged in one way (truncated,
edited without its checksum, another artifact's content, a non-finite value,
a wrong shape, a pickle in the ``.npz``, a directory in its place) and handed to
every command that reads it. The command must exit 2 with exactly one
``error:`` line naming the file (and the key where one is to blame), print no
traceback, and leave the artifact already at ``--out`` byte-identical with no
temporary file beside it.
"""

from __future__ import annotations

import re
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from robustness_helpers import (
    CONFIG,
    LOGS,
    assert_untouched,
    assert_user_error,
    canonical_checksum,
    digest_tree,
    invoke,
    pristine_build,
    temp_leftovers,
)

# --------------------------------------------------------------------------- consumers


@dataclass(frozen=True)
class Consumer:
    """A command reading some artifacts of a build folder ``d`` and writing ``out`` into it."""

    name: str
    needs: tuple[str, ...]
    out: str
    args: Callable[[Path], list[Any]]


CONSUMERS = {
    "identify": Consumer("identify", ("dataset.npz", "dataset.json", "model.json"), "model.json",
                         lambda d: ["identify", d / "dataset.npz", "--config", CONFIG, "--out", d / "model.json"]),
    "sweep": Consumer("sweep", ("dataset.npz", "dataset.json", "sweep.json", "model.json"), "sweep.json",
                      lambda d: ["sweep-alpha-beta", d / "dataset.npz", "--config", CONFIG, "--out", d / "sweep.json",
                                 "--model-out", d / "model.json", "--alpha-grid", "0.94,0.95,2", "--beta-grid", "0.9,0.91,2"]),
    "hull": Consumer("hull", ("dataset.npz", "dataset.json", "model.json", "disturbance.json"), "disturbance.json",
                     lambda d: ["hull", d / "dataset.npz", "--model", d / "model.json", "--config", CONFIG,
                                "--out", d / "disturbance.json"]),
    "sets": Consumer("sets", ("model.json", "disturbance.json", "sets.json"), "sets.json",
                     lambda d: ["sets", "--model", d / "model.json", "--disturbance", d / "disturbance.json",
                                "--config", CONFIG, "--out", d / "sets.json"]),
    "export": Consumer("export", ("sets.json", "controller.json"), "controller.json",
                       lambda d: ["export", "--sets", d / "sets.json", "--config", CONFIG, "--out", d / "controller.json"]),
    "replay": Consumer("replay", ("validation.mcap", "controller.json", "replay.json"), "replay.json",
                       lambda d: ["replay", d / "validation.mcap", "--controller", d / "controller.json",
                                  "--config", CONFIG, "--out", d / "replay.json"]),
    "simulate": Consumer("simulate", ("controller.json", "validation.mcap"), "validation.mcap",
                         lambda d: ["simulate", "--config", CONFIG, "--scenario", "validation", "--duration", "2",
                                    "--controller", d / "controller.json", "--out", d / "validation.mcap"]),
    "report": Consumer("report", ("model.json", "sweep.json", "heatmap.png", "disturbance.json", "sets.json",
                                  "controller.json", "replay.json", "figures", "report.md", "report.html"), "report.md",
                       lambda d: ["report", d, "--out", d / "report.md"]),
}

#: artifact -> the commands that read it
READERS = {
    "model.json": ("hull", "sets", "report"),
    "disturbance.json": ("sets", "report"),
    "dataset.npz": ("identify", "sweep", "hull"),
    "sweep.json": ("report",),
    "sets.json": ("export", "report"),
    "controller.json": ("replay", "simulate", "report"),
    "replay.json": ("report",),
}
#: where in each JSON artifact a number is damaged (its shape or finiteness); the error must name the top key
TARGET: dict[str, tuple[Any, ...]] = {
    "model.json": ("A", 1, 2),
    "disturbance.json": ("W", "H", 0, 0),
    "sweep.json": ("cells", 3, "A", 0, 1),
    "sets.json": ("AK", 2, 0),
    "controller.json": ("A", 0, 1),
    "replay.json": ("tube", "inside"),
}
#: another artifact's content, for "wrong schema" (e.g. a model.json passed as --sets)
IMPOSTOR = {
    "model.json": "disturbance.json",
    "disturbance.json": "model.json",
    "sweep.json": "model.json",
    "sets.json": "model.json",
    "controller.json": "sets.json",
    "replay.json": "sets.json",
}


def stage(tmp: Path, consumer: Consumer) -> Path:
    """Copy the consumer's inputs and its current output from the pristine build into ``tmp``."""
    src = pristine_build()
    for n in consumer.needs:
        if (src / n).is_dir():
            shutil.copytree(src / n, tmp / n)
        else:
            shutil.copy2(src / n, tmp / n)
    return tmp


# --------------------------------------------------------------------------- tampering (JSON)


_canonical_checksum = canonical_checksum


def _set(doc: Any, path: tuple, new: Any) -> None:
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = new


def _get(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def truncated(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    return ("not valid JSON",)


def edited(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """One number changed by hand; the checksum no longer matches."""
    doc = json.loads(p.read_text())
    _set(doc, where, _get(doc, where) + 1)
    p.write_text(json.dumps(doc, indent=1))
    return ("checksum",)


def not_finite(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """A hand-written copy (no checksum, which the loaders accept) with 1e999 (= inf) at ``where``."""
    doc = json.loads(p.read_text())
    doc.pop("checksum")
    _set(doc, where, 424242.25)
    text = json.dumps(doc, indent=1)
    assert text.count("424242.25") == 1
    p.write_text(text.replace("424242.25", "1e999"))
    return (f"'{where[0]}",)


def not_finite_signed(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """1e999 (= inf) written over a number while the old checksum stays: refused, never a crash."""
    text = p.read_text()
    doc = json.loads(text)
    _set(doc, where, 424242.25)
    text = json.dumps(doc, indent=1)
    p.write_text(text.replace("424242.25", "1e999"))
    return ("1e999",)


def nan_token(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """A bare NaN (not JSON) at ``where``."""
    doc = json.loads(p.read_text())
    _set(doc, where, float("nan"))
    p.write_text(json.dumps(doc, indent=1))
    return ("NaN",)


def wrong_shape(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """The list holding the number at ``where`` loses its last entry (a number: becomes a pair);
    re-signed, so only the loader's shape check can catch it."""
    doc = json.loads(p.read_text())
    holder = _get(doc, where[:-1])
    if isinstance(holder, list):
        holder.pop()
    else:
        holder[where[-1]] = [holder[where[-1]]] * 2
    doc["checksum"] = _canonical_checksum(doc)
    p.write_text(json.dumps(doc, indent=1))
    return (f"'{where[0]}",)


def wrong_schema(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    shutil.copy2(pristine_build() / IMPOSTOR[p.name], p)
    return ("schema",)


def _replace_number(p: Path, where: tuple[Any, ...], token: str, keep_checksum: bool) -> None:
    doc = json.loads(p.read_text())
    if not keep_checksum:
        doc.pop("checksum")
    _set(doc, where, 424242.25)
    text = json.dumps(doc, indent=1)
    assert text.count("424242.25") == 1
    p.write_text(text.replace("424242.25", token))


def deep_nesting(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """A number replaced by a list nested 100 000 levels deep (the JSON parser's stack overflows)."""
    _replace_number(p, where, "[" * 100_000 + "]" * 100_000, keep_checksum=True)
    return ("nested too deeply",)


def long_integer(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """A 5000-digit integer: beyond Python's limit for converting digits to int."""
    _replace_number(p, where, "9" * 5000, keep_checksum=True)
    return ("not valid JSON", "4300 digits")


def huge_integer(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    """A hand-written copy (no checksum) with a 400-digit integer: readable, but beyond the float range."""
    _replace_number(p, where, "1" + "0" * 400, keep_checksum=False)
    return (f"'{where[0]}",)


def directory(p: Path, where: tuple[Any, ...]) -> tuple[str, ...]:
    p.unlink()
    p.mkdir()
    (p / "x").write_text("not an artifact")
    return ()


JSON_TAMPERS = {f.__name__: f for f in (truncated, edited, not_finite, not_finite_signed, nan_token, wrong_shape,
                                        wrong_schema, directory, deep_nesting, long_integer, huge_integer)}

#: controller.json must carry its checksum (only tbmpc export writes one): a hand-written copy is refused as such
NEEDLE_OVERRIDE = {("controller.json", "not_finite"): ("checksum",), ("controller.json", "huge_integer"): ("checksum",)}
#: the report states an unreadable *optional* artifact in the report and goes on (tbmpc_cli.stages.report,
#: tests/test_report.py); only sets.json and replay.json are required
REPORT_OPTIONAL = ("model.json", "disturbance.json", "sweep.json", "controller.json")

JSON_CASES = [(art, reader, t) for art, readers in READERS.items() if art != "dataset.npz"
              for reader in readers for t in JSON_TAMPERS if not (reader == "report" and art in REPORT_OPTIONAL)]


@pytest.mark.parametrize("artifact,reader,tamper", JSON_CASES, ids=["-".join(c) for c in JSON_CASES])
def test_tampered_json_artifact(tmp_path: Path, artifact: str, reader: str, tamper: str) -> None:
    consumer = CONSUMERS[reader]
    d = stage(tmp_path, consumer)
    out = d / consumer.out
    before = out.read_bytes()
    needles = JSON_TAMPERS[tamper](d / artifact, TARGET[artifact])
    r = invoke(*consumer.args(d))
    assert_user_error(r, str(d / artifact), *NEEDLE_OVERRIDE.get((artifact, tamper), needles))
    assert_untouched(out, before)


#: the report checks model, disturbance and controller with their stages' loaders; of sweep.json only the
#: schema and checksum: a hand-written (checksum-free) or re-signed sweep.json with a bad number is shown as it is
REPORT_CASES = [(art, t) for art in REPORT_OPTIONAL for t in JSON_TAMPERS
                if not (art == "sweep.json" and t in ("not_finite", "wrong_shape", "huge_integer"))]


@pytest.mark.parametrize("artifact,tamper", REPORT_CASES, ids=["-".join(c) for c in REPORT_CASES])
def test_report_states_a_damaged_optional_artifact(tmp_path: Path, artifact: str, tamper: str) -> None:
    """Exit 0, no traceback, and the report says why the file is not used (the reason of the loader)."""
    consumer = CONSUMERS["report"]
    d = stage(tmp_path, consumer)
    needles = JSON_TAMPERS[tamper](d / artifact, TARGET[artifact])
    r = invoke(*consumer.args(d), "--json")
    assert r.exit_code == 0, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr
    why = json.loads(r.stdout)["missing"][artifact]
    needles = NEEDLE_OVERRIDE.get((artifact, tamper), needles)
    assert why.startswith("unreadable:") and all(n in why for n in needles), why
    assert why in (d / "report.md").read_text()
    assert not temp_leftovers(d)


# --------------------------------------------------------------------------- tampering (dataset.npz + dataset.json)


def _resave(p: Path, change: Callable[[dict[str, np.ndarray]], None], keep_meta: bool = False) -> None:
    """Rewrite the .npz with ``change`` applied; by default as a hand-made dataset (no dataset.json,
    which the loader accepts) so that the array checks themselves are exercised."""
    with np.load(p, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    with open(p, "wb") as fh:
        np.savez(fh, **arrays)
    if not keep_meta:
        p.with_suffix(".json").unlink()


def npz_truncated(d: Path) -> tuple[str, tuple[str, ...]]:
    p = d / "dataset.npz"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    return "dataset.npz", ("not a readable .npz",)


def npz_pickle(d: Path) -> tuple[str, tuple[str, ...]]:
    """An object array (pickled) among the arrays: must be refused, never unpickled."""
    _resave(d / "dataset.npz", lambda a: a.update(evil=np.array([{"__reduce__": "os.system"}], dtype=object)))
    return "dataset.npz", ("not a readable .npz",)


def npz_nan(d: Path) -> tuple[str, tuple[str, ...]]:
    def change(a: dict[str, np.ndarray]) -> None:
        a["X_x"] = a["X_x"].copy()
        a["X_x"][10, 1] = np.nan
    _resave(d / "dataset.npz", change)
    return "dataset.npz", ("'X_x'", "NaN")


def npz_shape(d: Path) -> tuple[str, tuple[str, ...]]:
    _resave(d / "dataset.npz", lambda a: a.update(X_y=a["X_y"][:, :2]))
    return "dataset.npz", ("'X_y'",)


def npz_length(d: Path) -> tuple[str, tuple[str, ...]]:
    _resave(d / "dataset.npz", lambda a: a.update(valid=a["valid"][:-5]))
    return "dataset.npz", ("'valid'",)


def npz_missing_key(d: Path) -> tuple[str, tuple[str, ...]]:
    _resave(d / "dataset.npz", lambda a: a.pop("segment"))
    return "dataset.npz", ("'segment'",)


def npz_swapped(d: Path) -> tuple[str, tuple[str, ...]]:
    """A valid .npz that is not the one dataset.json describes (one sample less valid)."""
    def change(a: dict[str, np.ndarray]) -> None:
        a["valid"] = a["valid"].copy()
        a["valid"][7] = not a["valid"][7]
    _resave(d / "dataset.npz", change, keep_meta=True)
    return "dataset.json", ("describes another dataset.npz", "sha256")


def npz_directory(d: Path) -> tuple[str, tuple[str, ...]]:
    (d / "dataset.npz").unlink()
    (d / "dataset.npz").mkdir()
    return "dataset.npz", ()


def meta_edited(d: Path) -> tuple[str, tuple[str, ...]]:
    edited(d / "dataset.json", ("n_samples",))
    return "dataset.json", ("checksum",)


def meta_truncated(d: Path) -> tuple[str, tuple[str, ...]]:
    truncated(d / "dataset.json", ())
    return "dataset.json", ("not valid JSON",)


def meta_wrong_schema(d: Path) -> tuple[str, tuple[str, ...]]:
    shutil.copy2(pristine_build() / "model.json", d / "dataset.json")
    return "dataset.json", ("schema",)


NPZ_TAMPERS = {f.__name__: f for f in (npz_truncated, npz_pickle, npz_nan, npz_shape, npz_length, npz_missing_key,
                                       npz_swapped, npz_directory, meta_edited, meta_truncated, meta_wrong_schema)}
NPZ_CASES = [(reader, t) for reader in READERS["dataset.npz"] for t in NPZ_TAMPERS]


@pytest.mark.parametrize("reader,tamper", NPZ_CASES, ids=["-".join(c) for c in NPZ_CASES])
def test_tampered_dataset(tmp_path: Path, reader: str, tamper: str) -> None:
    consumer = CONSUMERS[reader]
    d = stage(tmp_path, consumer)
    out = d / consumer.out
    before = out.read_bytes()
    name, needles = NPZ_TAMPERS[tamper](d)
    r = invoke(*consumer.args(d))
    assert_user_error(r, str(d / name), *needles)
    assert_untouched(out, before)


def test_pickle_in_npz_is_never_unpickled(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The object array above would run code when unpickled: prove no unpickling happens at all."""
    import pickle

    consumer = CONSUMERS["identify"]
    d = stage(tmp_path, consumer)
    npz_pickle(d)

    def refuse(*a: Any, **k: Any) -> None:
        raise AssertionError("tbmpc unpickled an array of a dataset")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    assert_user_error(invoke(*consumer.args(d)), str(d / "dataset.npz"))


# --------------------------------------------------------------------------- mismatched (valid, but not together)


def test_sets_from_another_config_refused_by_export(tmp_path: Path) -> None:
    """sets.json designed with one K, exported with a config holding another: exit 2 naming both."""
    import yaml

    consumer = CONSUMERS["export"]
    d = stage(tmp_path, consumer)
    doc = yaml.safe_load(CONFIG.read_text())
    doc["controller"]["K"] = [-0.6, -0.4, -1.0]
    cfg = d / "other.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    before = (d / "controller.json").read_bytes()
    r = invoke("export", "--sets", d / "sets.json", "--config", cfg, "--out", d / "controller.json")
    line = assert_user_error(r, str(d / "sets.json"), "controller.K")
    assert "np.float64" not in line, line
    assert "-0.6" in line and "-0.5" in line, line
    assert_untouched(d / "controller.json", before)


def test_sets_refuses_w_of_another_model(tmp_path: Path) -> None:
    """disturbance.json is the hull of the sweep model's residuals; a model.json identified at other
    (α, β) (a real `tbmpc identify`) does not go with it."""
    consumer = CONSUMERS["sets"]
    d = stage(tmp_path, consumer)
    for n in ("dataset.npz", "dataset.json"):
        shutil.copy2(pristine_build() / n, d / n)
    r = invoke("identify", d / "dataset.npz", "--config", CONFIG, "--alpha", "0.97", "--beta", "0.97",
               "--out", d / "model.json")
    assert r.exit_code == 0, r.stderr
    before = (d / "sets.json").read_bytes()
    r = invoke(*consumer.args(d))
    assert_user_error(r, str(d / "disturbance.json"), "another model", str(d / "model.json"))
    assert_untouched(d / "sets.json", before)
    # W made again from this model: accepted
    assert invoke("hull", d / "dataset.npz", "--model", d / "model.json", "--config", CONFIG,
                  "--out", d / "disturbance.json").exit_code == 0
    r = invoke(*consumer.args(d))
    # no longer refused: designed, and for this model's W condition (8) fails (by 0.19 on 'position >= -0.6')
    assert r.exit_code == 1 and "condition (8) fails" in r.stderr and "position >= -0.6" in r.stderr, r.stderr
    assert "another model" not in r.stderr


@pytest.mark.parametrize("reader", ["replay", "simulate"])
def test_controller_flown_at_another_tau_is_refused(tmp_path: Path, reader: str) -> None:
    import yaml

    consumer = CONSUMERS[reader]
    d = stage(tmp_path, consumer)
    doc = yaml.safe_load(CONFIG.read_text())
    doc["tau"] = 0.1
    cfg = d / "tau.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    argv = [str(a) for a in consumer.args(d)]
    argv[argv.index("--config") + 1] = str(cfg)
    out = d / consumer.out
    before = out.read_bytes()
    assert_user_error(invoke(*argv), str(d / "controller.json"), "0.1")
    assert_untouched(out, before)


def test_missing_required_input_names_it(tmp_path: Path) -> None:
    for reader, art in (("sets", "disturbance.json"), ("export", "sets.json"), ("replay", "controller.json"),
                        ("report", "sets.json"), ("hull", "model.json")):
        consumer = CONSUMERS[reader]
        d = stage(tmp_path / reader, consumer) if (tmp_path / reader).mkdir() is None else None
        assert d is not None
        (d / art).unlink()
        out = d / consumer.out
        before = out.read_bytes()
        assert_user_error(invoke(*consumer.args(d)), str(d / art))
        assert_untouched(out, before)


# --------------------------------------------------------------------------- a run killed in the middle


def _load_typed(path: Path) -> None:
    """Load an artifact with the loader its consumers use (schema, checksum, shapes, finiteness)."""
    from tbmpc_cli.stages.export import load_controller
    from tbmpc_cli.stages.hull import load_disturbance
    from tbmpc_cli.stages.identify import load_model
    from tbmpc_cli.stages.ingest import load_dataset
    from tbmpc_cli.stages.replay import load_replay
    from tbmpc_cli.stages.sets import load_sets

    from tbmpc_cli.core.artifacts import load_json_artifact

    loaders: dict[str, Callable[[Path], Any]] = {
        "dataset.npz": load_dataset, "dataset.json": lambda p: load_json_artifact(p, "tbmpc.dataset/1"),
        "model.json": load_model, "sweep.json": lambda p: load_json_artifact(p, "tbmpc.sweep/1"),
        "disturbance.json": load_disturbance, "sets.json": load_sets, "controller.json": load_controller,
        "replay.json": load_replay,
    }
    loaders[path.name](path)


def test_killed_run_leaves_valid_artifacts_and_resumes(tmp_path: Path) -> None:
    """SIGKILL `tbmpc run` once sets.json's stage record exists (export or the validation flight is
    running): every artifact on disk loads, every stage record matches its outputs, and the next run
    skips exactly the stages that had completed and finishes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from robustness_helpers import ARTIFACTS, ROOT, build_config_doc, write_config
    from tbmpc_cli.core.artifacts import sha256_file
    from tbmpc_cli.stages.pipeline import STAGE_NAMES

    doc = build_config_doc()
    doc["run"]["validation"]["duration"] = 10.0
    cfg = write_config(tmp_path / "p.yaml", doc)
    b = tmp_path / "build"
    with open(tmp_path / "log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "tbmpc_cli", "run", str(cfg), "--build", str(b)],
                                cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 180
            while not (b / ".run" / "sets.json").exists():
                assert proc.poll() is None, (tmp_path / "log").read_text()
                assert time.monotonic() < deadline, "tbmpc run did not reach the sets stage"
                time.sleep(0.005)
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = [s for s in STAGE_NAMES if (b / ".run" / f"{s}.json").is_file()]
    assert done[:4] == ["ingest", "sweep", "hull", "sets"] and done == STAGE_NAMES[: len(done)]
    assert "report" not in done, "killed too late: the run had finished"
    for name in ARTIFACTS:
        if (b / name).exists():
            _load_typed(b / name)
    for stage in done:
        rec = json.loads((b / ".run" / f"{stage}.json").read_text())
        for path, digest in rec["outputs"].items():
            assert sha256_file(b / path) == digest, (stage, path)  # relative to the build (or absolute)

    r = invoke("run", cfg, "--build", b)
    assert r.exit_code == 0, r.stderr
    for stage in STAGE_NAMES:
        skipped = re.search(rf"^{stage}\s+skipped", r.stderr, re.M) is not None
        ran = re.search(rf"^{stage}\s+done in \d+\.\d s", r.stderr, re.M) is not None
        assert (skipped, ran) == ((True, False) if stage in done else (False, True)), (stage, done, r.stderr)
    for name in ARTIFACTS:
        _load_typed(b / name)
    assert (b / "report.md").is_file()


# --------------------------------------------------------------------------- outputs that cannot be written

#: writer -> (inputs, argv with the output path o in folder d)
WRITERS: dict[str, tuple[tuple[str, ...], Callable[[Path, Path], list[Any]]]] = {
    "simulate": ((), lambda d, o: ["simulate", "--config", CONFIG, "--duration", "1", "--out", o]),
    "ingest": ((), lambda d, o: ["ingest", LOGS[0], "--config", CONFIG, "--out", o]),
    "identify": (("dataset.npz", "dataset.json"), lambda d, o: ["identify", d / "dataset.npz", "--config", CONFIG, "--out", o]),
    "sweep": (("dataset.npz", "dataset.json"),
              lambda d, o: ["sweep-alpha-beta", d / "dataset.npz", "--config", CONFIG, "--out", o,
                            "--alpha-grid", "0.94,0.95,2", "--beta-grid", "0.9,0.91,2"]),
    "hull": (("dataset.npz", "dataset.json", "model.json"),
             lambda d, o: ["hull", d / "dataset.npz", "--model", d / "model.json", "--out", o]),
    "sets": (("model.json", "disturbance.json"),
             lambda d, o: ["sets", "--model", d / "model.json", "--disturbance", d / "disturbance.json",
                           "--config", CONFIG, "--out", o]),
    "export": (("sets.json",), lambda d, o: ["export", "--sets", d / "sets.json", "--config", CONFIG, "--out", o]),
    "replay": (("validation.mcap", "controller.json"),
               lambda d, o: ["replay", d / "validation.mcap", "--controller", d / "controller.json",
                             "--config", CONFIG, "--out", o]),
    "report": (("sets.json", "replay.json"), lambda d, o: ["report", d, "--out", o, "--no-html"]),
}
OUT_CASES = [(w, k) for w in WRITERS for k in ("out_is_a_directory", "parent_is_a_file")]
#: the suffix of what each writer writes (the output guard refuses any other)
SUFFIX = {"simulate": ".mcap", "ingest": ".npz", "report": ".md"}


@pytest.mark.parametrize("writer,case", OUT_CASES, ids=["-".join(c) for c in OUT_CASES])
def test_unwritable_output(tmp_path: Path, writer: str, case: str) -> None:
    """--out naming an existing directory, or a path under a file: exit 2, one line naming the path,
    the directory (or file) in the way untouched, no temporary file left."""
    needs, argv = WRITERS[writer]
    d = tmp_path / "in"
    d.mkdir()
    stage(d, Consumer(writer, needs, "", lambda _: []))
    name = "out" + SUFFIX.get(writer, ".json")
    if case == "out_is_a_directory":
        out = tmp_path / name
        out.mkdir()
        (out / "keep").write_text("mine")
        blocker = out
    else:
        blocker = tmp_path / "a-file"
        blocker.write_text("mine")
        out = blocker / name
    before = digest_tree(tmp_path)
    r = invoke(*argv(d, out))
    assert_user_error(r, str(out), "give another output path")
    assert digest_tree(tmp_path) == before
    assert not temp_leftovers(tmp_path)


def test_replay_of_a_flight_not_flown_with_this_controller_names_the_log(tmp_path: Path) -> None:
    """An identification log (its waypoints leave this controller's X̄): exit 2 naming the log and the topic."""
    consumer = CONSUMERS["replay"]
    d = stage(tmp_path, consumer)
    before = (d / "replay.json").read_bytes()
    argv = [str(a) for a in consumer.args(d)]
    argv[1] = str(LOGS[0])
    assert_user_error(invoke(*argv), str(LOGS[0]), "/tbmpc/reference")
    assert_untouched(d / "replay.json", before)


def test_run_rebuilds_a_damaged_artifact_of_the_build(tmp_path: Path, fresh_build: Path) -> None:
    """A damaged replay.json in an up-to-date build is not trusted: `tbmpc run` re-runs its stage (and
    the report after it), skips the rest, and the new replay.json loads."""
    from robustness_helpers import build_config_doc, write_config

    b = fresh_build
    truncated(b / "replay.json", ())
    cfg = write_config(tmp_path / "p.yaml", build_config_doc())
    r = invoke("run", cfg, "--build", b)
    assert r.exit_code == 0, r.stderr
    for stage_name in ("ingest", "sweep", "hull", "sets", "export", "simulate"):
        assert re.search(rf"^{stage_name}\s+skipped", r.stderr, re.M), r.stderr
    for stage_name in ("replay", "report"):
        assert re.search(rf"^{stage_name}\s+done in", r.stderr, re.M), r.stderr
    _load_typed(b / "replay.json")


def test_export_refuses_sets_of_another_tau(tmp_path: Path) -> None:
    """A, B of sets.json are for τ = 0.05 s; a config with τ = 0.1 s must not relabel them."""
    import yaml

    consumer = CONSUMERS["export"]
    d = stage(tmp_path, consumer)
    doc = yaml.safe_load(CONFIG.read_text())
    doc["tau"] = 0.1
    cfg = d / "tau.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    before = (d / "controller.json").read_bytes()
    r = invoke("export", "--sets", d / "sets.json", "--config", cfg, "--out", d / "controller.json")
    assert_user_error(r, str(d / "sets.json"), "'tau'", "0.05", "0.1")
    assert_untouched(d / "controller.json", before)


# --------------------------------------------------------------------------- random damage (bit flips)


def _flip_and_run(tmp: Path, artifact: str, reader: str, positions: list[int]) -> tuple[Any, Path, bytes]:
    consumer = CONSUMERS[reader]
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    d = stage(tmp, consumer)
    data = bytearray((d / artifact).read_bytes())
    for pos in positions:
        data[pos % len(data)] ^= 1 << (pos // len(data) % 8)
    (d / artifact).write_bytes(bytes(data))
    out = d / consumer.out
    before = out.read_bytes()
    return invoke(*consumer.args(d)), out, before


@pytest.mark.parametrize("artifact,reader", [("model.json", "hull"), ("dataset.npz", "identify"),
                                             ("controller.json", "replay"), ("sets.json", "export")])
def test_bit_flips_never_crash(tmp_path: Path, artifact: str, reader: str) -> None:
    """1–3 flipped bits anywhere in the file: exit 2 with one line naming it (or, when the damage left
    the content equivalent, a normal run); never a traceback, an internal error or a changed --out on failure."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    size = (pristine_build() / artifact).stat().st_size

    @settings(max_examples=25, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.lists(st.integers(0, 8 * size - 1), min_size=1, max_size=3))
    def check(positions: list[int]) -> None:
        r, out, before = _flip_and_run(tmp_path / "case", artifact, reader, positions)
        assert r.exit_code in (0, 2), (positions, r.exit_code, r.stderr)
        assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
        if r.exit_code == 2:
            assert_user_error(r)
            assert_untouched(out, before)
        else:  # e.g. a flip in the zip's comment-free padding, or a digit beyond double precision
            _load_typed(out)

    check()
