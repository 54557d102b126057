"""States per axis from the pose: frames, tilt from the quaternion, smoothed position and velocity.

Frames (:mod:`tbmpc_cli.logs.record`). Mocap coordinates ``p_raw``
map to the z-up world by ``p = M p_raw`` with ``M = diag(signs) · Π(up_axis)``,
``Π`` the cyclic permutation that brings the up axis to z (up z: identity,
up y: (x, y, z) <- (z, x, y), up x: (x, y, z) <- (y, z, x)); attitudes map by
``R = M R_raw Mᵀ`` (a proper rotation even when ``M`` reflects). PX4's NED world
with an FRD body (``log.frame: ned``) maps by ``p = N p_ned`` and ``R = N R_ned F``
with ``N`` swapping x and y and negating z (north, east, down -> east, north, up)
and ``F = diag(1, −1, −1)`` (forward, right, down -> forward, left, up); the yaw
becomes ψ = π/2 − ψ_ned, pitch and roll keep their magnitude with the FLU signs
(an FRD nose-up pitch is a negative FLU pitch; a right-down roll is a positive roll
in both).

Heading: every grid sample has its own heading ψ_k, the ZYX yaw of the attitude
smoothed by a local quadratic fit (below) of half-width ``log.heading_smoothing``
over the unwrapped yaw of the attitude samples; the same fit gives the yaw rate.
States of sample k are in the heading frame of ψ_k: ``p_h = Rz(−ψ_k) p``,
``v_h = Rz(−ψ_k) v``. Tilt: the ZYX pitch θ and roll φ of ``Rz(−ψ_k) R`` (the
bottom row of R, so independent of ψ_k); per axis ``tilt_x = θ``, ``tilt_y = −φ``,
so a positive tilt accelerates along the positive heading axis (body z =
(sin θ cos φ, −sin φ, cos θ cos φ)). Commands (attitude set-points) are body
referenced, i.e. in each sample's heading frame already.

Velocity (and the smoothed position): local quadratic least squares — the
Savitzky–Golay filter (Savitzky & Golay 1964) generalised to irregular sample
times. At each grid time t the mocap samples with |s − t| ≤ h are fitted with
``c0 + c1 (s − t) + c2 (s − t)²``; position = c0, velocity = c1. The window is
centred, so there is no lag, and it is exact for quadratic motion. For dense
uniform samples the velocity estimate's gain at frequency f is
``G(x) = 3 (sin x − x cos x) / x³``, x = 2π f h (the slope of a least-squares
line over a symmetric window); G = 1/√2 at x ≈ 1.8, i.e. a −3 dB bandwidth of
``1.8 / (2π h)`` ≈ 4.8 Hz for the default h = 60 ms, and G(2π·1 Hz·h) = 0.986.
With mocap noise σ and n samples in the window the velocity noise is
≈ σ √(3/n) / h (≈ 4 mm/s for σ = 0.5 mm, 120 Hz, h = 60 ms).
"""

from __future__ import annotations

import numpy as np

from tbmpc_cli.core.config import LogConfig

_PERM = {"z": (0, 1, 2), "y": (2, 0, 1), "x": (1, 2, 0)}
#: grid samples per block of the heading fit
_CHUNK = 2048


def frame_matrix(up_axis: str, signs: tuple[float, float, float]) -> np.ndarray:
    """M with ``p_world = M p_raw`` (see the module docstring)."""
    M = np.zeros((3, 3))
    for row, col in enumerate(_PERM[up_axis]):
        M[row, col] = signs[row]
    return M


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions x, y, z, w (normalised here) -> (n, 3, 3) rotation matrices."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


#: PX4 NED (north, east, down) -> ENU (east, north, up); a proper rotation
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: body FRD (forward, right, down) -> FLU (forward, left, up)
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


def world_attitude(q_raw: np.ndarray, M: np.ndarray, body: np.ndarray | None = None) -> np.ndarray:
    """(n, 3, 3) attitudes in the z-up world: ``M R_raw B`` with ``B = Mᵀ`` (mocap: the body axes are
    the mocap's) or ``B = F`` (NED/FRD, see the module docstring)."""
    return M @ quat_to_matrix(q_raw) @ (M.T if body is None else body)


