"""One simulated flight: truth, command link, motion capture and ground station in closed loop.

Timeline (integer integration steps n at Δt = 1/rate, ROS time start_time + nΔt; the phases
— ground, takeoff climb, scenario, descent, ground — and the yaw ψ(t) of tbmpc_cli.sim.phases):

* mocap frames are exposed every rate/mocap_rate steps from n = 0; the truth is
  logged at every exposure (``/sim/truth``: control-frame [x, v_x, tilt_x, y, v_y, tilt_y],
  the tilts the body tilts turned by ψ − ψ_c), the kept frames as PoseStamped
  (stamp = exposure, log time = stamp + latency; the true yaw, the logged height);
* from n = lead·rate the ground station runs every τ·rate steps: it estimates
  X_meas in the control frame and the yaw ψ̂ causally from the frames received
  (tbmpc_cli.sim.estimator), asks the policy for control-frame inputs (or sends an
  all-zero Twist in a hover phase, and on the ground, in the climb and in the descent),
  adds the excitation, turns them into body set-points with ψ̂
  (``core.frames.to_body``), clips each to [−1, 1] and publishes them at that instant;
* each command reaches the drone after its transport delay and is held until a
  newer one arrives (tbmpc_cli.sim.disturbance); the drone hovers (brakes)
  until the first command arrives and while the command in force is all-zero;
  on the ground it is motionless (zero velocity, the ground tilt) and ignores commands;
* the world-frame model is integrated by RK4 over every step (tbmpc_cli.sim.vehicle).

Randomness: one ``numpy`` SeedSequence per flight seed, spawned into independent
streams (gusts, link, mocap, excitation, start), so a flight is a pure function of
(config, scenario, seed, duration, policy, yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from tbmpc_cli import __version__
from tbmpc_cli.core.config import SimulateConfig
from tbmpc_cli.core.frames import control_to_world, rotate_planar, to_body, world_to_control
from tbmpc_cli.logs.record import FlightRecord, TimedArray
from tbmpc_cli.sim.disturbance import active_commands, command_delays, gust_series
from tbmpc_cli.sim.errors import SimError
from tbmpc_cli.sim.estimator import MocapEstimator
from tbmpc_cli.sim.mocap import MocapSchedule
from tbmpc_cli.sim.policy import LinearFeedback, Policy
from tbmpc_cli.sim.scenario import SCENARIOS, build_scenario
from tbmpc_cli.sim.phases import Phases
from tbmpc_cli.sim.vehicle import AxisParams, continuous_linearization, discretize, world_rk4_step

MAX_DURATION = 4 * 3600.0
AXES = ("x", "y")


@dataclass(frozen=True)
class FlightSettings:
    """What a simulated flight takes from the pipeline config: the simulator's settings, the sampling
    period τ, the identification law's K (``controller.K``), the control frame's yaw ψ_c
    (``log.control_yaw``) and, for the log's metadata, where they came from (the config file and the
    sha256 of its ``tau``, ``controller`` and ``simulate`` sections)."""

    sim: SimulateConfig
    tau: float
    K: tuple[float, ...]
    config: str = "<config>"
    config_sha256: str = ""
    control_yaw: float = 0.0


#: columns of :attr:`SimulatedFlight.world`
WORLD_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "yaw", "tilt_f", "tilt_l", "landed")


@dataclass
class SimulatedFlight(FlightRecord):
    """A :class:`FlightRecord` plus the simulator's whole truth at every mocap exposure, in memory only
    (tests recover the phases, the yaw and the world motion from it; the log has ``/sim/truth``):
    ``world`` data (p, 10) = world x, y, true z, v_x, v_y, v_z, yaw ψ, body tilts (forward, left) of the
    thrust direction, landed (1/0) (:data:`WORLD_COLUMNS`); ``phases`` the flight's timeline."""

    world: Optional[TimedArray] = None
    phases: Optional[Phases] = field(default=None, repr=False)


