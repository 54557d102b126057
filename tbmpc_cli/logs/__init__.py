"""Flight logs: writing (:func:`write_flight`) and ingesting (:func:`ingest_logs`) them.

Everything that knows about file formats (bare MCAP, ROS 1 bags, ROS 2 bag
directories) lives in this package; the rest of tbmpc sees a
:class:`~tbmpc_cli.logs.record.FlightRecord` (what a simulator produces) or a
:class:`~tbmpc_cli.logs.dataset.Dataset` (what identification consumes).

Modules: ``writer`` (FlightRecord -> log), ``mcapfile`` (defensive MCAP container
reader), ``reader`` (any format -> raw messages of the wanted topics, counts
checked), ``extract`` / ``fastdecode`` (messages -> numbers), ``timebase`` (times,
grid, gaps, hold), ``states`` (frames, tilt, smoothing differentiator), ``flags``
(glitches, frozen mocap, sign check), ``ingest`` (the orchestration).
"""

from __future__ import annotations

from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.ingest import ingest_logs
from tbmpc_cli.logs.writer import FORMATS, ExtraTopic, write_flight

__all__ = ["FORMATS", "ExtraTopic", "LogError", "ingest_logs", "write_flight"]
