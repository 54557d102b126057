"""Flags: mocap glitches and frozen poses (per raw sample), holes, airborne detection, the sign check.

Raw pose samples marked bad are removed before smoothing; grid samples within the
smoothing half-width h of a bad sample inherit its flag. Flags are bits
of the dataset's ``flags`` array (names in :data:`FLAG_NAMES`) and are excluded from ``valid``:

* ``auto_hover`` 1, ``mocap_glitch`` 2, ``mocap_frozen`` 4, ``near_gap`` 8, ``sparse_pose`` 16;
* ``outside_window`` 32: outside ``log.window``;
* ``ground`` 64: landed by the log's own flag (``log.airborne.landed_topic``), else before the takeoff
  or after the landing by a ground level per end of the log (:func:`airborne`);
* ``takeoff_landing`` 128: within ``log.airborne.margin`` s of a ground sample, and the first climb
  and the last descent faster than ``log.airborne.max_climb`` (not a climb in mid-flight);
* ``yaw_rate`` 256: heading rate above ``log.max_yaw_rate`` (the heading frame turns by ψ̇τ
  within a pair: a position p is then off by up to |p| ψ̇ τ);
* ``one_sided`` 512: the smoothing window [t − h, t + h] overlaps a hole of the pose stream (:func:`holes`).
"""

from __future__ import annotations

import numpy as np

AUTO_HOVER, MOCAP_GLITCH, MOCAP_FROZEN, NEAR_GAP, SPARSE_POSE = 1, 2, 4, 8, 16
OUTSIDE_WINDOW, GROUND, TAKEOFF_LANDING, YAW_RATE, ONE_SIDED = 32, 64, 128, 256, 512
FLAG_NAMES = {AUTO_HOVER: "auto_hover", MOCAP_GLITCH: "mocap_glitch", MOCAP_FROZEN: "mocap_frozen",
              NEAR_GAP: "near_gap", SPARSE_POSE: "sparse_pose", OUTSIDE_WINDOW: "outside_window",
              GROUND: "ground", TAKEOFF_LANDING: "takeoff_landing", YAW_RATE: "yaw_rate", ONE_SIDED: "one_sided"}
#: what to do when a flag removed most samples (ingest's refusal of a dataset without a usable pair)
FLAG_HINTS = {
    "auto_hover": "the commands are all-zero Twists (read as the vehicle's own hover mode); set log.exclude_auto_hover: false if they are commands to fly",
    "mocap_glitch": "raise log.pose.max_speed or log.pose.glitch_window (log.position.* for split topics)",
    "mocap_frozen": "raise log.pose.frozen_samples, or check the mocap stream",
    "near_gap": "the streams have gaps longer than log.gap; raise log.gap or check the recording",
    "sparse_pose": "fewer than 5 pose samples per smoothing window: raise log.smoothing, or give log.velocity",
    "outside_window": "log.window excludes the flight; check its [start, end] (s from the first message)",
    "ground": ("give log.airborne.landed_topic (the log's landed flag), log.airborne.ground (the ground height) "
               "or log.airborne.enabled: false"),
    "takeoff_landing": "lower log.airborne.margin or raise log.airborne.max_climb",
    "yaw_rate": "raise log.max_yaw_rate (rad/s)",
    "one_sided": "the pose stream has holes; raise log.smoothing",
}
def why_unusable(flags: np.ndarray) -> str | None:
    """The flag that removed the most samples, with the others and what to do (for the messages of an
    ingest or identification that finds nothing usable); None when no sample is flagged."""
    counts = {name: int(np.sum((flags & bit) != 0)) for bit, name in FLAG_NAMES.items()}
    if not any(counts.values()):
        return None
    name = max(counts, key=lambda k: counts[k])
    others = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]) if v and k != name)
    return (f"flag '{name}' removed {counts[name]} of {len(flags)} grid samples"
            f"{' (also ' + others + ')' if others else ''}; {FLAG_HINTS[name]}")


#: a hole: consecutive pose samples further apart than max(h, HOLE_FACTOR × the mean interval)
HOLE_FACTOR = 10.0


