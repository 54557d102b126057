"""Fly the exported controller against a plant and write the flight as a log: what ``tbmpc fly``
does (and ``tbmpc simulate --plant rotorpy``: the identification law on RotorPy).

Plants (:mod:`tbmpc_cli.plants`): ``sim`` (the project's simulator stepped by τ), ``rotorpy``
(RotorPy's multirotor, cmd_ctatt), ``mavlink:URL`` (PX4 or ArduPilot over pymavlink). The schedule is
the config's validation scenario (``simulate.validation_waypoints``, ``validation_hold``, the hover
at the start), or a waypoints file (YAML or JSON: ``waypoints: [[x, y], ...]`` in the control frame
[m], ``hold`` [s] per waypoint, optional ``hover_start`` [s]), visited cyclically. The log is written
in the config's layout (:func:`tbmpc_cli.sim.topics.config_layout`) with ``/tbmpc/reference``
(frame_id ``control``), ``/tbmpc/nominal`` and ``/tbmpc/status`` (docs/design.md §2), so that
``tbmpc replay`` with the same config checks it — also after a safety stop or Ctrl-C (the log of
the flight up to then).
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import yaml

from tbmpc_cli import __version__
from tbmpc_cli.core.artifacts import sha256_file
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.errors import ConfigError
from tbmpc_cli.plants.errors import PlantError, SafetyStop
from tbmpc_cli.plants.loop import FlightResult, fly_loop, flight_record
from tbmpc_cli.sim.scenario import Scenario, build_scenario

PLANTS = ("sim", "rotorpy", "mavlink:URL")
MAX_DURATION = 4 * 3600.0


@dataclass(frozen=True)
class PlantOptions:
    """What the command line sets on a plant (each None: the plant's default)."""

    vehicle: str = "hummingbird"
    wind: str = "none"
    wind_args: tuple[float, ...] = ()
    mocap_noise: Optional[float] = None
    tilt_per_unit: Optional[float] = None  # default: the config's simulate.euler_angle_max
    hover_thrust: float = 0.5
    max_age: float = 0.2
    lockstep: bool = False
    arm: bool = False
    offboard: bool = False
    seed: int = 0


@dataclass
class FlyResult:
    """A flown flight: the loop's result, the log written and the summary."""

    flight: FlightResult
    log: Path
    plant: str
    summary: dict[str, Any] = field(default_factory=dict)
    record: Any = None  #: the :class:`tbmpc_cli.logs.record.FlightRecord` written (before the config's layout)
    topics: dict[str, Any] = field(default_factory=dict)  #: the topics written per role


def parse_wind(text: str) -> tuple[str, tuple[float, ...]]:
    """``KIND`` or ``KIND:a,b,...`` -> (kind, numbers); ConfigError naming the option's value."""
    kind, _, rest = text.partition(":")
    try:
        args = tuple(float(v) for v in rest.split(",")) if rest else ()
    except ValueError:
        raise ConfigError(f"wind '{text}': the numbers after ':' must be comma-separated floats") from None
    return kind, args


def load_waypoints(path: str | Path, tau: float, steps: int) -> Scenario:
    """The schedule of a waypoints file (module docstring); ConfigError (exit 2) naming file and key."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{p}: cannot read the waypoints file ({err.strerror or err})") from None
    try:
        doc = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as err:
        raise ConfigError(f"{p}: not valid {'JSON' if p.suffix == '.json' else 'YAML'} ({str(err).splitlines()[0]})") from None
    if not isinstance(doc, dict) or "waypoints" not in doc:
        raise ConfigError(f"{p}: needs a key 'waypoints' (a list of [x, y] in the control frame, m) and 'hold' (s)")
    unknown = set(doc) - {"waypoints", "hold", "hover_start"}
    if unknown:
        raise ConfigError(f"{p}: unknown key '{sorted(unknown)[0]}' (use waypoints, hold, hover_start)")
    try:
        wps = np.asarray(doc["waypoints"], dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{p}: key 'waypoints' must be a list of [x, y] pairs of numbers") from None
    if wps.ndim != 2 or wps.shape[1] != 2 or len(wps) < 1 or not np.isfinite(wps).all():
        raise ConfigError(f"{p}: key 'waypoints' must be a non-empty list of finite [x, y] pairs, got shape {list(wps.shape)}")
    hold, hover = doc.get("hold", 6.0), doc.get("hover_start", 0.0)
    for key, v in (("hold", hold), ("hover_start", hover)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (key == "hold" and v < tau):
            raise ConfigError(f"{p}: key '{key}' must be a number of seconds >= {tau if key == 'hold' else 0:g}, got {v!r}")
    return Scenario("waypoints", wps, float(hold), ((0.0, float(hover)),) if hover > 0 else (), np.zeros((steps, 2)))


def _start(scenario: Scenario) -> tuple[float, float]:
    return float(scenario.waypoints[0, 0]), float(scenario.waypoints[0, 1])


def make_plant(spec: str, cfg: Config, duration: float, start: tuple[float, float], opts: PlantOptions) -> Any:
    """The plant named by ``spec`` (module docstring)."""
    tau, psi_c = cfg.tau, float(cfg.log.control_yaw)
    G = cfg.simulate.euler_angle_max if opts.tilt_per_unit is None else float(opts.tilt_per_unit)
    if spec == "sim":
        from tbmpc_cli.plants.sim import SimPlant

        sim = cfg.simulate if opts.mocap_noise is None else dataclasses.replace(cfg.simulate, mocap_noise=opts.mocap_noise)
        return SimPlant(sim, tau, psi_c, opts.seed, duration + 1.0, start=start)
    if spec == "rotorpy":
        from tbmpc_cli.plants.rotorpy import RotorpyPlant, RotorpySettings

        rs = RotorpySettings(vehicle=opts.vehicle, wind=opts.wind, wind_args=opts.wind_args, tilt_per_unit=G,
                             altitude=cfg.simulate.altitude, yaw=cfg.simulate.yaw,
                             **({} if opts.mocap_noise is None else {"mocap_noise": opts.mocap_noise}))
        return RotorpyPlant(rs, tau, psi_c, opts.seed, duration + 1.0, start=start)
    if spec.startswith("mavlink:") and len(spec) > len("mavlink:"):
        from tbmpc_cli.plants.mavlink import MavlinkBridge, MavlinkSettings

        return MavlinkBridge(MavlinkSettings(url=spec[len("mavlink:"):], tau=tau, control_yaw=psi_c, tilt_per_unit=G,
                                             hover_thrust=opts.hover_thrust, max_age=opts.max_age,
                                             lockstep=opts.lockstep, arm=opts.arm, offboard=opts.offboard))
    raise PlantError(f"unknown plant '{spec}'; use one of {', '.join(PLANTS)} (e.g. mavlink:udpin:127.0.0.1:14550)")


def _check_duration(duration: float, tau: float) -> int:
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and tau <= duration <= MAX_DURATION):
        raise ConfigError(f"the duration must be in [{tau:g}, {MAX_DURATION:.0f}] seconds (got {duration!r})")
    return int(round(duration / tau))


def _write(result: FlightResult, cfg: Config, out: Path, fmt: str, metadata: dict[str, str]) -> tuple[Any, dict[str, Any]]:
    from tbmpc_cli.logs.writer import write_flight
    from tbmpc_cli.sim.topics import config_layout

    record, extra = flight_record(result, metadata, float(cfg.log.control_yaw))
    layout = config_layout(record, cfg.log, ros_version=1 if fmt in ("bag", "mcap-ros1") else 2)
    write_flight(layout.record, out, fmt=fmt, extra=[*layout.extra, *extra], skip=layout.skip)  # type: ignore[arg-type]
    return record, dict(layout.topics)


def fly_controller(
    cfg: Config,
    controller: str | Path,
    plant: str,
    out: str | Path,
    *,
    duration: float,
    waypoints: str | Path | None = None,
    fmt: str = "mcap",
    options: PlantOptions = PlantOptions(),
    stop: Optional[threading.Event] = None,
    progress: Optional[Callable[[float], None]] = None,
) -> FlyResult:
    """Fly the Tube-Based MPC of ``controller`` (both axes of the TubePolicy of
    :mod:`tbmpc_cli.controller.policy`) on ``plant`` for ``duration`` s and write the log ``out``.

    A safety stop (stale, lagging, garbled or lost link, NaN, state outside X) writes the log of the
    flight up to then and raises :class:`SafetyStop` (exit 1); Ctrl-C (``stop`` set) writes it and
    returns with ``summary["stopped"]["reason"] == "interrupted"``."""
    from tbmpc_cli.controller.policy import TubePolicy
    from tbmpc_cli.stages.export import load_controller, require_config_constraints

    art = load_controller(controller)
    if abs(art.tau - cfg.tau) > 1e-12:
        raise ConfigError(f"{controller}: key 'tau' is {art.tau:g} s but the config's tau is {cfg.tau:g} s; fly it with "
                          "the config it was exported with")
    require_config_constraints(art, cfg, str(controller))
    steps = _check_duration(duration, cfg.tau)
    scenario = (load_waypoints(waypoints, cfg.tau, steps) if waypoints is not None
                else build_scenario(cfg.simulate, "validation", np.random.default_rng(0), steps, cfg.tau, duration))
    lo, hi = art.waypoint_range
    bad = [w for w in scenario.waypoints.ravel() if not lo <= w <= hi]
    if bad:
        where = str(waypoints) if waypoints is not None else "key 'simulate.validation_waypoints'"
        raise ConfigError(f"{where}: waypoint {bad[0]:g} m is outside the controller's admissible range "
                          f"[{lo:.4f}, {hi:.4f}] m")
    policy = TubePolicy(art, source=str(controller))
    return _fly(cfg, policy, art.X, plant, out, scenario, steps, duration, fmt, options, stop, progress,
                {"controller": str(controller), "controller_sha256": sha256_file(controller)})


def simulate_plant(
    cfg: Config, plant: str, scenario_name: str, seed: int, duration: float, out: str | Path, *, fmt: str = "mcap",
    options: PlantOptions = PlantOptions(), controller: str | Path | None = None,
    progress: Optional[Callable[[float], None]] = None,
) -> FlyResult:
    """``tbmpc simulate --plant rotorpy``: fly ``scenario_name`` (identification: the law
    U = K (X − X_r) of ``controller.K`` with the scenario's excitation and hover phases; validation:
    the controller) on ``plant`` and write the log as :func:`fly_controller` does."""
    from tbmpc_cli.core.polytope import Polytope
    from tbmpc_cli.sim.policy import LinearFeedback

    steps = _check_duration(duration, cfg.tau)
    if controller is not None or scenario_name == "validation":
        if controller is None:
            raise PlantError("scenario 'validation' needs a controller (a TubePolicy of a controller.json)",
                             remedy="controller")
        return fly_controller(cfg, controller, plant, out, duration=duration, fmt=fmt,
                              options=dataclasses.replace(options, seed=seed), progress=progress)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(5)[3])
    scenario = build_scenario(cfg.simulate, scenario_name, rng, steps, cfg.tau, duration)
    c = cfg.constraints
    # identification flights are flown wider than X (no tube yet): stop only far outside the flight zone
    span = c.position[1] - c.position[0]
    box = Polytope(np.vstack([np.eye(3), -np.eye(3)]),
                   np.array([c.position[1] + span, 3 * c.velocity, 3 * c.angle, -(c.position[0] - span), 3 * c.velocity,
                             3 * c.angle]))
    return _fly(cfg, LinearFeedback(cfg.controller.K), box, plant, out, scenario, steps, duration, fmt,
                dataclasses.replace(options, seed=seed), None, progress, {"scenario": scenario_name})


def _fly(cfg: Config, policy: Any, X: Any, plant_spec: str, out: str | Path, scenario: Scenario, steps: int,
         duration: float, fmt: str, options: PlantOptions, stop: Optional[threading.Event],
         progress: Optional[Callable[[float], None]], metadata: dict[str, str]) -> FlyResult:
    plant = make_plant(plant_spec, cfg, duration, _start(scenario), options)
    real_time = plant_spec.startswith("mavlink:") and not options.lockstep
    t0 = time.perf_counter()
    try:
        result = fly_loop(plant, policy, scenario, steps, X, max_age=options.max_age, stop=stop, progress=progress,
                          clock=time.monotonic if real_time else None)
    finally:
        plant.close()
    wall = time.perf_counter() - t0
    md = {"simulator" if not plant_spec.startswith("mavlink:") else "bridge": f"tbmpc {__version__}",
          "plant": plant_spec, "seed": str(options.seed), "tau": repr(cfg.tau), "duration": repr(float(duration)),
          "config": cfg.path or "<config>", "config_sha256": cfg.section_digest("tau", "controller", "simulate"),
          "yaw": repr(float(cfg.simulate.yaw)), **metadata}
    if plant_spec == "rotorpy":
        md.update(vehicle=options.vehicle, wind=options.wind + (":" + ",".join(f"{v:g}" for v in options.wind_args)
                                                             if options.wind_args else ""))
    out = Path(out)
    stopped = result.stop
    if not len(result.t) and stopped is not None and stopped.reason == "interrupted":
        raise KeyboardInterrupt  # before the first control step: nothing to log
    record, topics = _write(result, cfg, out, fmt, md)
    s = result.summary()
    s.update(log=str(out), plant=plant_spec, format=fmt, wall_time=wall,
             real_time_factor=(s["duration"] / wall) if wall > 0 else None,
             max_tick_lateness=float(np.max(result.tick_lateness)) if real_time and len(result.tick_lateness) else None)
    if stopped is not None and stopped.reason != "interrupted":
        err = SafetyStop(f"{plant_spec}: flight stopped at t = {stopped.t:.2f} s: {stopped.message}; the hover "
                         f"set-point was sent and the log up to then written to {out}", reason=stopped.reason,
                         t=stopped.t)
        err.summary = s  # type: ignore[attr-defined]
        raise err
    return FlyResult(flight=result, log=out, plant=plant_spec, summary=s, record=record, topics=topics)

