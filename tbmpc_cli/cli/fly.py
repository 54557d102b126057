"""``tbmpc fly``: the exported controller against a plant (sim, rotorpy, mavlink:URL), logged for
``tbmpc replay``."""

from __future__ import annotations

import contextlib
import signal
import threading
from pathlib import Path
from typing import Any, Iterator, Optional

import typer

from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.artifacts import guard_outputs, out_file
from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs.writer import FORMATS
from tbmpc_cli.plants.errors import PlantError, SafetyStop
from tbmpc_cli.stages.fly import PLANTS, PlantOptions, fly_controller, parse_wind
from tbmpc_cli.stages.progress import progress_bar


@contextlib.contextmanager
def ctrl_c_stops(stop: threading.Event) -> Iterator[None]:
    """While the flight runs, the first Ctrl-C (SIGINT) sets ``stop``: the loop sends the hover set-point
    and ends, and the log is written; a second one interrupts at once (the previous handler is restored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def human(s: dict[str, Any]) -> str:
    """The summary at the end of a flight."""
    line = (f"wrote {s['log']} ({s['format']}): {s['plant']}, {s['duration']:.2f} s, {s['steps']} steps "
            f"({s['controlled_steps']} controlled, {s['hover_steps']} hover); refusals {s['refusals']}, "
            f"fallbacks {s['fallbacks']}, clipped {s['clipped']}, worst tube excess {s['worst_tube_excess']:.3g}")
    if s.get("real_time_factor"):
        line += f"; {s['real_time_factor']:.1f}x real time"
    if s.get("max_tick_lateness") is not None:
        line += f"; steps up to {1000 * s['max_tick_lateness']:.1f} ms late"
    if s.get("stopped"):
        line += f"\nstopped: {s['stopped']['message']}"
    return line


@app.command("fly")
@command
def fly_cmd(
    controller: Path = typer.Option(..., "--controller", help="controller.json (from tbmpc export)."),
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (tau, log topics, simulate: the vehicle and the validation schedule)."),
    plant: str = typer.Option(..., "--plant", "-p", help=f"One of: {', '.join(PLANTS)} (e.g. mavlink:udpin:127.0.0.1:14550)."),
    duration: float = typer.Option(..., "--duration", "-t", help="Flight time [s]."),
    out_path: Path = typer.Option(..., "--out", "-o", help="Log to write (.mcap, .bag)."),
    waypoints: Optional[Path] = typer.Option(None, "--waypoints", help="Waypoints file (YAML/JSON: waypoints [[x, y], ...] m in the control frame, hold s, hover_start s); default: the config's validation scenario."),
    fmt: str = typer.Option("mcap", "--format", "-f", help="Log format: mcap, mcap-ros1 or bag."),
    seed: int = typer.Option(0, "--seed", min=0, help="Random seed of a simulated plant."),
    vehicle: str = typer.Option("hummingbird", "--vehicle", help="RotorPy vehicle: hummingbird, crazyflie or px4_sih."),
    wind: str = typer.Option("none", "--wind", help="RotorPy wind [m/s]: none, constant:WX,WY,WZ, gusts:WX,WY,WZ,SIGMA,T, dryden:WX,WY,WZ,SIGMA (needs PyTorch), sinusoid:AMPLITUDE,HZ."),
    mocap_noise: Optional[float] = typer.Option(None, "--mocap-noise", min=0.0, help="Mocap position noise σ [m] of a simulated plant."),
    tilt_per_unit: Optional[float] = typer.Option(None, "--tilt-per-unit", help="Tilt set-point per unit of U [rad] (default: the config's simulate.euler_angle_max)."),
    hover_thrust: float = typer.Option(0.5, "--hover-thrust", help="MAVLink: the normalised thrust that hovers the vehicle."),
    max_age: float = typer.Option(0.2, "--max-age", help="Stop when the state is older than this [s]."),
    lockstep: bool = typer.Option(False, "--lockstep", help="MAVLink: step once per state sample (a simulator in lock-step), not by the wall clock."),
    arm: bool = typer.Option(False, "--arm", help="MAVLink: arm the vehicle (nothing is armed otherwise)."),
    offboard: bool = typer.Option(False, "--offboard", help="MAVLink: switch to offboard (PX4) / guided (ArduPilot) after streaming set-points."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Fly the exported controller (both axes, every τ) against a plant and write the flight as a log.

    The law runs in the control frame; its inputs are sent as body tilt set-points by the measured yaw.
    A stale, lagging, garbled or lost link, a NaN or a state outside X stops the tilt command (hover
    set-point), writes the log up to then and exits 1; Ctrl-C sends the hover set-point, writes the log
    and exits 130. Check the flight with tbmpc replay LOG --controller ... --config ...

    Example: tbmpc fly --controller build/demo/controller.json --config pipelines/ardrone2.yaml
    --plant sim --duration 60 --out /tmp/fly.mcap
    """
    if fmt not in FORMATS or fmt == "rosbag2":
        raise PlantError(f"--format: '{fmt}' is not one of mcap, mcap-ros1, bag")
    if not (plant in ("sim", "rotorpy") or plant.startswith("mavlink:") and len(plant) > 8):
        raise PlantError(f"--plant: unknown plant '{plant}'; use one of {', '.join(PLANTS)}")
    if not 0.0 < max_age <= 5.0:
        raise PlantError(f"--max-age must be in (0, 5] seconds (got {max_age:g})")
    if not 0.0 < hover_thrust < 1.0:
        raise PlantError(f"--hover-thrust must be in (0, 1) (got {hover_thrust:g})")
    if tilt_per_unit is not None and not 0.0 < tilt_per_unit <= 1.5:
        raise PlantError(f"--tilt-per-unit must be in (0, 1.5] rad (got {tilt_per_unit:g})")
    if (arm or offboard or lockstep) and not plant.startswith("mavlink:"):
        raise PlantError("--arm, --offboard and --lockstep are for --plant mavlink:URL")
    kind, args = parse_wind(wind)
    log_out = out_file(out_path, "--out", ".bag" if fmt == "bag" else ".mcap", f"a {fmt} log")
    guard_outputs([log_out], [config, controller, waypoints])
    cfg = load_config(config)
    options = PlantOptions(vehicle=vehicle, wind=kind, wind_args=args, mocap_noise=mocap_noise,
                           tilt_per_unit=tilt_per_unit, hover_thrust=hover_thrust, max_age=max_age,
                           lockstep=lockstep, arm=arm, offboard=offboard, seed=seed)
    stop = threading.Event()
    try:
        with ctrl_c_stops(stop), progress_bar("flying", out.progress) as progress:
            r = fly_controller(cfg, controller, plant, out_path, duration=duration, waypoints=waypoints, fmt=fmt,
                               options=options, stop=stop, progress=progress)
    except SafetyStop as err:
        summary = getattr(err, "summary", None)
        if summary is not None:
            out.result(summary, human(summary))
        raise
    out.result(r.summary, human(r.summary))
    if r.summary.get("stopped"):
        typer.echo("interrupted: the hover set-point was sent; the log of the flight up to then is written", err=True)
        raise typer.Exit(130)


