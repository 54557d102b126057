"""The project's simulator (``tbmpc_cli.sim``) as a plant stepped one control period at a time.

``tbmpc_cli.sim.flight.simulate_flight`` flies a whole scenario with a policy inside its own loop;
a plant that a controller (or an autopilot emulator, :mod:`tbmpc_cli.plants.autopilot`) drives
from outside needs the same vehicle in steps. :class:`SimPlant` puts the simulator's own parts
together in that form, with the same random streams per seed:

* the truth: the world-frame model of :func:`tbmpc_cli.sim.vehicle.world_rk4_step` (RK4 at
  ``simulate.rate``, body tilts following the set-points through the attitude loop, its lag and
  bias, linear and quadratic drag), the clipped Ornstein–Uhlenbeck gusts plus the steady wind of
  :mod:`tbmpc_cli.sim.disturbance`, the yaw profile and the height of :class:`tbmpc_cli.sim.phases.Phases`
  (airborne throughout: the ground phases are not flown here);
* the command link: each set-point arrives after its transport delay (``simulate.delay``) and the
  newest arrived one is in force (:func:`tbmpc_cli.sim.disturbance.command_delays`); an exactly
  all-zero set-point (and :meth:`SimPlant.hover`) is the AR.Drone's auto-hover, as in the simulator;
* the measurement: mocap frames at ``simulate.mocap_rate`` with drops, bursts, noise and latency
  (:class:`tbmpc_cli.sim.mocap.MocapSchedule`) and the ground station's causal line-fit estimate in
  the control frame (:class:`tbmpc_cli.sim.estimator.MocapEstimator`).

Timeline: integration step n at Δt = 1/rate; ``simulate.lead`` seconds of mocap only, then the
flight time t = 0 (the first control instant) — log time ``simulate.start_time + lead + t``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from tbmpc_cli.core.config import SimulateConfig
from tbmpc_cli.core.frames import control_to_world, rotate_planar, world_to_control
from tbmpc_cli.plants.errors import PlantError
from tbmpc_cli.plants.loop import IntegratedPlant, Observation, PoseSample
from tbmpc_cli.sim.disturbance import command_delays, gust_series
from tbmpc_cli.sim.estimator import MocapEstimator
from tbmpc_cli.sim.mocap import MocapSchedule
from tbmpc_cli.sim.phases import Phases
from tbmpc_cli.sim.vehicle import AxisParams, world_rk4_step


def _ratio(value: float, what: str) -> int:
    r = int(round(value))
    if r < 1 or abs(value - r) > 1e-6 * max(1.0, value):
        raise PlantError(f"key 'simulate.rate': {what} must be a whole number of integration steps (got {value:.6g})")
    return r


class SimPlant(IntegratedPlant):
    """The simulated AR.Drone (module docstring), started at ``start`` (control-frame x, y) plus the
    simulator's random start offset, for flights of up to ``duration`` seconds."""

    name = "sim"

    def __init__(self, sim: SimulateConfig, tau: float, control_yaw: float, seed: int, duration: float,
                 start: tuple[float, float] = (0.0, 0.0), yaw: Optional[float] = None) -> None:
        if not (math.isfinite(duration) and duration > 0):
            raise PlantError(f"the flight duration must be > 0 seconds (got {duration!r})")
        self.tau = float(tau)
        self.control_yaw = float(control_yaw)
        self.sim = sim
        self.dt = 1.0 / sim.rate
        self.per_frame = _ratio(sim.rate / sim.mocap_rate, "rate / mocap_rate")
        self.per_cmd = _ratio(sim.rate * tau, "rate * tau")
        self.n_lead = int(round(sim.lead * sim.rate))
        n_steps = self.n_lead + int(round(duration * sim.rate)) + 2 * self.per_cmd + 1
        self.n_steps = n_steps
        streams = np.random.SeedSequence(seed).spawn(5)
        rng_gust, rng_link, rng_mocap, _rng_exc, rng_start = (np.random.default_rng(s) for s in streams)
        gust = np.column_stack([gust_series(rng_gust, n_steps, self.dt, sim.gust_sigma, sim.gust_time, sim.gust_max)
                                for _ in range(2)])
        self._force = (gust + np.asarray(sim.wind, dtype=float)).tolist()
        self._delays = command_delays(rng_link, n_steps // self.per_cmd + 2, sim.delay).tolist()
        n_frames = (n_steps - 1) // self.per_frame + 1
        self._frames = MocapSchedule.draw(rng_mocap, n_frames, sim)
        psi0 = sim.yaw if yaw is None else float(yaw)
        airborne = dataclasses.replace(sim, ground=dataclasses.replace(sim.ground, enabled=False))
        self._phases = Phases.plan(airborne, duration, psi0)
        t_half = (np.arange(2 * n_steps - 1) * 0.5 - self.n_lead) * self.dt
        psi_half = self._phases.yaw(t_half)
        self._psi_half = psi_half.tolist()
        self._cos, self._sin = np.cos(psi_half).tolist(), np.sin(psi_half).tolist()
        self._p = AxisParams.from_config(sim)
        self._bias = (float(sim.tilt_bias[0]), float(sim.tilt_bias[1]))
        self._estimator = MocapEstimator(self.control_yaw, sim.estimator_window)
        offset = rng_start.uniform(-sim.start_offset, sim.start_offset, 2)
        x0, y0 = control_to_world(np.array([[start[0] + offset[0], start[1] + offset[1], 0.0]]), self.control_yaw)[0, :2]
        b = self._bias
        self._state = (float(x0), float(y0), 0.0, 0.0, 0.0, 0.0, b[0], b[1])
        self.clock_offset = sim.start_time + self.n_lead * self.dt
        self._n = 0
        self._sent = 0
        self._pending: list[tuple[int, int, float, float, bool]] = []  # arrival step, index, u_f, u_l, hover
        self._active: tuple[int, float, float, bool] = (-1, 0.0, 0.0, True)  # index, u_f, u_l, hover
        self._poses: list[PoseSample] = []
        self._expose()
        self._integrate(self.n_lead)

    # ------------------------------------------------------------------ the plant

    @property
    def t(self) -> float:
        """Flight time of the current integration step [s] (0 at the first control instant)."""
        return (self._n - self.n_lead) * self.dt

    @property
    def steps(self) -> int:
        """The current integration step n."""
        return self._n

    def observe(self) -> Observation:
        """The ground station's estimate at the current step (frames received by now only)."""
        try:
            X = self._estimator.estimate(self._n * self.dt)
        except ValueError:
            raise PlantError("no mocap frame received yet; raise key 'simulate.lead'") from None
        return Observation(t=self.t, states=X, yaw=float(self._estimator.yaw), age=0.0)

    def send(self, u_body: np.ndarray) -> None:
        """Publish the body set-points now; they arrive after the link's delay."""
        uf, ul = float(u_body[0]), float(u_body[1])
        self._queue(uf, ul, uf == 0.0 and ul == 0.0)

    def hover(self) -> None:
        """The neutral set-point: the all-zero command (the AR.Drone's auto-hover)."""
        self._queue(0.0, 0.0, True)

    def truth(self) -> np.ndarray:
        """(6,) the true control-frame [x, v_x, tilt_x, y, v_y, tilt_y] now."""
        return self._truth_now()

    def close(self) -> None:
        return None

    # ------------------------------------------------------------------ internals

    def _queue(self, uf: float, ul: float, hover: bool) -> None:
        if self._sent >= len(self._delays):
            raise PlantError("the simulated flight is longer than the duration it was set up for")
        arrival = self._n + int(math.ceil(self._delays[self._sent] / self.dt - 1e-9))
        self._pending.append((arrival, self._sent, uf, ul, hover))
        self._sent += 1

    def _truth_now(self) -> np.ndarray:
        x, y, vx, vy, tf, tl = self._state[:6]
        psi = self._psi_half[2 * self._n]
        p = world_to_control(np.array([[x, y, 0.0], [vx, vy, 0.0]]), self.control_yaw)
        tc = rotate_planar(np.array([tf, tl]), psi - self.control_yaw)
        return np.array([p[0, 0], p[1, 0], tc[0], p[0, 1], p[1, 1], tc[1]])

    def _expose(self) -> None:
        n = self._n
        if n % self.per_frame:
            return
        j = n // self.per_frame
        fr = self._frames
        if not fr.kept[j]:
            return
        x, y, vx, vy, tf, tl = self._state[:6]
        psi = self._psi_half[2 * n]
        z = float(self._phases.height(np.array([(n - self.n_lead) * self.dt]))[0])
        pose = fr.measure(j, x, y, z, tf + self._bias[0], tl + self._bias[1], psi)
        self._estimator.add(n * self.dt, n * self.dt + fr.latency[j], pose)
        stamp = self.sim.start_time + n * self.dt
        self._poses.append(PoseSample(stamp, stamp + float(fr.latency[j]), pose, self._truth_now(),
                                      np.array([vx, vy, 0.0])))

    def _integrate(self, count: int) -> None:
        if self._n + count >= self.n_steps:
            raise PlantError("the simulated flight is longer than the duration it was set up for")
        p, bias, dt = self._p, self._bias, self.dt
        for _ in range(count):
            n = self._n
            if self._pending:
                arrived = [c for c in self._pending if c[0] <= n]
                if arrived:
                    self._pending = [c for c in self._pending if c[0] > n]
                    newest = max(arrived, key=lambda c: c[1])
                    if newest[1] > self._active[0]:  # an older command arriving late is dropped
                        self._active = (newest[1], newest[2], newest[3], newest[4])
            _, uf, ul, hover = self._active
            i = 2 * n
            cs = ((self._cos[i], self._sin[i]), (self._cos[i + 1], self._sin[i + 1]), (self._cos[i + 2], self._sin[i + 2]))
            f = self._force[n]
            self._state = world_rk4_step(p, bias, cs, self._state, uf, ul, hover, f[0], f[1], dt)
            self._n = n + 1
            self._expose()
