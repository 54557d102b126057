"""Simulated flights: streams and rates, mocap noise and drops, yaw, hover, determinism,
the Policy protocol, and the closed loop with the paper's K (flight zone, identified structure)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tbmpc_cli.core.config import ConfigError, load_config, parse_config
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.sim import LinearFeedback, Policy, SimError
from tbmpc_cli.sim.mocap import euler_zyx_from_quat

CFG = load_config("pipelines/ardrone2.yaml")
SIM = CFG.simulate


def with_sim(**changes):
    return dataclasses.replace(CFG, simulate=dataclasses.replace(SIM, **changes))


@pytest.fixture(scope="module")
def flight():
    return fly(CFG, "identification", 11, 60.0)


@pytest.fixture(scope="module")
def yawed():
    return fly(CFG, "identification", 12, 20.0, yaw=1.2)


def test_streams_have_the_documented_rates_and_layout(flight):
    r = flight
    period = 1 / SIM.mocap_rate
    steps = np.round((r.truth.stamp - r.truth.stamp[0]) / period)
    np.testing.assert_allclose(r.truth.stamp - r.truth.stamp[0], steps * period, atol=1e-6)
    assert np.all(np.diff(steps) == 1)  # the truth is logged at every exposure, 120 Hz
    assert r.truth.stamp[-1] - r.truth.stamp[0] == pytest.approx(SIM.lead + 60.0, abs=period)
    assert r.truth.stamp[0] == SIM.start_time
    c = r.cmd
    assert c.data.shape == (int(60.0 / CFG.tau) + 1, 6)
    np.testing.assert_allclose(np.diff(c.log_time), CFG.tau, atol=1e-6)
    assert c.log_time[0] == pytest.approx(SIM.start_time + SIM.lead)
    assert np.all(c.data[:, 2:] == 0)
    assert r.pose.data.shape[1] == 7 and r.truth.data.shape[1] == 6
    np.testing.assert_allclose(np.linalg.norm(r.pose.data[:, 3:], axis=1), 1.0, atol=1e-12)
    assert r.reference is not None and r.reference.data.shape == (len(c.log_time), 3)
    assert r.nominal is None  # the linear law has no nominal trajectory
    assert r.metadata["seed"] == "11" and r.metadata["scenario"] == "identification"


def test_mocap_frames_are_dropped_now_and_then_and_logged_with_latency(flight):
    r = flight
    n_frames = len(r.truth.stamp)
    kept = np.isin(r.truth.stamp, r.pose.stamp)
    assert kept.sum() == len(r.pose.stamp)
    drop = 1 - kept.mean()
    expected = SIM.mocap_drop + SIM.mocap_burst * (2 + SIM.mocap_burst_frames) / 2
    assert 0.4 * expected < drop < 2.0 * expected
    edges = np.diff(np.r_[0, (~kept).astype(int), 0])
    runs = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]  # lengths of the dropped runs
    assert runs.min() == 1
    assert runs.max() >= 2 and runs.max() <= SIM.mocap_burst_frames + 1  # bursts, bounded
    lat = r.pose.log_time - r.pose.stamp
    assert lat.min() >= SIM.mocap_latency[0] and lat.max() <= SIM.mocap_latency[1]
    assert n_frames > 7000


def test_mocap_noise_has_the_configured_size(flight):
    r = flight
    idx = np.searchsorted(r.truth.stamp, r.pose.stamp)
    T = r.truth.data[idx]
    err = r.pose.data[:, :2] - T[:, [0, 3]]  # yaw = 0: heading = world
    assert err.std() == pytest.approx(SIM.mocap_noise, rel=0.1)
    assert (r.pose.data[:, 2] - SIM.altitude).std() == pytest.approx(SIM.mocap_noise, rel=0.1)
    yaw, pitch, roll = euler_zyx_from_quat(r.pose.data[:, 3:])
    assert (pitch - T[:, 2]).std() == pytest.approx(SIM.mocap_angle_noise, rel=0.1)
    assert (-roll - T[:, 5]).std() == pytest.approx(SIM.mocap_angle_noise, rel=0.1)
    assert yaw.std() == pytest.approx(SIM.mocap_angle_noise, rel=0.1)


def test_the_truth_obeys_the_drag_law_with_positive_tilt_accelerating_forward(flight):
    T = flight.truth.data
    dt = 1 / SIM.mocap_rate
    for i in (0, 3):
        v, phi = T[:, i + 1], T[:, i + 2]
        acc = np.gradient(v, dt)
        model = SIM.gravity * np.tan(phi) - SIM.drag_linear * v - SIM.drag_quadratic * v * np.abs(v)
        gust = (acc - model)[2:-2]
        assert np.abs(gust).max() <= SIM.gust_max + 2e-3  # what is left is the bounded gust
        assert np.abs(gust).std() > 0.2 * SIM.gust_sigma  # ... and it is there
        assert np.corrcoef(phi, acc)[0, 1] > 0.8
        np.testing.assert_allclose(np.gradient(T[:, i], dt)[2:-2], v[2:-2], atol=1e-4)


def test_yawed_flight_logs_the_yaw_and_keeps_the_control_frame_truth(yawed):
    """ψ = 1.2, ψ_c = 0: the truth is in the control frame (here the world), its tilts the body
    tilts (pitch, −roll of the pose) turned by ψ − ψ_c; waypoints are control-frame ones."""
    r = yawed
    assert r.yaw == 1.2 and r.metadata["control_yaw"] == "0.0"
    idx = np.searchsorted(r.truth.stamp, r.pose.stamp)
    T = r.truth.data[idx]
    assert np.abs(r.pose.data[:, 0] - T[:, 0]).max() < 8 * SIM.mocap_noise
    assert np.abs(r.pose.data[:, 1] - T[:, 3]).max() < 8 * SIM.mocap_noise
    yaw, pitch, roll = euler_zyx_from_quat(r.pose.data[:, 3:])
    assert np.abs(yaw - 1.2).max() < 8 * SIM.mocap_angle_noise
    c, s = math.cos(1.2), math.sin(1.2)
    # body tilts of the truth: R₂(−ψ) [tilt_x, tilt_y]
    tf, tl = c * T[:, 2] + s * T[:, 5], -s * T[:, 2] + c * T[:, 5]
    assert np.abs(pitch - tf).max() < 8 * SIM.mocap_angle_noise
    assert np.abs(-roll - tl).max() < 8 * SIM.mocap_angle_noise
    assert np.abs(T[:, 2] - tf).max() > 0.01  # the control-frame tilt is not the body one
    # references are logged per control axis, exactly as tracked (frame_id "control")
    assert r.reference_frame == "control"
    rx, ry = r.reference.data[:, 0], r.reference.data[:, 1]
    wp = np.asarray(SIM.waypoints)
    assert np.abs(np.c_[rx, ry][:, None, :] - wp[None]).sum(axis=2).min(axis=1).max() < 1e-9
    # the flight flies the control-frame waypoints: the position follows them in the world
    ends = r.cmd.stamp[::round(SIM.waypoint_hold / CFG.tau)][1:]
    reached = np.column_stack([np.interp(ends, r.truth.stamp, r.truth.data[:, i]) for i in (0, 3)])
    assert np.abs(reached[:, None, :] - wp[None]).max(axis=2).min(axis=1).max() < 0.06


def test_auto_hover_phases_send_all_zero_twists_and_brake(flight):
    r = flight
    t = r.cmd.log_time - r.cmd.log_time[0]
    zero = np.all(r.cmd.data == 0, axis=1)
    start = t < SIM.hover_start - 1e-9
    assert zero[start].all()
    mid = (t >= SIM.hover_start + SIM.hover_interval - 1e-9) & (t < SIM.hover_start + SIM.hover_interval + SIM.hover_duration - 1e-9)
    assert mid.sum() == round(SIM.hover_duration / CFG.tau) and zero[mid].all()
    assert zero.sum() == start.sum() + mid.sum()  # never elsewhere
    # during the mid-flight hover (after the link delay) the tilt opposes the velocity
    t0 = r.cmd.log_time[mid][0] + SIM.delay[1] + 0.15
    t1 = r.cmd.log_time[mid][-1] + CFG.tau
    sel = (r.truth.stamp > t0) & (r.truth.stamp < t1)
    T = r.truth.data[sel]
    for i in (0, 3):
        moving = np.abs(T[:, i + 1]) > 0.02
        if moving.any():
            assert np.all(np.sign(T[moving, i + 2]) == -np.sign(T[moving, i + 1]))


def test_the_excitation_is_bounded_and_in_the_commands(flight):
    r = flight
    active = ~np.all(r.cmd.data == 0, axis=1)
    U = r.cmd.data[active, :2]
    assert np.abs(U).max() <= 1.0
    # the commands are the linear law plus ±excitation: their differences jump by 2·a now and then
    assert np.abs(np.diff(U, axis=0)).max() >= 2 * SIM.excitation * 0.9


def test_same_seed_same_flight_and_other_seed_other_flight():
    a = fly(CFG, "identification", 5, 8.0)
    b = fly(CFG, "identification", 5, 8.0)
    c = fly(CFG, "identification", 6, 8.0)
    for name in ("pose", "cmd", "truth", "reference"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(x.stamp, y.stamp) and np.array_equal(x.log_time, y.log_time)
        assert np.array_equal(x.data, y.data)
    assert a.metadata == b.metadata
    assert not np.array_equal(a.truth.data, c.truth.data)
    assert not np.array_equal(a.pose.stamp, c.pose.stamp) or not np.array_equal(a.pose.data, c.pose.data)


class _Recorder:
    """A policy with both optional hooks: a linear law that logs a fake nominal and a lagged reference."""

    def __init__(self) -> None:
        self.law = LinearFeedback(CFG.controller.K)
        self.resets = 0
        self.calls: list[float] = []
        self._ref = {"x": 0.0, "y": 0.0}

    def reset(self, states, references):
        self.resets += 1
        assert set(states) == {"x", "y"} and all(np.shape(s) == (3,) for s in states.values())

    def command(self, t, states, references):
        self.calls.append(t)
        self._ref = {"x": references["x"] + 0.01, "y": references["y"] - 0.01}
        self._last = states
        return self.law.command(t, states, references)

    def reference(self):
        return self._ref

    def nominal(self):
        return {a: (self._last[a] * 2.0, 0.125) for a in ("x", "y")}


def test_validation_needs_a_policy_and_logs_its_hooks():
    with pytest.raises(SimError, match="needs a controller") as err:
        fly(CFG, "validation", 1, 5.0)
    assert err.value.remedy == "controller"  # the command line adds: pass --controller controller.json
    pol = _Recorder()
    assert isinstance(pol, Policy)
    r = fly(CFG, "validation", 1, 5.0, policy=pol)
    n_active = len(r.cmd.log_time) - round(SIM.hover_start / CFG.tau)
    assert pol.resets == 1 and len(pol.calls) == n_active
    assert pol.calls[0] == pytest.approx(SIM.hover_start)
    assert r.nominal is not None and r.nominal.data.shape == (n_active, 8)
    assert np.all(r.nominal.data[:, 6:] == 0.125)
    np.testing.assert_array_equal(r.nominal.log_time, r.cmd.log_time[-n_active:])
    ref = r.reference.data
    assert ref[-1, 0] == pytest.approx(SIM.validation_waypoints[0][0] + 0.01)
    assert np.all(np.all(r.cmd.data[-n_active:, :2] != 0, axis=1))
    assert r.metadata["policy"] == "_Recorder"


def test_bad_arguments_are_sim_errors():
    with pytest.raises(SimError, match="unknown scenario"):
        fly(CFG, "acrobatics", 1, 5.0)
    with pytest.raises(SimError, match="seed"):
        fly(CFG, "identification", -1, 5.0)
    with pytest.raises(SimError, match="duration"):
        fly(CFG, "identification", 1, float("nan"))
    with pytest.raises(SimError, match="simulate.rate"):
        fly(with_sim(rate=1000.0), "identification", 1, 1.0)  # 1000/120 is not whole
    text = open("pipelines/ardrone2.yaml").read()
    with pytest.raises(ConfigError, match="simulate.rate"):
        parse_config(text + "\nsimulate: {rate: 100}\n")
    with pytest.raises(ConfigError, match="simulate.delay"):
        parse_config(text + "\nsimulate: {delay: [0.08, 0.02]}\n")
    with pytest.raises(ConfigError, match="simulate.wind"):
        parse_config(text + "\nsimulate: {wind: 3}\n")
    cfg = parse_config(text + "\nsimulate: {yaw: 0.5, waypoints: [[0, 0], [0.2, 0.1]]}\n")
    assert cfg.simulate.yaw == 0.5 and cfg.simulate.waypoints == ((0.0, 0.0), (0.2, 0.1))


@pytest.fixture(scope="module")
def long_flight():
    return fly(CFG, "identification", 21, 240.0)


def test_a_long_closed_loop_identification_flight_stays_in_the_flight_zone(long_flight):
    T = long_flight.truth.data
    lo, hi = CFG.constraints.position
    assert T[:, [0, 3]].min() > lo and T[:, [0, 3]].max() < hi
    assert np.abs(T[:, [1, 4]]).max() < CFG.constraints.velocity
    assert np.abs(T[:, [2, 5]]).max() < CFG.constraints.angle
    # it visits every waypoint of the schedule (within 10 cm at the end of each hold)
    ref = long_flight.reference.data[:, :2]
    change = np.nonzero(np.any(np.diff(ref, axis=0) != 0, axis=1))[0]
    ends = long_flight.reference.log_time[change]
    pos = np.column_stack([np.interp(ends, long_flight.truth.stamp, T[:, i]) for i in (0, 3)])
    assert np.abs(pos - ref[change]).max() < 0.1
    assert len(change) >= 240.0 / SIM.waypoint_hold - 2


def test_the_truth_on_the_tau_grid_fits_a_model_of_the_papers_structure(long_flight):
    """Least squares on the noise-free truth at the command instants (hover samples left out):
    A has the paper's structure and magnitudes, the input enters through the tilt."""
    r = long_flight
    t = r.cmd.log_time
    X = {a: np.column_stack([np.interp(t, r.truth.stamp, r.truth.data[:, 3 * i + j]) for j in range(3)])
         for i, a in enumerate("xy")}
    zero = np.all(r.cmd.data == 0, axis=1)
    bad = zero | np.r_[False, zero[:-1]] | np.r_[False, False, zero[:-2]]
    ok = ~bad[:-1] & ~bad[1:]
    Xk = np.vstack([X[a][:-1][ok] for a in "xy"])
    X1 = np.vstack([X[a][1:][ok] for a in "xy"])
    Uk = np.concatenate([r.cmd.data[:-1, i][ok] for i in (0, 1)])
    row_v, *_ = np.linalg.lstsq(np.column_stack([Xk[:, 1], Xk[:, 2], Uk]), X1[:, 1], rcond=None)
    row_p, *_ = np.linalg.lstsq(np.column_stack([Xk[:, 2], Uk]), X1[:, 2], rcond=None)
    a_v, a_vphi, b_v = row_v
    a_phi, b_phi = row_p
    assert 0.95 < a_v < 0.99 and 0.38 < a_vphi < 0.52 and b_v >= -1e-3  # paper: .97, .4294, .01
    assert 0.9 < a_phi < 0.96 and 0.02 < b_phi < 0.06  # paper: .9389, .0695 (the link delay slows it)
    assert 0.35 < b_phi / (1 - a_phi) < 0.7  # ≈ G = 0.52 rad per unit U
    # and the paper's K stabilises this identified model
    A = np.array([[1, CFG.tau, 0.0], [0, a_v, a_vphi], [0, 0, a_phi]])
    B = np.array([[0.0], [b_v], [b_phi]])
    assert np.abs(np.linalg.eigvals(A + B @ np.array([CFG.controller.K]))).max() < 0.99


def test_a_flight_without_mocap_before_the_first_active_command_is_a_sim_error():
    with pytest.raises(SimError, match="simulate.lead"):
        fly(with_sim(lead=0.0, hover_start=0.0), "identification", 1, 1.0)
    # one hover second is enough for the estimator to have frames
    r = fly(with_sim(lead=0.0), "identification", 1, 2.0)
    assert r.cmd.log_time[0] == r.truth.stamp[0]


def test_a_policy_must_command_both_axes():
    class OneAxis(_Recorder):
        def command(self, t, states, references):
            return {"x": 0.1}

    with pytest.raises(SimError, match="axes x and y"):
        fly(CFG, "validation", 1, 2.0, policy=OneAxis())
