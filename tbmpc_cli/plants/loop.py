"""The closed loop of a controlled flight: a policy (the exported Tube-Based MPC, or the
identification law) against a plant, one step every τ (docs/design.md §3).

Per step k (flight time t = k τ):

1. ``obs = plant.observe()``: the state per control axis X = [position, velocity, tilt] in the
   control frame, the measured yaw ψ̂ and the state's age;
2. the safety checks, in this order: the plant could not give a state (a lost link), the state is
   older than ``max_age`` (a stale or lagging link), a NaN or an infinity, the state outside X
   (the controller's state constraints, H x ≤ h + ``x_tol`` per axis). Any of them: the plant gets
   the hover set-point (:meth:`Plant.hover`: level attitude, held yaw, the altitude loop's
   thrust), the loop ends and :attr:`FlightResult.stop` says why (the caller raises
   :class:`~tbmpc_cli.plants.errors.SafetyStop` after writing the log);
3. in a hover phase of the schedule (``Scenario.hovering``): the hover set-point, and the policy is
   reset when control resumes; otherwise ``U = policy.command(t, X, r) + excitation_k`` per axis,
   turned into the body set-points of the measured yaw, ``u_b = R₂(ψ_c − ψ̂) U``
   (:func:`tbmpc_cli.core.frames.to_body`), clipped to [−1, 1] (the firmware's range, as the
   simulator does) and sent;
4. the step is logged (the body set-points, the waypoint tracked, X̄_k and Ū_k, the solver's status)
   and ``plant.advance()`` moves to the next control instant (integrates τ, or waits for it);
   a set ``stop`` event (Ctrl-C) ends the loop the same way with the hover set-point.

The plant's pose samples (the mocap frames, the autopilot's state messages) are drained every
step into the log with the plant's truth (or its measured state where the truth is unknown), so
the log reads back through ``tbmpc ingest`` and ``tbmpc replay`` with the config's topics.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Callable, Mapping, Optional, Protocol

import numpy as np

from tbmpc_cli.core.frames import to_body
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.plants.errors import PlantError
from tbmpc_cli.sim.scenario import Scenario

AXES = ("x", "y")
#: columns of the per-step solver status (the log's ``/tbmpc/status``), per axis x then y
STATUS_COLUMNS = ("ok", "iterations", "fallback", "clipped", "tube_excess", "solve_time")


@dataclass
class Observation:
    """What a plant measures at a control instant."""

    t: float  #: the plant's time of the state [s since the flight started]
    states: dict[str, np.ndarray]  #: X per control axis, "x" and "y": [position, velocity, tilt]
    yaw: float  #: ψ̂, the measured heading [rad] (ENU)
    age: float = 0.0  #: how old the state is when it is used [s] (0 for a simulated plant)


@dataclass
class PoseSample:
    """A pose for the log: ``stamp`` (sample time) and ``log_time`` (receive time) in seconds on the
    log's clock, ``pose`` (7,) ENU position and quaternion (x, y, z, w) of the FLU body, ``truth``
    (6,) the control-frame [x, v_x, tilt_x, y, v_y, tilt_y] (true, or measured when unknown) and
    ``velocity`` (3,) the world (ENU) velocity."""

    stamp: float
    log_time: float
    pose: np.ndarray
    truth: np.ndarray
    velocity: np.ndarray


class Plant(Protocol):
    """A vehicle (simulated or over a link) flown one control period at a time."""

    tau: float  #: the control period [s]
    control_yaw: float  #: ψ_c of the control frame [rad]
    clock_offset: float  #: log time of the plant's t = 0 [s]

    def observe(self) -> Observation: ...

    def send(self, u_body: np.ndarray) -> None: ...  # (forward, left) tilt set-points in U's unit

    def hover(self) -> None: ...

    def advance(self) -> None: ...

    def poses(self) -> list[PoseSample]: ...

    def close(self) -> None: ...


class IntegratedPlant:
    """What the plants integrated here (the simulator, RotorPy) share: ``advance`` integrates to the next
    control instant (``per_cmd`` steps of ``dt``) or for ``seconds``, and ``poses`` hands over the mocap
    samples made meanwhile. A subclass sets ``per_cmd``, ``dt`` and ``_poses`` and defines ``_integrate(steps)``."""

    per_cmd: int
    dt: float
    _poses: list[PoseSample]

    def _integrate(self, steps: int) -> None:
        raise NotImplementedError

    def advance(self, seconds: Optional[float] = None) -> None:
        """Integrate to the next control instant (or for ``seconds``, rounded to whole steps)."""
        self._integrate(self.per_cmd if seconds is None else max(0, int(round(seconds / self.dt))))

    def poses(self) -> list[PoseSample]:
        out, self._poses = self._poses, []
        return out


@dataclass
class StopReason:
    """Why a flight ended before its duration."""

    reason: str  #: "stale", "nan", "outside_X", "link", "interrupted"
    message: str
    t: float


@dataclass
class FlightResult:
    """The flight as flown: per control step k (arrays of n steps) and the plant's pose samples."""

    t: np.ndarray  #: (n,) flight time of each step [s]
    log_time: np.ndarray  #: (n,) log time of each step's command [s]
    cmd: np.ndarray  #: (n, 2) body set-points sent (0, 0 in hover)
    hover: np.ndarray  #: (n,) bool: the hover set-point was sent
    reference: np.ndarray  #: (n, 2) the waypoint tracked per control axis
    nominal: np.ndarray  #: (n, 8) X̄ of x, X̄ of y, Ū of x, Ū of y (NaN when not controlled)
    status: np.ndarray  #: (n, 12) :data:`STATUS_COLUMNS` per axis (NaN when not controlled)
    states: np.ndarray  #: (n, 6) the measured state used
    poses: list[PoseSample]
    stop: Optional[StopReason]
    refusals: int  #: waypoint changes the law did not accept at once (the tracked waypoint lagged)
    tick_lateness: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: (n,) wall-clock lateness of each step [s]

    def summary(self) -> dict[str, object]:
        """Counts of the flight: steps, controlled steps, refusals, fallbacks, clipped inputs, the
        worst tube excess (max over steps and axes of ``tube_excess``) and the stop."""
        st = self.status
        ctl = ~np.isnan(st[:, 0]) if len(st) else np.zeros(0, dtype=bool)
        fb = np.nansum(st[ctl][:, [2, 8]]) if ctl.any() else 0.0
        cl = np.nansum(st[ctl][:, [3, 9]]) if ctl.any() else 0.0
        ex = float(np.nanmax(st[ctl][:, [4, 10]])) if ctl.any() else 0.0
        return {
            "steps": int(len(self.t)),
            "duration": float(self.t[-1] - self.t[0] + (self.t[1] - self.t[0] if len(self.t) > 1 else 0.0)) if len(self.t) else 0.0,
            "controlled_steps": int(np.count_nonzero(~self.hover)),
            "hover_steps": int(self.hover.sum()),
            "refusals": int(self.refusals),
            "fallbacks": int(fb),
            "clipped": int(cl),
            "worst_tube_excess": ex,
            "stopped": None if self.stop is None else {"reason": self.stop.reason, "t": self.stop.t,
                                                         "message": self.stop.message},
        }


