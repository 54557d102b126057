"""An autopilot emulator on MAVLink in front of the built-in simulator: the other end of
:class:`tbmpc_cli.plants.mavlink.MavlinkBridge` for flights and tests without hardware.

It speaks as PX4 does: ``HEARTBEAT`` at 1 Hz (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, its custom mode:
POSCTL, or OFFBOARD once switched; the armed flag), ``LOCAL_POSITION_NED`` and ``ATTITUDE`` at
``state_rate`` (one sample time on both), ``COMMAND_ACK`` to MAV_CMD_COMPONENT_ARM_DISARM and
MAV_CMD_DO_SET_MODE, and PX4's offboard rules: the switch is refused (MAV_RESULT_TEMPORARILY_REJECTED)
unless attitude set-points came at more than 2 Hz over the last second, and the vehicle leaves
offboard (back to POSCTL, where it brakes: the all-zero set-point) when they stop for ``loss_time``
(0.5 s). The vehicle is a :class:`tbmpc_cli.plants.sim.SimPlant` (its attitude loop lagged by
``simulate.attitude_lag`` when set); its state is what the simulator's ground-station estimator
measures (the role of PX4's EKF), sent in NED/FRD; a SET_ATTITUDE_TARGET's quaternion is read
back as the body tilts of its ZYX Euler angles in ENU/FLU, divided by ``tilt_per_unit`` (a tilt
below 1e-6 rad is zero: the level set-point is the simulator's hover).

Clocks. ``lockstep``: the emulator sends the state of step k, waits for one set-point, applies it
and integrates τ; nothing depends on the wall clock, so a flight over a perfect link is the direct
flight of the same SimPlant (up to MAVLink's float32 fields). Otherwise it runs in real time: the
simulator is integrated to the wall clock every 1/``state_rate`` s, each set-point applied when it
arrives.

Faults for the bridge's safety tests (flight times, s): ``silent_at`` (nothing is sent any more),
``lag_at`` with ``lag`` (the state messages are sent ``lag`` seconds late), ``garbage_at`` (random
bytes instead of messages), ``nan_at`` (a NaN position), ``jump_at`` (the position jumps by
``jump`` m along x).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from tbmpc_cli.core.frames import control_to_world
from tbmpc_cli.plants.attitude import T_NED, control_attitude, enu_ned, euler_zyx, matrix_xyzw
from tbmpc_cli.plants.sim import SimPlant

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_UNSUPPORTED = 0, 1, 3


@dataclass
class Faults:
    """Link faults injected from a flight time on (module docstring); None: never."""

    silent_at: Optional[float] = None
    lag_at: Optional[float] = None
    lag: float = 0.5
    garbage_at: Optional[float] = None
    nan_at: Optional[float] = None
    jump_at: Optional[float] = None
    jump: float = 10.0


class SimAutopilot:
    """The emulator (module docstring) on ``url`` (e.g. ``udpout:127.0.0.1:14550``), in a thread."""

    def __init__(self, plant: SimPlant, url: str, *, tilt_per_unit: float = 1.0, altitude: float = 1.0,
                 state_rate: Optional[float] = None, lockstep: bool = False, faults: Optional[Faults] = None,
                 loss_time: float = 0.5, seed: int = 0) -> None:
        from pymavlink import mavutil

        self.plant = plant
        self.G = tilt_per_unit
        self.altitude = altitude
        self.rate = state_rate or 1.0 / plant.tau
        self.lockstep = lockstep
        self.faults = faults or Faults()
        self.loss_time = loss_time
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=1)
        self.mode = PX4_POSCTL
        self.armed = False
        self.setpoints: deque[float] = deque(maxlen=200)  # wall times of the set-points received
        self.received: list[tuple[float, np.ndarray, float]] = []  # (flight time, tilts, thrust)
        self.heartbeats: list[float] = []  # wall times of the bridge's heartbeats
        self.mode_changes: list[tuple[float, int, int]] = []  # (wall time, mode, set-points received by then)
        self._rng = np.random.default_rng(seed)
        self._stop = threading.Event()
        self._new = threading.Event()
        self._lagged: deque[tuple[float, list[Any]]] = deque()
        self._last_hb = -math.inf
        self._latest: Optional[np.ndarray] = None
        self._lock = threading.Lock()
        self._t_boot = 10.0  # the autopilot booted 10 s before the flight
        self.thread = threading.Thread(target=self._run, name="sim-autopilot", daemon=True)
        self.error: Optional[BaseException] = None
        #: time.monotonic() when the first fault took effect (None: no fault yet)
        self.fault_time: Optional[float] = None

    def start(self) -> "SimAutopilot":
        self.thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(5.0)
        self.conn.close()

    # ------------------------------------------------------------------ messages

    def _heartbeat(self, now: float) -> None:
        if now - self._last_hb >= 1.0:
            base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            self.conn.mav.heartbeat_send(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, base, self.mode, 4)
            self._last_hb = now

    def _state_messages(self) -> list[Any]:
        p = self.plant
        obs = p.observe()
        t = obs.t
        X = obs.states
        pw = control_to_world(np.array([[X["x"][0], X["y"][0], self.altitude], [X["x"][1], X["y"][1], 0.0]]),
                              p.control_yaw)
        f = self.faults
        if f.jump_at is not None and t >= f.jump_at:
            pw[0, 0] += f.jump
            self._fault()
        if f.nan_at is not None and t >= f.nan_at:
            pw[0, 0] = float("nan")
            self._fault()
        R = enu_ned(control_attitude(X["x"][2], X["y"][2], obs.yaw, p.control_yaw))
        yaw, pitch, roll = euler_zyx(R)
        pn, vn = T_NED @ pw[0], T_NED @ pw[1]
        ms = int(round((self._t_boot + t) * 1000))
        mav = self.conn.mav
        return [mav.local_position_ned_encode(ms, *pn.tolist(), *vn.tolist()),
                mav.attitude_encode(ms, roll, pitch, yaw, 0.0, 0.0, 0.0)]

    def _fault(self) -> None:
        if self.fault_time is None:
            self.fault_time = time.monotonic()

    def _emit(self, msgs: list[Any], t: float, now: float) -> None:
        f = self.faults
        if f.silent_at is not None and t >= f.silent_at:
            self._fault()
            return
        if f.garbage_at is not None and t >= f.garbage_at:
            self._fault()
            self.conn.write(bytes(self._rng.integers(0, 256, 64, dtype=np.uint8)))
            return
        if f.lag_at is not None and t >= f.lag_at:
            self._fault()
            self._lagged.append((now + f.lag, msgs))
            while self._lagged and self._lagged[0][0] <= now:
                for m in self._lagged.popleft()[1]:
                    self.conn.mav.send(m)
            return
        for m in msgs:
            self.conn.mav.send(m)

    def _handle(self, m: Any, now: float) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            self.heartbeats.append(now)
        elif kind == "SET_ATTITUDE_TARGET":
            R = enu_ned(matrix_xyzw(np.array([m.q[1], m.q[2], m.q[3], m.q[0]])))
            _, pitch, roll = euler_zyx(R)
            tilts = np.array([pitch, -roll])
            tilts[np.abs(tilts) < 1e-6] = 0.0
            with self._lock:
                self._latest = tilts / self.G
                self.setpoints.append(now)
                self.received.append((self.plant.t, tilts, float(m.thrust)))
            self._new.set()
        elif kind == "COMMAND_LONG":
            result = MAV_RESULT_UNSUPPORTED
            if m.command == 400:
                self.armed, result = bool(m.param1 >= 0.5), MAV_RESULT_ACCEPTED
            elif m.command == 176:
                recent = [s for s in self.setpoints if now - s <= 1.0]
                if int(m.param2) == 6 and len(recent) > 2:
                    self.mode, result = PX4_OFFBOARD, MAV_RESULT_ACCEPTED
                    self.mode_changes.append((now, self.mode, len(self.received)))
                else:
                    result = MAV_RESULT_TEMPORARILY_REJECTED
            self.conn.mav.command_ack_send(int(m.command), result)
            self._last_hb = -math.inf  # the new mode at once in a heartbeat

    def _drain(self, now: float) -> None:
        while True:
            m = self.conn.recv_msg()
            if m is None:
                return
            self._handle(m, now)

    # ------------------------------------------------------------------ the loops

    def _run(self) -> None:
        try:
            (self._run_lockstep if self.lockstep else self._run_realtime)()
        except BaseException as err:  # the test reads it
            self.error = err

    def _apply(self) -> None:
        with self._lock:
            u = self._latest
            self._latest = None
        if u is not None:
            self.plant.send(u)

    def _run_lockstep(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            self._heartbeat(now)
            msgs = self._state_messages()
            t = self.plant.t
            self._new.clear()
            self._emit(msgs, t, now)
            got = False
            resend = time.monotonic() + 0.1
            while not self._stop.is_set():
                self._drain(time.monotonic())
                if self._new.is_set():
                    got = True
                    break
                if time.monotonic() > resend:  # the bridge may not be listening yet
                    self._heartbeat(time.monotonic())
                    self._emit(msgs, t, time.monotonic())
                    resend = time.monotonic() + 0.1
                self.conn.select(0.002)
            if got:
                self._apply()
                try:
                    self.plant.advance()
                except Exception:
                    return  # the end of the simulated flight

    def _run_realtime(self) -> None:
        period = 1.0 / self.rate
        start = time.monotonic()
        k = 0
        while not self._stop.is_set():
            now = time.monotonic()
            self._drain(now)
            self._heartbeat(now)
            if self.mode == PX4_OFFBOARD and self.setpoints and now - self.setpoints[-1] > self.loss_time:
                self.mode = PX4_POSCTL  # offboard lost: PX4's failsafe (here: the hover)
                self.plant.hover()
                self._last_hb = -math.inf
            self._apply()
            self._emit(self._state_messages(), self.plant.t, now)
            k += 1
            target = start + k * period
            while True:  # integrate to the wall clock, applying set-points as they come
                lag = target - time.monotonic()
                if lag <= 0:
                    break
                self.conn.select(min(lag, 0.005))
                self._drain(time.monotonic())
                self._apply()
            try:
                self.plant.advance(period)
            except Exception:
                return
