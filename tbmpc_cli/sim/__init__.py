"""The AR.Drone 2.0 flight simulator behind ``tbmpc simulate`` (docs/design.md §1).

``simulate_flight(settings, scenario, seed, duration, *, policy=None, yaw=None)`` returns a
:class:`~tbmpc_cli.sim.flight.SimulatedFlight` (a :class:`tbmpc_cli.logs.record.FlightRecord`
with the whole world truth); ``tbmpc_cli.logs.writer.write_flight`` turns it into a log
(``topics.config_layout`` first, for the config's topics). Modules: ``vehicle`` (truth physics
in the world frame and its linearisation), ``phases`` (ground, takeoff, landing, altitude, yaw
profile), ``disturbance`` (gusts, command link), ``mocap`` (frames, quaternions),
``estimator`` (ground-station control-frame state estimate), ``scenario`` (waypoints, hover,
excitation), ``policy`` (the Policy protocol, the linear identification law),
``flight`` (the closed loop), ``topics`` and ``px4_msgs`` (the config's log layout).
"""

from __future__ import annotations

from tbmpc_cli.sim.errors import SimError
from tbmpc_cli.sim.flight import FlightSettings, SimulatedFlight, simulate_flight
from tbmpc_cli.sim.policy import LinearFeedback, Policy
from tbmpc_cli.sim.scenario import SCENARIOS

__all__ = ["SCENARIOS", "FlightSettings", "LinearFeedback", "Policy", "SimError", "SimulatedFlight", "simulate_flight"]
