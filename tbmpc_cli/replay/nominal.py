"""The nominal trajectory X̄_k, Ū_k of a validation flight, on the dataset's τ grid.

Logged: ``/tbmpc/nominal`` (std_msgs/Float64MultiArray, data = X̄ of x (3),
X̄ of y (3), Ū of x, Ū of y — X̄_k before step k and the move Ū_k of that step)
is aligned to the grid by time.

Rebuilt: the nominal system (4) does not depend on measurements — X̄_{k+1} =
A X̄_k + B Ū_k with Ū_k the first move of QP (10) at X̄_k for the tracked
waypoint — so it is replayed exactly from ``/tbmpc/reference``
(geometry_msgs/PointStamped: per control-frame axis when ``frame_id`` is "control",
as tbmpc's flights log it; "heading" — an older log's per-axis waypoints of a
constant-yaw flight — is turned from the flight's heading ψ into the control frame
ψ_c by R₂(ψ − ψ_c); anything else is world coordinates, turned by Rz(−ψ_c)) with the
runtime itself (:class:`tbmpc_cli.controller.runtime.TubeMPC`), starting each control
phase (a run of steps after an auto-hover pause, where the runtime is reset) from
X̄_0 — the first logged nominal state of the phase when the log has one, else
the measured state there (the runtime's reset rule nominal := x0; then the
rebuilt X̄ differs from the flown one by the difference between the two
state estimates at the reset instant, which the report states).

Clocks (:func:`onto_grid_clock`): the grid runs on the clock of the states' topics
(e.g. PX4's µs since boot), the waypoints and the nominal states on theirs (header
stamps, or the log's receive time). The common clock is the log (receive) time: a
topic's times t map onto it by the median m of (log time − t) over its messages, and
the grid by the median m_g its ingest measured for the command topic (the clock the
grid's commands are held on; the controller publishes waypoint, nominal and command at
one instant), so a message time t lands on the grid's clock at t + m − m_g. A topic on
the grid's own time source is taken as it is (shifted only by the command topic's
``clock_offset``, which ingest added to the grid's times).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.core.frames import rotate_planar
from tbmpc_cli.replay.errors import ReplayError

NOMINAL_TOPIC = "/tbmpc/nominal"
REFERENCE_TOPIC = "/tbmpc/reference"
#: header.frame_id of a waypoint given per control-frame axis (what tbmpc's flights log)
CONTROL_FRAME = "control"
#: header.frame_id of an older log's per-axis waypoint, in the heading frame of a constant-yaw flight
HEADING_FRAME = "heading"
NOMINAL_LAYOUT = {"x": (slice(0, 3), 6), "y": (slice(3, 6), 7)}


def align(grid_t: np.ndarray, msg_t: np.ndarray, tau: float, what: str) -> np.ndarray:
    """Grid index of each message (time within τ/4 of a grid time), −1 where none is."""
    if len(grid_t) == 0:
        return np.full(len(msg_t), -1)
    j = np.clip(np.searchsorted(grid_t, msg_t), 1, len(grid_t) - 1) if len(grid_t) > 1 else np.zeros(len(msg_t), int)
    if len(grid_t) > 1:
        j = np.where(np.abs(grid_t[j - 1] - msg_t) <= np.abs(grid_t[j] - msg_t), j - 1, j)
    ok = np.abs(grid_t[j] - msg_t) <= tau / 4
    if np.any(np.diff(j[ok]) == 0):
        raise ReplayError(f"topic '{what}': two messages fall on one grid step (τ = {tau:g} s); is τ the controller's period?")
    return np.where(ok, j, -1)


def waypoints_in_control_frame(xy: np.ndarray, frame_ids: Sequence[str], yaw: float,
                               control_yaw: float) -> np.ndarray:
    """(n, 2) waypoints (x, y) of ``/tbmpc/reference`` in the control frame (module docstring): frame_id
    "control" as they are, "heading" turned by R₂(ψ − ψ_c) (ψ = ``yaw``, the flight's heading), any other
    frame_id world coordinates turned by Rz(−ψ_c)."""
    out = np.array(xy, dtype=float).reshape(-1, 2)
    ids = np.asarray(list(frame_ids), dtype=object)
    heading = ids == HEADING_FRAME
    world = (ids != CONTROL_FRAME) & ~heading
    out[heading] = rotate_planar(out[heading], yaw - control_yaw)
    out[world] = rotate_planar(out[world], -control_yaw)
    return out


def _log_time(source: str) -> bool:
    """True for a time source that is the log's receive time ("log", "log (… all zero)"; a ULog's one clock)."""
    return source == "log" or source.startswith("log ") or source == "ulog timestamp"


@dataclass(frozen=True)
class GridClock:
    """The clock of the dataset grid: the command topic's time source (ingest's ``clock`` entry of the
    dataset source), the ``clock_offset`` ingest added to it, and m_g = median(log time − time used)."""

    topic: str
    time_source: str
    clock_offset_s: float
    receive_minus_time_s: float
    start_ns: int
    end_ns: int

    @classmethod
    def from_source(cls, src: Mapping[str, Any], duration: float) -> "GridClock":
        """From one entry of a dataset's ``meta["sources"]`` (``duration``: the grid's last time, s). Without
        a ``clock`` entry the grid is taken to run on the log's receive time."""
        start = int(src["grid_start_ns"])
        clock = src.get("clock") if isinstance(src.get("clock"), Mapping) else {}
        cmd = clock.get("command") if isinstance(clock.get("command"), Mapping) else {}
        source = str(cmd.get("time_source", "log"))
        off = float(cmd.get("clock_offset_s") or 0.0)
        m = cmd.get("receive_minus_stamp_s")
        m_g = float(m) if isinstance(m, (int, float)) and not isinstance(m, bool) else -off
        return cls(str(cmd.get("topic", "")), source, off, m_g, start, start + int(round(duration * 1e9)))

    def log_range_s(self) -> tuple[float, float]:
        """The grid's span on the log (receive) clock, s."""
        return ((self.start_ns * 1e-9) + self.receive_minus_time_s, (self.end_ns * 1e-9) + self.receive_minus_time_s)

    def to_dict(self) -> dict[str, Any]:
        return {"topic": self.topic, "time_source": self.time_source, "clock_offset_s": self.clock_offset_s,
                "receive_minus_time_s": self.receive_minus_time_s,
                "range_s": [self.start_ns * 1e-9, self.end_ns * 1e-9]}


