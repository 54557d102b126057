"""The control frame: one fixed horizontal frame for the states, the inputs and the waypoints.

A vehicle that yaws turns its body (heading) frame under it. Were each sample's state
expressed in its own heading frame, a one-step pair (X_k, X_{k+1}) would mix two frames
and its position would "jump" by about |p| ψ̇ τ. Every state, input and waypoint of tbmpc
is therefore expressed in one frame that does not turn with the vehicle: the z-up world
turned by a fixed **control yaw** ψ_c (world axes: ψ_c = 0; docs/design.md §3):

* position and velocity: ``p_c = Rz(−ψ_c) p``, ``v_c = Rz(−ψ_c) v``;
* tilt: the thrust axis ``b = R e₃`` (the body z axis in the world) seen in the control
  frame, ``b_c = Rz(−ψ_c) b``; per axis ``tilt_x = atan2(b_c,x, b_c,z)``,
  ``tilt_y = atan2(b_c,y, b_c,z)``, so a positive tilt accelerates along the positive
  control axis, whatever the heading (at ψ = ψ_c, ``tilt_x`` is the ZYX pitch θ and
  ``tilt_y`` = −φ to second order in the tilt);
* inputs: a command is a pair of body set-points ``u_h = (u_fwd, u_left)`` (pitch forward,
  roll left, in the heading frame of the current yaw ψ); in the control frame it is
  ``u_c = R₂(ψ − ψ_c) u_h`` (:func:`to_control`), and the controller's ``u_c`` is sent to
  the vehicle as ``u_h = R₂(ψ_c − ψ) u_c`` (:func:`to_body`), with R₂ the planar rotation.

For small tilts the tilt dynamics are isotropic (pitch and roll loops alike), so the
rotated tilt and input obey the same per-axis model in every frame; what the rotation
leaves is second order (the frame of a tilt turns by ψ̇τ within a step: |φ| ψ̇ τ).
"""

from __future__ import annotations

import numpy as np


def rot2(angle: np.ndarray | float) -> np.ndarray:
    """(…, 2, 2) planar rotation matrices R₂(angle)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rotate_planar(v: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """(n, k≥2) vectors with their first two components turned by ``angle`` (scalar or (n,)):
    ``[c x − s y, s x + c y, …]``."""
    v = np.asarray(v, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = v.copy()
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def world_to_control(v: np.ndarray, psi_c: float) -> np.ndarray:
    """(n, 3) world vectors (positions, velocities) in the control frame: ``Rz(−ψ_c) v``."""
    return rotate_planar(v, -psi_c)


def control_to_world(v: np.ndarray, psi_c: float) -> np.ndarray:
    """Inverse of :func:`world_to_control`: ``Rz(ψ_c) v``."""
    return rotate_planar(v, psi_c)


def control_tilts(R_world: np.ndarray, psi_c: float) -> np.ndarray:
    """(n, 2) = [tilt_x, tilt_y] of (n, 3, 3) attitudes in the control frame (module docstring)."""
    b = world_to_control(R_world[:, :, 2], psi_c)  # the body z axis R e₃ of each attitude
    return np.stack([np.arctan2(b[:, 0], b[:, 2]), np.arctan2(b[:, 1], b[:, 2])], axis=1)


def to_control(u_body: np.ndarray, psi: np.ndarray | float, psi_c: float) -> np.ndarray:
    """(n, 2) body set-points (forward, left) at yaw ψ -> the control frame: ``R₂(ψ − ψ_c) u_h``."""
    return rotate_planar(u_body, np.asarray(psi, dtype=float) - psi_c)


def to_body(u_control: np.ndarray, psi: np.ndarray | float, psi_c: float) -> np.ndarray:
    """(n, 2) (or (2,)) control-frame inputs -> the body set-points (forward, left) at yaw ψ:
    ``R₂(ψ_c − ψ) u_c`` (what a vehicle is sent; the inverse of :func:`to_control`)."""
    return rotate_planar(u_control, psi_c - np.asarray(psi, dtype=float))
