"""Synthetic flight records with known truth, for the log writer and ingest tests.

Not a simulator: a smooth analytic trajectory per heading axis (sums of sines), so the
true position, velocity and tilt are known exactly at any time. Poses at ~120 Hz with
stamp jitter and receive latency, commands at 20 Hz (log time only, on a 50 ms lattice),
truth at 200 Hz. The world pose is the heading-frame state rotated by ``yaw``; the
quaternion is ZYX (yaw, pitch = tilt_x, roll = -tilt_y), docs/design.md §5.
"""

from __future__ import annotations

import numpy as np

from tbmpc_cli.logs.record import FlightRecord, TimedArray

T0 = 1_700_000_000.0


def truth_at(t: np.ndarray) -> np.ndarray:
    """(n, 6) = [x, v_x, tilt_x, y, v_y, tilt_y] in the heading frame at times t (s from T0)."""
    out = np.empty((len(t), 6))
    for k, (a, w, ph) in enumerate([(0.6, 0.9, 0.3), (0.4, 1.3, 1.1)]):
        pos = a * np.sin(w * t + ph) + 0.1 * np.sin(2.7 * w * t)
        vel = a * w * np.cos(w * t + ph) + 0.27 * w * np.cos(2.7 * w * t)
        tilt = 0.08 * np.sin(1.7 * w * t + ph) + 0.02 * np.cos(3.1 * t)
        out[:, 3 * k : 3 * k + 3] = np.stack([pos, vel, tilt], axis=1)
    return out


def truth_in_control(yaw: float, psi_c: float = 0.0):
    """The truth of a flight flown at constant ``yaw`` in the control frame of yaw ``psi_c``
    (tbmpc_cli.core.frames): position and velocity turned by yaw − ψ_c, the tilts of the thrust
    axis of Rz(yaw) Ry(θ) Rx(−tilt_y) seen in that frame. Returns a function of t like :func:`truth_at`."""
    from tbmpc_cli.core.frames import control_tilts
    from tbmpc_cli.logs.states import quat_to_matrix

    def at(t: np.ndarray) -> np.ndarray:
        X = truth_at(t)
        d = yaw - psi_c
        c, s = np.cos(d), np.sin(d)
        out = np.empty_like(X)
        for j in (0, 1):  # position, velocity
            out[:, j], out[:, 3 + j] = c * X[:, j] - s * X[:, 3 + j], s * X[:, j] + c * X[:, 3 + j]
        tilt = control_tilts(quat_to_matrix(quat_zyx(np.full(len(t), yaw), X[:, 2], -X[:, 5])), psi_c)
        out[:, 2], out[:, 5] = tilt[:, 0], tilt[:, 1]
        return out

    return at


def quat_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(n, 4) quaternion x, y, z, w of Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    w = cy * cp * cr + sy * sp * sr
    x = cy * cp * sr - sy * sp * cr
    y = cy * sp * cr + sy * cp * sr
    z = sy * cp * cr - cy * sp * sr
    return np.stack([x, y, z, w], axis=1)


def synth_record(duration: float = 20.0, yaw: float = 0.0, seed: int = 0, noise: float = 0.0,
                 pose_rate: float = 120.0, cmd_rate: float = 20.0) -> FlightRecord:
    rng = np.random.default_rng(seed)
    n = int(duration * pose_rate)
    tp = np.arange(n) / pose_rate + rng.uniform(-2e-4, 2e-4, n) + 0.0123
    X = truth_at(tp)
    c, s = np.cos(yaw), np.sin(yaw)
    xw = c * X[:, 0] - s * X[:, 3]
    yw = s * X[:, 0] + c * X[:, 3]
    z = 1.0 + 0.01 * np.sin(tp)
    pos = np.stack([xw, yw, z], axis=1) + noise * rng.standard_normal((n, 3))
    q = quat_zyx(np.full(n, yaw), X[:, 2], -X[:, 5])
    pose = TimedArray(T0 + tp, T0 + tp + rng.uniform(1e-3, 4e-3, n), np.hstack([pos, q]))
    m = int(duration * cmd_rate)
    tc = np.arange(m) / cmd_rate
    cmd = np.zeros((m, 6))
    cmd[:, 0] = 0.5 * np.sin(0.7 * tc)
    cmd[:, 1] = 0.4 * np.cos(1.1 * tc)
    cmd[:, 3] = 0.01  # keeps the Twist non-zero: no auto-hover flags by accident
    cmd_t = TimedArray(T0 + tc, T0 + tc, cmd)
    tt = np.arange(int(duration * 200)) / 200.0
    truth = TimedArray(T0 + tt, T0 + tt, truth_at(tt))
    return FlightRecord(pose=pose, cmd=cmd_t, truth=truth, yaw=yaw, metadata={"source": "tests/logs_synth.py", "seed": str(seed)})
