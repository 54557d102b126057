"""The polytope type: support, maps, differences, redundancy, hulls of (flat) clouds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.polytope import Polytope, spread_directions


def test_box_support_lp_and_vertices_agree():
    box = Polytope.from_box([-1, -2, -3], [1, 2, 3])
    D = spread_directions(3, 50)
    exact = np.abs(D) @ np.array([1, 2, 3])
    np.testing.assert_allclose(box.support(D), exact, atol=1e-12)  # by vertices
    hrep = Polytope(box.H, box.h)  # no vertices: one LP per direction
    np.testing.assert_allclose(hrep.support(D), exact, atol=1e-8)
    assert box.support(np.array([1.0, 0, 0])) == pytest.approx(1.0)


def test_linear_map_and_pontryagin():
    box = Polytope.from_box([-1, -1], [1, 1])
    M = np.array([[2.0, 1.0], [0.0, 1.0]])
    img = box.linear_map(M)
    D = spread_directions(2, 36)
    # h_{MP}(d) = h_P(Mᵀd)
    np.testing.assert_allclose(Polytope(img.H, img.h).support(D), box.support(D @ M), atol=1e-8)
    small = Polytope.from_box([-0.25, -0.5], [0.25, 0.5])
    diff = box.minus(small)
    np.testing.assert_allclose(diff.h, [0.75, 0.5, 0.75, 0.5])
    assert box.contains_set(small) and not small.contains_set(box)


def test_minimal_removes_redundant_rows_and_chebyshev():
    box = Polytope.from_box([0, 0], [2, 2])
    extra = Polytope(np.vstack([box.H, [[1, 1]], [[1, 0]]]), np.r_[box.h, 10.0, 3.0])
    m = extra.minimal()
    assert len(m.h) == 4
    centre, radius = m.chebyshev()
    np.testing.assert_allclose(centre, [1, 1], atol=1e-9)
    assert radius == pytest.approx(1.0)
    assert not m.is_empty() and m.is_bounded()
    assert Polytope(np.array([[1.0, 0], [-1.0, 0]]), np.array([-1.0, 0.0])).is_empty()
    assert not Polytope(np.array([[1.0, 0]]), np.array([1.0])).is_bounded()


def test_vertex_enumeration_of_hrep():
    tri = Polytope(np.array([[-1.0, 0], [0, -1.0], [1, 1]]), np.array([0.0, 0.0, 1.0]))
    V = tri.vertex_enumeration()
    assert sorted(map(tuple, np.round(V, 9))) == [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0)]


def test_hull_of_full_cloud_matches_qhull():
    pts = np.random.default_rng(0).normal(size=(400, 3))
    P = Polytope.from_points(pts)
    hull = ConvexHull(pts)
    assert len(P.vertices) == len(hull.vertices)
    D = spread_directions(3, 100)
    np.testing.assert_allclose(Polytope(P.H, P.h).support(D), (D @ pts.T).max(axis=1), atol=1e-8)
    assert np.all(P.contains(pts, tol=1e-9))


@pytest.mark.parametrize("rank", [0, 1, 2])
def test_flat_cloud_is_handled_in_its_subspace(rank):
    rng = np.random.default_rng(3)
    basis = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :rank]
    c = np.array([0.1, -0.2, 0.3])
    pts = c + rng.normal(size=(200, rank)) @ basis.T if rank else np.tile(c, (5, 1))
    P = Polytope.from_points(pts)  # Qhull alone raises "initial simplex is flat"
    assert "flat cloud" in P.note and f"dimension {rank}" in P.note
    assert np.all(P.contains(pts, tol=1e-9))
    D = spread_directions(3, 60)
    np.testing.assert_allclose(Polytope(P.H, P.h).support(D), (D @ pts.T).max(axis=1), atol=1e-7)
    # the subspace is enforced: a point off the plane is outside
    normal = np.linalg.svd(pts - pts.mean(0))[2][-1]
    assert not P.contains(pts.mean(0) + 1e-3 * normal)


def test_from_dict_rejects_bad_shapes_and_inconsistent_vertices():
    with pytest.raises(SetsError, match="'h'"):
        Polytope.from_dict({"H": [[1, 0], [0, 1]], "h": [1.0]}, "f.json: key 'W'")
    with pytest.raises(SetsError, match="NaN"):
        Polytope.from_dict({"H": [[1.0]], "h": [float("nan")]}, "f.json: key 'W'")
    with pytest.raises(SetsError, match="vertices"):
        Polytope.from_dict({"H": [[1.0], [-1.0]], "h": [1.0, 1.0], "vertices": [[2.0]]}, "f.json")
    box = Polytope.from_box([-1, -1], [1, 1])
    again = Polytope.from_dict(box.to_dict())
    np.testing.assert_allclose(again.h, box.h)
