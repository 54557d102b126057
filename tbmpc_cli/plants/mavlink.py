"""A PX4 or ArduPilot vehicle over MAVLink (pymavlink) as a plant: attitude set-points in
offboard (PX4) or guided (ArduPilot) mode.

In: ``LOCAL_POSITION_NED`` (#32: position and velocity, NED) with ``ATTITUDE`` (#30: roll, pitch,
yaw of the FRD body), or ``ODOMETRY`` (#331, local NED frame, quaternion w, x, y, z). A state is the
newest position and attitude; its time is the older of their ``time_boot_ms``. They are turned into
ENU/FLU (:mod:`tbmpc_cli.plants.attitude`) and into the control-frame state of docs/design.md §3.

Out: ``SET_ATTITUDE_TARGET`` (#82) every τ: the body tilt set-points (forward, left) times
``tilt_per_unit`` [rad per unit of U] at the yaw held since the start, as the NED→FRD quaternion
(w, x, y, z), body rates ignored (type_mask 7), and a normalised thrust in [0, 1] from the altitude
loop (:class:`~tbmpc_cli.plants.attitude.AltitudeHold`, the height held at the start, through the
configured hover thrust). ``HEARTBEAT`` (MAV_TYPE_ONBOARD_CONTROLLER) at ``heartbeat_rate`` (≥ 2 Hz)
from a thread of its own.

PX4's offboard rules: the vehicle accepts the switch to offboard only while set-points stream at
more than 2 Hz, and leaves offboard (to its failsafe) when they stop for about half a second. So
with ``offboard`` the bridge streams the hover set-point for ``prestream`` seconds first (from a
thread, also while it waits for the COMMAND_ACKs), then sends MAV_CMD_DO_SET_MODE (custom main
mode 6, OFFBOARD; ArduPilot: mode 4, GUIDED) and waits for the heartbeat to show the mode; the
start-up thread stops before control starts, so a controller that stalls stops the stream and PX4's
own failsafe takes over. Nothing arms or switches modes unless asked (``arm``, ``offboard``);
MAV_CMD_COMPONENT_ARM_DISARM and the mode switch must be ACCEPTED (else :class:`PlantError`).
In flight, a vehicle that leaves the mode it was put in ends control (:class:`PlantError`).

The state's age: the autopilot's clock is mapped onto the local one by the smallest
``receive time − time_boot`` seen (the offset of the fastest delivery), so the age of a state at
local time s is ``s − offset − time_boot``: it grows when the link stops (nothing arrives), lags
(old samples arrive late) or is garbled (no valid state arrives; corrupt packets are counted). A
latency that is constant from the first message is invisible to this (no time sync).

Clocks: ``lockstep`` (for a simulator that steps when it gets a set-point, e.g. the emulator of
:mod:`tbmpc_cli.plants.autopilot`): :meth:`advance` waits for the next state sample, so the loop runs
once per sample, as fast as the two sides can go; otherwise the loop runs every τ of the wall
clock on the newest state.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from tbmpc_cli.plants.attitude import AltitudeHold, control_state, enu_ned, matrix_xyzw, quat_xyzw, rot_zyx, \
    T_NED, tilt_attitude, yaw_of
from tbmpc_cli.plants.errors import PlantError
from tbmpc_cli.plants.loop import Observation, PoseSample

#: how long a stale state waits for the receiver to parse what is queued before it is told from a garbled link [s]
RECEIVER_GRACE = 0.05
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_ACTIVE = 4
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_RESULT_ACCEPTED = 0
PX4_MAIN_MODE_OFFBOARD = 6
ARDUPILOT_COPTER_GUIDED = 4
#: SET_ATTITUDE_TARGET type_mask: ignore the body roll, pitch and yaw rates (attitude and thrust used)
TYPE_MASK_ATTITUDE_THRUST = 1 | 2 | 4


@dataclass(frozen=True)
class MavlinkSettings:
    """How the bridge talks to the autopilot (module docstring)."""

    url: str  #: a pymavlink connection string, e.g. ``udpin:127.0.0.1:14550``
    tau: float  #: control period [s]
    control_yaw: float = 0.0  #: ψ_c [rad]
    tilt_per_unit: float = 1.0  #: tilt set-point per unit of U [rad]
    max_tilt: float = 0.6  #: the tilt set-points are clipped to this [rad]
    hover_thrust: float = 0.5  #: the normalised thrust that holds the vehicle at g
    max_age: float = 0.2  #: the loop's limit on the state's age [s] (also the lock-step wait)
    heartbeat_rate: float = 4.0  #: HEARTBEAT rate [Hz], at least 2
    prestream: float = 1.0  #: seconds of hover set-points before the mode switch
    connect_timeout: float = 5.0  #: wait for the autopilot's heartbeat and first state [s]
    ack_timeout: float = 3.0  #: wait for a COMMAND_ACK [s]
    lockstep: bool = False
    arm: bool = False
    offboard: bool = False
    altitude: Optional[float] = None  #: the height to hold [m, up]; None: the height at the start
    source_system: int = 255
    source_component: int = 191  #: MAV_COMP_ID_ONBOARD_COMPUTER (PX4 accepts offboard from any component)

    def check(self) -> None:
        for key, v, ok in (("tau", self.tau, self.tau > 0), ("tilt_per_unit", self.tilt_per_unit, self.tilt_per_unit > 0),
                           ("max_tilt", self.max_tilt, 0 < self.max_tilt < 1.2),
                           ("hover_thrust", self.hover_thrust, 0 < self.hover_thrust < 1),
                           ("max_age", self.max_age, self.max_age > 0),
                           ("heartbeat_rate", self.heartbeat_rate, self.heartbeat_rate >= 2.0),
                           ("prestream", self.prestream, self.prestream >= 0.5 or not self.offboard)):
            if not (math.isfinite(float(v)) and ok):
                raise PlantError(f"MAVLink setting '{key}' = {v!r} is out of range")


@dataclass
class _State:
    t_pos: float = float("nan")  # autopilot time of the position [s]
    t_att: float = float("nan")
    p_ned: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    v_ned: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    R_ned: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    received: float = float("nan")  # local time of the newer half


class MavlinkBridge:
    """The plant behind a MAVLink connection (module docstring)."""

    name = "mavlink"

    def __init__(self, s: MavlinkSettings, *, clock: Any = time.monotonic, wall: Any = time.time) -> None:
        s.check()
        from pymavlink import mavutil  # optional at import time of the package

        self.s = s
        self.tau = s.tau
        self.control_yaw = s.control_yaw
        self._clock, self._wall = clock, wall
        self._t0_local = clock()
        self.clock_offset = 0.0  # set when the first state arrives: the log time of flight time 0
        try:
            self.conn = mavutil.mavlink_connection(s.url, source_system=s.source_system,
                                                   source_component=s.source_component, robust_parsing=True)
        except Exception as err:  # pymavlink raises bare Exceptions, socket errors, serial errors
            raise PlantError(f"MAVLink connection '{s.url}': {err}") from err
        self._send_lock = threading.Lock()
        self._lock = threading.Condition()
        self._st = _State()
        self._offset = math.inf  # min(local receive − autopilot time)
        self._samples: deque[PoseSample] = deque()
        self._last_used = -math.inf  # autopilot time of the state the loop used last
        self.bad_packets = 0
        self.messages = 0
        self.target: tuple[int, int] = (1, 1)
        self.autopilot: Optional[int] = None
        self.mode: Optional[int] = None  # custom_mode of the last heartbeat
        self._wanted_mode: Optional[int] = None
        self._acks: dict[int, int] = {}
        self._t_boot0: Optional[float] = None
        self._yaw_hold = 0.0
        self._alt: Optional[AltitudeHold] = None
        self._setpoint = np.zeros(2)
        self._stop = threading.Event()
        self._streaming = threading.Event()
        self._tick_local = 0.0
        self._rx = threading.Thread(target=self._receive, name="mavlink-rx", daemon=True)
        self._hb = threading.Thread(target=self._heartbeat, name="mavlink-heartbeat", daemon=True)
        self._rx.start()
        self._hb.start()
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ start-up

    def _start(self) -> None:
        s = self.s
        deadline = self._clock() + s.connect_timeout
        with self._lock:
            while self.autopilot is None and self._clock() < deadline:
                self._lock.wait(0.05)
            if self.autopilot is None:
                raise PlantError(f"MAVLink '{s.url}': no autopilot heartbeat within {s.connect_timeout:g} s; check the "
                                 "address and that the autopilot streams to it")
            while not self._complete() and self._clock() < deadline:
                self._lock.wait(0.05)
            if not self._complete():
                raise PlantError(f"MAVLink '{s.url}': no LOCAL_POSITION_NED + ATTITUDE (or ODOMETRY) within "
                                 f"{s.connect_timeout:g} s; ask the autopilot to stream them (SET_MESSAGE_INTERVAL)")
            st = self._st
            R_enu = enu_ned(st.R_ned)
            if not (np.isfinite(R_enu).all() and np.isfinite(st.p_ned).all()):
                raise PlantError(f"MAVLink '{s.url}': the first state has a NaN; not starting")
            self._yaw_hold = yaw_of(R_enu)
            z0 = float(-st.p_ned[2])
            self._alt = AltitudeHold(z_ref=z0 if s.altitude is None else float(s.altitude))
            self._t_boot0 = min(st.t_pos, st.t_att)
            self.clock_offset = self._wall() - (self._clock() - (self._offset + self._t_boot0))
        if s.offboard or s.arm:
            self._streaming.set()
            streamer = threading.Thread(target=self._prestream, name="mavlink-prestream", daemon=True)
            streamer.start()
            try:
                time.sleep(s.prestream)
                if s.arm:
                    self._command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, "arm")
                if s.offboard:
                    mode = PX4_MAIN_MODE_OFFBOARD if self.autopilot == MAV_AUTOPILOT_PX4 else ARDUPILOT_COPTER_GUIDED
                    self._command(MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode), "mode switch")
                    want = (mode << 16) if self.autopilot == MAV_AUTOPILOT_PX4 else mode
                    end = self._clock() + s.ack_timeout
                    with self._lock:
                        while self._main_mode(self.mode) != self._main_mode(want) and self._clock() < end:
                            self._lock.wait(0.05)
                    if self._main_mode(self.mode) != self._main_mode(want):
                        raise PlantError(f"MAVLink '{s.url}': the autopilot acknowledged the mode switch but its "
                                         f"heartbeat still shows mode {self.mode}")
                    self._wanted_mode = want
            finally:
                self._streaming.clear()
                streamer.join(1.0)
        with self._lock:
            self._last_used = -math.inf
            self._samples.clear()  # stamped before the log clock was known
            self._bad_at_use = self.bad_packets
        self._tick_local = self._clock()

    def _main_mode(self, custom: Optional[int]) -> Optional[int]:
        if custom is None:
            return None
        return (custom >> 16) & 0xFF if self.autopilot == MAV_AUTOPILOT_PX4 else custom

    def _command(self, command: int, p1: float, p2: float, what: str) -> None:
        s = self.s
        with self._lock:
            self._acks.pop(command, None)
        with self._send_lock:
            self.conn.mav.command_long_send(self.target[0], self.target[1], command, 0, p1, p2, 0, 0, 0, 0, 0)
        end = self._clock() + s.ack_timeout
        with self._lock:
            while command not in self._acks and self._clock() < end:
                self._lock.wait(0.05)
            result = self._acks.get(command)
        if result is None:
            raise PlantError(f"MAVLink '{s.url}': no COMMAND_ACK for the {what} within {s.ack_timeout:g} s")
        if result != MAV_RESULT_ACCEPTED:
            raise PlantError(f"MAVLink '{s.url}': the autopilot refused the {what} (MAV_RESULT {result})")

    def _prestream(self) -> None:
        while self._streaming.is_set() and not self._stop.is_set():
            self.hover()
            time.sleep(self.tau)

    # ------------------------------------------------------------------ threads

    def _heartbeat(self) -> None:
        period = 1.0 / self.s.heartbeat_rate
        while not self._stop.is_set():
            try:
                with self._send_lock:
                    self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
            except OSError:
                pass  # no peer address yet (udpin) or the network is down: the state's age tells
            self._stop.wait(period)

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_msg()
            except Exception:  # a socket error or a parser bug on garbage: count it as a corrupt packet
                with self._lock:
                    self.bad_packets += 1
                m = None
            if m is None:
                try:
                    self.conn.select(0.01)
                except Exception:
                    time.sleep(0.01)
                continue
            self._handle(m)

    def _handle(self, m: Any) -> None:
        kind = m.get_type()
        now = self._clock()
        with self._lock:
            if kind == "BAD_DATA":
                self.bad_packets += 1
                return
            self.messages += 1
            if kind == "HEARTBEAT":
                if m.autopilot in (MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA) or (
                        m.autopilot != MAV_AUTOPILOT_INVALID and self.autopilot is None):
                    self.autopilot = int(m.autopilot)
                    self.target = (m.get_srcSystem(), m.get_srcComponent())
                    self.mode = int(m.custom_mode)
            elif kind == "COMMAND_ACK":
                self._acks[int(m.command)] = int(m.result)
            elif kind == "LOCAL_POSITION_NED":
                t = m.time_boot_ms / 1000.0
                self._st.t_pos = t
                self._st.p_ned = np.array([m.x, m.y, m.z], dtype=float)
                self._st.v_ned = np.array([m.vx, m.vy, m.vz], dtype=float)
                self._sample(t, now)
            elif kind == "ATTITUDE":
                t = m.time_boot_ms / 1000.0
                self._st.t_att = t
                self._st.R_ned = rot_zyx(float(m.yaw), float(m.pitch), float(m.roll))
                self._sample(t, now)
            elif kind == "ODOMETRY":
                t = m.time_usec / 1e6
                w, x, y, z = (float(v) for v in m.q)
                self._st.t_pos = self._st.t_att = t
                self._st.p_ned = np.array([m.x, m.y, m.z], dtype=float)
                R = matrix_xyzw(np.array([x, y, z, w])) if np.isfinite([w, x, y, z]).all() and (w or x or y or z) \
                    else np.full((3, 3), np.nan)
                self._st.R_ned = R
                # MAV_FRAME_BODY_FRD (12) velocities are in the body: turn them into the local frame
                v = np.array([m.vx, m.vy, m.vz], dtype=float)
                self._st.v_ned = R @ v if int(m.child_frame_id) == 12 else v
                self._sample(t, now)

    def _complete(self) -> bool:
        st = self._st
        return math.isfinite(st.t_pos) and math.isfinite(st.t_att) and abs(st.t_pos - st.t_att) < 0.5

    def _sample(self, t: float, now: float) -> None:
        """A new half of the state arrived at local time ``now``: the clock offset, and (once both
        halves carry the same time, or on ODOMETRY) a pose sample for the log."""
        self._offset = min(self._offset, now - t)
        st = self._st
        st.received = now
        if not (self._complete() and st.t_pos == st.t_att):
            self._lock.notify_all()
            return
        p = T_NED @ st.p_ned
        v = T_NED @ st.v_ned
        R = enu_ned(st.R_ned)
        X = control_state(p, v, R, self.control_yaw) if np.isfinite(R).all() else \
            {"x": np.full(3, np.nan), "y": np.full(3, np.nan)}
        q = quat_xyzw(R) if np.isfinite(R).all() else np.full(4, np.nan)
        stamp = self.clock_offset + (t - (self._t_boot0 or 0.0))
        log_time = self._wall()
        self._samples.append(PoseSample(stamp, max(log_time, stamp), np.r_[p, q], np.r_[X["x"], X["y"]], v))
        self._lock.notify_all()

    # ------------------------------------------------------------------ the plant

    def observe(self) -> Observation:
        """The newest state, its age (module docstring) and the flight time of its sample."""
        with self._lock:
            if self._wanted_mode is not None and self._main_mode(self.mode) != self._main_mode(self._wanted_mode):
                raise PlantError(f"the autopilot left the commanded mode (heartbeat mode {self.mode})")
            st = self._st
            t = min(st.t_pos, st.t_att)
            age = self._clock() - self._offset - t
            if age > self.s.max_age and self.bad_packets == getattr(self, "_bad_at_use", 0):
                # before telling a stale link from a garbled one, let the receiver parse what is queued
                # (on a loaded machine its thread may not have run since the last valid state)
                self._lock.wait(timeout=RECEIVER_GRACE)
                st = self._st
                t = min(st.t_pos, st.t_att)
                age = self._clock() - self._offset - t
            garbled = self.bad_packets - getattr(self, "_bad_at_use", 0)
            if age > self.s.max_age and garbled > 0:
                raise PlantError(f"the link is garbled: {garbled} corrupt packet(s) and no valid state for {age:.3f} s")
            if age <= self.s.max_age:
                self._bad_at_use = self.bad_packets
            p = T_NED @ st.p_ned
            v = T_NED @ st.v_ned
            R = enu_ned(st.R_ned)
            self._last_used = t
        with np.errstate(invalid="ignore"):
            X = control_state(p, v, R, self.control_yaw)
            yaw = yaw_of(R)
        self._z, self._vz, self._r33 = float(p[2]), float(v[2]), float(R[2, 2])
        return Observation(t=t - (self._t_boot0 or 0.0), states=X, yaw=yaw, age=max(0.0, age))

    def send(self, u_body: np.ndarray) -> None:
        """SET_ATTITUDE_TARGET of the body set-points (module docstring)."""
        G, lim = self.s.tilt_per_unit, self.s.max_tilt
        tf = min(max(G * float(u_body[0]), -lim), lim)
        tl = min(max(G * float(u_body[1]), -lim), lim)
        self._setpoint = np.array([tf, tl])
        R = enu_ned(tilt_attitude(tf, tl, self._yaw_hold))
        x, y, z, w = quat_xyzw(R)
        alt = self._alt
        z_now, vz, r33 = getattr(self, "_z", alt.z_ref if alt else 0.0), getattr(self, "_vz", 0.0), math.cos(tf) * math.cos(tl)
        thrust = alt.normalised(z_now, vz, r33, self.s.hover_thrust) if alt is not None and math.isfinite(z_now) \
            and math.isfinite(vz) else self.s.hover_thrust
        ms = int((self._clock() - self._t0_local) * 1000) & 0xFFFFFFFF
        with self._send_lock:
            self.conn.mav.set_attitude_target_send(ms, self.target[0], self.target[1], TYPE_MASK_ATTITUDE_THRUST,
                                                   [float(w), float(x), float(y), float(z)], 0.0, 0.0, 0.0, float(thrust))

    def hover(self) -> None:
        """The neutral set-point: level at the held yaw, the altitude loop's thrust."""
        self.send(np.zeros(2))

    def advance(self) -> None:
        """Lock-step: wait (at most ``max_age``) for a state newer than the one used; else sleep until
        the next τ of the wall clock."""
        if self.s.lockstep:
            end = self._clock() + self.s.max_age
            with self._lock:
                while self._clock() < end and not (min(self._st.t_pos, self._st.t_att) > self._last_used):
                    self._lock.wait(min(0.01, self.s.max_age))
            return
        self._tick_local += self.tau
        delay = self._tick_local - self._clock()
        if delay > 0:
            time.sleep(delay)
        else:
            self._tick_local = self._clock()  # late: do not try to catch up with a burst

    def poses(self) -> list[PoseSample]:
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
        return out

    def close(self) -> None:
        self._stop.set()
        self._streaming.clear()
        for th in (self._rx, self._hb):
            if th.is_alive() and th is not threading.current_thread():
                th.join(1.0)
        try:
            self.conn.close()
        except Exception:
            pass
