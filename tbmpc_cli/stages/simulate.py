"""Simulate a flight and write it as a log: what ``tbmpc simulate`` does."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from tbmpc_cli.core.config import Config
from tbmpc_cli.logs.record import FlightRecord
from tbmpc_cli.sim.flight import FlightSettings, simulate_flight
from tbmpc_cli.sim.policy import Policy


def flight_summary(record: FlightRecord, constraints: Optional[Any] = None) -> dict[str, Any]:
    """Figures of a simulated flight from its truth (control frame) and streams; the yaw range and the
    phase times (ROS time) when the record has them (a :class:`~tbmpc_cli.sim.flight.SimulatedFlight`)."""
    T = record.truth.data
    cmd = record.cmd.data
    frames = len(record.truth.stamp)
    summary: dict[str, Any] = {
        "duration": float(record.cmd.log_time[-1] - record.cmd.log_time[0]) if len(cmd) else 0.0,
        "pose_messages": int(len(record.pose.stamp)),
        "dropped_frames": int(frames - len(record.pose.stamp)),
        "command_messages": int(len(cmd)),
        "hover_commands": int(np.count_nonzero(np.all(cmd == 0.0, axis=1))),
        "yaw": float(record.yaw),
        "control_yaw": float(record.metadata.get("control_yaw", "0.0")),
    }
    world = getattr(record, "world", None)
    if world is not None:
        psi = world.data[:, 6]
        summary["yaw_range"] = [float(psi.min()), float(psi.max())]
    for key in ("takeoff_time", "landing_time"):
        if key in record.metadata:
            summary[key] = float(record.metadata[key])
            summary["start_time"] = float(record.truth.stamp[0])
    for i, axis in enumerate(("x", "y")):
        summary[f"position_{axis}"] = [float(T[:, 3 * i].min()), float(T[:, 3 * i].max())]
    summary["max_speed"] = float(np.abs(T[:, [1, 4]]).max())
    summary["max_tilt"] = float(np.abs(T[:, [2, 5]]).max())
    summary["max_command"] = float(np.abs(cmd[:, :2]).max()) if len(cmd) else 0.0
    if constraints is not None:
        lo, hi = constraints.position
        summary["inside_flight_zone"] = bool(T[:, [0, 3]].min() >= lo and T[:, [0, 3]].max() <= hi)
    return summary


def flight_settings(cfg: Config) -> FlightSettings:
    """What a simulated flight takes from the config (:class:`tbmpc_cli.sim.flight.FlightSettings`)."""
    return FlightSettings(sim=cfg.simulate, tau=cfg.tau, K=tuple(cfg.controller.K), config=cfg.path or "<config>",
                          config_sha256=cfg.section_digest("tau", "controller", "simulate"),
                          control_yaw=float(getattr(cfg.log, "control_yaw", 0.0)))


def tube_policy(controller: str | Path) -> Policy:
    """The simulator's policy that flies the Tube-Based MPC of ``controller`` (a controller.json)."""
    from tbmpc_cli.controller.policy import TubePolicy
    from tbmpc_cli.stages.export import load_controller

    return TubePolicy(load_controller(controller), source=str(controller))


def fly(cfg: Config, scenario: str, seed: int, duration: float, **kwargs: Any) -> FlightRecord:
    """:func:`tbmpc_cli.sim.flight.simulate_flight` with the settings of the pipeline config ``cfg``."""
    return simulate_flight(flight_settings(cfg), scenario, seed, duration, **kwargs)


def simulate_to_log(
    cfg: Config,
    scenario: str,
    seed: int,
    duration: float,
    out: str | Path,
    *,
    fmt: str = "mcap",
    storage: str = "sqlite3",
    controller: str | Path | None = None,
    yaw: Optional[float] = None,
    progress: Optional[Callable[[float], None]] = None,
    plant: str = "sim",
    plant_options: Optional[Any] = None,
) -> dict[str, Any]:
    """Fly (with ``controller``: the Tube-Based MPC of that controller.json, :func:`tube_policy`), write
    the log atomically (tbmpc_cli.logs.writer) with the config's topics, message types, frame and command
    signs (:mod:`tbmpc_cli.sim.topics`) and return :func:`flight_summary` plus the path and the topics written.
    ``plant`` "rotorpy" flies RotorPy instead (:func:`tbmpc_cli.stages.fly.simulate_plant`, ``plant_options``:
    its :class:`~tbmpc_cli.stages.fly.PlantOptions`)."""
    from tbmpc_cli.logs.writer import write_flight  # the file formats live in tbmpc_cli.logs
    from tbmpc_cli.sim.topics import config_layout

    if plant != "sim":
        from tbmpc_cli.stages.fly import PlantOptions, simulate_plant

        r = simulate_plant(cfg, plant, scenario, seed, duration, out, fmt=fmt, options=plant_options or PlantOptions(),
                           controller=controller, progress=progress)
        summary = {"log": str(out), "format": fmt, "scenario": scenario, "seed": seed, "plant": plant, "topics": r.topics}
        summary.update(flight_summary(r.record, cfg.constraints))
        return summary

    policy = tube_policy(controller) if controller is not None else None
    record = fly(cfg, scenario, seed, duration, policy=policy, yaw=yaw, progress=progress)
    layout = config_layout(record, cfg.log, ros_version=1 if fmt in ("bag", "mcap-ros1") else 2)
    write_flight(layout.record, out, fmt=fmt, storage=storage, extra=layout.extra, skip=layout.skip)  # type: ignore[arg-type]
    summary = {"log": str(out), "format": fmt, "scenario": scenario, "seed": seed, "topics": layout.topics}
    if fmt == "rosbag2":
        summary["storage"] = storage
    summary.update(flight_summary(record, cfg.constraints))
    return summary
