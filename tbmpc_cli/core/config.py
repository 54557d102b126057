"""The pipeline config (``pipelines/NAME.yaml``, docs/design.md §2).

The config is parsed with a ``yaml.SafeLoader`` (libyaml's where installed;
anchors/aliases refused, a key given twice refused naming both lines, nesting
and size capped) and then mapped onto frozen dataclasses: every key is checked
by name and type, unknown keys are rejected, the values that size a
computation are bounded (:func:`check_limits`, the ``MAX_*``/``MIN_*``
constants below), and every error names the file and the dotted key. Sections are plain dataclasses so that a stage reads
``cfg.controller.K`` rather than dictionary lookups.

To add a key: add a field with a default to the right dataclass below (and
document it in ``pipelines/ardrone2.yaml``). Never rename a key of docs/design.md §2.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Optional, Union

import yaml

from tbmpc_cli.core.errors import ConfigError
# the limits on the values that size a computation live in one place, which the loaders of sets.json and
# controller.json apply too (re-exported here for the modules that name them)
from tbmpc_cli.core.limits import (MAX_DIRECTIONS, MAX_GRID_SAMPLES, MAX_HORIZON, MAX_MOAS_ITER,  # noqa: F401
                                   MAX_MRPI_S, MAX_SWEEP_CELLS, MAX_SWEEP_COUNT, MIN_TAU)

MAX_CONFIG_BYTES = 1 << 20

# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class _PositionStream:
    """What log.pose and log.position share: the topic, the glitch and frozen-stream checks, the clock offset."""

    topic: str
    #: a position step longer than max_speed · max(Δt, glitch_window) (m/s) is a glitch
    max_speed: float = 5.0
    #: the shortest time (s) over which a position step is judged (bursts of stamps µs apart are not jumps)
    glitch_window: float = 0.02
    #: this many identical consecutive positions count as a frozen stream (a frozen mocap)
    frozen_samples: int = 12
    #: added to this topic's times (s): corrects a clock offset between header stamps and receive times
    clock_offset: float = 0.0

    def _check(self, where: str) -> None:
        _require(self.max_speed > 0, f"{where}.max_speed", "must be > 0")
        _require(0 < self.glitch_window <= 1.0, f"{where}.glitch_window", "must be > 0 and <= 1 s")
        _require(self.frozen_samples >= 2, f"{where}.frozen_samples", "must be >= 2")


@dataclass(frozen=True)
class PoseTopic(_PositionStream):
    """Motion-capture pose: geometry_msgs PoseStamped, TransformStamped or nav_msgs/Odometry."""

    up_axis: Literal["x", "y", "z"] = "z"
    #: sign of each world axis after the up-axis permutation (x, y, z), e.g. [1, -1, 1]
    signs: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def _check(self, where: str) -> None:
        _require(all(s in (-1.0, 1.0) for s in self.signs), f"{where}.signs", "each sign must be 1 or -1")
        super()._check(where)


@dataclass(frozen=True)
class PositionTopic(_PositionStream):
    """Split topics: the position alone (x, y, z field paths, any message type; ULog vehicle_local_position)."""

    x: str = "x"
    y: str = "y"
    z: str = "z"


@dataclass(frozen=True)
class AttitudeTopic:
    """Split topics: the attitude; ``q`` names a 4-array w, x, y, z (ULog q[0..3], px4_msgs q) or a
    geometry_msgs/Quaternion field (x, y, z, w), e.g. ``pose.orientation``."""

    topic: str
    q: str = "q"
    clock_offset: float = 0.0


@dataclass(frozen=True)
class CommandTopic:
    """Commands: any message type with its definition in the log; dotted field paths, a leading '-' negates."""

    topic: str
    x: str = "linear.x"
    y: str = "linear.y"
    scale: float = 1.0
    #: input delay (s): the command sent at t acts from t + delay (tbmpc ingest --estimate-delay)
    delay: float = 0.0
    clock_offset: float = 0.0

    def _check(self, where: str) -> None:
        _require(self.scale != 0, f"{where}.scale", "must be non-zero")
        _require(0 <= self.delay <= 1.0, f"{where}.delay", "must be >= 0 and <= 1 s")


@dataclass(frozen=True)
class VelocityTopic:
    """Optional world-frame velocity used instead of differentiating the position: geometry_msgs/TwistStamped,
    or any type by field paths x, y, z (e.g. vx, vy, vz of vehicle_local_position)."""

    topic: str
    x: Optional[str] = None
    y: Optional[str] = None
    z: Optional[str] = None
    clock_offset: float = 0.0

    def _check(self, where: str) -> None:
        given = [f is not None for f in (self.x, self.y, self.z)]
        _require(all(given) or not any(given), f"{where}.x", "give all of x, y, z or none (TwistStamped)")


@dataclass(frozen=True)
class AirborneConfig:
    """Airborne detection (tbmpc_cli.logs.flags.airborne): ``ground`` is what the log's landed flag
    (``landed_topic``) says, else before the takeoff (the height first ``min_height`` above the level of
    the first ``rest`` s) and after the landing (last ``min_height`` above the level of the last ``rest`` s);
    ``takeoff_landing``: within ``margin`` s of ground, and the first climb and last descent faster than
    ``max_climb``."""

    enabled: bool = True
    #: one ground level for both ends (m, world z up); default: a level per end, the median heights of the
    #: first and of the last ``rest`` s (an EKF height drifts between takeoff and landing)
    ground: Optional[float] = None
    min_height: float = 0.15
    margin: float = 1.0
    max_climb: float = 0.3
    #: the span (s) at each end of the log whose median height is that end's ground level
    rest: float = 1.0
    #: a topic with the log's own landed flag (PX4: vehicle_land_detected, /fmu/out/vehicle_land_detected):
    #: when given, ground = landed (held from each message), and the heights decide nothing
    landed_topic: Optional[str] = None
    #: the boolean field of ``landed_topic`` that is true on the ground
    landed_field: str = "landed"

    def _check(self, where: str) -> None:
        _require(self.min_height > 0, f"{where}.min_height", "must be > 0 (m)")
        _require(self.margin >= 0, f"{where}.margin", "must be >= 0 (s)")
        _require(self.max_climb > 0, f"{where}.max_climb", "must be > 0 (m/s)")
        _require(0 < self.rest <= 60, f"{where}.rest", "must be > 0 and <= 60 (s)")
        _require(self.ground is None or self.landed_topic is None, f"{where}.ground",
                 "give log.airborne.ground or log.airborne.landed_topic, not both")
        _require(not self.landed_field.startswith("-"), f"{where}.landed_field",
                 "a landed flag cannot be negated: name the boolean field that is true on the ground")


@dataclass(frozen=True)
class LogConfig:
    command: CommandTopic
    #: one message with position and orientation; or the split topics position + attitude
    pose: Optional[PoseTopic] = None
    position: Optional[PositionTopic] = None
    attitude: Optional[AttitudeTopic] = None
    velocity: Optional[VelocityTopic] = None
    #: "enu" (ROS REP 103, FLU body) or "ned" (PX4, FRD body): converted to ENU / FLU on ingest
    frame: Literal["enu", "ned"] = "enu"
    #: [start, end] (s from the first message of the topics read): only this part is identified from
    window: Optional[tuple[float, float]] = None
    airborne: AirborneConfig = field(default_factory=AirborneConfig)
    #: the control frame's yaw ψ_c [rad] from the world's x axis (ENU: east), counter-clockwise: every state,
    #: input and waypoint is expressed in this fixed frame (tbmpc_cli.core.frames); 0 = the world axes
    control_yaw: float = 0.0
    #: a heading rate above this (rad/s) is flagged ``yaw_rate`` (the control frame does not turn, so only
    #: a turn fast enough to make the tilt's own frame turn within a step matters)
    max_yaw_rate: float = 1.5
    #: half-width (s) of the local quadratic fit of the yaw that gives each sample's heading and yaw rate
    heading_smoothing: float = 0.5
    #: "header": header stamps where a message has one, else log time; "log": log time always (a PX4 ULog
    #: has one clock, each message's timestamp: "log" is refused for it)
    time: Literal["header", "log"] = "header"
    #: a gap in any required stream longer than this (s) starts a new segment
    gap: float = 0.25
    #: half-width h (s) of the centred local quadratic (Savitzky–Golay) fit for position and velocity
    smoothing: float = 0.06
    #: exclude auto-hover samples (all-zero Twist commands) from identification
    exclude_auto_hover: bool = True

    def _check(self, where: str) -> None:
        _require(self.gap > 0, f"{where}.gap", "must be > 0")
        _require(0 < self.smoothing < self.gap, f"{where}.smoothing", "must be > 0 and below log.gap")
        split = self.position is not None or self.attitude is not None
        _require(self.pose is not None or split, f"{where}.pose",
                 "give log.pose (one message with position and orientation) or log.position and log.attitude")
        _require(not (self.pose is not None and split), f"{where}.position",
                 "give either log.pose or log.position + log.attitude, not both")
        _require(self.pose is not None or self.position is not None, f"{where}.position",
                 "log.attitude needs log.position (or use log.pose)")
        _require(self.pose is not None or self.attitude is not None, f"{where}.attitude",
                 "log.position needs log.attitude (the heading and tilt)")
        if self.pose is not None and self.frame == "ned":
            _require(self.pose.up_axis == "z" and self.pose.signs == (1.0, 1.0, 1.0), f"{where}.pose.up_axis",
                     "up_axis and signs apply to frame: enu only (frame: ned fixes the axes)")
        if self.window is not None:
            _require(0 <= self.window[0] < self.window[1], f"{where}.window", "must be [start, end] with 0 <= start < end (s)")
        _require(self.max_yaw_rate > 0, f"{where}.max_yaw_rate", "must be > 0 (rad/s)")
        _require(_finite(self.control_yaw) and abs(self.control_yaw) <= 2 * math.pi, f"{where}.control_yaw",
                 "must be a finite angle in radians, |ψ_c| <= 2π")
        _require(self.heading_smoothing >= self.smoothing, f"{where}.heading_smoothing", "must be >= log.smoothing")

    @property
    def split(self) -> bool:
        """Position and attitude come from separate topics."""
        return self.pose is None


@dataclass(frozen=True)
class ControllerConfig:
    K: tuple[float, float, float]
    N: int
    Q: tuple[float, float, float]
    R: float
    #: online law: "tracking" (Limon et al. 2010: an artificial steady state with offset cost T (θ − r)²
    #: and the terminal set Ω_t; any admissible waypoint) or "paper" (QP (10) with λ X̄f(0) ⊕ {X_r})
    law: Literal["tracking", "paper"] = "tracking"
    #: offset weight T of the tracking law's V_O = T (θ − r)² [1/m²]: a large T answers a waypoint as fast
    #: as the paper law but makes the plan ride the bounds (more active-set changes per step); see README
    T: float = 1000.0
    #: QP solver of the online law: "daqp" (dual active set, exact) or "osqp" (ADMM)
    solver: Literal["daqp", "osqp"] = "daqp"
    #: OSQP tolerance (eps_abs = eps_rel) of the online QP (tbmpc_cli.controller.solvers; osqp only)
    qp_eps: float = 1.0e-6
    #: iteration budget per solve; when exceeded the controller falls back to the previous plan's tail
    qp_max_iter: int = 4000
    #: wall-clock budget per step's solve [s] (Python runtime, step() only: reset and set_reference are
    #: never timed; the generated C code has no clock); 0 disables
    qp_time_limit: float = 0.004
    #: X̄, Ū and the terminal set are tightened by this much inside the QP so that OSQP's
    #: tolerance-level constraint residuals never leave the true sets
    qp_margin: float = 1.0e-5
    #: arithmetic of the generated C law (docs/design.md §3, C code precision): "float64" or "float32"
    c_precision: Literal["float64", "float32"] = "float64"

    def _check(self, where: str) -> None:
        # the one statement of these bounds, also applied to every sets.json and controller.json loaded
        from tbmpc_cli.core.limits import OFFSET_WEIGHT, SOLVER_BOUNDS, SOLVER_CONFIG_KEYS, WEIGHT

        _require(self.N >= 1, f"{where}.N", "the horizon must be >= 1")
        _require(all(q > 0 for q in self.Q), f"{where}.Q", "diagonal weights must be > 0")
        _require(self.R > 0, f"{where}.R", "must be > 0")
        _require(self.T > 0, f"{where}.T", "the offset weight must be > 0")
        for key, values, bound in (("Q", self.Q, WEIGHT), ("R", (self.R,), WEIGHT), ("T", (self.T,), OFFSET_WEIGHT)):
            bad = [p for p in map(bound.problem, values) if p]
            _require(not bad, f"{where}.{key}", bad[0] if bad else "")
        for name, key in SOLVER_CONFIG_KEYS.items():
            bad = SOLVER_BOUNDS[name].problem(getattr(self, key))
            _require(bad is None, f"{where}.{key}", str(bad))


@dataclass(frozen=True)
class ConstraintsConfig:
    """X = {position in [lo, hi], |velocity| <= v, |tilt| <= angle}, U = {|u| <= input}."""

    position: tuple[float, float]
    velocity: float
    angle: float
    input: float

    def _check(self, where: str) -> None:
        lo, hi = self.position
        _require(lo < hi, f"{where}.position", "needs [lower, upper] with lower < upper")
        for key in ("velocity", "angle", "input"):
            _require(getattr(self, key) > 0, f"{where}.{key}", "must be > 0")


@dataclass(frozen=True)
class SweepConfig:
    #: [lo, hi, n]: n values from lo to hi inclusive
    alpha: tuple[float, float, int] = (0.90, 0.99, 10)
    beta: tuple[float, float, int] = (0.90, 0.99, 10)

    def _check(self, where: str) -> None:
        for key in ("alpha", "beta"):
            lo, hi, n = getattr(self, key)
            _require(0 <= lo <= hi <= 1, f"{where}.{key}", "needs 0 <= lo <= hi <= 1")
            _require(n >= 1, f"{where}.{key}", "the count (third entry) must be >= 1")
            _require(n > 1 or lo == hi, f"{where}.{key}", "a count of 1 needs lo == hi")

    def grid(self, key: str) -> list[float]:
        lo, hi, n = getattr(self, key)
        if n == 1:
            return [lo]
        return [lo + (hi - lo) * i / (n - 1) for i in range(n)]


#: the coverage W is calibrated to when the config gives neither ``identification.coverage`` nor ``inflate``
#: (docs/design.md §2: a default config's validation flight stays inside W; the plain hull of a finite
#: sample misses about 1 % of the next flight's residuals)
DEFAULT_COVERAGE = 0.999


@dataclass(frozen=True)
class IdentificationConfig:
    alpha: float = 0.97
    beta: float = 0.97
    sweep: SweepConfig = field(default_factory=SweepConfig)
    #: W from residuals (tbmpc hull, sweep): drop this fraction of most extreme residuals first (0: off)
    trim_quantile: float = 0.0
    #: W from residuals: an explicit margin per state [position, velocity, tilt] (W ⊕ box); given, it
    #: overrides the default coverage ([0, 0, 0]: the plain hull). None: not given, and (0, 0, 0) once
    #: constructed (:meth:`__post_init__`)
    inflate: Optional[tuple[float, float, float]] = None
    #: W from residuals: the smallest scaled-box margin whose cross-validated coverage (leave one
    #: log / segment out) reaches this fraction (tbmpc_cli.ident.coverage). None: :data:`DEFAULT_COVERAGE`
    #: unless ``inflate`` is given, then off
    coverage: Optional[float] = None

    def __post_init__(self) -> None:
        """Resolve the defaults: coverage 0.999 unless an explicit ``inflate`` is given."""
        if self.inflate is None:
            object.__setattr__(self, "inflate", (0.0, 0.0, 0.0))
            if self.coverage is None:
                object.__setattr__(self, "coverage", DEFAULT_COVERAGE)
    #: an affine trim term per axis and row (hover tilt bias, steady wind) fitted beside A and B, kept in W
    #: (tbmpc_cli.ident.identify); false: no intercept
    hover_trim: bool = True
    #: b_v free (true) or fixed at 0 (false): the velocity row's direct input coefficient
    velocity_input: bool = True

    def _check(self, where: str) -> None:
        for key in ("alpha", "beta"):
            _require(0 <= getattr(self, key) <= 1, f"{where}.{key}", "must be in [0, 1]")
        _require(0 <= self.trim_quantile < 0.5, f"{where}.trim_quantile", "must be in [0, 0.5) (a fraction dropped)")
        _require(all(m >= 0 for m in self.inflate or ()), f"{where}.inflate", "margins must be >= 0")
        if self.coverage is not None:
            _require(0 < self.coverage <= 1, f"{where}.coverage", "must be in (0, 1] (the fraction of held-out residuals in W)")
            _require(not any(m > 0 for m in self.inflate or ()), f"{where}.coverage",
                     "set either coverage (a calibrated margin) or inflate (an explicit one), not both; "
                     "inflate alone switches the calibration off")


@dataclass(frozen=True)
class SetsConfig:
    #: ε of Raković et al. 2005 Algorithm 1, in the ∞-norm of the *scaled* state (see tbmpc_cli.sets.mrpi)
    epsilon: float = 1.0e-4
    #: number of well-spread directions of Z's outer polytope (beside ±axes and ±K)
    directions: int = 200
    #: condition (8) must hold with this margin (tightened bounds at least this far from empty)
    margin: float = 1.0e-6
    #: cap on s in Algorithm 1
    max_s: int = 5000
    #: cap on the MOAS determination index (X̄f(0) and Ω_t)
    moas_max_iter: int = 500
    #: λ_t of the tracking set Ω_t: artificial steady states stay in λ_t (X̄ × Ū), λ_t ∈ (0, 1)
    lambda_t: float = 0.99

    def _check(self, where: str) -> None:
        # the one statement of these bounds, also applied to every sets.json and controller.json loaded
        from tbmpc_cli.core.limits import EPSILON, LAMBDA_T

        _require(EPSILON.holds(self.epsilon), f"{where}.epsilon", f"must be {EPSILON.text()}")
        _require(self.directions >= 0, f"{where}.directions", "must be >= 0")
        _require(self.margin >= 0, f"{where}.margin", "must be >= 0")
        _require(self.max_s >= 1, f"{where}.max_s", "must be >= 1")
        _require(self.moas_max_iter >= 1, f"{where}.moas_max_iter", "must be >= 1")
        _require(LAMBDA_T.holds(self.lambda_t), f"{where}.lambda_t",
                 f"must be {LAMBDA_T.text()} (Ω_t is finitely determined only then)")


@dataclass(frozen=True)
class SimulateConfig:
    """The flight simulator of ``tbmpc simulate`` (``tbmpc_cli.sim``).

    Truth in the world frame: the body tilts φ = (pitch forward, roll left) in the heading frame
    of the yaw ψ(t), the body velocity v_b = R₂(−ψ) v, per body axis::

        φ̇ = sat_ω(−C (φ + b − φ_r)),   φ_r = G · clip(U, −1, 1)   (auto-hover: φ_r = clip(−k_h v_b, ±G))
        v̇ = R₂(ψ) (g tan φ − d₁ v_b − d₂ v_b|v_b|) + f_gust + f_wind,   ṗ = v

    (b: ``tilt_bias``; at a constant yaw each heading axis is the paper's model (1) made physical).
    The traps of real flights are options, all off by default: a yaw profile (``yaw_rate``,
    ``yaw_turns``), ground phases with takeoff and landing (``ground``), an EKF height drift
    (``height_drift``), mid-flight climbs (``altitude_steps``), a tilt bias and a steady wind
    (hover trim), and a first-order attitude lag (``attitude_lag``, on top of the link ``delay``).

    The defaults are argued from the paper's AR.Drone 2.0 indoors (τ = 0.05 s) and
    its identified model A = [[1, .049, .0524], [0, .97, .4294], [0, 0, .9389]],
    B = [.005, .01, .0695]ᵀ: e^{−d₁τ} = 0.97 gives d₁ ≈ 0.6 /s; g·τ ≈ 0.49 ~ a_vφ = 0.43;
    e^{−Cτ} = 0.9389 would give C ≈ 1.26 /s, but a 20–80 ms link delay makes a
    one-step least-squares fit see a slower tilt loop than the true one: with
    C = 2 /s (e^{−Cτ} = 0.905) the fit at α = β = 0.97 returns a_φ ≈ 0.939, the
    paper's value, and A + BK of the truth is as fast as the paper's
    (spectral radius 0.96 vs 0.956; at C = 1.26 it is 0.975). G is the firmware's
    ``euler_angle_max`` at its ceiling (0.52 rad = 30°): the paper's |U| ≤ 0.56
    then means |φ_r| ≤ 0.29 rad, its |φ| ≤ 0.3 constraint (the paper's own
    b_φ/(1 − a_φ) ≈ 1.14 is not reachable by the firmware). See tbmpc_cli/sim.
    """

    # --- vehicle (truth) ---
    #: integration rate [Hz]; >= 500 and a multiple of mocap_rate and of 1/tau
    rate: float = 1200.0
    #: G: tilt reference per unit U [rad] (firmware euler_angle_max; 0.52 rad is its maximum)
    euler_angle_max: float = 0.52
    #: C: bandwidth of the onboard attitude loop [1/s] (identified through the link delay as a_φ ≈ 0.939)
    tilt_bandwidth: float = 2.0
    #: |φ̇| limit of the attitude loop [rad/s] (motor saturation); rarely reached at C·2G ≈ 2.1
    tilt_rate_max: float = 3.0
    #: g [m/s²]
    gravity: float = 9.81
    #: d₁: linear (rotor/induced) drag [1/s] (paper: a_v = e^{−d₁τ} = 0.97)
    drag_linear: float = 0.6
    #: d₂: quadratic (parasitic) drag [1/m]: ½ρ c_d S / m ≈ ½·1.2·1.0·0.07/0.42 ≈ 0.1 for the indoor hull
    drag_quadratic: float = 0.1
    #: stationary standard deviation of the gust acceleration (Ornstein–Uhlenbeck) [m/s²]; indoor air, prop wash
    #: (0.03 m/s² ≈ a 13 mN force on the 0.42 kg drone)
    gust_sigma: float = 0.03
    #: correlation time of the gusts [s]
    gust_time: float = 1.5
    #: the gust acceleration is clipped to this bound [m/s²] (a bounded disturbance)
    gust_max: float = 0.09
    #: auto-hover (all-zero Twist) braking gain k_h [rad per m/s]: the firmware's optical-flow velocity loop
    hover_gain: float = 0.3
    #: flight altitude [m] (constant unless altitude_steps)
    altitude: float = 1.0
    # --- command link (ground PC -> WiFi -> drone) ---
    #: transport delay of each command, uniform in [lo, hi] [s]; an older command arriving late is dropped (AT sequence numbers)
    delay: tuple[float, float] = (0.02, 0.08)
    # --- motion capture ---
    #: mocap frame rate [Hz]
    mocap_rate: float = 120.0
    #: position noise, standard deviation per coordinate [m] (OptiTrack rigid-body jitter: ~0.1 mm)
    mocap_noise: float = 0.0001
    #: orientation noise, standard deviation of roll, pitch and yaw [rad] (0.1 mm over a 0.15 m marker base)
    mocap_angle_noise: float = 0.0007
    #: probability that a single frame is dropped
    mocap_drop: float = 0.01
    #: probability per frame that an occlusion burst starts
    mocap_burst: float = 0.002
    #: an occlusion burst drops 2..this many consecutive frames (4: up to 33 ms, the rigid body is
    #: lost only while fewer than 3 of its markers are seen)
    mocap_burst_frames: int = 4
    #: pose log time = header stamp + a latency uniform in [lo, hi] [s] (VRPN over the network)
    mocap_latency: tuple[float, float] = (0.002, 0.006)
    #: the controller's causal estimate: least-squares line through the frames received in this window [s]
    estimator_window: float = 0.1
    # --- flight ---
    #: initial heading ψ₀ [rad] (overridden by tbmpc simulate --yaw); constant unless yaw_rate or yaw_turns
    yaw: float = 0.0
    #: yaw while moving: ψ̇(t) = yaw_rate · sin(2π t / yaw_period) [rad/s], t from the start of the
    #: scenario (after the takeoff), so ψ swings between ψ₀ and ψ₀ + yaw_rate·yaw_period/π (0: off)
    yaw_rate: float = 0.0
    #: period of the yaw swing [s]
    yaw_period: float = 20.0
    #: scheduled turns: (start [s from the start of the scenario], angle [rad]) each, flown at yaw_turn_rate
    yaw_turns: tuple[tuple[float, float], ...] = ()
    #: |ψ̇| of a scheduled turn [rad/s]
    yaw_turn_rate: float = 0.5
    #: hover trim: the attitude the vehicle logs (and its own attitude loop holds) is the thrust direction
    #: tilted by this (forward, left) [rad] in the body frame (an IMU or marker misalignment), so it hovers
    #: with a mean logged tilt of about the bias
    tilt_bias: tuple[float, float] = (0.0, 0.0)
    #: a steady wind: a constant world-frame acceleration (x, y) [m/s²] added to the gusts
    wind: tuple[float, float] = (0.0, 0.0)
    #: attitude-loop lag: the tilt set-point passes a first-order lag of this time constant [s] before
    #: the attitude loop (0: none); with a constant ``delay: [d, d]`` it makes a PX4-like 60-80 ms response
    attitude_lag: float = 0.0
    #: EKF height drift: added to the logged height (not the truth), linear from the first value at the
    #: first frame to the second at the last one [m] (a real PX4 EKF: e.g. [0.6, 0.02])
    height_drift: tuple[float, float] = (0.0, 0.0)
    #: mid-flight altitude changes: (time [s from the start of the scenario], altitude [m]) each, flown
    #: at altitude_speed from the altitude in force (e.g. a climb between two waypoints)
    altitude_steps: tuple[tuple[float, float], ...] = ()
    #: vertical speed of an altitude change [m/s]
    altitude_speed: float = 0.5
    #: ROS time of the first mocap frame [s]
    start_time: float = 1.7e9
    #: mocap-only time before the first command [s]
    lead: float = 0.25
    #: all-zero Twist (auto-hover) at the start of the flight [s]
    hover_start: float = 1.0
    #: identification flights hover again every this many seconds (0: never) ...
    hover_interval: float = 30.0
    #: ... for this long [s]
    hover_duration: float = 0.5
    #: identification waypoints (x, y) [m] in the control frame (log.control_yaw), visited in sequence and cyclically (paper Fig. 3)
    #: (steps of at most 0.3 m: a jump ΔU = K₁Δr reaches the drone 20–80 ms late, which the model
    #: X⁺ = AX + BU cannot represent, so large jumps would inflate W and Z)
    waypoints: tuple[tuple[float, float], ...] = (
        (0.0, 0.0), (0.3, 0.1), (0.6, 0.3), (0.8, 0.6), (0.6, 0.9), (0.3, 1.0), (0.0, 0.8), (-0.1, 0.5), (0.0, 0.2),
    )
    #: time spent at each identification waypoint [s]
    waypoint_hold: float = 5.0
    #: validation waypoints: close to one another so that the TBMPC problems stay feasible, and in
    #: the middle of the flight zone, where they stay inside X̄ = X ⊖ Z (Z takes ~0.5 m off each side)
    validation_waypoints: tuple[tuple[float, float], ...] = (
        (0.4, 0.4), (0.7, 0.4), (0.7, 0.7), (1.0, 0.7), (1.0, 1.0), (0.7, 1.0), (0.4, 0.7),
    )
    #: time spent at each validation waypoint [s]
    validation_hold: float = 6.0
    #: random-binary excitation amplitude added to U in identification flights (0: none)
    #: (small: every step of U reaches the drone 20–80 ms late and its mismatch enters W)
    excitation: float = 0.02
    #: bit period [s] (a multiple of tau): each bit keeps or flips the sign with probability 1/2
    excitation_hold: float = 0.1
    #: the flight starts at rest within this distance (per axis) of the first waypoint [m]
    start_offset: float = 0.05

    @dataclass(frozen=True)
    class Ground:
        """Ground phases (``simulate.ground``): the flight starts and ends on the ground, motionless
        (zero velocity, commands ignored) and tilted by ``tilt``; it climbs to ``altitude`` at
        ``climb_speed``, flies the scenario, descends at ``descent_speed`` and stays ``after`` s."""

        enabled: bool = False
        #: seconds on the ground after the first command, before the takeoff
        before: float = 3.0
        #: seconds on the ground after the touchdown
        after: float = 3.0
        #: the airframe's tilt while it sits on the ground (forward, left) [rad], e.g. [0.22, 0]
        tilt: tuple[float, float] = (0.0, 0.0)
        #: takeoff climb speed [m/s]
        climb_speed: float = 0.5
        #: landing descent speed [m/s]
        descent_speed: float = 0.3

        def _check(self, where: str) -> None:
            for key in ("before", "after"):
                _require(getattr(self, key) >= 0, f"{where}.{key}", "must be >= 0 (s)")
            for key in ("climb_speed", "descent_speed"):
                _require(getattr(self, key) > 0, f"{where}.{key}", "must be > 0 (m/s)")
            _require(all(abs(a) < 1.0 for a in self.tilt), f"{where}.tilt", "needs (forward, left) with |tilt| < 1 rad")

    ground: Ground = field(default_factory=Ground)

    def _check(self, where: str) -> None:
        _require(self.rate >= 500, f"{where}.rate", "the truth is integrated at >= 500 Hz")
        for key in ("euler_angle_max", "tilt_bandwidth", "tilt_rate_max", "gravity", "gust_time", "mocap_rate",
                    "estimator_window", "waypoint_hold", "validation_hold", "excitation_hold"):
            _require(getattr(self, key) > 0, f"{where}.{key}", "must be > 0")
        _require(self.euler_angle_max < 1.5, f"{where}.euler_angle_max", "must be below pi/2 rad")
        for key in ("drag_linear", "drag_quadratic", "gust_sigma", "gust_max", "hover_gain", "mocap_noise",
                    "mocap_angle_noise", "lead", "hover_start", "hover_interval", "hover_duration", "excitation",
                    "start_offset"):
            _require(getattr(self, key) >= 0, f"{where}.{key}", "must be >= 0")
        for key in ("delay", "mocap_latency"):
            lo, hi = getattr(self, key)
            _require(0 <= lo <= hi <= 1, f"{where}.{key}", "needs [lo, hi] seconds with 0 <= lo <= hi <= 1")
        _require(self.mocap_latency[1] < 1 / self.mocap_rate, f"{where}.mocap_latency",
                 "the latency must stay below one mocap frame period")
        for key in ("mocap_drop", "mocap_burst"):
            _require(0 <= getattr(self, key) < 0.5, f"{where}.{key}", "is a probability in [0, 0.5)")
        _require(self.mocap_burst_frames >= 2, f"{where}.mocap_burst_frames", "must be >= 2")
        _require(self.excitation < 1, f"{where}.excitation", "must be < 1 (U is clipped to [-1, 1])")
        for key in ("waypoints", "validation_waypoints"):
            _require(len(getattr(self, key)) >= 1, f"{where}.{key}", "needs at least one (x, y) waypoint")
        for key in ("yaw_rate", "attitude_lag"):
            _require(getattr(self, key) >= 0, f"{where}.{key}", "must be >= 0")
        _require(self.yaw_rate <= 3.0, f"{where}.yaw_rate", "must be <= 3 rad/s")
        for key in ("yaw_period", "yaw_turn_rate", "altitude_speed"):
            _require(getattr(self, key) > 0, f"{where}.{key}", "must be > 0")
        _require(self.attitude_lag <= 1.0, f"{where}.attitude_lag", "must be <= 1 s (a time constant)")
        _require(all(abs(b) < 0.5 for b in self.tilt_bias), f"{where}.tilt_bias", "needs (forward, left) with |bias| < 0.5 rad")
        _require(all(abs(w) <= 5.0 for w in self.wind), f"{where}.wind", "needs (x, y) with |wind| <= 5 m/s²")
        _require(all(abs(d) <= 100.0 for d in self.height_drift), f"{where}.height_drift", "needs [start, end] within ±100 m")
        _require(self.altitude > 0, f"{where}.altitude", "must be > 0 (m)")
        for key in ("yaw_turns", "altitude_steps"):
            times = [t for t, _ in getattr(self, key)]
            _require(all(t >= 0 for t in times) and times == sorted(times), f"{where}.{key}",
                     "needs (time, value) pairs with times >= 0 in increasing order")
        _require(all(a > 0 for _, a in self.altitude_steps), f"{where}.altitude_steps", "altitudes must be > 0 (m)")


@dataclass(frozen=True)
class ValidationRun:
    """The validation flight of ``tbmpc run``: a real log, or one simulated with the controller."""

    #: a recorded validation flight to replay; when absent one is simulated with the controller
    log: Optional[str] = None
    seed: int = 7
    duration: float = 60.0
    #: the plant the simulated validation flight is flown on: sim (the built-in simulator) or rotorpy
    plant: Literal["sim", "rotorpy"] = "sim"
    #: RotorPy's vehicle and wind (plant rotorpy; as tbmpc fly --vehicle, --wind)
    vehicle: str = "hummingbird"
    wind: str = "none"

    def _check(self, where: str) -> None:
        _require(self.seed >= 0, f"{where}.seed", "must be >= 0")
        _require(self.duration > 0, f"{where}.duration", "must be > 0 (seconds)")


@dataclass(frozen=True)
class RunConfig:
    """What ``tbmpc run`` feeds the pipeline; paths are relative to the current directory."""

    #: identification logs: an entry that exists (a file, a ROS 2 bag directory) is that path, literally;
    #: any other entry with ``*``, ``?`` or ``[`` is a glob pattern (``glob.escape`` of a name with such
    #: characters matches that name only); each log once (``stages.pipeline.resolve_logs``)
    logs: tuple[str, ...] = ("data/*.mcap",)
    validation: ValidationRun = field(default_factory=ValidationRun)
    #: worker processes of the α/β sweep
    jobs: int = 2
    #: also generate the embedded C controller (needs a C compiler only to build it); it exists for
    #: controller.solver: daqp only, so with osqp it is skipped
    c_code: bool = True

    def _check(self, where: str) -> None:
        _require(len(self.logs) >= 1, f"{where}.logs", "needs at least one identification log")
        _require(self.jobs >= 1, f"{where}.jobs", "must be >= 1")


@dataclass(frozen=True)
class Config:
    name: str
    tau: float
    log: LogConfig
    controller: ControllerConfig
    constraints: ConstraintsConfig
    axes: tuple[Literal["x", "y"], ...] = ("x", "y")
    identification: IdentificationConfig = field(default_factory=IdentificationConfig)
    sets: SetsConfig = field(default_factory=SetsConfig)
    run: RunConfig = field(default_factory=RunConfig)
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    #: the file it was read from (not a YAML key)
    path: Optional[str] = field(default=None, compare=False)
    #: the parsed YAML document (not a YAML key), used for per-section digests
    raw: Optional[dict] = field(default=None, compare=False, repr=False)

    def _check(self, where: str) -> None:
        _require(self.tau > 0, "tau", "the sampling period must be > 0 (seconds)")
        _require(len(self.axes) >= 1 and len(set(self.axes)) == len(self.axes), "axes", "needs distinct axes from [x, y]")

    def section_digest(self, *keys: str) -> str:
        """sha256 of the named top-level sections (canonical JSON): what a stage's cache keys on."""
        raw = self.raw or {}
        doc = {k: raw.get(k) for k in keys}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


# Fields that are not YAML keys.
_INTERNAL = {"path", "raw"}


# --------------------------------------------------------------------------- loading


def load_config(path: str | Path) -> Config:
    """Read and validate a pipeline config; raise :class:`ConfigError` naming file and key."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: is a directory, not a config file; pass a YAML file (e.g. pipelines/ardrone2.yaml)")
    if not p.is_file():
        raise ConfigError(f"{p}: config file not found; pass an existing YAML file (e.g. pipelines/ardrone2.yaml)")
    if p.stat().st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{p}: config is larger than {MAX_CONFIG_BYTES} bytes; is this really a pipeline config?")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{p}: cannot read config ({err})") from err
    return parse_config(text, source=str(p))


class _YamlRefusal(Exception):
    """A document the config loader refuses (raised inside PyYAML, prefixed with the file later)."""


#: libyaml's parser where PyYAML has it: linear in the nesting depth and capped at 1000 levels (the
#: pure-Python scanner takes quadratic time: a minute for 50 000 nested brackets)
_SafeBase: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _ConfigLoader(_SafeBase):  # type: ignore[misc,valid-type]
    """``yaml.SafeLoader`` (libyaml's where available) that refuses a key given twice in one mapping (PyYAML silently keeps the
    last one) naming the dotted key and both lines, and an integer too long to convert naming its line."""

    def construct_document(self, node: yaml.Node) -> Any:
        _refuse_duplicate_keys(node)
        return super().construct_document(node)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        try:
            return super().construct_yaml_int(node)
        except ValueError:
            raise _YamlRefusal(f"line {node.start_mark.line + 1}: an integer of {len(node.value)} digits; "
                               "no config value is that long") from None


_ConfigLoader.add_constructor("tag:yaml.org,2002:int", _ConfigLoader.construct_yaml_int)
# YAML 1.2 floats that PyYAML's YAML 1.1 leaves as strings: 1e-4, 5E3 (an exponent without a dot); so a
# quoted "1e-4" stays the string it is (refused where a number is meant, as every quoted number)
_ConfigLoader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9]+[eE][-+]?[0-9]+$"),
                                    list("-+0123456789"))


def _refuse_duplicate_keys(root: yaml.Node) -> None:
    """Walk the node tree (iteratively: no recursion limit) and refuse a repeated mapping key."""
    stack: list[tuple[yaml.Node, str]] = [(root, "")]
    while stack:
        node, where = stack.pop()
        if isinstance(node, yaml.MappingNode):
            seen: dict[str, int] = {}
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                key = f"{where}.{name}" if where else name
                if isinstance(k, yaml.ScalarNode):
                    if name in seen:
                        raise _YamlRefusal(f"key '{key}' is given twice (lines {seen[name] + 1} and "
                                           f"{k.start_mark.line + 1}); keep one of them")
                    seen[name] = k.start_mark.line
                stack.append((v, key))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(node.value))


def parse_config(text: str, source: str = "<config>") -> Config:
    """Validate a config given as YAML text (see :func:`load_config`): aliases, duplicate keys,
    nesting beyond the parser's stack and overlong integers are refused, then every key is checked
    by name and type, then the limits of :func:`check_limits`."""
    try:
        for event in yaml.parse(text, Loader=_SafeBase):
            if isinstance(event, yaml.AliasEvent):
                raise ConfigError(f"{source}: YAML aliases (*name) are not allowed in a pipeline config; write values out")
        data = yaml.load(text, Loader=_ConfigLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        if "nesting depth" in problem:  # libyaml's cap
            raise ConfigError(f"{source}: nested too deeply{where} (more than 1000 levels); a pipeline config is a "
                              "few levels of keys") from None
        tab = _tab_near(text, mark.line if mark is not None else None)
        if tab is not None:
            raise ConfigError(f"{source}: line {tab[0]}, column {tab[1]}: a tab character; YAML indents with spaces "
                              "only: replace the tab with spaces") from None
        raise ConfigError(f"{source}: invalid YAML{where}: {problem}") from err
    except _YamlRefusal as err:
        raise ConfigError(f"{source}: {err}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply (thousands of levels); a pipeline config is a few "
                          "levels of keys") from None
    except (ValueError, OverflowError) as err:  # a value PyYAML cannot convert
        raise ConfigError(f"{source}: invalid value ({str(err).split(';')[0][:120]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a pipeline config must be a YAML mapping of keys (name, tau, log, ...)")
    try:
        cfg = _build(Config, data, "")
        check_limits(cfg)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    except RecursionError:  # a value nested hundreds of levels deep
        raise ConfigError(f"{source}: nested too deeply (hundreds of levels); a pipeline config is a few "
                          "levels of keys") from None
    return dataclasses.replace(cfg, path=source, raw=data)


def _tab_near(text: str, line: int | None) -> tuple[int, int] | None:
    """(line, column), 1-based, of a tab on the line a YAML error points at (0-based ``line``) or the
    line before it (a parser often notices the bad indentation at the next token); None without one."""
    if line is None:
        return None
    lines = text.splitlines()
    for i in (line, line - 1):
        if 0 <= i < len(lines) and "\t" in lines[i]:
            return i + 1, lines[i].index("\t") + 1
    return None


def unknown_key_message(key: str, name: str, allowed: typing.Iterable[str]) -> str:
    """The refusal of an unknown key (``key`` dotted, ``name`` its last part), at any level: the closest
    allowed key when one is near (a typo such as 'contoller'), then every key allowed there."""
    import difflib

    names = sorted(allowed)
    close = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return f"unknown key '{key}' ({hint}allowed here: {', '.join(names)})"


def check_name(name: str) -> None:
    """``name`` names the build folder ``build/NAME``: a plain folder name, so that it stays inside build/."""
    _require(bool(name) and not any(c in name for c in "/\\\0") and name not in (".", ".."), "name",
             f"{name!r} is not a plain folder name (no '/', '\\' or '..'): the build folder build/NAME "
             "must stay inside build/")


def check_limits(cfg: Config) -> None:
    """The bounds of :mod:`tbmpc_cli.core.limits` on the values that size a computation (the loaders of
    sets.json and controller.json apply the same ones); each message names its bound."""
    from tbmpc_cli.core import limits as lim  # the one statement of the bounds

    check_name(cfg.name)
    _require(cfg.tau >= lim.MIN_TAU, "tau", f"{cfg.tau:g} s is below the smallest sampling period {lim.MIN_TAU:g} s "
             "(MIN_TAU); the model and controller run at the mocap rate or slower")
    _require(cfg.controller.N <= lim.MAX_HORIZON, "controller.N", f"{cfg.controller.N} is above the longest horizon "
             f"{lim.MAX_HORIZON} (MAX_HORIZON); the paper uses 30")
    sweep = cfg.identification.sweep
    for key in ("alpha", "beta"):
        n = getattr(sweep, key)[2]
        _require(n <= lim.MAX_SWEEP_COUNT, f"identification.sweep.{key}", f"a count of {n} is above "
                 f"{lim.MAX_SWEEP_COUNT} values per axis (MAX_SWEEP_COUNT)")
    cells = sweep.alpha[2] * sweep.beta[2]
    _require(cells <= lim.MAX_SWEEP_CELLS, "identification.sweep", f"{cells} cells are above {lim.MAX_SWEEP_CELLS} "
             "(MAX_SWEEP_CELLS)")
    _require(cfg.sets.directions <= lim.MAX_DIRECTIONS, "sets.directions", f"{cfg.sets.directions} is above "
             f"{lim.MAX_DIRECTIONS} (MAX_DIRECTIONS)")
    _require(cfg.sets.max_s <= lim.MAX_MRPI_S, "sets.max_s", f"{cfg.sets.max_s} is above {lim.MAX_MRPI_S} (MAX_MRPI_S)")
    _require(cfg.sets.moas_max_iter <= lim.MAX_MOAS_ITER, "sets.moas_max_iter",
             f"{cfg.sets.moas_max_iter} is above {lim.MAX_MOAS_ITER} (MAX_MOAS_ITER)")


def check_grid_length(span: float, tau: float, where: str) -> None:
    """Refuse a τ grid longer than :data:`MAX_GRID_SAMPLES` samples (``span`` seconds of log at ``tau``)."""
    n = span / tau if tau > 0 else math.inf
    if not math.isfinite(n) or n > MAX_GRID_SAMPLES:
        raise ConfigError(f"{where}: {span:.6g} s of log at tau = {tau:g} s make {n:.3g} grid samples, above the "
                          f"bound of {MAX_GRID_SAMPLES:,} (MAX_GRID_SAMPLES); raise tau or cut the log")


def _require(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"key '{key}': {msg}")


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the float range
        return False


def _describe(value: Any) -> str:
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # nested hundreds of levels; an int of > 4300 digits
        return f"a {type(value).__name__} too large to show"
    return text if len(text) <= 40 else text[:37] + "..."


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"key '{where or '<top>'}': expected a mapping, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in _INTERNAL}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        key = f"{where}.{unknown[0]}" if where else unknown[0]
        key = key if key.isprintable() else repr(key)[1:-1]  # one line, whatever the key holds
        raise ConfigError(unknown_key_message(key, unknown[0], fields))
    kwargs = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if name in data:
            kwargs[name] = _coerce(hints[name], data[name], key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"missing key '{key}'")
    obj = cls(**kwargs)
    check = getattr(obj, "_check", None)
    if check is not None:
        check(where)
    return obj


def _coerce(tp: Any, value: Any, key: str) -> Any:
    """``value`` as the field type ``tp``, strictly: YAML's own types only, never a conversion of a string
    (a quoted ``"0.999"`` is a string, refused where a number is meant, as ``"true"`` where a boolean
    is), a bool is no number, an int field takes no float (``30.0``), a float field takes an int.
    (The loader reads YAML 1.2's ``1e-4`` as the float it is: :data:`_ConfigLoader`'s resolver.)"""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, getattr(types, "UnionType", Union)):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(inner, value, key)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"key '{key}': expected one of {list(args)}, got {_describe(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"key '{key}': expected a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"key '{key}': expected a list of {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    def numeric(v: Any) -> bool:  # a number in quotes
        try:
            return isinstance(v, str) and math.isfinite(float(v))
        except ValueError:
            return False

    if tp is bool:
        if not isinstance(value, bool):
            hint = "; write true or false without quotes" if isinstance(value, str) and value.lower() in (
                "true", "false", "yes", "no", "on", "off") else ""
            raise ConfigError(f"key '{key}': expected true or false, got {_describe(value)}{hint}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            hint = "; write the number without quotes" if numeric(value) else ""
            raise ConfigError(f"key '{key}': expected an integer, got {_describe(value)}{hint}")
        return value
    if tp is float:
        if isinstance(value, str):
            hint = "; write the number without quotes" if numeric(value) else ""
            raise ConfigError(f"key '{key}': expected a finite number, got the string {_describe(value)}{hint}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
            raise ConfigError(f"key '{key}': expected a finite number, got {_describe(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str) or not value:
            raise ConfigError(f"key '{key}': expected a non-empty string, got {_describe(value)}")
        return value
    raise TypeError(f"config type {tp!r} of key {key} is not supported")  # a bug, not user input
