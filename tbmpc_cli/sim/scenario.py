"""Flight scenarios: the waypoint schedule, hover phases and excitation of a simulated flight.

* ``identification`` (paper §4.3, Fig. 3): the waypoints of ``simulate.waypoints``
  visited in sequence and cyclically, ``waypoint_hold`` seconds each, both axes
  moving; a random binary sequence (RBS) excitation added to U on each axis
  (±``excitation``, a new independent sign every ``excitation_hold`` seconds —
  white up to the bit rate, so the tilt loop and the position loop are both
  excited); auto-hover phases (all-zero Twist) at the start and every
  ``hover_interval`` seconds.
* ``validation`` (paper §5.2): the waypoints of ``simulate.validation_waypoints``
  (close to one another), ``validation_hold`` seconds each, no excitation, an
  auto-hover only at the start; it needs a controller policy.

Waypoints are in the control frame (the world turned by log.control_yaw). Times here are
seconds since the scenario started: the first command, or the end of the takeoff climb
when the flight starts on the ground (tbmpc_cli.sim.phases).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from tbmpc_cli.core.config import SimulateConfig

ScenarioName = Literal["identification", "validation"]
SCENARIOS: tuple[str, ...] = ("identification", "validation")


@dataclass(frozen=True)
class Scenario:
    name: str
    waypoints: np.ndarray  #: (m, 2) control-frame (x, y) [m]
    hold: float  #: seconds per waypoint
    hover: tuple[tuple[float, float], ...]  #: [start, end) intervals of auto-hover
    excitation: np.ndarray  #: (n_commands, 2) added to U at each command

    def reference(self, t: float) -> tuple[float, float]:
        """The waypoint in force at time t (the first one during the initial hover)."""
        start = self.hover[0][1] if self.hover and self.hover[0][0] <= 0.0 else 0.0
        i = int(max(0.0, t - start) // self.hold) % len(self.waypoints)
        return float(self.waypoints[i, 0]), float(self.waypoints[i, 1])

    def hovering(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.hover)


def build_scenario(
    sim: SimulateConfig, name: str, rng: np.random.Generator, n_commands: int, tau: float, duration: float
) -> Scenario:
    """The scenario ``name`` for a flight of ``n_commands`` commands at period τ lasting ``duration`` s."""
    hover = [(0.0, sim.hover_start)] if sim.hover_start > 0 else []
    if name == "identification":
        if sim.hover_interval > 0 and sim.hover_duration > 0:
            t = sim.hover_start + sim.hover_interval
            while t < duration:
                hover.append((t, t + sim.hover_duration))
                t += sim.hover_interval
        bit = max(1, int(round(sim.excitation_hold / tau)))
        n_bits = -(-n_commands // bit)
        signs = np.where(rng.random((n_bits, 2)) < 0.5, -1.0, 1.0)
        excitation = np.repeat(signs, bit, axis=0)[:n_commands] * sim.excitation
        return Scenario(name, np.asarray(sim.waypoints, dtype=float), sim.waypoint_hold, tuple(hover), excitation)
    if name == "validation":
        excitation = np.zeros((n_commands, 2))
        return Scenario(name, np.asarray(sim.validation_waypoints, dtype=float), sim.validation_hold, tuple(hover), excitation)
    raise ValueError(f"unknown scenario {name!r}")
