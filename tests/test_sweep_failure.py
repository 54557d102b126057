"""`tbmpc sweep-alpha-beta` without a feasible cell, on the sample logs: sweep.json (every cell) and the
heat-map are written, exit 1, no model.json, one line naming the closest cell, its binding row and the
constraints to widen — and the widening, written into the config, makes that cell feasible. The edge
warning appears only where the bound on a_v / a_φ is active."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.stages.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
PIPELINE = (ROOT / "pipelines" / "ardrone2.yaml").read_text()
GRID = ["--alpha-grid", "0.88,0.98,3", "--beta-grid", "0.86,0.96,3"]
runner = CliRunner()


def _config(path: Path, **constraints: str) -> Path:
    """pipelines/ardrone2.yaml with some ``constraints`` replaced (YAML values as text)."""
    text = PIPELINE
    for key, value in constraints.items():
        text, n = re.subn(rf"(?m)^(  {key}:\s*)\S.*?(\s+#.*)?$", rf"\g<1>{value}\g<2>", text, count=1)
        assert n == 1, key
    path.write_text(text)
    return path


def _sweep(ds: Path, cfg: Path, out: Path, *extra: str):
    return runner.invoke(app, ["sweep-alpha-beta", str(ds), "--config", str(cfg), "--out", str(out), *GRID, *extra])


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("error:")]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    ds = tmp_path_factory.mktemp("sweep-failure") / "dataset.npz"
    r = runner.invoke(app, ["ingest", str(ROOT / "data" / "ident-seed1.mcap"), "--config",
                            str(ROOT / "pipelines" / "ardrone2.yaml"), "--out", str(ds)])
    assert r.exit_code == 0, r.output
    return ds


@pytest.fixture(scope="module")
def failed(dataset: Path, tmp_path_factory):
    """The sweep with position [-0.2, 0.2]: no cell feasible."""
    d = tmp_path_factory.mktemp("tight")
    cfg = _config(d / "tight.yaml", position="[-0.2, 0.2]")
    out, png = d / "sweep.json", d / "heatmap.png"
    r = _sweep(dataset, cfg, out, "--plot", str(png))
    return d, r, out, png


def test_no_feasible_cell_writes_sweep_json_and_the_heatmap_and_exits_1(failed) -> None:
    d, r, out, png = failed
    assert r.exit_code == 1, r.output
    assert not (d / "model.json").exists()
    errors = _errors(r.stderr)
    assert len(errors) == 1 and "Traceback" not in r.output
    art = load_sweep(out)  # schema and checksum checked
    doc = art.doc
    cells = doc["cells"]
    assert len(cells) == 9 and not any(c["feasible"] for c in cells) and doc["n_feasible"] == 0
    for c in cells:
        assert {"alpha", "beta", "A", "B", "z_position_width", "feasible", "violation"} <= set(c)
        assert np.asarray(c["A"]).shape == (3, 3) and c["violation"] > 0
    assert doc["best"] is None
    k = int(np.argmin([c["violation"] for c in cells]))  # the closest: the smallest summed relative excess
    closest = doc["closest"]
    assert (closest["alpha"], closest["beta"], closest["feasible"]) == (cells[k]["alpha"], cells[k]["beta"], False)
    binding = closest["failing"][0]
    assert binding["name"] in ("position >= -0.2", "position <= 0.2")
    z = cells[k]["z_support"]
    support = z[3] if binding["name"] == "position >= -0.2" else z[0]
    assert binding["support"] == pytest.approx(support) and binding["excess"] == pytest.approx(support - 0.2, abs=1e-5)
    lo, hi = doc["remedy"]["constraints"]["position"]
    line = errors[0]
    assert f"the closest, α = {closest['alpha']:g}, β = {closest['beta']:g}" in line
    assert f"): condition (8) fails on '{binding['name']}' by {binding['excess']:.4g}" in line
    assert f"widen constraints.position to [{lo:g}, {hi:g}]" in line
    assert f"wrote {out} (all 9 cells, none feasible) and {png}; no model.json" in line
    img = matplotlib.image.imread(png)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300


def test_the_remedy_makes_the_closest_cell_feasible(dataset: Path, failed) -> None:
    d, _, out, _ = failed
    doc = json.loads(out.read_text())
    rem = doc["remedy"]
    assert rem["verified"] is True and [w["key"] for w in rem["widen"]] == ["constraints.position"]
    lo, hi = rem["widen"][0]["to"]
    assert lo < -0.2 and hi > 0.2  # both rows of the position failed
    again = d / "widened"
    again.mkdir()
    cfg = _config(again / "widened.yaml", position=f"[{lo!r}, {hi!r}]")
    r = _sweep(dataset, cfg, again / "sweep.json")
    assert r.exit_code == 0, r.output
    cells = {(c["alpha"], c["beta"]): c for c in json.loads((again / "sweep.json").read_text())["cells"]}
    cell = cells[(rem["alpha"], rem["beta"])]
    assert cell["feasible"] and cell["slack"] == pytest.approx(rem["after"]["slack"], rel=1e-9)
    assert (again / "model.json").exists()


def test_several_failing_constraints_are_all_named_and_widened(dataset: Path, tmp_path: Path) -> None:
    cfg = _config(tmp_path / "tight.yaml", position="[-0.2, 0.2]", velocity="0.3")
    r = _sweep(dataset, cfg, tmp_path / "sweep.json")
    assert r.exit_code == 1, r.output
    rem = json.loads((tmp_path / "sweep.json").read_text())["remedy"]
    assert [w["key"] for w in rem["widen"]] == ["constraints.position", "constraints.velocity"]
    assert {f["name"] for f in rem["failing"]} >= {"velocity <= 0.3", "velocity >= -0.3"}
    (lo, hi), v = rem["widen"][0]["to"], rem["widen"][1]["to"]
    assert f"and constraints.velocity to {v:g}" in _errors(r.stderr)[0]
    cfg = _config(tmp_path / "widened.yaml", position=f"[{lo!r}, {hi!r}]", velocity=repr(v))
    r = _sweep(dataset, cfg, tmp_path / "again.json")
    assert r.exit_code == 0, r.output
    cells = json.loads((tmp_path / "again.json").read_text())["cells"]
    assert next(c for c in cells if (c["alpha"], c["beta"]) == (rem["alpha"], rem["beta"]))["feasible"]


def test_json_output_carries_the_failure_and_the_remedy(dataset: Path, failed, tmp_path: Path) -> None:
    d, _, _, _ = failed
    r = _sweep(dataset, d / "tight.yaml", tmp_path / "sweep.json", "--json")
    assert r.exit_code == 1
    doc = json.loads(r.stdout)
    assert doc["exit_code"] == 1 and doc["best"] is None and doc["model"] is None
    assert doc["error"].startswith("no cell of the 3×3 grid") and doc["error"] == _errors(r.stderr)[0][len("error: "):]
    assert doc["out"] == str(tmp_path / "sweep.json") and "cells" not in doc
    assert doc["remedy"]["widen"][0]["key"] == "constraints.position" and doc["remedy"]["verified"]
    assert doc["closest"] == json.loads((tmp_path / "sweep.json").read_text())["closest"]


def test_a_failed_sweep_keeps_an_earlier_model(dataset: Path, tmp_path: Path) -> None:
    good = _config(tmp_path / "good.yaml")
    out = tmp_path / "sweep.json"
    assert _sweep(dataset, good, out).exit_code == 0
    model = tmp_path / "model.json"
    before = hashlib.sha256(model.read_bytes()).hexdigest()
    r = _sweep(dataset, _config(tmp_path / "tight.yaml", position="[-0.2, 0.2]"), out)
    assert r.exit_code == 1
    assert hashlib.sha256(model.read_bytes()).hexdigest() == before
    assert f"no model.json ({model} is from an earlier run, left as it was)" in _errors(r.stderr)[0]
    assert json.loads(out.read_text())["n_feasible"] == 0  # sweep.json says what this run found


def test_edge_warning_only_where_the_bound_is_active(dataset: Path, tmp_path: Path) -> None:
    cfg = _config(tmp_path / "cfg.yaml")

    def warnings(beta_grid: str) -> tuple[list[str], dict]:
        out = tmp_path / f"sweep-{beta_grid}.json"
        r = runner.invoke(app, ["sweep-alpha-beta", str(dataset), "--config", str(cfg), "--out", str(out),
                                "--alpha-grid", "0.90,0.95,2", "--beta-grid", beta_grid])
        assert r.exit_code == 0, r.output
        return [w for w in r.stderr.splitlines() if w.startswith("warning: the chosen beta")], json.loads(out.read_text())

    # a_φ is identified at about 0.934: above it, every β gives the same model and the lowest is chosen
    found, doc = warnings("0.95,0.99,2")
    cells = [c for c in doc["cells"] if c["beta"] == doc["best"]["beta"]]
    assert doc["best"]["beta"] == 0.95 and all(c["A"][2][2] < 0.95 - 1e-6 for c in cells)
    assert found == []
    # below it the bound is active (a_φ = β) and the choice on the grid's edge is reported
    found, doc = warnings("0.86,0.90,2")
    beta = doc["best"]["beta"]
    assert all(c["A"][2][2] == pytest.approx(c["beta"], abs=1e-12) for c in doc["cells"])
    side = "lowest" if beta == 0.86 else "highest"
    assert found == [f"warning: the chosen beta = {beta:g} is the {side} value of the grid; a better cell may lie outside "
                     "it (a_φ = β there: the bound is active; widen identification.sweep.beta)"]
