"""``tbmpc simulate``: fly the AR.Drone simulator and write a flight log."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from tbmpc_cli.core.artifacts import guard_outputs, out_dir, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.progress import progress_bar
from tbmpc_cli.stages.simulate import simulate_to_log
from tbmpc_cli.logs.writer import FORMATS
from tbmpc_cli.sim.errors import SimError
from tbmpc_cli.sim.scenario import SCENARIOS


@app.command("simulate")
@command
def simulate_cmd(
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (YAML), e.g. pipelines/ardrone2.yaml."),
    scenario: str = typer.Option("identification", "--scenario", "-s", help=f"One of: {', '.join(SCENARIOS)}."),
    seed: int = typer.Option(0, "--seed", min=0, help="Random seed (same seed: same flight, byte-identical MCAP)."),
    duration: float = typer.Option(60.0, "--duration", "-t", help="Flight time after the lead-in [s]."),
    out_path: Path = typer.Option(..., "--out", "-o", help="Log to write (.mcap, .bag, or a ROS 2 bag directory)."),
    fmt: str = typer.Option("mcap", "--format", help=f"Log format: {', '.join(FORMATS)}."),
    storage: str = typer.Option("sqlite3", "--storage", help="ROS 2 bag storage (with --format rosbag2): sqlite3 or mcap."),
    yaw: Optional[float] = typer.Option(None, "--yaw", help="Initial heading [rad] (default: simulate.yaw of the config; constant unless simulate.yaw_rate or yaw_turns)."),
    controller: Optional[Path] = typer.Option(
        None, "--controller", help="controller.json (from tbmpc export): fly the Tube-Based MPC (needed by --scenario validation)."
    ),
    plant: str = typer.Option("sim", "--plant", help="sim (the built-in simulator) or rotorpy (pip install -e '.[rotorpy]')."),
    vehicle: str = typer.Option("hummingbird", "--vehicle", help="RotorPy vehicle: hummingbird, crazyflie, px4_sih."),
    wind: str = typer.Option("none", "--wind", help="RotorPy wind, as tbmpc fly --wind."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Simulate a flight and write it as a log (MCAP, bag).

    The identification scenario flies the paper's linear law over simulate.waypoints with a small
    random excitation; the validation scenario flies the exported Tube-Based MPC (--controller) over
    simulate.validation_waypoints and also logs /tbmpc/reference and /tbmpc/nominal.

    \b
    Example:
      tbmpc simulate -c pipelines/ardrone2.yaml --seed 4 --duration 30 -o build/my/ident-seed4.mcap
      tbmpc simulate -c pipelines/ardrone2.yaml --scenario validation --controller build/my/controller.json -o build/my/validation.mcap
    """
    if scenario not in SCENARIOS:
        raise SimError(f"--scenario: unknown scenario '{scenario}'; use one of {', '.join(SCENARIOS)}")
    if fmt not in FORMATS:
        raise SimError(f"--format: unknown log format '{fmt}'; use one of {', '.join(FORMATS)}")
    if storage not in ("sqlite3", "mcap"):
        raise SimError(f"--storage: unknown ROS 2 bag storage '{storage}'; use sqlite3 or mcap")
    if plant not in ("sim", "rotorpy"):
        raise SimError(f"--plant: unknown plant '{plant}'; use sim or rotorpy")
    options = None
    if plant == "rotorpy":
        from tbmpc_cli.stages.fly import PlantOptions, parse_wind

        kind, args = parse_wind(wind)
        options = PlantOptions(vehicle=vehicle, wind=kind, wind_args=args)
    log_out = (out_dir(out_path, "--out", "a ROS 2 bag", marker="metadata.yaml") if fmt == "rosbag2"
               else out_file(out_path, "--out", ".bag" if fmt == "bag" else ".mcap", f"a {fmt} log"))
    guard_outputs([log_out], [config, controller])
    cfg = load_config(config)
    with progress_bar("simulating", out.progress) as progress:
        s = simulate_to_log(cfg, scenario, seed, duration, out_path, fmt=fmt, storage=storage, yaw=yaw,
                            controller=controller, progress=progress, plant=plant, plant_options=options)
    zone = "inside" if s.get("inside_flight_zone", True) else "OUTSIDE"
    out.result(
        s,
        f"wrote {out_path} ({fmt}): {scenario} flight, seed {seed}, {s['duration']:.1f} s, "
        f"{s['pose_messages']} poses ({s['dropped_frames']} dropped), {s['command_messages']} commands "
        f"({s['hover_commands']} hover); x in [{s['position_x'][0]:.2f}, {s['position_x'][1]:.2f}], "
        f"y in [{s['position_y'][0]:.2f}, {s['position_y'][1]:.2f}] m ({zone} the flight zone), "
        f"max |v| {s['max_speed']:.2f} m/s, max |tilt| {s['max_tilt']:.3f} rad"
        + (f"; yaw in [{s['yaw_range'][0]:.2f}, {s['yaw_range'][1]:.2f}] rad" if "yaw_range" in s
           and s["yaw_range"][1] > s["yaw_range"][0] else "")
        + (f"; takeoff {s['takeoff_time'] - s['start_time']:.2f} s, landing {s['landing_time'] - s['start_time']:.2f} s"
           if "takeoff_time" in s else ""),
    )
