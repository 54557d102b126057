"""Flags: mocap glitches and frozen poses (per raw sample), and the sign check per axis.

Raw pose samples marked bad are removed before smoothing; grid samples within the
smoothing half-width h of a bad sample inherit its flag. Flags are bits
of the dataset's ``flags`` array and are excluded from ``valid``:
"""

from __future__ import annotations

import numpy as np

AUTO_HOVER, MOCAP_GLITCH, MOCAP_FROZEN, NEAR_GAP, SPARSE_POSE = 1, 2, 4, 8, 16
FLAG_NAMES = {AUTO_HOVER: "auto_hover", MOCAP_GLITCH: "mocap_glitch", MOCAP_FROZEN: "mocap_frozen",
              NEAR_GAP: "near_gap", SPARSE_POSE: "sparse_pose"}


def glitches(t: np.ndarray, p: np.ndarray, max_speed: float, gap: float) -> np.ndarray:
    """(n,) bool: sample j is a glitch when reaching it from the last good sample needs a speed
    above ``max_speed`` (a spike and every sample until the track returns); after ``gap``
    seconds without a good sample the next sample is accepted as a new anchor."""
    n = len(t)
    bad = np.zeros(n, dtype=bool)
    if n < 2:
        return bad
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(np.diff(t), 1e-9)
    if not np.any(speed > max_speed):
        return bad
    tl, pl = t.tolist(), p.tolist()
    ref = 0
    for j in range(1, n):
        dt = tl[j] - tl[ref]
        dx = ((pl[j][0] - pl[ref][0]) ** 2 + (pl[j][1] - pl[ref][1]) ** 2 + (pl[j][2] - pl[ref][2]) ** 2) ** 0.5
        if dx > max_speed * max(dt, 1e-9) and dt <= gap:
            bad[j] = True
        else:
            ref = j
    return bad


def frozen(values: np.ndarray, min_run: int) -> np.ndarray:
    """(n,) bool: repeats of the previous pose (all 7 numbers equal) in runs of ≥ ``min_run``
    identical samples; the first sample of a run is a real measurement and stays good."""
    n = len(values)
    same = np.zeros(n, dtype=bool)
    if n > 1:
        same[1:] = np.all(values[1:] == values[:-1], axis=1)
    out = np.zeros(n, dtype=bool)
    j = 0
    while j < n:
        if same[j]:
            k = j
            while k < n and same[k]:
                k += 1
            if k - j + 1 >= min_run:
                out[j:k] = True
            j = k
        else:
            j += 1
    return out


def near_bad(t_raw: np.ndarray, bad: np.ndarray, t: np.ndarray, h: float) -> np.ndarray:
    """(m,) bool: a bad raw sample lies within ``h`` of grid time t (it would have been in the
    smoothing window; a run of bad samples covers every grid time between its ends)."""
    bt = t_raw[bad]
    if len(bt) == 0:
        return np.zeros(len(t), dtype=bool)
    j = np.searchsorted(bt, t)
    before = np.abs(t - bt[np.clip(j - 1, 0, len(bt) - 1)])
    after = np.abs(bt[np.clip(j, 0, len(bt) - 1)] - t)
    return np.minimum(before, after) <= h


def sign_check(X: np.ndarray, U: np.ndarray, pair: np.ndarray) -> dict:
    """Input -> tilt and tilt -> acceleration per axis from one-step pairs (DESIGN.md §5).

    Least squares on the usable pairs: Δtilt_k ≈ c0 + c1 tilt_k + c2 U_k (c2 > 0 expected: a
    positive input tilts positively) and Δv_k ≈ d0 + d1 v_k + d2 tilt_k (d2 > 0: a positive tilt
    accelerates positively). Also the plain correlations. ``ok`` is False when a sign is wrong.
    """
    m = int(pair.sum())
    if m < 10:
        return {"pairs": m, "ok": None, "note": "fewer than 10 usable pairs"}
    x0, x1, u = X[:-1][pair], X[1:][pair], U[:-1][pair]
    dtilt, dv = x1[:, 2] - x0[:, 2], x1[:, 1] - x0[:, 1]
    c = np.linalg.lstsq(np.column_stack([np.ones(m), x0[:, 2], u]), dtilt, rcond=None)[0]
    d = np.linalg.lstsq(np.column_stack([np.ones(m), x0[:, 1], x0[:, 2]]), dv, rcond=None)[0]

    def corr(a: np.ndarray, b: np.ndarray) -> float:
        sa, sb = float(np.std(a)), float(np.std(b))
        return float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb)) if sa > 0 and sb > 0 else 0.0

    return {
        "pairs": m,
        "input_to_tilt": float(c[2]),
        "tilt_to_accel": float(d[2]),
        "corr_input_dtilt": corr(u, dtilt),
        "corr_tilt_dv": corr(x0[:, 2], dv),
        "ok": bool(c[2] > 0 and d[2] > 0),
    }
