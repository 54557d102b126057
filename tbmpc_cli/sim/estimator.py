"""The ground station's causal state estimate X_meas from the motion capture, in the control frame.

At a control instant t the estimator uses only frames already received
(log time ≤ t). Position and velocity per control axis come from the
least-squares line p(s) = a + b (s − t) through the frames whose stamps lie in
(t − window, t] (at least the last three received, so an occlusion burst
widens the window instead of failing): a is the position extrapolated to t
(compensating the mocap latency), b the velocity. The slope of an n-point fit
at spacing h has noise σ_p √(12 / (n (n² − 1))) / h: for the defaults
(σ_p = 0.1 mm, 12 frames at 120 Hz) about 1 mm/s, at a lag of about half the
window. The world position is turned into the control frame of the fixed control
yaw ψ_c (``p_c = Rz(−ψ_c) p``); the tilt is the newest frame's thrust axis seen in the
control frame (:func:`tbmpc_cli.core.frames.control_tilts`). The yaw ψ̂ (what the
ground station turns its control-frame inputs into body set-points with) is the same line
fit of the frames' unwrapped ZYX yaw, extrapolated to t.
"""

from __future__ import annotations

import math

import numpy as np

from tbmpc_cli.core.frames import control_tilts
from tbmpc_cli.logs.states import quat_to_matrix
from tbmpc_cli.sim.mocap import euler_zyx_from_quat

MIN_FRAMES = 3


class MocapEstimator:
    """Causal line-fit estimator of (position, velocity, tilt) per control axis and of the yaw."""

    def __init__(self, control_yaw: float, window: float) -> None:
        self._psi_c = float(control_yaw)
        self._c, self._s = math.cos(control_yaw), math.sin(control_yaw)
        self._window = window
        self._stamp: list[float] = []
        self._log: list[float] = []
        self._pos: list[tuple[float, float, float]] = []  # control-frame x, y and the unwrapped yaw
        self._quat: list[np.ndarray] = []
        #: the yaw ψ̂ at the time of the last :meth:`estimate` [rad]
        self.yaw = 0.0

    def add(self, stamp: float, log_time: float, pose: np.ndarray) -> None:
        """Queue a frame (pose (7,): world position, quaternion x, y, z, w) that is received at log_time."""
        xw, yw = float(pose[0]), float(pose[1])
        yaw = float(euler_zyx_from_quat(pose[3:7])[0])
        if self._pos:  # unwrap against the previous frame
            prev = self._pos[-1][2]
            yaw += 2 * math.pi * round((prev - yaw) / (2 * math.pi))
        self._stamp.append(stamp)
        self._log.append(log_time)
        self._pos.append((self._c * xw + self._s * yw, -self._s * xw + self._c * yw, yaw))
        self._quat.append(np.asarray(pose[3:7], dtype=float))

    def estimate(self, t: float) -> dict[str, np.ndarray]:
        """X_meas at time t: {"x": [p, v, tilt], "y": [...]} in the control frame (and :attr:`yaw`);
        raises ValueError before any frame is received."""
        last = len(self._log) - 1
        while last >= 0 and self._log[last] > t:
            last -= 1
        if last < 0:
            raise ValueError("no mocap frame received yet")
        first = last
        while first > 0 and (self._stamp[first - 1] > t - self._window or last - first + 1 < MIN_FRAMES):
            first -= 1
        s = np.asarray(self._stamp[first : last + 1]) - t
        p = np.asarray(self._pos[first : last + 1])
        if len(s) == 1:
            a, b = p[0], np.zeros(3)
        else:
            sm = s.mean()
            ds = s - sm
            b = ds @ (p - p.mean(axis=0)) / (ds @ ds)
            a = p.mean(axis=0) - b * sm
        tx, ty = control_tilts(quat_to_matrix(self._quat[last][None, :]), self._psi_c)[0]
        self.yaw = float(a[2])
        # frames older than the window will never be used again
        drop = max(0, first - 1)
        if drop > 256:
            del self._stamp[:drop], self._log[:drop], self._pos[:drop], self._quat[:drop]
        return {"x": np.array([a[0], b[0], tx]), "y": np.array([a[1], b[1], ty])}
