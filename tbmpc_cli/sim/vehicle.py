"""Truth dynamics of the AR.Drone 2.0's horizontal motion: per heading axis, and in the world frame.

The paper's continuous model (1) (x, v, φ with φ̇ = −C(φ − φ^r), m v̇ = Fφ + f)
made physical. Per axis, with the tilt φ signed so that φ > 0 accelerates
along +axis (x: pitch, y: −roll)::

    φ̇ = sat_ω(−C (φ − φ_r))                     first-order attitude loop, rate-limited at ω_max
    v̇ = g tan φ − d₁ v − d₂ v|v| + f_gust        thrust tilt at constant altitude, linear + quadratic drag
    ẋ = v

The tilt reference is φ_r = G · clip(U, −1, 1) (the firmware reads U as a
fraction of ``euler_angle_max`` = G and clamps it); an all-zero Twist engages
the firmware's auto-hover, which brakes on its own optical-flow velocity:
φ_r = clip(−k_h v, −G, G). The step integrator is classical fourth-order
Runge–Kutta with φ_r's mode, U and f_gust held over the step (they change only
at integration-step boundaries in :mod:`tbmpc_cli.sim.flight`).

**The world frame** (:func:`world_rk4_step`, what a flight integrates). The vehicle yaws with a
prescribed ψ(t); its body tilts φ = (φ_f, φ_l) (pitch forward, roll left: the per-axis tilts of
the heading frame of ψ(t)) follow the body set-points U = (U_f, U_l) by the loop above, per body
axis; the horizontal acceleration is the world-frame rotation by ψ of the per-axis thrust and
drag, with the drag on the body velocity v_b = R₂(−ψ) v (rotor drag acts along the body axes)::

    φ̇_i = sat_ω(−C (φ_i + b_i − r_i)),   r_i = φ_r(U_i, v_b,i)  (or ṙ_i = (φ_r − r_i)/T_l with a lag)
    v̇ = R₂(ψ) (g tan φ − d₁ v_b − d₂ v_b|v_b|) + f_gust + f_wind,   ṗ = v

b is a tilt bias (the attitude the loop holds and the log shows is φ + b: an IMU misalignment),
T_l an optional first-order lag of the set-point (``attitude_lag``: the loop then responds in
second order, like PX4's attitude-over-rate loops). At a constant ψ, with b = 0 and no lag,
each heading axis R₂(−ψ)·(p, v) obeys exactly the per-axis model above with the gust R₂(−ψ) f
(and at ψ = 0 the arithmetic is the per-axis one, operation for operation). ψ changes within a
step: RK4's stages use ψ at t, t + Δt/2 and t + Δt.

The linearisation about hover (tan φ ≈ φ, the quadratic drag vanishes at
v = 0) is the paper's (1): A_c = [[0, 1, 0], [0, −d₁, g], [0, 0, −C]],
B_c = [0, 0, C·G]ᵀ; :func:`discretize` gives its zero-order-hold
discretisation (A, B of (2)), optionally with an input delay (Åström &
Wittenmark, *Computer-Controlled Systems*, 3rd ed., §2.3: a delay
d = lτ + d′ splits each hold interval into two and adds l + 1 past inputs to
the state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from tbmpc_cli.core.config import SimulateConfig


@dataclass(frozen=True)
class AxisParams:
    """Physical parameters of one axis (see :class:`tbmpc_cli.core.config.SimulateConfig`)."""

    C: float  #: attitude-loop bandwidth [1/s]
    G: float  #: tilt per unit U, euler_angle_max [rad]
    omega_max: float  #: tilt-rate limit [rad/s]
    g: float  #: gravity [m/s²]
    d1: float  #: linear drag [1/s]
    d2: float  #: quadratic drag [1/m]
    k_h: float  #: auto-hover braking gain [rad per m/s]
    lag: float = 0.0  #: T_l: first-order lag of the tilt set-point [s] (0: none)

    @classmethod
    def from_config(cls, sim: SimulateConfig) -> "AxisParams":
        return cls(
            C=sim.tilt_bandwidth,
            G=sim.euler_angle_max,
            omega_max=sim.tilt_rate_max,
            g=sim.gravity,
            d1=sim.drag_linear,
            d2=sim.drag_quadratic,
            k_h=sim.hover_gain,
            lag=sim.attitude_lag,
        )


def tilt_reference(p: AxisParams, u: float, hover: bool, v: float) -> float:
    """φ_r: G·clip(U, −1, 1), or the auto-hover braking law clip(−k_h v, ±G)."""
    if hover:
        return max(-p.G, min(p.G, -p.k_h * v))
    return p.G * max(-1.0, min(1.0, u))


def derivative(p: AxisParams, v: float, phi: float, u: float, hover: bool, f: float) -> tuple[float, float, float]:
    """(ẋ, v̇, φ̇) of the truth model at velocity v and tilt φ (the position does not enter)."""
    rate = -p.C * (phi - tilt_reference(p, u, hover, v))
    rate = max(-p.omega_max, min(p.omega_max, rate))
    acc = p.g * math.tan(phi) - p.d1 * v - p.d2 * v * abs(v) + f
    return v, acc, rate


def rk4_step(
    p: AxisParams, x: float, v: float, phi: float, u: float, hover: bool, f: float, dt: float
) -> tuple[float, float, float]:
    """One classical RK4 step of length dt with U, the hover mode and f_gust held."""
    k1 = derivative(p, v, phi, u, hover, f)
    h = 0.5 * dt
    k2 = derivative(p, v + h * k1[1], phi + h * k1[2], u, hover, f)
    k3 = derivative(p, v + h * k2[1], phi + h * k2[2], u, hover, f)
    k4 = derivative(p, v + dt * k3[1], phi + dt * k3[2], u, hover, f)
    s = dt / 6.0
    return (
        x + s * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        v + s * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
        phi + s * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
    )


#: the state of :func:`world_rk4_step`: world x, y, v_x, v_y, body tilts φ_f, φ_l, lagged set-points r_f, r_l
WorldState = tuple[float, float, float, float, float, float, float, float]


def world_derivative(
    p: AxisParams, bf: float, bl: float, c: float, s: float, st: WorldState, uf: float, ul: float, hover: bool,
    fx: float, fy: float,
) -> WorldState:
    """Time derivative of the world-frame state ``st`` at cos ψ = c, sin ψ = s (module docstring)."""
    _, _, vx, vy, tf, tl, rf, rl = st
    vf = c * vx + s * vy
    vl = c * vy - s * vx
    if p.lag > 0:
        drf = (tilt_reference(p, uf, hover, vf) - rf) / p.lag
        drl = (tilt_reference(p, ul, hover, vl) - rl) / p.lag
        ref_f, ref_l = rf, rl
    else:
        drf = drl = 0.0
        ref_f, ref_l = tilt_reference(p, uf, hover, vf), tilt_reference(p, ul, hover, vl)
    wf = -p.C * ((tf + bf) - ref_f)
    wf = max(-p.omega_max, min(p.omega_max, wf))
    wl = -p.C * ((tl + bl) - ref_l)
    wl = max(-p.omega_max, min(p.omega_max, wl))
    af = p.g * math.tan(tf) - p.d1 * vf - p.d2 * vf * abs(vf)
    al = p.g * math.tan(tl) - p.d1 * vl - p.d2 * vl * abs(vl)
    return vx, vy, c * af - s * al + fx, s * af + c * al + fy, wf, wl, drf, drl


def world_rk4_step(
    p: AxisParams, bias: tuple[float, float], cs: tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
    st: WorldState, uf: float, ul: float, hover: bool, fx: float, fy: float, dt: float,
) -> WorldState:
    """One classical RK4 step of the world-frame model; ``cs`` = (cos ψ, sin ψ) at t, t + Δt/2, t + Δt,
    U, the hover mode and the disturbance (fx, fy) held."""
    bf, bl = bias
    (c0, s0), (ch, sh), (c1, s1) = cs
    h = 0.5 * dt
    k1 = world_derivative(p, bf, bl, c0, s0, st, uf, ul, hover, fx, fy)
    k2 = world_derivative(p, bf, bl, ch, sh, tuple(a + h * b for a, b in zip(st, k1)), uf, ul, hover, fx, fy)  # type: ignore[arg-type]
    k3 = world_derivative(p, bf, bl, ch, sh, tuple(a + h * b for a, b in zip(st, k2)), uf, ul, hover, fx, fy)  # type: ignore[arg-type]
    k4 = world_derivative(p, bf, bl, c1, s1, tuple(a + dt * b for a, b in zip(st, k3)), uf, ul, hover, fx, fy)  # type: ignore[arg-type]
    w = dt / 6.0
    return tuple(a + w * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(st, k1, k2, k3, k4))  # type: ignore[return-value]


def steady_tilt(p: AxisParams, u: float) -> float:
    """Steady-state tilt for a constant U (no hover): G·clip(U, −1, 1)."""
    return tilt_reference(p, u, False, 0.0)


def terminal_velocity(p: AxisParams, phi: float, f: float = 0.0) -> float:
    """The speed at which drag balances thrust: g tan φ + f = d₁ v + d₂ v|v| (closed form)."""
    a = p.g * math.tan(phi) + f
    s = 1.0 if a >= 0 else -1.0
    a = abs(a)
    if p.d2 == 0:
        return s * a / p.d1
    return s * (-p.d1 + math.sqrt(p.d1 * p.d1 + 4 * p.d2 * a)) / (2 * p.d2)


def continuous_linearization(p: AxisParams) -> tuple[np.ndarray, np.ndarray]:
    """A_c (3×3), B_c (3×1) of the paper's (1) about hover (v = 0, φ = 0); with a set-point lag
    T_l > 0 the lagged set-point r is a fourth state (ṙ = (G U − r)/T_l, φ̇ = −C (φ − r))."""
    if p.lag > 0:
        Ac = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, -p.d1, p.g, 0.0], [0.0, 0.0, -p.C, p.C], [0.0, 0.0, 0.0, -1.0 / p.lag]])
        return Ac, np.array([[0.0], [0.0], [0.0], [p.G / p.lag]])
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -p.d1, p.g], [0.0, 0.0, -p.C]])
    Bc = np.array([[0.0], [0.0], [p.C * p.G]])
    return Ac, Bc


def _hold(Ac: np.ndarray, Bc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A h}, ∫₀ʰ e^{A s} ds B) from one matrix exponential of [[A, B], [0, 0]]·h."""
    n, m = Bc.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = Ac
    M[:n, n:] = Bc
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


