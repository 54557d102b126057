"""The numerics of ingest checked against independent derivations: the local quadratic fit
(exactness, the velocity gain G(x) = 3 (sin x − x cos x) / x³ of the docstring), frames,
tilts, nlerp, and the time-base helpers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation, Slerp

from tbmpc_cli.logs import timebase as T
from tbmpc_cli.logs.states import (frame_matrix, heading_tilts, local_quadratic, nlerp, quat_to_matrix, world_attitude,
                                   yaw_of, circular_mean)


def test_local_quadratic_exact_on_quadratics_with_irregular_times():
    rng = np.random.default_rng(0)
    ts = np.sort(rng.uniform(0, 2, 300))
    y = np.column_stack([1.0 - 2.0 * ts + 0.7 * ts**2, 3.0 * ts])
    t = np.linspace(0.2, 1.8, 33)
    val, der, n = local_quadratic(ts, y, t, 0.06)
    np.testing.assert_allclose(val[:, 0], 1.0 - 2.0 * t + 0.7 * t**2, atol=1e-9)
    np.testing.assert_allclose(der[:, 0], -2.0 + 1.4 * t, atol=1e-7)
    np.testing.assert_allclose(der[:, 1], 3.0, atol=1e-7)
    assert n.min() >= 3


@pytest.mark.parametrize("f", [1.0, 3.0, 4.8])
def test_velocity_gain_matches_docstring(f):
    h, fs = 0.06, 5000.0
    ts = np.arange(0, 3, 1 / fs)
    w = 2 * np.pi * f
    t = np.linspace(1.0, 2.0, 50)
    _, der, _ = local_quadratic(ts, np.sin(w * ts)[:, None], t, h)
    x = w * h
    gain = 3 * (np.sin(x) - x * np.cos(x)) / x**3
    np.testing.assert_allclose(der[:, 0], gain * w * np.cos(w * t), atol=2e-3 * w)
    if f == 4.8:
        assert gain == pytest.approx(1 / np.sqrt(2), abs=0.02)  # the stated −3 dB bandwidth 1.8 / (2π h)


def test_frame_matrix_y_up_is_a_right_handed_permutation():
    M = frame_matrix("y", (1.0, 1.0, 1.0))
    np.testing.assert_array_equal(M @ np.array([1.0, 2.0, 3.0]), [3.0, 1.0, 2.0])  # raw y (up) -> world z
    assert np.linalg.det(M) == pytest.approx(1.0)
    assert np.linalg.det(frame_matrix("z", (1.0, -1.0, 1.0))) == pytest.approx(-1.0)


def test_tilts_and_yaw_against_scipy():
    rng = np.random.default_rng(1)
    yaw, pitch, roll = 1.2, rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.3, 0.3, 50)
    q = Rotation.from_euler("ZYX", np.column_stack([np.full(50, yaw), pitch, roll])).as_quat()  # x, y, z, w
    R = world_attitude(q, np.eye(3))
    np.testing.assert_allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(yaw_of(R), yaw, atol=1e-12)
    tilt = heading_tilts(R, yaw)
    np.testing.assert_allclose(tilt[:, 0], pitch, atol=1e-12)
    np.testing.assert_allclose(tilt[:, 1], -roll, atol=1e-12)
    # the sign rule: a positive tilt tilts the thrust axis (body z) toward the positive heading axis
    bz = (Rotation.from_euler("Z", -yaw).as_matrix() @ R)[:, :, 2]
    assert np.all(np.sign(bz[:, 0]) == np.sign(tilt[:, 0])) and np.all(np.sign(bz[:, 1]) == np.sign(tilt[:, 1]))
    mean, spread = circular_mean(np.array([np.pi - 0.1, -np.pi + 0.1]))
    assert abs(abs(mean) - np.pi) < 1e-12 and spread == pytest.approx(0.1, rel=1e-2)


def test_nlerp_close_to_slerp_and_sign_safe():
    rng = np.random.default_rng(2)
    ts = np.arange(0, 1, 1 / 120)
    rots = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.02, (len(ts), 3)), axis=0))
    q = rots.as_quat()
    q[::3] *= -1  # the same rotations, alternate hemispheres
    t = np.linspace(0.01, 0.98, 77)
    got = Rotation.from_quat(nlerp(q, ts, t))
    want = Slerp(ts, rots)(t)
    assert np.max((got.inv() * want).magnitude()) < 1e-5
    np.testing.assert_allclose(quat_to_matrix(nlerp(q, ts, ts[:-1]))[:, :, :], rots.as_matrix()[:-1], atol=1e-12)


def test_timebase_helpers():
    tc = np.array([0.0, 0.05, 0.1, 0.4, 0.45])
    grid = 0.05 * np.arange(10)
    np.testing.assert_array_equal(T.hold_index(tc, grid), [0, 1, 2, 2, 2, 2, 2, 2, 3, 4])
    np.testing.assert_array_equal(T.in_gap(tc, grid, 0.25), [0, 0, 0, 1, 1, 1, 1, 1, 0, 0])
    dropped = T.in_gap(tc, grid, 0.25)
    np.testing.assert_array_equal(T.segments(dropped)[~dropped], [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(T.near(np.array([0, 0, 0, 0, 1, 0, 0, 0, 0, 0], bool), 1),
                                  [1, 0, 0, 1, 1, 1, 0, 0, 0, 1])



@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0, 10, allow_nan=False), min_size=2, max_size=40, unique=True),
       st.floats(0.01, 0.5), st.floats(0.05, 2.0))
def test_hold_and_gap_against_brute_force(times, tau, gap):
    ts = np.array(sorted(times))
    grid = ts[0] + tau * np.arange(int((ts[-1] - ts[0]) / tau) + 1)
    hold = T.hold_index(ts, grid)
    want = np.array([max(i for i, s in enumerate(ts) if s <= t + T.HOLD_TOLERANCE) for t in grid])
    np.testing.assert_array_equal(hold, want)
    inside = np.array([any(a < t < b and b - a > gap for a, b in zip(ts[:-1], ts[1:])) for t in grid])
    np.testing.assert_array_equal(T.in_gap(ts, grid, gap), inside)
