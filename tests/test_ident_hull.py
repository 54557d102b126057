"""W = conv of residuals: exactness, flat clouds, trimming, inflation, disturbance.json."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from ident_helpers import PAPER_A, PAPER_B, simulate_dataset
from tbmpc_cli.core.artifacts import ArtifactError
from tbmpc_cli.core.errors import TbmpcError
from tbmpc_cli.stages.hull import load_disturbance, save_disturbance
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.coverage import disturbance_set
from tbmpc_cli.ident.hull import disturbance_from_points, hull, hull_candidates
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.core.polytope import Polytope, spread_directions

DIRS = spread_directions(3, 300)


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.normal(size=(5000, 3)) * [1e-3, 1e-2, 5e-3]


def test_hull_is_the_convex_hull(cloud: np.ndarray) -> None:
    W = hull(cloud)
    ref = ConvexHull(cloud)
    # same vertex set as Qhull on the whole cloud, and every residual inside
    np.testing.assert_array_equal(np.sort(W.vertices, axis=0), np.sort(cloud[ref.vertices], axis=0))
    assert np.all(W.contains(cloud, tol=1e-12))
    # the support function of W is the max over the cloud, in every direction
    np.testing.assert_allclose(W.support(DIRS), (DIRS @ cloud.T).max(axis=1), rtol=0, atol=1e-15)
    # facets: every H row is tight at some vertex
    slack = W.h[:, None] - W.H @ W.vertices.T
    assert np.all(slack.min(axis=1) < 1e-12)


def test_flat_cloud_is_hulled_in_its_subspace(cloud: np.ndarray) -> None:
    flat = cloud.copy()
    flat[:, 0] = 0.0  # an exact kinematic row: position residual identically 0
    d = disturbance_from_points(flat)
    assert "flat cloud: affine dimension 2 < 3" in " ".join(d.notes)
    assert np.all(d.W.contains(flat, tol=1e-12))
    np.testing.assert_allclose(d.W.support(DIRS), (DIRS @ flat.T).max(axis=1), atol=1e-15)
    assert d.W.support(np.array([1.0, 0, 0])) == pytest.approx(0.0, abs=1e-15)
    line = np.c_[cloud[:, 1], 2 * cloud[:, 1], -cloud[:, 1]]  # affine dimension 1
    assert len(hull_candidates(line)) == 2
    assert "affine dimension 1" in hull(line).note


def test_inflate_is_minkowski_sum_with_a_box(cloud: np.ndarray) -> None:
    m = np.array([1e-4, 2e-3, 5e-4])
    d = disturbance_from_points(cloud, inflate=m)
    base = hull(cloud)
    # h_{W ⊕ B}(d) = h_W(d) + Σ_j m_j |d_j|
    np.testing.assert_allclose(d.W.support(DIRS), base.support(DIRS) + np.abs(DIRS) @ m, atol=1e-14)
    # a flat cloud becomes full-dimensional (and the box margin gives it an interior around 0)
    flat = cloud.copy()
    flat[:, 0] = 0.0
    fd = disturbance_from_points(flat, inflate=1e-4)
    assert not fd.W.note and fd.W.support(np.array([1.0, 0, 0])) == pytest.approx(1e-4)
    assert fd.W.support(np.array([-1.0, 0, 0])) == pytest.approx(1e-4)


def test_trim_drops_the_requested_fraction(cloud: np.ndarray) -> None:
    d = disturbance_from_points(cloud, trim_quantile=0.02)
    assert d.n_points == 5000 and abs(d.n_used - 4900) <= 1
    outside = ~d.W.contains(cloud, tol=1e-15)
    assert 0 < outside.sum() <= 100
    # what is dropped is the most extreme by max_j |w_j − med_j| / σ_j
    score = np.max(np.abs(cloud - np.median(cloud, axis=0)) / cloud.std(axis=0), axis=1)
    assert score[outside].min() > np.quantile(score, 0.9)
    assert np.all(d.W.support(DIRS) <= hull(cloud).support(DIRS) + 1e-15)
    with pytest.raises(IdentError, match="trim quantile 0.5"):
        disturbance_from_points(cloud, trim_quantile=0.5)
    with pytest.raises(IdentError, match="inflate margin"):
        disturbance_from_points(cloud, inflate=-1.0)


def test_disturbance_set_uses_model_residuals() -> None:
    ds = simulate_dataset(n=800, noise=(1e-3, 1e-2, 5e-3), seed=9)
    model = LinearModel(tau=0.05, A=PAPER_A, B=PAPER_B)
    d = disturbance_set(ds, model, ds.axes)
    X, U, Xn = ds.pairs()
    Wk = Xn - X @ PAPER_A.T - U[:, None] * PAPER_B.T
    assert d.n_points == len(Wk)
    np.testing.assert_allclose(d.lo, Wk.min(axis=0), atol=1e-15)
    np.testing.assert_allclose(d.hi, Wk.max(axis=0), atol=1e-15)
    with pytest.raises(IdentError, match="model has tau = 0.02"):
        disturbance_set(ds, LinearModel(tau=0.02, A=PAPER_A, B=PAPER_B), ds.axes)


def test_disturbance_json_round_trip_and_refusals(tmp_path, cloud: np.ndarray) -> None:
    d = disturbance_from_points(cloud)
    p = tmp_path / "disturbance.json"
    save_disturbance(p, d.W, d.n_points, d.summary(), inputs=[])
    doc = json.loads(p.read_text())
    assert doc["schema"] == "tbmpc.disturbance/1" and doc["n_points"] == 5000
    assert {"H", "h", "vertices"} <= set(doc["W"])
    W = load_disturbance(p).W
    np.testing.assert_allclose(W.support(DIRS), d.W.support(DIRS), rtol=1e-15, atol=0)
    # tampering is refused (checksum), a wrong schema is refused, a hand-written box is accepted
    doc["W"]["h"][0] *= 2
    p.write_text(json.dumps(doc))
    with pytest.raises(ArtifactError, match="checksum"):
        load_disturbance(p)
    p.write_text(json.dumps({"schema": "tbmpc.model/1"}))
    with pytest.raises(ArtifactError, match="expected tbmpc.disturbance/1"):
        load_disturbance(p)
    box = Polytope.from_box([-1e-3, -1e-2, -1e-2], [1e-3, 1e-2, 1e-2])
    hand = {"schema": "tbmpc.disturbance/1", "n_points": 0, "W": {"H": box.H.tolist(), "h": box.h.tolist()}}
    p.write_text(json.dumps(hand))
    assert load_disturbance(p).W.support(np.array([0, 1.0, 0])) == pytest.approx(1e-2)
    hand["W"] = {"H": [[1.0, 0.0]], "h": [1.0]}
    p.write_text(json.dumps(hand))
    with pytest.raises(TbmpcError, match="key 'W'.*'H'"):
        load_disturbance(p)
    hand["W"] = {"H": [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], "h": [1.0, 1.0]}
    p.write_text(json.dumps(hand))
    with pytest.raises(IdentError, match="key 'W': the polytope is unbounded"):
        load_disturbance(p)
