"""Motion capture (OptiTrack via vrpn_client_ros) and the frame conventions of a pose.

Frames (REP-103, z up; tbmpc_cli.logs.record): the heading frame is the world
rotated by the yaw ψ, so world = R_z(ψ)·heading. The attitude is the
ZYX Euler sequence (yaw ψ, pitch θ, roll φ): q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ).
Positive pitch tilts the thrust toward +x (body), positive roll toward −y, so
the body tilts (forward, left) are θ and −φ (docs/design.md §5). A frame carries
the true world position, the logged height (the true one plus an EKF drift, where
configured), the true yaw ψ(t) and the body tilts plus the tilt bias (the attitude
the vehicle shows is the thrust direction tilted by the bias).

Frames are exposed at the mocap rate; each is dropped independently with
probability p_drop, and occlusion bursts of 2..n_burst frames start with
probability p_burst per frame. A kept frame carries Gaussian noise on the
position (σ_p per coordinate) and on roll, pitch and yaw (σ_a) and is logged
at its exposure stamp plus a latency ~ U[lat_lo, lat_hi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.config import SimulateConfig


def quat_from_euler_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(..., 4) quaternion (x, y, z, w) of R_z(yaw) R_y(pitch) R_x(roll)."""
    cy, sy = np.cos(np.multiply(yaw, 0.5)), np.sin(np.multiply(yaw, 0.5))
    cp, sp = np.cos(np.multiply(pitch, 0.5)), np.sin(np.multiply(pitch, 0.5))
    cr, sr = np.cos(np.multiply(roll, 0.5)), np.sin(np.multiply(roll, 0.5))
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return np.stack([x, y, z, w], axis=-1)


def euler_zyx_from_quat(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(yaw, pitch, roll) of a (..., 4) quaternion (x, y, z, w) (inverse of :func:`quat_from_euler_zyx`)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return yaw, pitch, roll


def heading_to_world(xh: np.ndarray, yh: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of heading-frame coordinates: world = R_z(ψ)·heading."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * xh - s * yh, s * xh + c * yh


def world_to_heading(xw: np.ndarray, yw: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading-frame (x_h, y_h) = R_z(−ψ)·world (tbmpc_cli.logs.record)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * xw + s * yw, -s * xw + c * yw


@dataclass(frozen=True)
class MocapSchedule:
    """Which frames are kept, their log latencies and noise, drawn in advance for n frames."""

    kept: np.ndarray  #: (n,) bool
    latency: np.ndarray  #: (n,) s
    position_noise: np.ndarray  #: (n, 3) m
    angle_noise: np.ndarray  #: (n, 3) rad: yaw, pitch, roll

    @classmethod
    def draw(cls, rng: np.random.Generator, n: int, sim: SimulateConfig) -> "MocapSchedule":
        kept = rng.random(n) >= sim.mocap_drop
        starts = np.nonzero(rng.random(n) < sim.mocap_burst)[0]
        lengths = rng.integers(2, sim.mocap_burst_frames + 1, size=len(starts))
        for s0, m in zip(starts, lengths):
            kept[s0 : s0 + m] = False
        kept[0] = True  # the stream starts with a frame (a log begins when the first pose is received)
        latency = rng.uniform(sim.mocap_latency[0], sim.mocap_latency[1], n)
        position_noise = rng.standard_normal((n, 3)) * sim.mocap_noise
        angle_noise = rng.standard_normal((n, 3)) * sim.mocap_angle_noise
        return cls(kept=kept, latency=latency, position_noise=position_noise, angle_noise=angle_noise)

    def measure(self, j: int, xw: float, yw: float, z: float, tilt_f: float, tilt_l: float, yaw: float) -> np.ndarray:
        """(7,) noisy pose of frame j: world position (xw, yw, z) and the quaternion of yaw ψ,
        pitch ``tilt_f`` and roll ``−tilt_l`` (body tilts forward, left)."""
        pn, an = self.position_noise[j], self.angle_noise[j]
        q = quat_from_euler_zyx(yaw + an[0], tilt_f + an[1], -tilt_l + an[2])
        return np.array([xw + pn[0], yw + pn[1], z + pn[2], q[0], q[1], q[2], q[3]])
