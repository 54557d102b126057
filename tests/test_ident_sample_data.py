"""Acceptance on the bundled sample logs: the sweep finds a feasible design with the paper's
constraints, K, N, Q, R, and `tbmpc sets` on its output satisfies condition (8)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from tbmpc_cli.cli import app

CONFIG = "pipelines/ardrone2.yaml"
LOGS = sorted(str(p) for p in Path("data").glob("ident-*.mcap"))


def test_sweep_hull_sets_on_the_sample_logs(tmp_path: Path) -> None:
    assert LOGS, "data/ident-*.mcap (the bundled sample logs) are missing"
    runner = CliRunner()
    sweep, model, dist, sets = (tmp_path / n for n in ("sweep.json", "model.json", "disturbance.json", "sets.json"))
    r = runner.invoke(app, ["sweep-alpha-beta", *LOGS, "--config", CONFIG, "--out", str(sweep), "--model-out", str(model), "--jobs", "2"])
    assert r.exit_code == 0, r.output
    doc = json.loads(sweep.read_text())
    assert doc["best"] is not None and doc["n_feasible"] >= 1
    best = next(c for c in doc["cells"] if (c["alpha"], c["beta"]) == (doc["best"]["alpha"], doc["best"]["beta"]))
    r = runner.invoke(app, ["hull", *LOGS, "--config", CONFIG, "--model", str(model), "--out", str(dist)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["sets", "--model", str(model), "--disturbance", str(dist), "--config", CONFIG, "--out", str(sets), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["feasible"] is True
    np.testing.assert_allclose(s["Z_support"]["plus"] + s["Z_support"]["minus"], best["z_support"], rtol=1e-12)
    # the identified model has the paper's structure and a stable closed loop with the paper's K
    A, B = np.array(best["A"]), np.array(best["B"])
    K = np.array([[-0.5, -0.4, -1.0]])
    assert np.max(np.abs(np.linalg.eigvals(A + B @ K))) < 1
    assert A[0, 0] == 1 and A[1, 1] <= best["alpha"] and A[2, 2] <= best["beta"]
