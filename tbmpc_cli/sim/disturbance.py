"""Exogenous processes of a simulated flight, drawn in advance from the flight's random streams.

* Gusts: a clipped Ornstein–Uhlenbeck acceleration per axis,
  f_{n+1} = clip(ρ f_n + σ √(1 − ρ²) ξ_n, −f_max, f_max), ρ = e^{−Δt/T_g}, ξ_n ~ N(0, 1)
  (the exact discretisation of df = −f/T_g dt + σ √(2/T_g) dW, stationary std σ,
  clipped so that the disturbance is bounded).
* The command link (ground PC → WiFi → drone): command k, published at t_k,
  arrives after a transport delay d_k ~ U[d_lo, d_hi], rounded up to the next
  integration step. AR.Drone AT commands carry sequence numbers and the
  firmware ignores one older than the last it applied, so the command in force
  at step n is the newest k whose arrival step is ≤ n, held until a newer one
  arrives (the zero-order hold at the command rate).
"""

from __future__ import annotations

import math

import numpy as np


def gust_series(rng: np.random.Generator, n: int, dt: float, sigma: float, time_constant: float, bound: float) -> np.ndarray:
    """(n,) clipped OU acceleration samples at spacing dt, starting from the stationary law (clipped)."""
    out = np.empty(n)
    if n == 0:
        return out
    rho = math.exp(-dt / time_constant)
    gain = sigma * math.sqrt(1.0 - rho * rho)
    xi = rng.standard_normal(n)
    f = min(bound, max(-bound, sigma * xi[0]))
    out[0] = f
    for i in range(1, n):
        f = rho * f + gain * xi[i]
        f = bound if f > bound else (-bound if f < -bound else f)
        out[i] = f
    return out


def command_delays(rng: np.random.Generator, n_commands: int, delay: tuple[float, float]) -> np.ndarray:
    """(n_commands,) transport delays d_k ~ U[lo, hi] [s]."""
    lo, hi = delay
    return rng.uniform(lo, hi, n_commands)


def active_commands(publish_steps: np.ndarray, delays: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """(n_steps,) index of the command in force at each integration step (−1: none received yet).

    Command k arrives at step ⌈(publish_k·dt + d_k)/dt⌉ (the first step boundary at or after
    its arrival); the newest command received so far is in force (sequence-number rule).
    """
    arrival = publish_steps + np.ceil(delays / dt - 1e-9).astype(np.int64)
    best = np.full(n_steps, -1, dtype=np.int64)
    inside = arrival < n_steps
    # several commands arriving at the same step: the newest wins
    np.maximum.at(best, arrival[inside], np.nonzero(inside)[0])
    return np.maximum.accumulate(best)
