"""The offline design on the paper's system: eigenvalues, P, MOAS, tightening, λ, sets.json, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog
from typer.testing import CliRunner

from tbmpc_cli.core import paper
from tbmpc_cli.core.artifacts import write_json_artifact
from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.hull import save_disturbance
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.sets.design import design_sets, lyapunov_P
from tbmpc_cli.stages.sets import load_sets, save_sets
from tbmpc_cli.core.errors import InfeasibleDesign
from tbmpc_cli.sets.moas import moas
from tbmpc_cli.core.polytope import Polytope

from paper import A, B, CONFIG, K, Q, R, TAU, UBAR, XBAR_H, XBAR_H_OFFSETS, residual_cloud

AK = A + B @ K


def lp_max(c, H, h):
    res = linprog(-c, A_ub=H, b_ub=h, bounds=[(None, None)] * len(c), method="highs")
    assert res.status == 0
    return -res.fun


def test_paper_closed_loop_eigenvalues_and_P():
    eig = np.linalg.eigvals(AK)
    for e in paper.AK_EIGENVALUES:
        assert np.min(np.abs(eig - e)) <= 1e-3 * abs(e)
    assert max(abs(eig)) == pytest.approx(0.95596, rel=1e-3)
    P = lyapunov_P(AK, Q, K, R)
    np.testing.assert_allclose(P, paper.P, rtol=1e-3)
    np.testing.assert_allclose(AK.T @ P @ AK - P + Q + K.T @ R @ K, 0, atol=1e-9)


@pytest.fixture(scope="module")
def paper_moas():
    C = np.vstack([XBAR_H, K, -K])
    c = np.r_[XBAR_H_OFFSETS, UBAR, UBAR]
    return moas(AK, C, c), C, c


def test_moas_of_the_paper_tightened_sets(paper_moas):
    mo, C, c = paper_moas
    assert mo.index == 28
    assert len(mo.set.h) == 68
    H, h = mo.set.H, mo.set.h
    # invariance A_K X̄f(0) ⊆ X̄f(0): one LP per row, written here
    assert all(lp_max(H[i] @ AK, H, h) <= h[i] + 1e-8 for i in range(len(h)))
    # admissibility: X̄f(0) ⊆ X̄ and K X̄f(0) ⊆ Ū
    assert all(lp_max(C[i], H, h) <= c[i] + 1e-8 for i in range(len(c)))
    # irredundant: dropping any row enlarges the set
    for i in range(0, len(h), 7):
        keep = np.arange(len(h)) != i
        assert lp_max(H[i], np.vstack([H[keep], H[i]]), np.r_[h[keep], h[i] + 1]) > h[i] + 1e-9


@pytest.fixture(scope="module")
def design():
    cfg = load_config(CONFIG)
    W = Polytope.from_points(residual_cloud())
    return design_sets(LinearModel(tau=TAU, A=A, B=B), W, cfg.controller, cfg.constraints, cfg.sets)


def test_design_tightening_is_by_support_values_and_Z_is_rpi(design):
    d = design
    assert d.feasible
    hz = d.mrpi.support(d.X.H)
    np.testing.assert_allclose(d.Xbar.h, d.X.h - hz)
    np.testing.assert_allclose(d.Ubar.h, 0.56 - np.array([d.mrpi.support(K.ravel()), d.mrpi.support(-K.ravel())]))
    # Z's outer faces are supporting: the support points lie on them
    D = d.Z.H
    pts = d.mrpi.support_points(D)
    np.testing.assert_allclose(np.sum(D * pts, axis=1), d.Z.h, rtol=1e-10, atol=1e-12)
    # RPI on every face direction: h_Z(A_Kᵀ d) + h_W(d) <= h_Z(d)
    assert np.all(d.mrpi.support(D @ d.AK) + d.W.support(D) <= d.Z.h + 1e-10)
    # the terminal set is invariant and admissible
    H, h = d.Xf0.H, d.Xf0.h
    assert all(lp_max(H[i] @ d.AK, H, h) <= h[i] + 1e-8 for i in range(len(h)))
    np.testing.assert_allclose(d.xf0_support_xbar, [lp_max(r, H, h) for r in d.Xbar.H], atol=1e-8)


@pytest.mark.parametrize("r", [0.0, 0.5, 1.1])
def test_terminal_lambda_closed_form(design, r):
    d = design
    x_r = np.array([r, 0.0, 0.0])
    lam = d.terminal_lambda(x_r)
    assert lam > 0
    H, h = d.Xf0.H, d.Xf0.h
    # λ X̄f(0) ⊕ {X_r} ⊆ X̄ and λ K X̄f(0) ⊆ Ū, tight on some row (LPs written here)
    slack_x = [d.Xbar.h[i] - d.Xbar.H[i] @ x_r - lam * lp_max(d.Xbar.H[i], H, h) for i in range(6)]
    slack_u = [d.Ubar.h[j] - lam * lp_max(d.Ubar.H[j, 0] * d.K.ravel(), H, h) for j in range(2)]
    assert min(slack_x + slack_u) == pytest.approx(0.0, abs=1e-9)
    assert min(slack_x + slack_u) >= -1e-9
    assert d.terminal_lambda(np.array([d.Xbar.h[0] + 0.01, 0, 0])) < 0  # outside X̄: not admissible


def test_sets_json_round_trip_and_tamper(design, tmp_path):
    path = tmp_path / "sets.json"
    save_sets(path, design)
    doc = json.loads(path.read_text())
    for key in ("K", "AK", "mrpi", "Z", "Xbar", "Ubar", "P", "Xf0", "feasible"):
        assert key in doc
    assert set(doc["mrpi"]) >= {"epsilon", "s", "alpha"}
    back = load_sets(path)
    np.testing.assert_allclose(back.P, design.P)
    np.testing.assert_allclose(back.Z.h, design.Z.h)
    assert back.terminal_lambda(np.array([0.3, 0, 0])) == pytest.approx(design.terminal_lambda(np.array([0.3, 0, 0])))
    doc["Z"]["h"][0] *= 0.5
    path.write_text(json.dumps(doc))
    with pytest.raises(Exception, match="checksum"):
        load_sets(path)
    del doc["checksum"]
    path.write_text(json.dumps(doc))
    with pytest.raises(Exception, match="key 'Z'"):
        load_sets(path)


# ------------------------------------------------------------------------- the command


def _write_inputs(tmp: Path, W_points=None, A_=A, B_=B):
    write_json_artifact(tmp / "model.json", "tbmpc.model/1", {"tau": TAU, "A": A_, "B": B_})
    pts = residual_cloud() if W_points is None else W_points
    save_disturbance(tmp / "disturbance.json", Polytope.from_points(pts), len(pts))


def _run(tmp: Path, config: str = CONFIG, *extra: str):
    args = ["sets", "--model", str(tmp / "model.json"), "--disturbance", str(tmp / "disturbance.json"),
            "--config", config, "--out", str(tmp / "sets.json"), *extra]
    return CliRunner().invoke(app, args)


def test_cli_sets_success_json(tmp_path):
    _write_inputs(tmp_path)
    res = _run(tmp_path, CONFIG, "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["moas"]["rows"] > 0 and summary["mrpi"]["s"] > 100 and summary["feasible"]
    assert load_sets(tmp_path / "sets.json").feasible


def _assert_clean_failure(res, code, match, tmp: Path, existed: bytes | None = None):
    assert res.exit_code == code, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and match in err, err
    assert "Traceback" not in res.output
    if existed is None:
        assert not (tmp / "sets.json").exists()
    else:
        assert (tmp / "sets.json").read_bytes() == existed  # never clobbered


def test_cli_flat_W_is_a_clear_error(tmp_path):
    rng = np.random.default_rng(0)
    flat = np.c_[rng.normal(size=(200, 2)) * 0.01, np.zeros(200)]  # an exact row: residuals in a plane
    _write_inputs(tmp_path, flat)
    _assert_clean_failure(_run(tmp_path), 2, "flat cloud", tmp_path)


def test_cli_W_not_containing_origin(tmp_path):
    _write_inputs(tmp_path, residual_cloud() + np.array([0.01, 0.0, 0.0]))
    _assert_clean_failure(_run(tmp_path), 2, "origin in its interior", tmp_path)


def test_cli_non_schur_AK(tmp_path):
    _write_inputs(tmp_path)
    cfg = Path(CONFIG).read_text().replace("K: [-0.5, -0.4, -1.0]", "K: [0.5, 0.4, 1.0]")
    (tmp_path / "cfg.yaml").write_text(cfg)
    _assert_clean_failure(_run(tmp_path, str(tmp_path / "cfg.yaml")), 2, "not Schur", tmp_path)


def test_cli_empty_Xbar_is_an_infeasible_design_and_keeps_the_old_artifact(tmp_path):
    _write_inputs(tmp_path)
    assert _run(tmp_path).exit_code == 0
    before = (tmp_path / "sets.json").read_bytes()
    cfg = Path(CONFIG).read_text().replace("angle: 0.3 ", "angle: 0.05")
    (tmp_path / "cfg.yaml").write_text(cfg)
    res = _run(tmp_path, str(tmp_path / "cfg.yaml"))
    _assert_clean_failure(res, 1, "condition (8) fails", tmp_path, existed=before)
    assert "angle <= 0.05" in res.stderr and "X̄ = X ⊖ Z is empty" in res.stderr


def test_design_error_names_rows():
    cfg = load_config(CONFIG)
    W = Polytope.from_points(residual_cloud() * 3)
    with pytest.raises(InfeasibleDesign, match="velocity"):
        design_sets(LinearModel(tau=TAU, A=A, B=B), W, cfg.controller, cfg.constraints, cfg.sets)