def discretize(Ac: np.ndarray, Bc: np.ndarray, tau: float, delay: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation at period τ with an input delay (Åström & Wittenmark §2.3).

    Without delay: A = e^{A_c τ}, B = ∫₀^τ e^{A_c s} ds B_c (the (A, B) of the paper's (2)).
    With delay d = lτ + d′ (0 ≤ d′ < τ) the state is augmented with the past inputs
    z_k = [X_k, U_{k−1}, …, U_{k−l−1}] and
    X_{k+1} = Φ X_k + Γ₀ U_{k−l} + Γ₁ U_{k−l−1},  Γ₀ = ∫₀^{τ−d′} e^{A_c s} ds B_c,
    Γ₁ = e^{A_c(τ−d′)} ∫₀^{d′} e^{A_c s} ds B_c. Returns the augmented (A, B).
    """
    if delay < 0:
        raise ValueError("the delay must be >= 0")
    Phi, Gam = _hold(Ac, Bc, tau)
    n = Ac.shape[0]
    if delay == 0:
        return Phi, Gam
    lag = int(math.floor(delay / tau + 1e-12))
    frac = delay - lag * tau
    E0, Gam0 = _hold(Ac, Bc, tau - frac)
    _, Gpart = _hold(Ac, Bc, frac)
    Gam1 = E0 @ Gpart
    q = lag + 1  # past inputs u_{k-1} .. u_{k-l-1}
    A = np.zeros((n + q, n + q))
    B = np.zeros((n + q, 1))
    A[:n, :n] = Phi
    # U_{k-l}: the current input when l = 0, else the past input u_{k-l} at slot l-1
    if lag == 0:
        B[:n] += Gam0
    else:
        A[:n, n + lag - 1 : n + lag] += Gam0
    A[:n, n + lag : n + lag + 1] += Gam1
    # shift register: new u_{k-1} := u_k, u_{k-j-1} := u_{k-j}
    B[n, 0] = 1.0
    for j in range(1, q):
        A[n + j, n + j - 1] = 1.0
    return A, B


def closed_loop(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> np.ndarray:
    """A + B K̃ with K acting on the first three (physical) states of a possibly augmented model."""
    Kt = np.zeros((1, A.shape[0]))
    Kt[0, :3] = np.asarray(K, dtype=float).reshape(-1)[:3]
    return A + B @ Kt