@dataclass(frozen=True)
class TopicClock:
    """How one topic's times were put on the grid's clock: its time source and range (own clock, s),
    m = median(log time − time used), the shift added (ns) and the rule that chose it."""

    topic: str
    time_source: str
    messages: int
    first_s: float
    last_s: float
    receive_minus_time_s: float
    shift_ns: int
    rule: str
    #: the first and last log (receive) time of its messages, s
    log_range_s: tuple[float, float] = (0.0, 0.0)
    on_grid: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"time_source": self.time_source, "messages": self.messages, "range_s": [self.first_s, self.last_s],
                "receive_minus_time_s": self.receive_minus_time_s, "shift_s": self.shift_ns * 1e-9,
                "rule": self.rule, "log_range_s": list(self.log_range_s), "on_grid": self.on_grid}

    def describe(self) -> str:
        return (f"'{self.topic}' ({self.messages} messages, {self.time_source} times "
                f"{self.first_s:.3f}..{self.last_s:.3f} s, received {self.log_range_s[0]:.3f}..{self.log_range_s[1]:.3f} s, "
                f"shifted {self.shift_ns * 1e-9:+.3f} s onto the grid's clock)")


def message_times(msgs: Sequence[Any], log_ns: np.ndarray, time_mode: str) -> tuple[np.ndarray, str]:
    """The time ingest would use for these messages (tbmpc_cli.logs.extract): the header stamps when
    ``time_mode`` is "header" and the messages have headers whose stamps are set, else the log time."""
    log_ns = np.asarray(log_ns, dtype=np.int64)
    if time_mode != "header" or not msgs or not all(hasattr(m, "header") for m in msgs):
        return log_ns.copy(), "log"
    st = np.array([(m.header.stamp.sec, m.header.stamp.nanosec) for m in msgs], dtype=np.int64).reshape(-1, 2)
    ns = st[:, 0] * 1_000_000_000 + st[:, 1]
    if np.all(ns == 0):
        return log_ns.copy(), "log (header stamps are all zero)"
    return ns, "header"


