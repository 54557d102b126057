"""`tbmpc identify`, `tbmpc sweep-alpha-beta`, `tbmpc hull` through the command line, on real files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ident_helpers import simulate_dataset
from tbmpc_cli.cli import app
from tbmpc_cli.stages.hull import load_disturbance
from tbmpc_cli.stages.identify import load_model
from tbmpc_cli.stages.ingest import save_dataset

CONFIG = Path("pipelines/ardrone2.yaml")
runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("ident")
    save_dataset(d / "dataset.npz", simulate_dataset(n=1200, noise=(1e-3, 4e-3, 2e-3), seed=21))
    return d


def test_identify_writes_model_and_reports(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "model.json"
    r = run("identify", data / "dataset.npz", "--config", CONFIG, "--out", out)
    assert r.exit_code == 0, r.output
    assert "residual RMS" in r.output and "20-step RMS" in r.output
    m = load_model(out)
    assert (m.alpha, m.beta) == (0.97, 0.97) and m.n_samples > 2000
    doc = json.loads(out.read_text())
    assert {"tau", "A", "B", "alpha", "beta", "n_samples", "residual_rms"} <= set(doc)
    assert [i["path"] for i in doc["inputs"]] == [str(data / "dataset.npz"), str(CONFIG)]
    r = run("identify", data / "dataset.npz", "--config", CONFIG, "--out", out, "--axis", "x", "--alpha", "0.95", "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["axes"] == ["x"] and s["alpha"] == 0.95 and s["validation"]["horizon"] == 20


def test_identify_bad_input_exit_2_without_clobbering(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "model.json"
    out.write_text("good")
    ds = simulate_dataset(n=300, segments=1)
    ds.valid[:] = False
    save_dataset(tmp_path / "flagged.npz", ds)
    r = run("identify", tmp_path / "flagged.npz", "--config", CONFIG, "--out", out)
    assert r.exit_code == 2
    assert r.output.count("\n") == 1 and "all 300 samples are flagged" in r.output and "Traceback" not in r.output
    assert out.read_text() == "good"
    r = run("identify", tmp_path / "missing.npz", "--config", CONFIG, "--out", out)
    assert r.exit_code == 2 and "missing.npz: file not found" in r.output
    r = run("identify", data / "dataset.npz", "--config", CONFIG, "--out", out, "--axis", "z")
    assert r.exit_code == 2 and "--axis 'z'" in r.output
    assert out.read_text() == "good"


def test_sweep_then_hull_then_sets(data: Path, tmp_path: Path) -> None:
    sweep, model, png = tmp_path / "sweep.json", tmp_path / "chosen.json", tmp_path / "sweep.png"
    r = run(
        "sweep-alpha-beta", data / "dataset.npz", "--config", CONFIG, "--out", sweep, "--model-out", model,
        "--plot", png, "--jobs", "2", "--alpha-grid", "0.93,0.99,4", "--beta-grid", "0.92,0.98,3",
    )
    assert r.exit_code == 0, r.output
    doc = json.loads(sweep.read_text())
    assert doc["schema"] == "tbmpc.sweep/1" and len(doc["cells"]) == 12
    best = doc["best"]
    chosen = min((c for c in doc["cells"] if c["feasible"]), key=lambda c: c["z_position_width"])
    assert (best["alpha"], best["beta"]) == (chosen["alpha"], chosen["beta"])
    m = load_model(model)
    assert (m.alpha, m.beta) == (best["alpha"], best["beta"])
    np.testing.assert_allclose(m.A, chosen["A"], atol=1e-12)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000

    dist = tmp_path / "disturbance.json"
    # the same W as the sweep's: the config's identification.inflate applies to both
    r = run("hull", data / "dataset.npz", "--model", model, "--config", CONFIG, "--out", dist)
    assert r.exit_code == 0, r.output
    assert "bounding box" in r.output
    W = load_disturbance(dist).W
    stated = re.search(r"W = conv of \d+ residuals \(\d+ recorded\): (\d+) vertices, (\d+) facets", r.output)
    assert stated, r.output  # the file holds the hull the command described
    assert W.vertices.shape == (int(stated[1]), 3) and W.H.shape == (int(stated[2]), 3) and len(W.vertices) >= 4
    assert np.all(W.contains(W.vertices, tol=1e-9))

    sets = tmp_path / "sets.json"
    r = run("sets", "--model", model, "--disturbance", dist, "--config", CONFIG, "--out", sets, "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["feasible"] is True
    z = s["Z_support"]
    np.testing.assert_allclose(z["plus"] + z["minus"], chosen["z_support"], rtol=1e-12)


def test_sweep_without_feasible_cell_exit_1(data: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "tight.yaml"
    cfg.write_text(CONFIG.read_text().replace("position: [-0.6, 1.8]", "position: [-0.1, 0.1]"))
    sweep = tmp_path / "sweep.json"
    r = run("sweep-alpha-beta", data / "dataset.npz", "--config", cfg, "--out", sweep, "--alpha-grid", "0.95,0.97,2", "--beta-grid", "0.95,0.97,2")
    assert r.exit_code == 1
    assert "no cell of the 2×2 grid" in r.output and "condition (8) fails on 'position" in r.output
    assert json.loads(sweep.read_text())["best"] is None and not (tmp_path / "model.json").exists()


def test_hull_options_and_errors(data: Path, tmp_path: Path) -> None:
    model = tmp_path / "model.json"
    assert run("identify", data / "dataset.npz", "--config", CONFIG, "--out", model).exit_code == 0
    plain, infl = tmp_path / "w.json", tmp_path / "w_infl.json"
    assert run("hull", data / "dataset.npz", "--model", model, "--out", plain).exit_code == 0
    r = run("hull", data / "dataset.npz", "--model", model, "--out", infl, "--inflate", "1e-3,0,2e-3", "--trim-quantile", "0.01", "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["inflate"] == [1e-3, 0.0, 2e-3] and s["n_used"] < s["n_points"]
    for text in ("abc", "1,2", "-1"):
        r = run("hull", data / "dataset.npz", "--model", model, "--out", tmp_path / "x.json", "--inflate", text)
        assert r.exit_code == 2 and "--inflate" in r.output
    r = run("hull", data / "dataset.npz", "--model", tmp_path / "nope.json", "--out", tmp_path / "x.json")
    assert r.exit_code == 2 and "nope.json: file not found" in r.output
    r = run("hull", tmp_path / "log.mcap", "--model", model, "--out", tmp_path / "x.json")
    assert r.exit_code == 2 and "run `tbmpc ingest` first" in r.output
    assert not (tmp_path / "x.json").exists()


def test_identify_and_hull_read_a_flight_log_directly(tmp_path: Path) -> None:
    from tbmpc_cli.core.config import load_config
    from tbmpc_cli.stages.inputs import load_inputs
    from tbmpc_cli.ident.identify import identify
    from tbmpc_cli.stages.simulate import simulate_to_log

    cfg = load_config(CONFIG)
    log = tmp_path / "ident.mcap"
    simulate_to_log(cfg, "identification", 5, 40.0, log)
    out = tmp_path / "model.json"
    r = run("identify", log, "--config", CONFIG, "--out", out)
    assert r.exit_code == 0, r.output
    # on the fly = ingest then identify: the same model as from the ingested dataset
    m = load_model(out)
    ref = identify(load_inputs([log], cfg), alpha=cfg.identification.alpha, beta=cfg.identification.beta).model
    np.testing.assert_allclose(m.A, ref.A, atol=1e-14)
    assert json.loads(out.read_text())["inputs"][0]["path"] == str(log)
    r = run("hull", log, "--model", out, "--config", CONFIG, "--out", tmp_path / "w.json")
    assert r.exit_code == 0, r.output


def test_sweep_on_a_flat_residual_cloud_needs_inflate(tmp_path: Path) -> None:
    # no position noise: row 1 of (12) is exact, the residuals are coplanar, W has no interior
    save_dataset(tmp_path / "flat.npz", simulate_dataset(n=800, noise=(0.0, 4e-3, 2e-3), seed=8))
    args = ["sweep-alpha-beta", tmp_path / "flat.npz", "--config", CONFIG, "--out", tmp_path / "s.json",
            "--alpha-grid", "0.95,0.97,2", "--beta-grid", "0.93,0.95,2"]
    r = run(*args, "--inflate", "0,0,0")  # the bare hull (the config's own margin switched off)
    assert r.exit_code == 1 and "no cell has an mRPI set" in r.output and "--inflate" in r.output
    r = run(*args, "--inflate", "1e-4,0,0")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "s.json").read_text())["hull"]["inflate"] == [1e-4, 0.0, 0.0]
