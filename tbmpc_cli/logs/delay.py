"""Input delay: commands on the grid with a delay d, and the estimate of d from the tilt row.

A command sent at time s acts from s + d (``log.command.delay``; the AR.Drone's WiFi
link, a flight controller's queue). On the grid, U_k must stand for the input acting
over the step [t_k, t_k + τ):

* d = 0: the zero-order hold at t_k, the last command with time ≤ t_k (:func:`hold`);
* d > 0: the time average over [t_k, t_k + τ) of the held command stream shifted by d,
  the exact integral of the piecewise-constant input (:func:`step_average`). Where one
  command covers the whole step it is that command exactly. A delay that is not a
  multiple of τ then mixes the two commands acting within the step by the fraction of
  the step each acts, which is what a first-order attitude loop integrates (its kernel
  e^{−C(τ−s)} is flat to C τ / 2 ≈ 5 % over a step for C = 2 /s, τ = 50 ms).

Estimate (an option of ``tbmpc ingest``, :func:`estimate`): for each candidate d in
:data:`DELAY_RANGE` (every :data:`DELAY_STEP`), the tilt row of every axis,
``tilt_{k+1} = a tilt_k + b U_k(d) + c``, is fitted by least squares on the usable pairs
(valid, same segment, commands known at t_k − d); the estimate minimises the pooled
residual RMS, refined by the vertex of the parabola through the best candidate and its
two neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tbmpc_cli.logs.timebase import HOLD_TOLERANCE, hold_index

#: candidate delays of the estimate (s) and their spacing
DELAY_RANGE = (0.0, 0.3)
DELAY_STEP = 0.005


def hold(t_cmd: np.ndarray, values: np.ndarray, tg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(U (m, k), index of the held command (m,)): zero-order hold at the grid times."""
    j = hold_index(t_cmd, tg)
    return values[np.maximum(j, 0)], j


def step_average(t_cmd: np.ndarray, values: np.ndarray, tg: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(U (m, k), index of the command held at t_k (m,)): the mean over [t_k, t_k + τ) of the held
    commands (``t_cmd`` already shifted by the delay); before the first command the first one is
    extended (the caller flags those samples)."""
    j0 = hold_index(t_cmd, tg)
    j1 = np.searchsorted(t_cmd, tg + tau - HOLD_TOLERANCE, side="right") - 1  # the command held just before t_k + τ
    U = values[np.maximum(j0, 0)].astype(float).copy()
    mixed = np.flatnonzero(j1 > j0)
    if len(mixed):
        seg = np.diff(t_cmd)
        cum = np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(values[:-1] * seg[:, None], axis=0)])

        def integral(s: np.ndarray) -> np.ndarray:
            i = np.clip(np.searchsorted(t_cmd, s, side="right") - 1, 0, len(t_cmd) - 1)
            return cum[i] + values[i] * (s - t_cmd[i])[:, None]

        a, b = tg[mixed], tg[mixed] + tau
        U[mixed] = (integral(b) - integral(a)) / tau
    return U, j0


def commands_at(t_cmd: np.ndarray, values: np.ndarray, tg: np.ndarray, tau: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
    """U on the grid for the command stream at (unshifted) times ``t_cmd`` with ``delay`` (module docstring)."""
    if delay == 0.0:
        return hold(t_cmd, values, tg)
    return step_average(t_cmd + delay, values, tg, tau)


@dataclass
class TiltRows:
    """What one log contributes to the estimate: grid times, tilt per axis (m, n_axes), usable pairs (m−1,),
    and the command stream (unshifted times, values (n, n_axes))."""

    tg: np.ndarray
    tilt: np.ndarray
    pair: np.ndarray
    t_cmd: np.ndarray
    cmd: np.ndarray


def _ssr(rows: list[TiltRows], d: float, tau: float) -> tuple[float, int]:
    total, count = 0.0, 0
    for r in rows:
        U, _ = step_average(r.t_cmd + d, r.cmd, r.tg, tau)
        known = r.tg[:-1] >= r.t_cmd[0] + d
        m = r.pair & known
        if m.sum() < 10:
            continue
        for a in range(r.tilt.shape[1]):
            y = r.tilt[1:, a][m]
            A = np.column_stack([r.tilt[:-1, a][m], U[:-1, a][m], np.ones(int(m.sum()))])
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            total += float(np.sum((y - A @ coef) ** 2))
            count += len(y)
    return total, count


def estimate(rows: list[TiltRows], tau: float, configured: float) -> dict:
    """The best-fit delay (module docstring) with the residual RMS curve; ``None`` delay when no log
    has 10 usable pairs at every candidate."""
    lo, hi = DELAY_RANGE
    cand = np.round(np.arange(lo, hi + DELAY_STEP / 2, DELAY_STEP), 9)
    fits = [_ssr(rows, float(d), tau) for d in cand]
    counts = {c for _, c in fits}
    out: dict = {"method": "least squares of the tilt row tilt[k+1] = a tilt[k] + b U[k](d) + c per axis, pooled "
                           "residual RMS minimised over the candidate delays, parabolic vertex refinement",
                 "range_s": [lo, hi], "step_s": DELAY_STEP, "configured_s": configured}
    if 0 in counts or not fits:
        out.update({"delay_s": None, "note": "fewer than 10 usable pairs with known commands"})
        return out
    n = min(counts)  # the pairs usable at the largest delay; compare RMS, each over its own pairs
    rms = np.array([np.sqrt(s / c) for s, c in fits])
    i = int(np.argmin(rms))
    best = float(cand[i])
    if 0 < i < len(cand) - 1:
        y0, y1, y2 = rms[i - 1], rms[i], rms[i + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            best = float(cand[i] + 0.5 * DELAY_STEP * (y0 - y2) / den)
    at_best = _ssr(rows, best, tau)
    at_conf = _ssr(rows, configured, tau)
    out.update({"delay_s": round(best, 4), "rms_at_estimate": float(np.sqrt(at_best[0] / at_best[1])),
                "rms_at_configured": float(np.sqrt(at_conf[0] / at_conf[1])) if at_conf[1] else None,
                "rms_at_zero": float(rms[0]), "pairs": int(n),
                "curve": [[float(d), float(r)] for d, r in zip(cand, rms)]})
    return out