def log_frame(lc: LogConfig) -> tuple[np.ndarray, np.ndarray]:
    """(M, B) of a ``log`` config section: positions in the z-up world are ``M p_raw`` and attitudes
    ``M R_raw B`` (:func:`world_attitude`): NED/FRD logs, a mocap with another up axis or signs
    (``log.pose``), or the identity."""
    if lc.frame == "ned":
        return NED_TO_ENU.copy(), FRD_TO_FLU.copy()
    if lc.pose is not None:
        M = frame_matrix(lc.pose.up_axis, lc.pose.signs)
        return M, M.T.copy()
    return np.eye(3), np.eye(3)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions w, x, y, z (PX4, ULog) -> x, y, z, w (ROS, used here)."""
    return np.column_stack([q[:, 1], q[:, 2], q[:, 3], q[:, 0]])


def sample_heading(t_att: np.ndarray, yaw: np.ndarray, tg: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(ψ_k, ψ̇_k) at the grid times ``tg`` from the yaw of the attitude samples at ``t_att``: the local
    quadratic fit of half-width ``h`` over the unwrapped yaw (linear interpolation where the window
    holds fewer than 3 samples); ψ_k wrapped to (−π, π]."""
    yu = np.unwrap(yaw)
    psi, dpsi, used = np.empty(len(tg)), np.empty(len(tg)), np.empty(len(tg), dtype=np.int64)
    for a in range(0, len(tg), _CHUNK):  # the window holds ~2 h × rate samples: bound the (m, width, 3) arrays
        val, rate, n = local_quadratic(t_att, yu[:, None], tg[a:a + _CHUNK], h)
        psi[a:a + _CHUNK], dpsi[a:a + _CHUNK], used[a:a + _CHUNK] = val[:, 0], rate[:, 0], n
    thin = used < 3
    if thin.any():
        psi[thin] = np.interp(tg[thin], t_att, yu)
        j = np.clip(np.searchsorted(t_att, tg[thin], side="right") - 1, 0, len(t_att) - 2)
        dpsi[thin] = (yu[j + 1] - yu[j]) / np.maximum(t_att[j + 1] - t_att[j], 1e-9)
    return np.angle(np.exp(1j * psi)), dpsi


def rotate_to_heading(v: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(n, 3) world vectors in the heading frame of each sample: ``Rz(−ψ_k) v_k``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])


def yaw_of(R: np.ndarray) -> np.ndarray:
    """ZYX yaw ψ of (n, 3, 3) rotations."""
    return np.arctan2(R[:, 1, 0], R[:, 0, 0])


def circular_mean(angles: np.ndarray) -> tuple[float, float]:
    """(mean, circular standard deviation sqrt(−2 ln R̄)) of angles in radians."""
    c, s = float(np.mean(np.cos(angles))), float(np.mean(np.sin(angles)))
    r = min(max(np.hypot(c, s), 1e-300), 1.0)
    return float(np.arctan2(s, c)), float(np.sqrt(-2.0 * np.log(r)))


def rot_z(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def heading_tilts(R_world: np.ndarray, psi: float = 0.0) -> np.ndarray:
    """(n, 2) = [tilt_x, tilt_y] = [θ, −φ], the ZYX pitch and roll of ``Rz(−ψ) R`` (the same for every ψ)."""
    Rh = rot_z(-psi) @ R_world
    pitch = np.arcsin(np.clip(-Rh[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(Rh[:, 2, 1], Rh[:, 2, 2])
    return np.stack([pitch, -roll], axis=1)


def nlerp(q: np.ndarray, t_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Quaternions (n, 4) at times ``t_src`` interpolated at ``t`` by normalised linear
    interpolation between the bracketing samples (the shorter arc: q and −q are aligned).
    For the small rotations between 120 Hz mocap frames it equals slerp to O(Δθ³)."""
    q = q.copy()
    flip = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.cumprod(np.where(flip, -1.0, 1.0))
    q[1:] *= sign[:, None]
    j = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, len(t_src) - 2)
    span = t_src[j + 1] - t_src[j]
    a = np.clip((t - t_src[j]) / np.where(span > 0, span, 1.0), 0.0, 1.0)[:, None]
    out = (1 - a) * q[j] + a * q[j + 1]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def local_quadratic(t_src: np.ndarray, y: np.ndarray, t: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local quadratic fit (see the module docstring) of ``y`` (n, k) at ``t`` with half-width ``h``.

    Returns (value (m, k), derivative (m, k), samples used (m,)). Rows with fewer
    than three samples fall back towards a line or a constant (a tiny ridge on c1, c2);
    the caller flags them.
    """
    lo = np.searchsorted(t_src, t - h, side="left")
    hi = np.searchsorted(t_src, t + h, side="right")
    count = hi - lo
    width = int(count.max()) if len(count) else 0
    m, k = len(t), y.shape[1]
    if width == 0:
        return np.full((m, k), np.nan), np.full((m, k), np.nan), count
    idx = lo[:, None] + np.arange(width)[None, :]
    inside = idx < hi[:, None]
    idx = np.minimum(idx, len(t_src) - 1)
    u = np.where(inside, (t_src[idx] - t[:, None]) / h, 0.0)  # normalised offsets in [−1, 1]
    wgt = inside.astype(float)
    basis = np.stack([wgt, wgt * u, wgt * u * u], axis=2)  # (m, width, 3), zero outside the window
    A = np.einsum("mwi,mwj->mij", basis, basis) + np.diag([0.0, 1e-9, 1e-9])
    Y = np.where(inside[:, :, None], y[idx], 0.0)  # (m, width, k)
    b = np.einsum("mwi,mwk->mik", basis, Y)
    ok = count > 0
    coef = np.full((m, 3, k), np.nan)
    coef[ok] = np.linalg.solve(A[ok], b[ok])
    return coef[:, 0, :], coef[:, 1, :] / h, count
