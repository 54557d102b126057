"""The simulator's physics is what tbmpc_cli.sim says: tilt loop, drag law, hover braking,
gusts, command link, linearisation and its discretisation (independent references:
closed forms, scipy's ODE solver, scipy's rotations)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from tbmpc_cli.core.config import SimulateConfig
from tbmpc_cli.sim.disturbance import active_commands, command_delays, gust_series
from tbmpc_cli.sim.estimator import MocapEstimator
from tbmpc_cli.sim.mocap import euler_zyx_from_quat, heading_to_world, quat_from_euler_zyx, world_to_heading
from tbmpc_cli.sim.vehicle import (
    AxisParams,
    closed_loop,
    continuous_linearization,
    discretize,
    rk4_step,
    steady_tilt,
    terminal_velocity,
)

SIM = SimulateConfig()
P = AxisParams.from_config(SIM)
DT = 1.0 / SIM.rate
K_PAPER = np.array([-0.5, -0.4, -1.0])
TAU = 0.05


def run(p: AxisParams, state, u: float, seconds: float, hover: bool = False, f: float = 0.0):
    x, v, phi = state
    traj = [(x, v, phi)]
    for _ in range(int(round(seconds / DT))):
        x, v, phi = rk4_step(p, x, v, phi, u, hover, f, DT)
        traj.append((x, v, phi))
    return np.array(traj)


def test_steady_state_tilt_is_the_commanded_fraction_of_euler_angle_max_and_saturates():
    for u in (0.3, -0.45, 1.7, -3.0):
        traj = run(P, (0.0, 0.0, 0.0), u, 12.0)
        expected = P.G * max(-1.0, min(1.0, u))
        assert steady_tilt(P, u) == pytest.approx(expected)
        assert traj[-1, 2] == pytest.approx(expected, abs=1e-8)
    assert P.G == pytest.approx(0.52)


def test_tilt_time_constant_is_one_over_C():
    u = 0.2  # C·G·u = 0.21 rad/s: far below the rate limit
    traj = run(P, (0.0, 0.0, 0.0), u, 2.0)
    t = np.arange(len(traj)) * DT
    np.testing.assert_allclose(traj[:, 2], P.G * u * (1 - np.exp(-P.C * t)), atol=1e-10)
    k = int(round(1.0 / P.C / DT))
    assert traj[k, 2] / (P.G * u) == pytest.approx(1 - math.exp(-1), abs=1e-6)


def test_tilt_rate_limit_saturates_a_large_step():
    p = dataclasses.replace(P, omega_max=0.5)
    traj = run(p, (0.0, 0.0, -p.G), 1.0, 0.4)  # −G -> +G: C·2G = 2.08 rad/s > 0.5 rad/s
    rate = np.diff(traj[:, 2]) / DT
    assert rate.max() == pytest.approx(0.5, rel=1e-9)
    np.testing.assert_allclose(traj[:, 2], -p.G + 0.5 * np.arange(len(traj)) * DT, atol=1e-12)


def test_terminal_velocity_balances_thrust_against_linear_and_quadratic_drag():
    for u in (0.1, 0.3, -0.5):
        phi = P.G * u
        vt = terminal_velocity(P, phi)
        ref = brentq(lambda v: P.g * math.tan(phi) - P.d1 * v - P.d2 * v * abs(v), -20, 20)
        assert vt == pytest.approx(ref, rel=1e-12)
        traj = run(P, (0.0, 0.0, phi), u, 25.0)  # the tilt starts at its steady state
        assert traj[-1, 1] == pytest.approx(vt, rel=1e-6)
    # the quadratic term matters: at u = 0.5 the speed is well below the linear-drag-only g·tanφ/d₁
    phi = P.G * 0.5
    assert terminal_velocity(P, phi) < 0.85 * P.g * math.tan(phi) / P.d1
    # a steady gust of f shifts the balance
    assert terminal_velocity(P, 0.0, 0.05) == pytest.approx(brentq(lambda v: 0.05 - P.d1 * v - P.d2 * v * abs(v), 0, 1))


def test_auto_hover_brakes_actively():
    traj = run(P, (0.0, 0.6, 0.0), 0.9, 8.0, hover=True)  # U is ignored in hover
    assert traj[40, 2] < -0.005  # tilts against the motion
    assert abs(traj[-1, 1]) < 0.01
    # faster than the drag alone would stop it
    coast = run(P, (0.0, 0.6, 0.0), 0.0, 2.0)
    brake = traj[: len(coast)]
    assert abs(brake[-1, 1]) < 0.6 * abs(coast[-1, 1])


def test_gusts_are_a_bounded_ornstein_uhlenbeck_process():
    rng = np.random.default_rng(5)
    dt, sigma, T = 1 / 120, 0.03, 1.5
    f = gust_series(rng, 200_000, dt, sigma, T, 1.0)  # bound far away: the plain OU law
    assert f.std() == pytest.approx(sigma, rel=0.1)
    lag = int(round(T / dt))
    rho = np.corrcoef(f[:-lag], f[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1), abs=0.08)
    g = gust_series(np.random.default_rng(5), 50_000, dt, sigma, T, 0.04)
    assert np.abs(g).max() <= 0.04 and np.abs(g).max() == pytest.approx(0.04)


def test_command_delays_lie_in_the_wifi_range_and_older_late_commands_are_dropped():
    rng = np.random.default_rng(1)
    d = command_delays(rng, 5000, SIM.delay)
    assert d.min() >= 0.02 and d.max() <= 0.08
    assert d.min() < 0.022 and d.max() > 0.078
    per_cmd = int(round(SIM.rate * TAU))
    publish = np.arange(0, 5000 * per_cmd, per_cmd)
    active = active_commands(publish, d, DT, int(publish[-1]) + 200)
    assert np.all(np.diff(active) >= 0)  # never goes back to an older command
    arrival = publish + np.ceil(d / DT - 1e-9).astype(int)
    shown = np.unique(active[active >= 0])
    for k in shown[:-1]:
        first = np.argmax(active == k)
        assert first == arrival[k]  # applied exactly when it arrives
        assert 0.02 - 1e-12 <= (first - publish[k]) * DT <= 0.08 + DT
    # a command overtaken by its successor (delay difference > τ) is never applied
    overtaken = np.nonzero(arrival[:-1] >= arrival[1:])[0]
    assert len(overtaken) > 0 and not np.isin(overtaken, shown).any()


def test_active_commands_on_a_hand_made_schedule():
    publish = np.array([0, 10, 20])
    delays = np.array([0.5, 0.2, 0.9]) * DT * 10  # arrive at steps 5, 12, 29
    active = active_commands(publish, delays, DT, 35)
    assert list(active[:5]) == [-1] * 5
    assert list(active[5:12]) == [0] * 7 and list(active[12:29]) == [1] * 17 and list(active[29:]) == [2] * 6


def test_quaternion_convention_is_zyx_and_the_tilt_signs_follow_rep103():
    rng = np.random.default_rng(3)
    e = rng.uniform([-3, -0.5, -0.5], [3, 0.5, 0.5], (50, 3))
    q = quat_from_euler_zyx(e[:, 0], e[:, 1], e[:, 2])
    ref = Rotation.from_euler("ZYX", e).as_quat()  # scalar-last (x, y, z, w)
    np.testing.assert_allclose(q * np.sign(q[:, 3:]), ref * np.sign(ref[:, 3:]), atol=1e-12)
    yaw, pitch, roll = euler_zyx_from_quat(q)
    np.testing.assert_allclose(np.column_stack([yaw, pitch, roll]), e, atol=1e-12)
    # positive pitch tilts the thrust (body z) toward +x, positive roll toward −y
    thrust = lambda qq: Rotation.from_quat(qq).apply([0, 0, 1])  # noqa: E731
    assert thrust(quat_from_euler_zyx(0.0, 0.2, 0.0))[0] > 0.19
    assert thrust(quat_from_euler_zyx(0.0, 0.0, 0.2))[1] < -0.19
    xw, yw = heading_to_world(np.array([1.0]), np.array([0.0]), math.pi / 2)
    assert (xw[0], yw[0]) == pytest.approx((0.0, 1.0))
    xh, yh = world_to_heading(xw, yw, math.pi / 2)
    assert (xh[0], yh[0]) == pytest.approx((1.0, 0.0))


def test_linearization_discretised_by_zoh_has_the_closed_form_and_paper_structure():
    Ac, Bc = continuous_linearization(P)
    A, B = discretize(Ac, Bc, TAU)
    aphi, av = math.exp(-P.C * TAU), math.exp(-P.d1 * TAU)
    assert A[2, 2] == pytest.approx(aphi) and A[1, 1] == pytest.approx(av)
    assert A[0, 1] == pytest.approx((1 - av) / P.d1)
    assert A[1, 2] == pytest.approx(P.g * (av - aphi) / (P.C - P.d1))
    assert B[2, 0] == pytest.approx(P.G * (1 - aphi))
    assert A[0, 0] == 1 and A[1, 0] == A[2, 0] == A[2, 1] == 0 and B.min() >= 0
    # resembles the paper's identified model: A = [[1, .049, .0524], [0, .97, .4294], [0, 0, .9389]]
    assert A[0, 1] == pytest.approx(0.049, rel=0.05) and A[1, 1] == pytest.approx(0.97, abs=0.005)
    assert A[1, 2] == pytest.approx(0.4294, rel=0.2) and A[2, 2] == pytest.approx(0.9389, abs=0.05)


@pytest.mark.parametrize("delay", [0.0, 0.02, 0.05, 0.065, 0.08])
def test_delayed_discretisation_matches_an_ode_solution(delay):
    Ac, Bc = continuous_linearization(P)
    A, B = discretize(Ac, Bc, TAU, delay)
    rng = np.random.default_rng(7)
    u = rng.uniform(-0.5, 0.5, 12)
    n = len(u)

    def inp(t):  # the input applied at time t: u_k from kτ + delay on (zero before)
        k = int(math.floor((t - delay) / TAU + 1e-12))
        return u[k] if 0 <= k < n else 0.0

    breaks = sorted({k * TAU for k in range(n + 1)} | {k * TAU + delay for k in range(n)})
    x = np.zeros(3)
    X = [x.copy()]
    t_grid = [k * TAU for k in range(n + 1)]
    for a, b in zip(breaks[:-1], breaks[1:]):
        if b - a < 1e-12:
            continue
        ua = inp(0.5 * (a + b))
        sol = solve_ivp(lambda t, s: Ac @ s + Bc[:, 0] * ua, (a, b), x, rtol=1e-11, atol=1e-13)
        x = sol.y[:, -1]
        if any(abs(b - tg) < 1e-12 for tg in t_grid):
            X.append(x.copy())
    z = np.zeros(A.shape[0])
    for k in range(n):
        z = A @ z + B[:, 0] * u[k]
        np.testing.assert_allclose(z[:3], X[k + 1], atol=1e-9)


@pytest.mark.parametrize("delay", [0.0, 0.02, 0.05, 0.08])
def test_paper_K_stabilises_the_discretised_linearisation_with_the_link_delay(delay):
    Ac, Bc = continuous_linearization(P)
    A, B = discretize(Ac, Bc, TAU, delay)
    rho = np.abs(np.linalg.eigvals(closed_loop(A, B, K_PAPER))).max()
    assert rho < 0.97  # Schur, and about as fast as the paper's A + BK (0.956)
    assert rho > 0.94


def test_estimator_is_exact_on_straight_lines_and_causal():
    """Control yaw 0.4: the control frame is the world turned by 0.4; the vehicle yaws at 0.8 rad/s
    (through ±π, unwrapped), so the yaw estimate is the line extrapolated to t and the tilts are the
    thrust axis b = R e₃ seen in the control frame."""
    est = MocapEstimator(control_yaw=0.4, window=0.1)
    c, s = math.cos(0.4), math.sin(0.4)
    for j in range(40):
        t = j / 120
        xh, yh = 0.3 + 0.5 * t, -0.2 - 0.25 * t
        yaw = math.pi - 0.1 + 0.8 * t  # crosses +π: the quaternion's yaw wraps to −π
        pose = np.r_[c * xh - s * yh, s * xh + c * yh, 1.0, quat_from_euler_zyx(yaw, 0.05, -0.02)]
        est.add(t, t + 0.004, pose)
    t = 30 / 120 + 0.002  # frames with log time after t are not yet received
    X = est.estimate(t)
    assert est.yaw == pytest.approx(math.pi - 0.1 + 0.8 * t, abs=1e-9)
    # the newest received frame (j = 29): b in the world, then turned by −0.4
    yaw29 = math.pi - 0.1 + 0.8 * 29 / 120
    R = Rotation.from_euler("ZYX", [yaw29, 0.05, -0.02]).as_matrix()
    b = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ R[:, 2]
    assert X["x"] == pytest.approx([0.3 + 0.5 * t, 0.5, math.atan2(b[0], b[2])], abs=1e-9)
    assert X["y"] == pytest.approx([-0.2 - 0.25 * t, -0.25, math.atan2(b[1], b[2])], abs=1e-9)
    with pytest.raises(ValueError):
        MocapEstimator(0.0, 0.1).estimate(0.0)
