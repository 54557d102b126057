"""The simulator's real-flight traps: yaw while moving (world-frame dynamics), the control frame in
the loop, ground phases with takeoff and landing, the EKF height drift, PX4's land detector, the
hover trim (tilt bias, wind) and the attitude-loop lag; each checked against an independently
derived value, an invariance, or a log read back through tbmpc's own reader."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.core.config import ConfigError, load_config, parse_config
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.logs.writer import write_flight
from tbmpc_cli.sim.flight import require_stabilising, simulate_flight
from tbmpc_cli.sim.mocap import euler_zyx_from_quat
from tbmpc_cli.sim.topics import config_layout
from tbmpc_cli.sim.vehicle import AxisParams, rk4_step, world_rk4_step
from tbmpc_cli.stages.simulate import flight_settings

CFG = load_config("pipelines/ardrone2.yaml")
SIM = CFG.simulate
DT = 1.0 / SIM.rate
runner = CliRunner()

PX4_LOG = """log:
  frame: ned
  position: {topic: /fmu/out/vehicle_local_position, x: x, y: y, z: z}
  attitude: {topic: /fmu/out/vehicle_attitude, q: q}
  command: {topic: /fmu/out/vehicle_attitude_setpoint, x: -pitch_body, y: -roll_body, scale: 1.0}
  control_yaw: 0.3
"""
ALL_TRAPS = """simulate:
  yaw_rate: 1.0
  yaw_period: 6.0
  yaw_turns: [[4.0, 1.5]]
  tilt_bias: [0.03, -0.02]
  wind: [0.05, 0.0]
  attitude_lag: 0.07
  delay: [0.005, 0.005]
  height_drift: [0.6, 0.02]
  altitude_steps: [[3.0, 1.6]]
  ground: {enabled: true, before: 2.0, after: 2.0, tilt: [0.22, 0.0]}
"""


def settings(control_yaw: float = 0.0, **sim):
    cfg = dataclasses.replace(CFG, simulate=dataclasses.replace(SIM, **sim))
    return dataclasses.replace(flight_settings(cfg), control_yaw=control_yaw)


def px4_config(tmp: Path, simulate: str = ALL_TRAPS) -> Path:
    """The shipped config with PX4's split NED topics, a control yaw and the given simulate section."""
    lines = Path("pipelines/ardrone2.yaml").read_text().splitlines()
    start = lines.index("log:")
    end = next(i for i in range(start + 1, len(lines)) if lines[i][:1].isalpha())
    p = tmp / "px4.yaml"
    p.write_text("\n".join(lines[:start] + PX4_LOG.splitlines() + [""] + lines[end:]) + "\n" + simulate)
    return p


class Constant:
    """A policy that commands the same control-frame input whatever the state."""

    def __init__(self, ux: float, uy: float) -> None:
        self.u = {"x": ux, "y": uy}

    def reset(self, states, references) -> None:
        return None

    def command(self, t, states, references):
        return dict(self.u)


# --------------------------------------------------------------------------- world-frame dynamics