def outside(X: Polytope, x: np.ndarray, tol: float) -> float:
    """How far x lies outside X: max_i (H_i x − h_i)⁺ (0 inside)."""
    return max(0.0, float((X.H @ x - X.h).max()) - tol)


def _policy_status(policy: object) -> Optional[np.ndarray]:
    """(12,) status of the last step of a policy with one TubeMPC per axis (``policy.ctl``)."""
    ctl = getattr(policy, "ctl", None)
    if not isinstance(ctl, Mapping):
        return None
    row = np.full(12, np.nan)
    for i, a in enumerate(AXES):
        last = getattr(ctl.get(a), "last", None)
        if last is None:
            continue
        row[6 * i: 6 * i + 6] = (0.0 if last.fallback else 1.0, last.iterations, float(last.fallback),
                                 float(last.clipped), last.tube_excess, last.solve_time)
    return row


def fly_loop(
    plant: Plant,
    policy: object,
    scenario: Scenario,
    steps: int,
    X: Polytope,
    *,
    max_age: float = 0.2,
    x_tol: float = 1e-9,
    stop: Optional[threading.Event] = None,
    progress: Optional[Callable[[float], None]] = None,
    clock: Optional[Callable[[], float]] = None,
) -> FlightResult:
    """Fly ``steps`` control steps of ``scenario`` with ``policy`` (``reset``/``command``, optional
    ``reference``/``nominal`` hooks: :class:`tbmpc_cli.sim.policy.Policy`) on ``plant`` (module
    docstring). ``clock`` (wall time) measures how late each step starts against the first one's
    schedule (real-time plants)."""
    tau = plant.tau
    psi_c = plant.control_yaw
    n = steps
    t_arr = np.full(n, np.nan)
    log_t = np.full(n, np.nan)
    cmd = np.zeros((n, 2))
    hov = np.zeros(n, dtype=bool)
    refs = np.full((n, 2), np.nan)
    nominal = np.full((n, 8), np.nan)
    status = np.full((n, 12), np.nan)
    meas = np.full((n, 6), np.nan)
    late = np.zeros(n)
    poses: list[PoseSample] = []
    reason: Optional[StopReason] = None
    active = False
    refusals = 0
    pending = {a: False for a in AXES}
    ref_hook = getattr(policy, "reference", None)
    nom_hook = getattr(policy, "nominal", None)
    tick = max(1, n // 100)
    wall0 = clock() if clock is not None else 0.0
    k = 0
    done = False
    try:
        for k in range(n):
            t = k * tau
            if clock is not None:
                late[k] = clock() - wall0 - t
            if stop is not None and stop.is_set():
                reason = StopReason("interrupted", "interrupted: the hover set-point was sent", t)
                break
            try:
                obs = plant.observe()
            except PlantError as err:
                reason = StopReason("link", f"no state at t = {t:.2f} s: {err}", t)
                break
            finally:
                poses.extend(plant.poses())
            X_meas = np.r_[obs.states["x"], obs.states["y"]]
            meas[k] = X_meas
            if not obs.age <= max_age:
                reason = StopReason("stale", f"the state is {obs.age:.3f} s old at t = {t:.2f} s (the limit is "
                                             f"{max_age:g} s): the link is stale or lagging", t)
                break
            if not (np.isfinite(X_meas).all() and math.isfinite(obs.yaw)):
                reason = StopReason("nan", f"the state has a NaN or an infinity at t = {t:.2f} s: "
                                           f"{np.round(X_meas, 4).tolist()}, yaw {obs.yaw!r}", t)
                break
            worst = max(outside(X, obs.states[a], x_tol) for a in AXES)
            if worst > 0:
                a = max(AXES, key=lambda ax: outside(X, obs.states[ax], x_tol))
                reason = StopReason("outside_X", f"the state of axis {a} {np.round(obs.states[a], 4).tolist()} is "
                                                 f"outside X by {worst:.3g} at t = {t:.2f} s", t)
                break
            t_arr[k] = t
            log_t[k] = plant.clock_offset + obs.t
            sched = scenario.reference(t)
            references = {"x": sched[0], "y": sched[1]}
            if scenario.hovering(t):
                plant.hover()
                hov[k] = True
                active = False
                refs[k] = sched
            else:
                if not active:
                    policy.reset(obs.states, references)  # type: ignore[attr-defined]
                    active = True
                u = policy.command(t, obs.states, references)  # type: ignore[attr-defined]
                u_c = np.array([float(u["x"]) + scenario.excitation[k, 0], float(u["y"]) + scenario.excitation[k, 1]])
                if not np.isfinite(u_c).all():
                    plant.hover()
                    reason = StopReason("nan", f"the policy returned a non-finite input {u_c.tolist()} at t = {t:.2f} s", t)
                    break
                u_b = np.clip(to_body(u_c, obs.yaw, psi_c), -1.0, 1.0)
                plant.send(u_b)
                cmd[k] = u_b
                hov[k] = bool(u_b[0] == 0.0 and u_b[1] == 0.0)
                tracked = ref_hook() if ref_hook is not None else references
                refs[k] = (float(tracked["x"]), float(tracked["y"]))
                for i, a in enumerate(AXES):
                    lagging = refs[k, i] != sched[i]
                    if lagging and not pending[a]:
                        refusals += 1
                    pending[a] = lagging
                if nom_hook is not None:
                    nom = nom_hook()
                    nominal[k, 0:3] = nom["x"][0]
                    nominal[k, 3:6] = nom["y"][0]
                    nominal[k, 6], nominal[k, 7] = nom["x"][1], nom["y"][1]
                st = _policy_status(policy)
                if st is not None:
                    status[k] = st
            if progress is not None and k % tick == 0:
                progress(k / n)
            if k < n - 1:
                plant.advance()
        done = True
    except KeyboardInterrupt:
        reason = StopReason("interrupted", "interrupted: the hover set-point was sent", k * tau)
        done = True
    finally:
        if reason is not None or not done:  # a stop, or an error on the way out: hover first
            try:
                plant.hover()
            except Exception:  # the link may be gone: the autopilot's own failsafe takes over
                pass
        poses.extend(plant.poses())
    if progress is not None:
        progress(1.0)
    m = int(np.count_nonzero(~np.isnan(t_arr)))
    keep = slice(0, m)
    return FlightResult(t=t_arr[keep], log_time=log_t[keep], cmd=cmd[keep], hover=hov[keep], reference=refs[keep],
                        nominal=nominal[keep], status=status[keep], states=meas[keep], poses=poses, stop=reason,
                        refusals=refusals, tick_lateness=late[keep])


STATUS_TOPIC = "/tbmpc/status"


def flight_record(result: FlightResult, metadata: Mapping[str, str], control_yaw: float) -> tuple["FlightRecord", list["ExtraTopic"]]:
    """The flight as a :class:`tbmpc_cli.logs.record.FlightRecord` (poses, the body set-points as a
    Twist, the truth at each pose, ``/tbmpc/reference`` with frame_id ``control`` and
    ``/tbmpc/nominal``, docs/design.md §2) and the extra topic ``/tbmpc/status``
    (std_msgs/Float64MultiArray per controlled step: :data:`STATUS_COLUMNS` of axis x, then y)."""
    from tbmpc_cli.logs.record import FlightRecord, TimedArray
    from tbmpc_cli.logs.writer import ExtraTopic

    if not result.poses or not len(result.t):
        raise PlantError("the flight has no pose or no control step to log")
    ps = sorted(result.poses, key=lambda p: p.stamp)
    stamp = np.array([p.stamp for p in ps])
    log_time = np.maximum(np.array([p.log_time for p in ps]), stamp)
    pose = np.array([p.pose for p in ps])
    truth = np.array([p.truth for p in ps])
    twist = np.zeros((len(result.t), 6))
    twist[:, :2] = result.cmd
    z = float(np.median(pose[:, 2]))
    lt = result.log_time
    ref = np.column_stack([result.reference, np.full(len(lt), z)])
    rows = ~np.isnan(result.nominal[:, 0])
    record = FlightRecord(
        pose=TimedArray(stamp, log_time, pose),
        cmd=TimedArray(lt, lt, twist),
        truth=TimedArray(stamp, log_time, truth),
        reference=TimedArray(lt, lt, ref),
        nominal=TimedArray(lt[rows], lt[rows], result.nominal[rows]) if rows.any() else None,
        reference_frame="control",
        metadata={"control_yaw": repr(float(control_yaw)), **dict(metadata)},
    )
    srows = np.nonzero(~np.isnan(result.status[:, 0]))[0]
    status = ExtraTopic(STATUS_TOPIC, "std_msgs/msg/Float64MultiArray", lt[srows],
                        ({"layout": {"dim": [], "data_offset": 0}, "data": result.status[i].astype(np.float64)}
                         for i in srows))
    return record, [status]
