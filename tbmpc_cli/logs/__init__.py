"""Flight logs: writing (:func:`write_flight`) and reading them (ingest: :mod:`tbmpc_cli.stages.ingest`).

Everything that knows about file formats (bare MCAP, ROS 1 bags, ROS 2 bag
directories) lives in this package; the rest of tbmpc sees a
:class:`~tbmpc_cli.logs.record.FlightRecord` (what a simulator produces) or a
:class:`~tbmpc_cli.logs.dataset.Dataset` (what identification consumes).

Modules: ``writer`` (FlightRecord -> log), ``mcapfile`` (defensive MCAP container
reader), ``reader`` (any format -> raw messages of the wanted topics, counts
checked), ``extract`` / ``fastdecode`` (messages -> numbers), ``timebase`` (times,
grid, gaps, hold), ``states`` (frames, tilt, smoothing differentiator), ``flags``
(glitches, frozen mocap, sign check), ``delay`` (input delay), ``dataset`` (the
ingested type).
"""

from __future__ import annotations

from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.writer import FORMATS, ExtraTopic, write_flight

__all__ = ["FORMATS", "ExtraTopic", "LogError", "write_flight"]
