"""The AR.Drone 2.0 flight simulator behind ``tbmpc simulate`` (docs/design.md §1).

``simulate_flight(settings, scenario, seed, duration, *, policy=None, yaw=None)`` returns a
:class:`tbmpc_cli.logs.record.FlightRecord`; ``tbmpc_cli.logs.writer.write_flight``
turns it into a log. Modules: ``vehicle`` (truth physics and its linearisation),
``disturbance`` (gusts, command link), ``mocap`` (frames, quaternions),
``estimator`` (ground-station state estimate), ``scenario`` (waypoints, hover,
excitation), ``policy`` (the Policy protocol, the linear identification law),
``flight`` (the closed loop).
"""

from __future__ import annotations

from tbmpc_cli.sim.errors import SimError
from tbmpc_cli.sim.flight import FlightSettings, simulate_flight
from tbmpc_cli.sim.policy import LinearFeedback, Policy
from tbmpc_cli.sim.scenario import SCENARIOS

__all__ = ["SCENARIOS", "FlightSettings", "LinearFeedback", "Policy", "SimError", "simulate_flight"]