def require_stabilising(s: FlightSettings) -> None:
    """Refuse an identification law U = K (X − X_r) that cannot hold the simulated drone.

    The truth linearised about hover (the paper's (1), :func:`tbmpc_cli.sim.vehicle.continuous_linearization`)
    is discretised with a zero-order hold at τ, with the shortest and the longest command delay of
    ``simulate.delay`` (Åström & Wittenmark §2.3, :func:`discretize`); the closed loop A + B K must be
    Schur at both. This is necessary, not sufficient (the true loop is nonlinear and saturates), but a
    K that fails it flies the drone away. :class:`SimError` (exit 2) names controller.K."""
    Ac, Bc = continuous_linearization(AxisParams.from_config(s.sim))
    K = np.asarray(s.K, dtype=float)
    for delay in sorted(set(s.sim.delay)):
        A, B = discretize(Ac, Bc, s.tau, delay)
        K_aug = np.zeros((1, A.shape[0]))
        K_aug[0, :3] = K  # the law feeds back the vehicle state only, not the delayed inputs
        rho = float(np.max(np.abs(np.linalg.eigvals(A + B @ K_aug))))
        if not rho < 1.0:
            raise SimError(
                f"key 'controller.K' = {K.tolist()}: the identification flight's law U = K (X − X_r) does not "
                f"stabilise the simulated drone (spectral radius {rho:.4f} >= 1 at a command delay of {delay:g} s); "
                "use a stabilising K such as the paper's [-0.5, -0.4, -1.0]"
            )


def _ratio(value: float, key: str, what: str) -> int:
    r = int(round(value))
    if r < 1 or abs(value - r) > 1e-6 * max(1.0, value):
        raise SimError(f"key 'simulate.{key}': {what} must be a whole number of integration steps (got {value:.6g})")
    return r