def glitches(t: np.ndarray, p: np.ndarray, max_speed: float, gap: float, window: float = 0.0) -> np.ndarray:
    """(n,) bool: sample j is a glitch when the position step from the last good sample r is longer
    than ``max_speed · max(t_j − t_r, window)``: no motion at the admissible speed explains it over
    the time elapsed, nor over ``window`` (so a burst of stamps microseconds apart, carrying frames
    captured milliseconds apart, is not a jump). A spike is flagged with every sample until the
    track returns; after ``gap`` seconds without a good sample the next sample is a new anchor."""
    n = len(t)
    bad = np.zeros(n, dtype=bool)
    if n < 2:
        return bad
    floor = max(window, 1e-9)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(np.diff(t), floor)
    if not np.any(speed > max_speed):
        return bad
    tl, pl = t.tolist(), p.tolist()
    ref = 0
    for j in range(1, n):
        dt = tl[j] - tl[ref]
        dx = ((pl[j][0] - pl[ref][0]) ** 2 + (pl[j][1] - pl[ref][1]) ** 2 + (pl[j][2] - pl[ref][2]) ** 2) ** 0.5
        if dx > max_speed * max(dt, floor) and dt <= gap:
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


def holes(t: np.ndarray, tg: np.ndarray, h: float, gap: float) -> tuple[np.ndarray, float]:
    """(grid flags, hole threshold): grid times whose window [t − h, t + h] overlaps a hole, an interval
    between consecutive samples longer than ``max(h, HOLE_FACTOR · mean interval)`` and at most
    ``gap`` (longer ones are gaps: dropped). The local fit there extrapolates from one side."""
    if len(t) < 3:
        return np.zeros(len(tg), dtype=bool), h
    d = np.diff(t)
    limit = max(h, HOLE_FACTOR * float((t[-1] - t[0]) / (len(t) - 1)))
    k = np.flatnonzero((d > limit) & (d <= gap))
    lo = np.searchsorted(tg, t[k] - h, side="right")  # grid times with t − h < hole end and t + h > hole start
    hi = np.searchsorted(tg, t[k + 1] + h, side="left")
    mark = np.zeros(len(tg) + 1, dtype=np.int64)
    np.add.at(mark, lo, 1)
    np.add.at(mark, hi, -1)
    return np.cumsum(mark[:-1]) > 0, limit


def _within(tg: np.ndarray, mask: np.ndarray, margin: float) -> np.ndarray:
    """(m,) bool: a sample of ``mask`` lies within ``margin`` s of grid time t (``tg`` sorted)."""
    if not mask.any():
        return np.zeros(len(tg), dtype=bool)
    tm = tg[mask]
    j = np.searchsorted(tm, tg)
    before = np.abs(tg - tm[np.clip(j - 1, 0, len(tm) - 1)])
    after = np.abs(tm[np.clip(j, 0, len(tm) - 1)] - tg)
    return np.minimum(before, after) <= margin


def _run(fast: np.ndarray, tg: np.ndarray, start: int, margin: float, step: int) -> tuple[int, int] | None:
    """Walking from ``start`` by ``step`` (+1: forward from a takeoff, −1: back from a landing): the
    first ``fast`` sample within ``margin`` s of ``start``, then on while the samples stay fast; the
    inclusive index range (lo, hi) from ``start`` to the run's end, or None when no fast sample begins
    within the margin."""
    if step > 0:
        f = np.flatnonzero(fast[start:])
        if not f.size or tg[start + f[0]] - tg[start] > margin:
            return None
        k = start + int(f[0])
        slow = np.flatnonzero(~fast[k:])
        return start, (k + int(slow[0]) - 1 if slow.size else len(tg) - 1)
    f = np.flatnonzero(fast[:start + 1])
    if not f.size or tg[start] - tg[f[-1]] > margin:
        return None
    k = int(f[-1])
    slow = np.flatnonzero(~fast[:k + 1])
    return (int(slow[-1]) + 1 if slow.size else 0), start