@pytest.mark.parametrize("psi", [0.0, 0.7])
def test_world_frame_model_at_constant_yaw_is_the_per_axis_model(psi: float) -> None:
    """At a constant yaw the world-frame state turned into the heading frame follows the per-axis model
    (rk4_step) with the gust turned alike: bit for bit at ψ = 0, to rounding otherwise."""
    p = AxisParams.from_config(SIM)
    rng = np.random.default_rng(3)
    n = 3000
    u = np.repeat(rng.uniform(-0.6, 0.6, (n // 60, 2)), 60, axis=0)
    hover = np.repeat(rng.random(n // 60) < 0.2, 60)
    f_h = rng.uniform(-0.09, 0.09, (n, 2))
    c, s = math.cos(psi), math.sin(psi)
    f_w = np.column_stack([c * f_h[:, 0] - s * f_h[:, 1], s * f_h[:, 0] + c * f_h[:, 1]])
    cs = ((c, s),) * 3
    xh, yh = [0.3, 0.0, 0.0], [-0.2, 0.0, 0.0]
    st = (c * 0.3 + s * 0.2, s * 0.3 - c * 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    worst = 0.0
    for k in range(n):
        xh = list(rk4_step(p, *xh, u[k, 0], bool(hover[k]), f_h[k, 0], DT))
        yh = list(rk4_step(p, *yh, u[k, 1], bool(hover[k]), f_h[k, 1], DT))
        st = world_rk4_step(p, (0.0, 0.0), cs, st, u[k, 0], u[k, 1], bool(hover[k]), f_w[k, 0], f_w[k, 1], DT)
        x, y, vx, vy, tf, tl = st[:6]
        mine = np.array([c * x + s * y, c * vx + s * vy, tf, -s * x + c * y, -s * vx + c * vy, tl])
        ref = np.array(xh + yh)
        if psi == 0.0:
            np.testing.assert_array_equal(mine, ref)
        worst = max(worst, float(np.abs(mine - ref).max()))
    assert worst < 1e-12
    assert abs(xh[1]) > 0.1 and abs(yh[2]) > 0.02  # the trajectory went somewhere


def test_the_closed_loop_is_invariant_under_turning_the_world() -> None:
    """Yaw ψ₀ = ψ_c = 0.7 and ψ₀ = ψ_c = 0 are the same flight in the control frame (no gusts, no
    mocap noise: nothing else tells the two apart): truth and body set-points agree to rounding."""
    quiet = dict(gust_sigma=0.0, mocap_noise=0.0, mocap_angle_noise=0.0)
    a = simulate_flight(settings(0.0, **quiet), "identification", 4, 10.0, yaw=0.0)
    b = simulate_flight(settings(0.7, **quiet), "identification", 4, 10.0, yaw=0.7)
    assert np.abs(a.truth.data - b.truth.data).max() < 1e-12
    assert np.abs(a.cmd.data - b.cmd.data).max() < 1e-12
    assert np.abs(a.truth.data[:, [0, 3]]).max() > 0.2  # it flew
    # while the world pose is turned by 0.7
    np.testing.assert_allclose(b.pose.data[:, 0], math.cos(0.7) * a.pose.data[:, 0] - math.sin(0.7) * a.pose.data[:, 1],
                               atol=1e-12)


def test_a_yawing_flight_keeps_speed_and_course_in_the_control_frame() -> None:
    """A constant control-frame input u while yawing at ω = 1 rad/s: the body set-points turn against
    the yaw (R₂(ψ_c − ψ̂) u), so the course stays put. In the control frame the tilt obeys
    ṫ = ω J t − C (t − G u_eff) (the tilt turns with the heading within the loop), u_eff the set-point
    turned on by ω τ/2 on average over the zero-order hold: t = C G (C I + ω J) u_eff / (C² + ω²), i.e.
    |t| = C G |u| / √(C² + ω²) at the angle atan(ω / C) + ω τ / 2; with linear drag only the velocity
    is g tan(t) / d₁ along it, at a constant speed although the heading turns through 20 rad."""
    s = settings(gust_sigma=0.0, excitation=0.0, hover_interval=0.0, drag_quadratic=0.0, delay=(0.0, 0.0),
                 yaw_turns=((0.0, 40.0),), yaw_turn_rate=1.0)
    r = simulate_flight(s, "identification", 1, 20.0, policy=Constant(0.1, 0.0))
    psi = r.world.data[:, 6]
    assert np.ptp(psi) == pytest.approx(20.0, abs=0.01)
    sel = r.truth.stamp > r.truth.stamp[-1] - 6.0
    T = r.truth.data[sel]
    C, G, w, tau = SIM.tilt_bandwidth, SIM.euler_angle_max, 1.0, CFG.tau
    tilt = np.hypot(T[:, 2], T[:, 5])
    assert tilt.mean() == pytest.approx(C * G * 0.1 / math.hypot(C, w), rel=1e-3)
    assert np.arctan2(T[:, 5], T[:, 2]).mean() == pytest.approx(math.atan2(w, C) + w * tau / 2, abs=2e-3)
    speed = np.hypot(T[:, 1], T[:, 4])
    assert speed.std() < 1e-3 * speed.mean()
    assert speed.mean() == pytest.approx(SIM.gravity * math.tan(tilt.mean()) / SIM.drag_linear, rel=2e-3)
    assert np.arctan2(T[:, 4], T[:, 1]).mean() == pytest.approx(np.arctan2(T[:, 5], T[:, 2]).mean(), abs=2e-3)
    # the world speed is the speed from the logged world positions (a frame-free quantity)
    W = r.world.data[sel]
    assert np.abs(np.hypot(W[:, 3], W[:, 4]) - speed).max() < 1e-12
    p = r.pose.data[np.isin(r.pose.stamp, r.truth.stamp[sel])]
    t = r.pose.stamp[np.isin(r.pose.stamp, r.truth.stamp[sel])]
    fd = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1])) / np.diff(t)
    assert np.median(fd) == pytest.approx(speed.mean(), rel=5e-3)
    # and the logged yaw is the true one (mocap noise only)
    yaw = np.unwrap(euler_zyx_from_quat(r.pose.data[:, 3:])[0])
    psi_at = np.interp(r.pose.stamp, r.world.stamp, psi)
    assert np.abs(yaw - psi_at).max() < 8 * SIM.mocap_angle_noise


# --------------------------------------------------------------------------- ground, drift, land detector


@pytest.fixture(scope="module")
def grounded():
    s = settings(ground=dataclasses.replace(SIM.ground, enabled=True, before=2.0, after=1.5, tilt=(0.22, -0.05)),
                 height_drift=(0.6, 0.02), altitude_steps=((2.0, 1.8),), altitude_speed=0.6)
    return simulate_flight(s, "identification", 5, 8.0)


def test_ground_phases_are_motionless_with_the_ground_tilt(grounded) -> None:
    r = grounded
    W, t = r.world.data, r.world.stamp
    ph = r.phases
    t0 = float(r.metadata["takeoff_time"]) - ph.t_takeoff  # ROS time of the first command
    assert float(r.metadata["takeoff_time"]) == pytest.approx(SIM.start_time + SIM.lead + 2.0)
    # the climb at 0.5 m/s to 1 m, 8 s of scenario, the descent from 1.8 m at 0.3 m/s
    assert ph.t_air - ph.t_takeoff == pytest.approx(SIM.altitude / SIM.ground.climb_speed)
    assert ph.t_land - ph.t_descent == pytest.approx(1.8 / SIM.ground.descent_speed)
    assert float(r.metadata["landing_time"]) == pytest.approx(t0 + ph.t_land)
    landed = W[:, 9] == 1.0
    expected = (t < float(r.metadata["takeoff_time"])) | (t >= float(r.metadata["landing_time"]))
    np.testing.assert_array_equal(landed, expected)
    assert landed[0] and landed[-1] and not landed.all()
    for part in (landed & (t < t0 + ph.t_air), landed & (t > t0 + ph.t_air)):
        G = W[part]
        assert np.all(G[:, [3, 4, 5]] == 0.0) and np.all(G[:, 2] == 0.0)  # still, on the ground
        assert np.ptp(G[:, 0]) == 0.0 and np.ptp(G[:, 1]) == 0.0
        np.testing.assert_array_equal(G[:, 7:9], np.tile([0.22, -0.05], (len(G), 1)))
    # the logged attitude shows the ground tilt (pitch forward 0.22, roll left −0.05 -> roll +0.05)
    on = np.isin(r.pose.stamp, t[landed])
    _, pitch, roll = euler_zyx_from_quat(r.pose.data[on, 3:])
    assert np.abs(pitch - 0.22).max() < 8 * SIM.mocap_angle_noise
    assert np.abs(roll - 0.05).max() < 8 * SIM.mocap_angle_noise
    # commands are all-zero (auto-hover) on the ground, in the climb and the descent
    off = (r.cmd.stamp < t0 + ph.t_air) | (r.cmd.stamp > t0 + ph.t_descent)
    assert np.all(r.cmd.data[off, :2] == 0.0) and np.any(r.cmd.data[~off, :2] != 0.0)
    # airborne: the horizontal motion goes on
    assert np.ptp(W[~landed, 0]) > 0.1


def test_the_height_drift_and_the_climbs_are_as_configured(grounded) -> None:
    r = grounded
    W = r.world.data
    j = np.searchsorted(r.world.stamp, r.pose.stamp)
    drift = r.pose.data[:, 2] - W[j, 2]  # logged minus true height
    expected = 0.6 + (0.02 - 0.6) * j / (len(r.world.stamp) - 1)
    assert np.abs(drift - expected).max() < 6 * SIM.mocap_noise
    # the true height: 0 on the ground, 1 m after the climb, 1.8 m after the mid-flight climb at 0.6 m/s
    ph = r.phases
    assert ph.height(np.array([ph.t_takeoff, ph.t_air, ph.t_air + 2.0, ph.t_air + 2.0 + 0.8 / 0.6, ph.t_land])) == \
        pytest.approx([0.0, 1.0, 1.0, 1.8, 0.0])
    vz = W[:, 5]
    assert vz.max() == pytest.approx(0.6) and vz.min() == pytest.approx(-SIM.ground.descent_speed)
    # ż is the derivative of the true height (away from the knots, where the slope changes)
    steady = np.r_[False, (vz[:-2] == vz[1:-1]) & (vz[2:] == vz[1:-1]), False]
    np.testing.assert_allclose(np.gradient(W[:, 2], 1.0 / SIM.mocap_rate)[steady], vz[steady], atol=1e-9)


def test_px4_flight_with_all_traps_writes_a_log_tbmpc_reads(tmp_path: Path) -> None:
    cfg = px4_config(tmp_path)
    out = tmp_path / "px4.mcap"
    res = runner.invoke(app, ["simulate", "--config", str(cfg), "--seed", "1", "--duration", "10", "--out", str(out),
                              "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["topics"]["landed"] == {"topic": "/fmu/out/vehicle_land_detected", "type": "px4_msgs/msg/VehicleLandDetected"}
    assert s["control_yaw"] == 0.3 and s["yaw_range"][1] - s["yaw_range"][0] > 2.0
    log = read_log(out, {"/fmu/out/vehicle_land_detected", "/fmu/out/vehicle_local_position", "/fmu/out/vehicle_attitude",
                         "/fmu/out/vehicle_attitude_setpoint", "/tbmpc/reference"})
    meta = {k.removeprefix("tbmpc."): v for k, v in log.metadata.items()}
    t_off, t_land = float(meta["takeoff_time"]), float(meta["landing_time"])
    assert s["takeoff_time"] == t_off and s["landing_time"] == t_land
    start = float(meta["takeoff_time"]) - 2.0 - CFG.simulate.lead  # 2 s on the ground after the lead-in
    ld = log.messages["/fmu/out/vehicle_land_detected"]
    msgs = [ld.decode(b) for b in ld.data]
    t = np.array([m.timestamp for m in msgs]) / 1e6 - 10.0 + start  # µs since the simulated boot
    landed = np.array([m.landed for m in msgs])
    np.testing.assert_array_equal(landed, (t < t_off - 1e-6) | (t >= t_land - 1e-6))
    assert all(m.maybe_landed == m.landed == m.ground_contact for m in msgs)
    assert landed[0] and landed[-1] and not landed.all()
    assert np.min(np.abs(t - t_off)) < 1e-6 and np.min(np.abs(t - t_land)) < 1e-6  # published at the changes ...
    assert np.diff(t).max() <= 1.0 + 1e-6  # ... and at least once a second
    # the logged height: NED down, with the EKF drift (+0.6 m at the start on the ground)
    lp = log.messages["/fmu/out/vehicle_local_position"]
    first, last = lp.decode(lp.data[0]), lp.decode(lp.data[-1])
    assert -first.z == pytest.approx(0.6, abs=1e-3) and -last.z == pytest.approx(0.02, abs=1e-3)
    mid = lp.decode(lp.data[len(lp.data) // 2])
    assert abs(mid.vx) + abs(mid.vy) > 0 and math.isfinite(mid.heading)
    ref = log.messages["/tbmpc/reference"]
    assert ref.decode(ref.data[-1]).header.frame_id == "control"
    # tbmpc's own tools read it
    res = runner.invoke(app, ["inspect", str(out)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["ingest", str(out), "--config", str(cfg), "--out", str(tmp_path / "ds.npz")])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize("fmt", ["mcap-ros1", "bag", "rosbag2"])
def test_every_format_carries_the_traps(tmp_path: Path, fmt: str) -> None:
    """A mocap (AR.Drone) layout with ground phases, drift and a yaw profile in the other formats: the
    pose carries the logged height and the true yaw, the metadata the phase times where the format has any."""
    s = settings(ground=dataclasses.replace(SIM.ground, enabled=True, before=1.0, after=1.0),
                 height_drift=(0.4, 0.0), yaw_rate=0.8, yaw_period=4.0)
    rec = simulate_flight(s, "identification", 2, 3.0)
    layout = config_layout(rec, CFG.log, ros_version=1 if fmt != "rosbag2" else 2)
    out = tmp_path / ("log" if fmt == "rosbag2" else f"log.{'bag' if fmt == 'bag' else 'mcap'}")
    write_flight(layout.record, out, fmt=fmt, extra=layout.extra, skip=layout.skip)
    log = read_log(out, {CFG.log.pose.topic})
    m = log.messages[CFG.log.pose.topic]
    poses = [m.decode(b) for b in m.data]
    z = np.array([p.pose.position.z for p in poses])
    assert z[0] == pytest.approx(0.4, abs=1e-3) and z[-1] == pytest.approx(0.0, abs=1e-3)
    q = np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in poses])
    yaw = np.unwrap(euler_zyx_from_quat(q)[0])
    assert np.ptp(yaw) == pytest.approx(0.8 * 4.0 / math.pi, abs=0.01)
    if fmt == "rosbag2":  # metadata.yaml's custom_data
        import yaml

        info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert float(info["custom_data"]["tbmpc.takeoff_time"]) == float(rec.metadata["takeoff_time"])
    elif fmt != "bag":  # a ROS 1 bag has no metadata
        meta = {k.removeprefix("tbmpc."): v for k, v in log.metadata.items()}
        assert float(meta["takeoff_time"]) == float(rec.metadata["takeoff_time"])


# --------------------------------------------------------------------------- hover trim and attitude lag


def test_tilt_bias_is_the_mean_logged_tilt_in_hover_and_wind_tilts_the_thrust() -> None:
    """Bias b (body) and wind w (world): at rest the thrust balances the wind, g tan t = −w, and the
    logged attitude is the thrust direction tilted by b, so its mean body tilt is
    b + R₂(−ψ) atan(−w / g). The identification law U = K (X − X_r) then holds the position off the
    waypoint by p − r = (u_c − K₂ t_log,c) / K₀ with u_c = R₂(ψ − ψ_c) (t_log / G), t_log the logged tilt."""
    b, w, psi = np.array([0.03, -0.02]), np.array([0.05, 0.0]), 0.5
    s = settings(tilt_bias=tuple(b), wind=tuple(w), gust_sigma=0.0, excitation=0.0, hover_interval=0.0,
                 waypoints=((0.5, 0.5),), start_offset=0.0)
    r = simulate_flight(s, "identification", 1, 40.0, yaw=psi)
    sel = r.pose.stamp > r.pose.stamp[-1] - 10.0
    _, pitch, roll = euler_zyx_from_quat(r.pose.data[sel, 3:])
    logged = np.array([pitch.mean(), -roll.mean()])
    c, s_ = math.cos(psi), math.sin(psi)
    thrust_w = np.arctan(-w / SIM.gravity)
    thrust_b = np.array([c * thrust_w[0] + s_ * thrust_w[1], -s_ * thrust_w[0] + c * thrust_w[1]])
    np.testing.assert_allclose(logged, b + thrust_b, atol=2e-4)
    # the truth's thrust tilt (control frame) balances the wind
    T = r.truth.data[r.truth.stamp > r.truth.stamp[-1] - 10.0]
    np.testing.assert_allclose([T[:, 2].mean(), T[:, 5].mean()], thrust_w, atol=2e-4)
    # the position offset of the linear law
    K = np.asarray(CFG.controller.K)
    t_log_c = np.array([c * logged[0] - s_ * logged[1], s_ * logged[0] + c * logged[1]])
    offset = (t_log_c / SIM.euler_angle_max - K[2] * t_log_c) / K[0]
    np.testing.assert_allclose([T[:, 0].mean() - 0.5, T[:, 3].mean() - 0.5], offset, atol=2e-3)
    assert np.abs(offset).max() > 0.1  # the trap: a bias of 0.03 rad holds the vehicle 0.1-0.2 m off


def test_attitude_lag_makes_the_tilt_response_second_order() -> None:
    """ṙ = (G U − r)/T_l, φ̇ = −C (φ − r): the step response is
    φ(t) = G U [1 − (e^{−C t} − C T_l e^{−t/T_l}) / (1 − C T_l)] (no rate limit reached at U = 0.2)."""
    T_l = 0.07
    p = dataclasses.replace(AxisParams.from_config(SIM), lag=T_l)
    st = (0.0,) * 8
    cs = ((1.0, 0.0),) * 3
    C, G, U = p.C, p.G, 0.2
    worst = 0.0
    for k in range(1, 1201):
        st = world_rk4_step(p, (0.0, 0.0), cs, st, U, 0.0, False, 0.0, 0.0, DT)
        t = k * DT
        exact = G * U * (1 - (math.exp(-C * t) - C * T_l * math.exp(-t / T_l)) / (1 - C * T_l))
        worst = max(worst, abs(st[4] - exact))
    assert worst < 1e-9
    assert st[4] == pytest.approx(G * U * (1 - (math.exp(-C) - C * T_l * math.exp(-1 / T_l)) / (1 - C * T_l)))
    # the identification law still holds the lagged drone (necessary check on the 4-state linearisation)
    require_stabilising(settings(attitude_lag=T_l, delay=(0.07, 0.07)))


def test_bad_trap_settings_are_config_errors_naming_the_key() -> None:
    text = Path("pipelines/ardrone2.yaml").read_text()
    for section, key in (("{ground: {tilt: [1.2, 0]}}", "simulate.ground.tilt"),
                         ("{ground: {climb_speed: 0}}", "simulate.ground.climb_speed"),
                         ("{ground: {landing: 1}}", "simulate.ground.landing"),
                         ("{yaw_rate: -1}", "simulate.yaw_rate"),
                         ("{yaw_turns: [[5, 1], [2, 1]]}", "simulate.yaw_turns"),
                         ("{altitude_steps: [[1, -1]]}", "simulate.altitude_steps"),
                         ("{tilt_bias: [0.7, 0]}", "simulate.tilt_bias"),
                         ("{attitude_lag: 2}", "simulate.attitude_lag")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            parse_config(text + f"\nsimulate: {section}\n")


@pytest.mark.parametrize("fmt", ["mcap", "bag"])
def test_a_configured_landed_topic_of_another_rig_gets_its_own_bool_type(tmp_path: Path, fmt: str) -> None:
    cfg = load_config("pipelines/ardrone2.yaml")
    lc = dataclasses.replace(cfg.log, airborne=dataclasses.replace(cfg.log.airborne, landed_topic="/rig/landed",
                                                                   landed_field="on_ground"))
    rec = simulate_flight(settings(ground=dataclasses.replace(SIM.ground, enabled=True, before=1.0, after=1.0)),
                          "identification", 1, 2.0)
    lay = config_layout(rec, lc, ros_version=1 if fmt == "bag" else 2)
    assert lay.topics["landed"] == {"topic": "/rig/landed", "type": "tbmpc_sim/msg/RigLanded"}
    out = tmp_path / f"landed.{fmt}"
    write_flight(lay.record, out, fmt=fmt, extra=lay.extra, skip=lay.skip)
    m = read_log(out, {"/rig/landed"}).messages["/rig/landed"]
    msgs = [m.decode(b) for b in m.data]
    t = np.array([x.header.stamp.sec + 1e-9 * x.header.stamp.nanosec for x in msgs])
    landed = np.array([x.on_ground for x in msgs])
    off, on = float(rec.metadata["takeoff_time"]), float(rec.metadata["landing_time"])
    np.testing.assert_array_equal(landed, (t < off - 1e-6) | (t >= on - 1e-6))
    assert landed.any() and not landed.all()
