"""The timeline of a simulated flight: ground phases, takeoff and landing, altitude, yaw.

Times ``t`` here are seconds since the first command (negative in the mocap-only lead-in).
Without ``simulate.ground`` the vehicle is airborne throughout at the flight altitude and the
scenario starts at t = 0. With it::

    [−lead, t_takeoff)            landed (t_takeoff = ground.before)
    [t_takeoff, t_air)            climb at climb_speed to the flight altitude (t_air: the scenario starts)
    [t_air, t_air + duration]     the scenario (its own times s = t − t_air)
    (t_air + duration, t_land)    descent at descent_speed to the ground
    [t_land, t_end]               landed (t_end = t_land + ground.after)

The true height z(t) is piecewise linear through those knots and the ``altitude_steps``
(each flown at ``altitude_speed`` from the altitude in force when it starts, or later when
the previous change has not finished), so it is ``np.interp`` of the knots and ż is the slope
of the segment in force. The yaw follows the scenario time clipped to [0, duration] (the
vehicle does not turn on the ground, nor while climbing or descending)::

    ψ(s) = ψ₀ + ω T/(2π) (1 − cos(2π s / T))              (ψ̇ = ω sin(2π s/T), ``yaw_rate``, ``yaw_period``)
         + Σ_i Δψ_i · clip((s − s_i) r / |Δψ_i|, 0, 1)     (``yaw_turns`` (s_i, Δψ_i) at rate r = ``yaw_turn_rate``)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.config import SimulateConfig


@dataclass(frozen=True)
class Phases:
    """The timeline of one flight (module docstring); times in s since the first command."""

    ground: bool  #: the flight starts and ends on the ground
    t_takeoff: float
    t_air: float  #: the scenario starts (the climb ends)
    t_descent: float  #: the scenario ends (the descent starts)
    t_land: float  #: touchdown
    t_end: float  #: the last command
    knots_t: np.ndarray  #: knots of the true height
    knots_z: np.ndarray
    psi0: float
    yaw_rate: float
    yaw_period: float
    yaw_turns: tuple[tuple[float, float], ...]
    yaw_turn_rate: float

    @classmethod
    def plan(cls, sim: SimulateConfig, duration: float, psi0: float) -> "Phases":
        g = sim.ground
        alt = sim.altitude
        if g.enabled:
            t_to = g.before
            t_air = t_to + alt / g.climb_speed
            kt, kz = [t_to - 1.0, t_to, t_air], [0.0, 0.0, alt]
        else:
            t_to = t_air = 0.0
            kt, kz = [-1.0, 0.0], [alt, alt]
        z = alt
        free = t_air  # when the previous altitude change is over
        for s, target in sim.altitude_steps:
            start = max(t_air + s, free)
            if start >= t_air + duration:
                break
            end = start + abs(target - z) / sim.altitude_speed
            kt += [start, end]
            kz += [z, target]
            z, free = target, end
        t_desc = t_air + duration
        if free > t_desc:  # a change still under way when the scenario ends: cut it there
            z = float(np.interp(t_desc, kt, kz))
            keep = [i for i, t in enumerate(kt) if t < t_desc]
            kt, kz = [kt[i] for i in keep], [kz[i] for i in keep]
        kt.append(t_desc)
        kz.append(z)
        if g.enabled:
            t_land = t_desc + z / g.descent_speed
            t_end = t_land + g.after
            kt += [t_land, t_end + 1.0]
            kz += [0.0, 0.0]
        else:
            t_land = t_end = t_desc
            kt.append(t_desc + 1.0)
            kz.append(z)
        return cls(g.enabled, t_to, t_air, t_desc, t_land, t_end, np.asarray(kt), np.asarray(kz), psi0,
                   sim.yaw_rate, sim.yaw_period, tuple(sim.yaw_turns), sim.yaw_turn_rate)

    @property
    def duration(self) -> float:
        return self.t_descent - self.t_air

    def landed(self, t: np.ndarray) -> np.ndarray:
        """True on the ground: before the takeoff and from the touchdown on."""
        t = np.asarray(t, dtype=float)
        if not self.ground:
            return np.zeros(t.shape, dtype=bool)
        return (t < self.t_takeoff) | (t >= self.t_land)

    def height(self, t: np.ndarray) -> np.ndarray:
        """The true height z(t) [m] (world, z up; the ground at 0)."""
        return np.interp(np.asarray(t, dtype=float), self.knots_t, self.knots_z)

    def climb_rate(self, t: np.ndarray) -> np.ndarray:
        """ż(t): the slope of the height's segment in force at t."""
        t = np.asarray(t, dtype=float)
        dt = np.diff(self.knots_t)
        slope = np.divide(np.diff(self.knots_z), dt, out=np.zeros(len(dt)), where=dt > 0)
        i = np.clip(np.searchsorted(self.knots_t, t, side="right") - 1, 0, len(slope) - 1)
        return slope[i]

    def scenario_time(self, t: np.ndarray | float) -> np.ndarray | float:
        """The scenario's own time s = t − t_air."""
        return t - self.t_air

    def in_scenario(self, t: float) -> bool:
        """Does the ground station fly the scenario at t (else: ground, climb or descent: auto-hover)?"""
        if not self.ground:
            return True
        s = t - self.t_air
        return 0.0 <= s < self.duration

    def yaw(self, t: np.ndarray) -> np.ndarray:
        """The true yaw ψ(t) [rad] (module docstring)."""
        s = np.clip(np.asarray(t, dtype=float) - self.t_air, 0.0, self.duration)
        psi = np.full(s.shape, float(self.psi0))
        if self.yaw_rate > 0:
            w = 2 * math.pi / self.yaw_period
            psi = psi + self.yaw_rate / w * (1.0 - np.cos(w * s))
        for s0, angle in self.yaw_turns:
            if angle != 0.0:
                psi = psi + angle * np.clip((s - s0) * self.yaw_turn_rate / abs(angle), 0.0, 1.0)
        return psi

    def metadata(self, t0: float) -> dict[str, str]:
        """The phase times as ROS times (``t0``: the ROS time of t = 0), for the log's metadata."""
        if not self.ground:
            return {}
        return {"takeoff_time": repr(t0 + self.t_takeoff), "airborne_time": repr(t0 + self.t_air),
                "descent_time": repr(t0 + self.t_descent), "landing_time": repr(t0 + self.t_land)}
