"""The ground station's causal state estimate X_meas from the motion capture.

At a control instant t the estimator uses only frames already received
(log time ≤ t). Position and velocity per heading axis come from the
least-squares line p(s) = a + b (s − t) through the frames whose stamps lie in
(t − window, t] (at least the last three received, so an occlusion burst
widens the window instead of failing): a is the position extrapolated to t
(compensating the mocap latency), b the velocity. The slope of an n-point fit
at spacing h has noise σ_p √(12 / (n (n² − 1))) / h: for the defaults
(σ_p = 0.1 mm, 12 frames at 120 Hz) about 1 mm/s, at a lag of about half the
window. The tilt is the newest frame's ZYX pitch (x) and minus roll (y). The
world position is rotated into the heading frame with the known constant yaw.
"""

from __future__ import annotations

import math

import numpy as np

from tbmpc_cli.sim.mocap import euler_zyx_from_quat

MIN_FRAMES = 3


class MocapEstimator:
    """Causal line-fit estimator of (position, velocity, tilt) per heading axis."""

    def __init__(self, yaw: float, window: float) -> None:
        self._c, self._s = math.cos(yaw), math.sin(yaw)
        self._window = window
        self._stamp: list[float] = []
        self._log: list[float] = []
        self._pos: list[tuple[float, float]] = []
        self._tilt: list[tuple[float, float]] = []

    def add(self, stamp: float, log_time: float, pose: np.ndarray) -> None:
        """Queue a frame (pose (7,): world position, quaternion x, y, z, w) that is received at log_time."""
        xw, yw = float(pose[0]), float(pose[1])
        _, pitch, roll = euler_zyx_from_quat(pose[3:7])
        self._stamp.append(stamp)
        self._log.append(log_time)
        self._pos.append((self._c * xw + self._s * yw, -self._s * xw + self._c * yw))
        self._tilt.append((float(pitch), -float(roll)))

    def estimate(self, t: float) -> dict[str, np.ndarray]:
        """X_meas at time t: {"x": [p, v, tilt], "y": [...]}; raises ValueError before any frame is received."""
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
            a, b = p[0], np.zeros(2)
        else:
            sm = s.mean()
            ds = s - sm
            b = ds @ (p - p.mean(axis=0)) / (ds @ ds)
            a = p.mean(axis=0) - b * sm
        tx, ty = self._tilt[last]
        # frames older than the window will never be used again
        drop = max(0, first - 1)
        if drop > 256:
            del self._stamp[:drop], self._log[:drop], self._pos[:drop], self._tilt[:drop]
        return {"x": np.array([a[0], b[0], tx]), "y": np.array([a[1], b[1], ty])}
