"""Plants a controlled flight is flown against (docs/design.md §3), one step every τ.

``loop`` (the closed loop with its safety checks, the flight's log record), ``sim`` (the project's
simulator stepped from outside), ``rotorpy`` (RotorPy's multirotor, collective thrust + attitude),
``mavlink`` (a PX4 or ArduPilot vehicle over pymavlink: attitude set-points in offboard or guided
mode), ``autopilot`` (an autopilot emulator on MAVLink in front of the simulator, for flights and
tests without hardware), ``attitude`` (frames, attitudes, the altitude loop), ``errors``.
RotorPy and pymavlink are imported only when their plant is made.
"""

from __future__ import annotations

from tbmpc_cli.plants.errors import PlantError, SafetyStop

__all__ = ["PlantError", "SafetyStop"]
