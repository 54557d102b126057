"""Truth dynamics of one horizontal axis of the AR.Drone 2.0, in the heading frame.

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
    """A_c (3×3), B_c (3×1) of the paper's (1) about hover (v = 0, φ = 0)."""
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
