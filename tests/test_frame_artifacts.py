"""The artifact layer: header, checksum, atomic writes, strict loads."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tbmpc_cli.core.artifacts import (
    atomic_path,
    load_json_artifact,
    load_npz,
    sha256_file,
    write_json_artifact,
    write_npz_artifact,
)
from tbmpc_cli.core.errors import ArtifactError


def test_header_checksum_and_typed_getters(tmp_path):
    src = tmp_path / "in.txt"
    src.write_text("hello")
    p = tmp_path / "a.json"
    write_json_artifact(p, "tbmpc.test/1", {"A": np.eye(2), "n": np.int64(3)}, inputs=[src])
    doc = json.loads(p.read_text())
    assert doc["schema"] == "tbmpc.test/1" and doc["created_by"].startswith("tbmpc ")
    assert doc["inputs"] == [{"path": str(src), "sha256": sha256_file(src)}]
    art = load_json_artifact(p, "tbmpc.test/1")
    np.testing.assert_array_equal(art.array("A", (2, 2)), np.eye(2))
    assert art.integer("n") == 3
    with pytest.raises(ArtifactError, match=r"a.json: key 'A': expected shape 3×3"):
        art.array("A", (3, 3))
    with pytest.raises(ArtifactError, match="missing key 'B'"):
        art["B"]


def test_refusals(tmp_path):
    p = tmp_path / "a.json"
    write_json_artifact(p, "tbmpc.test/1", {"x": [1.0, 2.0]})
    with pytest.raises(ArtifactError, match="expected tbmpc.other/1"):
        load_json_artifact(p, "tbmpc.other/1")
    with pytest.raises(ArtifactError, match="not supported"):
        load_json_artifact(p, "tbmpc.test/2")
    doc = json.loads(p.read_text())
    doc["x"][0] = 5.0
    p.write_text(json.dumps(doc))
    with pytest.raises(ArtifactError, match="checksum"):
        load_json_artifact(p, "tbmpc.test/1")
    p.write_text(p.read_text()[:20])
    with pytest.raises(ArtifactError, match="not valid JSON"):
        load_json_artifact(p, "tbmpc.test/1")
    p.write_text('{"schema": "tbmpc.test/1", "x": NaN}')
    with pytest.raises(ArtifactError, match="not valid JSON"):
        load_json_artifact(p, "tbmpc.test/1")
    with pytest.raises(ArtifactError, match="NaN"):
        write_json_artifact(tmp_path / "b.json", "tbmpc.test/1", {"x": float("nan")})
    assert not (tmp_path / "b.json").exists()


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path):
    p = tmp_path / "a.json"
    write_json_artifact(p, "tbmpc.test/1", {"x": 1})
    before = p.read_bytes()
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("killed mid-write")
    assert p.read_bytes() == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.json"]


def test_npz_never_pickles(tmp_path):
    p = tmp_path / "d.npz"
    write_npz_artifact(p, {"t": np.arange(3.0)})
    np.testing.assert_array_equal(load_npz(p, ["t"])["t"], [0, 1, 2])
    with pytest.raises(ArtifactError, match="missing array 'X_x'"):
        load_npz(p, ["t", "X_x"])
    with pytest.raises(ArtifactError, match="pickle"):
        write_npz_artifact(p, {"o": np.array([{}], dtype=object)})
    bad = tmp_path / "p.npz"
    np.savez(bad, o=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ArtifactError, match="not a readable .npz"):
        load_npz(bad)
