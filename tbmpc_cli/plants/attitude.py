"""Frames and attitudes shared by the plants: the control-frame state of a measured pose, the
attitude of a tilt set-point, ENU/FLU <-> NED/FRD, and the altitude loop by thrust.

Conventions (docs/design.md §3, ``tbmpc_cli.core.frames``): the world is z-up ENU with an FLU
body; the control frame is the world turned by the fixed control yaw ψ_c. A tilt set-point pair
(forward, left) at the yaw ψ is the attitude ``R = Rz(ψ) Ry(tilt_f) Rx(−tilt_l)`` (ZYX Euler: a
positive pitch tilts the thrust toward +x body, a positive roll toward −y body; the simulator's
``sim.mocap`` uses the same). PX4 and ArduPilot speak NED/FRD: ``p_ned = T p_enu`` and
``R_ned = T R_enu B`` with ``T = [[0, 1, 0], [1, 0, 0], [0, 0, −1]]`` and ``B = diag(1, −1, −1)``
(px4_ros_com's frame_transforms); both are symmetric and orthogonal, so the same formulas map back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.frames import control_tilts, world_to_control

T_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
B_FRD = np.diag([1.0, -1.0, -1.0])


def rot_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R_z(yaw) R_y(pitch) R_x(roll)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) of a rotation matrix (inverse of :func:`rot_zyx`)."""
    yaw = math.atan2(R[1, 0], R[0, 0])
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    return yaw, pitch, roll


def tilt_attitude(tilt_f: float, tilt_l: float, yaw: float) -> np.ndarray:
    """The ENU/FLU attitude of the body tilts (forward, left) [rad] at the yaw ψ (module docstring)."""
    return rot_zyx(yaw, tilt_f, -tilt_l)


def yaw_of(R: np.ndarray) -> float:
    """The heading ψ of an ENU/FLU attitude: the angle of the body x axis in the world plane."""
    return math.atan2(R[1, 0], R[0, 0])


def enu_ned(R: np.ndarray) -> np.ndarray:
    """ENU/FLU attitude -> NED/FRD (and back: the map is an involution)."""
    return T_NED @ R @ B_FRD


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_xyzw(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w) (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def control_state(p_world: np.ndarray, v_world: np.ndarray, R_world: np.ndarray, psi_c: float) -> dict[str, np.ndarray]:
    """The per-axis state X = [position, velocity, tilt] in the control frame of a world (ENU)
    position, velocity and attitude: p and v turned by −ψ_c, the thrust axis R e₃'s tilts in the
    control frame (:func:`tbmpc_cli.core.frames.control_tilts`)."""
    p = world_to_control(np.asarray(p_world, dtype=float).reshape(1, 3), psi_c)[0]
    v = world_to_control(np.asarray(v_world, dtype=float).reshape(1, 3), psi_c)[0]
    tx, ty = control_tilts(np.asarray(R_world, dtype=float)[None], psi_c)[0]
    return {"x": np.array([p[0], v[0], tx]), "y": np.array([p[1], v[1], ty])}


def control_attitude(tilt_x: float, tilt_y: float, yaw: float, psi_c: float) -> np.ndarray:
    """An ENU/FLU attitude at the yaw ψ whose thrust axis has the control-frame tilts (tilt_x,
    tilt_y) (the inverse of the tilts of :func:`control_state`): the thrust axis is
    ``Rz(ψ_c) normalise(tan tilt_x, tan tilt_y, 1)``; seen in the heading frame of ψ it is
    b_h = (cos φ sin θ, −sin φ, cos φ cos θ) of ``R = Rz(ψ) Ry(θ) Rx(φ)``."""
    b = np.array([math.tan(tilt_x), math.tan(tilt_y), 1.0])
    b /= np.linalg.norm(b)
    a = psi_c - yaw  # control frame -> heading frame of ψ
    bh = np.array([math.cos(a) * b[0] - math.sin(a) * b[1], math.sin(a) * b[0] + math.cos(a) * b[1], b[2]])
    pitch = math.atan2(bh[0], bh[2])
    roll = math.asin(max(-1.0, min(1.0, -bh[1])))
    return rot_zyx(yaw, pitch, roll)


@dataclass(frozen=True)
class AltitudeHold:
    """The altitude loop by thrust: a PD law on the height z (ENU, up) to a held ``z_ref``,
    ``a = g + kp (z_ref − z) − kd ż``, the collective thrust ``a / (R₃₃)`` (its vertical part is
    ``a``: tilting does not lose height), clipped to [a_min, a_max] m/s² of vertical
    acceleration. :meth:`normalised` maps it to PX4's and ArduPilot's thrust in [0, 1] through
    the hover thrust (thrust ∝ acceleration, ``hover_thrust`` at g)."""

    z_ref: float
    kp: float = 4.0
    kd: float = 3.0
    g: float = 9.81
    a_min: float = 2.0
    a_max: float = 20.0

    def acceleration(self, z: float, vz: float, r33: float) -> float:
        """Collective specific thrust [m/s²] along the body z axis."""
        a = self.g + self.kp * (self.z_ref - z) - self.kd * vz
        a = min(max(a, self.a_min), self.a_max)
        return a / max(r33, 0.5)

    def normalised(self, z: float, vz: float, r33: float, hover_thrust: float) -> float:
        """Thrust in [0, 1]: ``hover_thrust · a / g``."""
        return float(min(max(hover_thrust * self.acceleration(z, vz, r33) / self.g, 0.0), 1.0))