def airborne(tg: np.ndarray, height: np.ndarray, vz: np.ndarray, t_pos: np.ndarray, z_pos: np.ndarray, *,
             ground: float | None, min_height: float, margin: float, max_climb: float, rest: float = 1.0,
             landed: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Airborne detection on the grid: (ground (m,) bool, takeoff_landing (m,) bool, description).

    ``ground``, by the first method that applies:

    1. ``landed`` = (times, flags) of the log's own landed flag (PX4 ``vehicle_land_detected``): the
       flag held (zero-order) from each message's time; before the first message, the first message's.
    2. a level per end: g₀ = the median height of the position samples (``t_pos``, ``z_pos``) in the
       first ``rest`` s, g₁ in the last ``rest`` s (both = ``ground`` when given). Takeoff is the
       first grid sample whose height is ``min_height`` above g₀, landing the last one ``min_height``
       above g₁; ground = before the takeoff or after the landing. No sample above g₀ means no
       takeoff (the log starts in flight: no ground at its start), likewise g₁ and the landing; only
       with a given ``ground`` does a log that never rises above it lie on the ground throughout.
       A level per end survives an EKF height that drifts between takeoff and landing, and the
       heights in between decide nothing (a low pass is no landing).

    ``takeoff_landing`` (never ground): the samples within ``margin`` s of a ground sample, plus the
    first climb and the last descent: from the takeoff (the first airborne sample after a ground
    sample) through the contiguous run of |vz| > ``max_climb`` that begins within ``margin`` s of it,
    and from the landing (the last airborne sample before ground) back through such a run. A climb
    in mid-flight is not flagged.

    The description holds the method, both levels (for the landed flag: the median grid heights
    before the takeoff and after the landing), ``takeoff_s`` and ``landing_s`` (grid times, None when
    the log shows none) and the counts.
    """
    m = len(tg)
    desc: dict = {"min_height_m": min_height, "margin_s": margin, "max_climb_m_s": max_climb, "rest_s": rest}
    on_ground = np.zeros(m, dtype=bool)
    if landed is not None:
        t_l, f_l = np.asarray(landed[0], dtype=float), np.asarray(landed[1], dtype=bool)
        if len(t_l) == 0:
            raise ValueError("the landed flag has no message")
        order = np.argsort(t_l, kind="stable")
        t_l, f_l = t_l[order], f_l[order]
        on_ground = f_l[np.clip(np.searchsorted(t_l, tg, side="right") - 1, 0, len(t_l) - 1)]
        method, source = "landed topic", "the log's landed flag"
        air = np.flatnonzero(~on_ground)
        lo, hi = (int(air[0]), int(air[-1]) + 1) if air.size else (m, m)
        levels: list[float | None] = [float(np.median(height[s])) if len(height[s]) else None
                                      for s in (slice(0, lo), slice(hi, m))]
    else:
        if ground is not None:
            g0 = g1 = float(ground)
            method, source = "log.airborne.ground", f"log.airborne.ground = {g0:.3f} m"
        else:
            g0 = float(np.median(z_pos[t_pos <= t_pos[0] + rest]))
            g1 = float(np.median(z_pos[t_pos >= t_pos[-1] - rest]))
            method, source = "per-end levels", f"median heights of the first and the last {rest:g} s"
        levels = [g0, g1]
        up0, up1 = np.flatnonzero(height - g0 >= min_height), np.flatnonzero(height - g1 >= min_height)
        if up0.size:
            on_ground[:up0[0]] = True
        if up1.size:
            on_ground[up1[-1] + 1:] = True
        if ground is not None and not up0.size:
            on_ground[:] = True
        elif not up0.size and not up1.size:
            source += " (no sample rises log.airborne.min_height above either: airborne throughout)"
        air = np.flatnonzero(~on_ground)
    i_to = int(air[0]) if air.size and air[0] > 0 else None
    i_ld = int(air[-1]) if air.size and air[-1] < m - 1 else None
    near = _within(tg, on_ground, margin) if margin > 0 else np.zeros(m, dtype=bool)
    fast = np.abs(vz) > max_climb
    climb = np.zeros(m, dtype=bool)
    for start, step in ((i_to, 1), (i_ld, -1)):
        run = _run(fast, tg, start, margin, step) if start is not None else None
        if run is not None:
            climb[run[0]:run[1] + 1] = True
    tl = (near | climb) & ~on_ground
    known = [g for g in levels if g is not None]
    desc.update({"method": method, "ground_from": source, "ground_levels_m": levels,
                 "ground_level_m": min(known) if known else None,
                 "takeoff_s": float(tg[i_to]) if i_to is not None else None,
                 "landing_s": float(tg[i_ld]) if i_ld is not None else None,
                 "ground_samples": int(on_ground.sum()), "takeoff_landing_samples": int(tl.sum()),
                 "climb_samples": int((climb & ~near & ~on_ground).sum())})
    return on_ground, tl, desc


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
    """Input -> tilt and tilt -> acceleration per axis from one-step pairs (docs/design.md §5).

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