def onto_grid_clock(topic: str, t_ns: np.ndarray, log_ns: np.ndarray, source: str,
                    grid: GridClock) -> tuple[np.ndarray, TopicClock]:
    """``t_ns`` (the topic's times, on its ``source``) on the grid's clock (module docstring): unchanged but
    for the command topic's ``clock_offset`` when both share a time source, else t + m − m_g."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    m = float(np.median(np.asarray(log_ns, dtype=np.int64) - t_ns)) * 1e-9 if len(t_ns) else 0.0
    same = source == grid.time_source or (_log_time(source) and _log_time(grid.time_source))
    if same:
        shift = int(round(grid.clock_offset_s * 1e9))
        rule = f"same time source as the grid ({grid.time_source})"
    else:
        shift = int(round((m - grid.receive_minus_time_s) * 1e9))
        rule = (f"onto the log clock: median(log − {source}) = {m:+.6f} s; the grid's "
                f"median(log − {grid.time_source}) = {grid.receive_minus_time_s:+.6f} s")
    first, last = (float(t_ns.min()) * 1e-9, float(t_ns.max()) * 1e-9) if len(t_ns) else (0.0, 0.0)
    lg = np.asarray(log_ns, dtype=np.int64)
    log_range = (float(lg.min()) * 1e-9, float(lg.max()) * 1e-9) if len(lg) else (0.0, 0.0)
    return t_ns + shift, TopicClock(topic, source, len(t_ns), first, last, m, shift, rule, log_range)


@dataclass
class Nominal:
    Xbar: dict[str, np.ndarray]  # axis -> (K, 3)
    Ubar: dict[str, np.ndarray]  # axis -> (K,)
    reference: dict[str, np.ndarray]  # axis -> (K,), NaN where no reference
    controlled: np.ndarray  # (K,) bool
    source: str  # "logged" or "rebuilt"


def logged_nominal(K: int, idx: np.ndarray, data: np.ndarray, axes: tuple[str, ...]) -> tuple[dict, dict, np.ndarray]:
    """Place the ``/tbmpc/nominal`` rows on the grid (idx from :func:`align`)."""
    if data.ndim != 2 or data.shape[1] != 8:
        raise ReplayError(f"topic '{NOMINAL_TOPIC}': expected 8 numbers per message (X̄x, X̄y, Ūx, Ūy), got {data.shape[1:]}")
    ok = idx >= 0
    controlled = np.zeros(K, dtype=bool)
    controlled[idx[ok]] = True
    Xbar, Ubar = {}, {}
    for a in axes:
        xs, us = NOMINAL_LAYOUT[a]
        Xbar[a] = np.full((K, 3), np.nan)
        Ubar[a] = np.full(K, np.nan)
        Xbar[a][idx[ok]] = data[ok, xs]
        Ubar[a][idx[ok]] = data[ok, us]
    return Xbar, Ubar, controlled


def phase_starts(controlled: np.ndarray) -> np.ndarray:
    """First step of each run of controlled steps (the runtime is reset there)."""
    prev = np.r_[False, controlled[:-1]]
    return controlled & ~prev


def rebuild_nominal(
    art: TubeDesign, axis: str, reference: np.ndarray, controlled: np.ndarray, X0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Replay the nominal system (4) with the runtime: X̄_k, Ū_k on the controlled steps.

    ``X0`` (K, 3) holds X̄_0 at each phase start (other rows unused).
    """
    from tbmpc_cli.controller.runtime import TubeMPC

    ctl = TubeMPC(art.without_time_limit(), axis=axis)  # replayed time is not wall time
    n = len(controlled)
    Xbar, Ubar = np.full((n, 3), np.nan), np.full(n, np.nan)
    starts = phase_starts(controlled)
    for k in np.flatnonzero(controlled):
        r = float(reference[k])
        if not np.isfinite(r):
            raise ReplayError(f"topic '{REFERENCE_TOPIC}': no waypoint at grid step {k} of a controlled phase")
        try:
            if starts[k]:
                ctl.reset(X0[k], reference=r)
            elif abs(r - ctl.reference) > 1e-9:
                ctl.set_reference(r)
        except ValueError as err:
            raise ReplayError(f"topic '{REFERENCE_TOPIC}': the controller refuses waypoint {r:g} on axis {axis} "
                              f"at grid step {k} ({err}); was this flight flown with this controller?") from err
        Xbar[k] = ctl.nominal_state
        ctl.step(Xbar[k])  # the nominal system does not depend on the measurement
        Ubar[k] = ctl.nominal_input
    return Xbar, Ubar