def simulate_flight(
    settings: FlightSettings,
    scenario: str,
    seed: int,
    duration: float,
    *,
    policy: Optional[Policy] = None,
    yaw: Optional[float] = None,
    progress: Optional[Callable[[float], None]] = None,
) -> SimulatedFlight:
    """Fly ``scenario`` for ``duration`` seconds of scenario and return the :class:`SimulatedFlight`.

    ``policy`` defaults to the paper's linear law U = K (X_meas − X_r) with K = ``settings.K``
    for the identification scenario; the validation scenario needs one (the TBMPC). ``yaw``
    overrides ``simulate.yaw`` (the initial heading ψ₀). With ``simulate.ground`` the log also holds
    the ground phases, the climb and the descent around the scenario. ``progress`` is called with
    the fraction done.
    """
    sim, tau = settings.sim, settings.tau
    if scenario not in SCENARIOS:
        raise SimError(f"unknown scenario '{scenario}': use one of {', '.join(SCENARIOS)}")
    if policy is None:
        if scenario == "validation":
            raise SimError("scenario 'validation' needs a controller (a TubePolicy of a controller.json)",
                           remedy="controller")
        require_stabilising(settings)
        policy = LinearFeedback(settings.K)
    designed_tau = getattr(policy, "tau", None)  # a controller artifact's sampling period
    if designed_tau is not None and abs(designed_tau - tau) > 1e-12:
        raise SimError(
            f"{getattr(policy, 'source', 'the controller')}: key 'tau' is {designed_tau:g} s but the config's tau is "
            f"{tau:g} s; fly it with the config it was exported with, or export it again"
        )
    if not (isinstance(seed, int) and seed >= 0):
        raise SimError(f"seed must be an integer >= 0 (got {seed!r})")
    if not (math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise SimError(f"duration must be in (0, {MAX_DURATION:.0f}] seconds (got {duration!r})")
    psi0 = sim.yaw if yaw is None else float(yaw)
    if not math.isfinite(psi0):
        raise SimError(f"yaw must be a finite angle in radians (got {yaw!r})")
    psi_c = float(settings.control_yaw)
    if not math.isfinite(psi_c):
        raise SimError(f"key 'log.control_yaw' must be a finite angle in radians (got {psi_c!r})")

    dt = 1.0 / sim.rate
    per_frame = _ratio(sim.rate / sim.mocap_rate, "rate", "rate / mocap_rate")
    per_cmd = _ratio(sim.rate * tau, "rate", "rate * tau")
    phases = Phases.plan(sim, duration, psi0)
    n_lead = int(round(sim.lead * sim.rate))
    n_steps = n_lead + int(round(phases.t_end * sim.rate)) + 1
    publish = np.arange(n_lead, n_steps, per_cmd, dtype=np.int64)
    n_cmd = len(publish)
    n_frames = (n_steps - 1) // per_frame + 1
    if n_cmd < 1:
        raise SimError(f"duration {duration} s is shorter than one command period ({tau} s)")

    streams = np.random.SeedSequence(seed).spawn(5)
    rng_gust, rng_link, rng_mocap, rng_exc, rng_start = (np.random.default_rng(s) for s in streams)
    gust = np.column_stack(
        [gust_series(rng_gust, n_steps, dt, sim.gust_sigma, sim.gust_time, sim.gust_max) for _ in AXES]
    )
    force = (gust + np.asarray(sim.wind, dtype=float)).tolist()  # world-frame gusts plus the steady wind
    delays = command_delays(rng_link, n_cmd, sim.delay)
    active = active_commands(publish, delays, dt, n_steps)
    frames = MocapSchedule.draw(rng_mocap, n_frames, sim)
    plan = build_scenario(sim, scenario, rng_exc, n_cmd, tau, duration)
    p = AxisParams.from_config(sim)
    estimator = MocapEstimator(psi_c, sim.estimator_window)

    # the timeline on the integration grid: ψ at every half step (RK4's stages), landed per step,
    # true and logged heights per frame (the EKF drift: linear over the frames)
    t_half = (np.arange(2 * n_steps - 1) * 0.5 - n_lead) * dt
    psi_half = phases.yaw(t_half)
    cos_h, sin_h = np.cos(psi_half).tolist(), np.sin(psi_half).tolist()
    landed = phases.landed((np.arange(n_steps) - n_lead) * dt).tolist()
    t_frame_rel = (np.arange(n_frames) * per_frame - n_lead) * dt
    z_true = phases.height(t_frame_rel)
    vz_true = phases.climb_rate(t_frame_rel)
    d0, d1 = sim.height_drift
    z_log = (z_true + (d0 + (d1 - d0) * np.arange(n_frames) / max(1, n_frames - 1))).tolist()
    bias = (float(sim.tilt_bias[0]), float(sim.tilt_bias[1]))
    gf, gl = (float(sim.ground.tilt[0]), float(sim.ground.tilt[1])) if phases.ground else (0.0, 0.0)

    r0 = plan.reference(0.0)
    offset = rng_start.uniform(-sim.start_offset, sim.start_offset, 2)
    x0, y0 = control_to_world(np.array([[r0[0] + offset[0], r0[1] + offset[1], 0.0]]), psi_c)[0, :2]
    # x, y, v_x, v_y, body tilts, lagged set-points (the loop at rest: the set-point is the shown tilt)
    state = (float(x0), float(y0), 0.0, 0.0, gf, gl, gf + bias[0], gl + bias[1])
    ground_xy = (state[0], state[1])
    on_ground = False

    world = np.empty((n_frames, len(WORLD_COLUMNS)))
    pose_rows: list[np.ndarray] = []
    pose_idx: list[int] = []
    cmd = np.zeros((n_cmd, 2))
    cmd_zero = np.zeros(n_cmd, dtype=bool)
    refs = np.empty((n_cmd, 2))
    nominal = np.full((n_cmd, 8), np.nan)
    has_nominal = False
    ref_hook = getattr(policy, "reference", None)
    nom_hook = getattr(policy, "nominal", None)
    was_active = False
    k = 0
    tick = max(1, n_steps // 100)

    for n in range(n_steps):
        if landed[n]:  # on the ground: motionless, tilted by the ground, commands ignored
            if not on_ground:
                ground_xy, on_ground = (state[0], state[1]), True
            state = (ground_xy[0], ground_xy[1], 0.0, 0.0, gf, gl, gf + bias[0], gl + bias[1])
        else:
            on_ground = False
        if n % per_frame == 0:
            j = n // per_frame
            x, y, vx, vy, tf, tl = state[:6]
            psi = psi_half[2 * n]
            world[j] = (x, y, z_true[j], vx, vy, vz_true[j], psi, tf, tl, 1.0 if landed[n] else 0.0)
            if frames.kept[j]:
                pose = frames.measure(j, x, y, z_log[j], tf + bias[0], tl + bias[1], psi)
                estimator.add(n * dt, n * dt + frames.latency[j], pose)
                pose_rows.append(pose)
                pose_idx.append(j)
        if k < n_cmd and n == publish[k]:
            t_rel = (n - n_lead) * dt
            t_scn = t_rel - phases.t_air
            sched = plan.reference(t_scn)
            references = {"x": sched[0], "y": sched[1]}
            if not phases.in_scenario(t_rel) or plan.hovering(t_scn):
                cmd_zero[k] = True
                was_active = False
            else:
                try:
                    X = estimator.estimate(n * dt)
                except ValueError:
                    raise SimError(
                        "no mocap frame was received before the first active command; "
                        "raise key 'simulate.lead' or 'simulate.hover_start'"
                    ) from None
                if not was_active:
                    policy.reset(X, references)
                    was_active = True
                u = policy.command(t_scn, X, references)
                if not all(axis in u for axis in AXES):
                    raise SimError(f"the policy {type(policy).__name__} must return a command for axes x and y, got {sorted(u)}")
                u_c = np.empty(2)
                for a, axis in enumerate(AXES):
                    u_c[a] = float(u[axis]) + plan.excitation[k, a]
                    if not math.isfinite(u_c[a]):
                        raise SimError(f"the policy returned a non-finite command on axis {axis} at t = {t_scn:.2f} s")
                u_b = to_body(u_c, estimator.yaw, psi_c)  # the body set-points of the measured yaw
                cmd[k] = np.clip(u_b, -1.0, 1.0)
                cmd_zero[k] = bool(cmd[k, 0] == 0.0 and cmd[k, 1] == 0.0)
                if ref_hook is not None:
                    tracked = ref_hook()
                    references = {"x": float(tracked["x"]), "y": float(tracked["y"])}
                if nom_hook is not None:
                    nom = nom_hook()
                    nominal[k, 0:3] = np.asarray(nom["x"][0], dtype=float)
                    nominal[k, 3:6] = np.asarray(nom["y"][0], dtype=float)
                    nominal[k, 6] = float(nom["x"][1])
                    nominal[k, 7] = float(nom["y"][1])
                    has_nominal = True
            refs[k] = (references["x"], references["y"])
            k += 1
        if n == n_steps - 1:
            break
        if not landed[n]:
            a = active[n]
            hover = a < 0 or cmd_zero[a]
            uf, ul = (0.0, 0.0) if hover else (cmd[a, 0], cmd[a, 1])
            i = 2 * n
            cs = ((cos_h[i], sin_h[i]), (cos_h[i + 1], sin_h[i + 1]), (cos_h[i + 2], sin_h[i + 2]))
            f = force[n]
            state = world_rk4_step(p, bias, cs, state, uf, ul, hover, f[0], f[1], dt)
        if progress is not None and n % tick == 0:
            progress(n / n_steps)

    if progress is not None:
        progress(1.0)
    t_frames = sim.start_time + np.arange(n_frames) * (per_frame * dt)
    idx = np.asarray(pose_idx, dtype=np.int64)
    t_cmd = sim.start_time + publish * dt
    twist = np.zeros((n_cmd, 6))
    twist[:, :2] = cmd
    zeros = np.zeros(n_frames)
    pos_c = world_to_control(np.column_stack([world[:, 0], world[:, 1], zeros]), psi_c)
    vel_c = world_to_control(np.column_stack([world[:, 3], world[:, 4], zeros]), psi_c)
    tilt_c = rotate_planar(world[:, 7:9], world[:, 6] - psi_c)  # body tilts in the control frame
    truth = np.column_stack([pos_c[:, 0], vel_c[:, 0], tilt_c[:, 0], pos_c[:, 1], vel_c[:, 1], tilt_c[:, 1]])
    t0 = sim.start_time + n_lead * dt  # the ROS time of the first command
    record = SimulatedFlight(
        pose=TimedArray(t_frames[idx], t_frames[idx] + frames.latency[idx], np.asarray(pose_rows)),
        cmd=TimedArray(t_cmd, t_cmd, twist),
        truth=TimedArray(t_frames, t_frames, truth),
        # the waypoint per control axis, exactly as the policy tracked it (frame_id "control"), so that
        # a replay rebuilds the nominal trajectory bit for bit without re-estimating the yaw
        reference=TimedArray(t_cmd, t_cmd, np.column_stack([refs[:, 0], refs[:, 1],
                                                            phases.height((publish - n_lead) * dt)])),
        yaw=psi0,
        reference_frame="control",
        metadata={
            "simulator": f"tbmpc {__version__}",
            "scenario": scenario,
            "seed": str(seed),
            "duration": repr(float(duration)),
            "yaw": repr(psi0),
            "control_yaw": repr(psi_c),
            "tau": repr(tau),
            "config": settings.config,
            "config_sha256": settings.config_sha256,
            "policy": type(policy).__name__,
            **phases.metadata(t0),
        },
        world=TimedArray(t_frames, t_frames, world),
        phases=phases,
    )
    if has_nominal:
        rows = ~np.isnan(nominal[:, 0])
        record.nominal = TimedArray(t_cmd[rows], t_cmd[rows], nominal[rows])
    return record
