"""Flight logs' streams -> a :class:`~tbmpc_cli.logs.dataset.Dataset` on the uniform τ grid (the work of
``tbmpc ingest``; reading the files is :func:`tbmpc_cli.stages.ingest.ingest_logs`).

Per log (several logs become separate segments, in the order given):

1. refuse a log that is not a regular file or directory (FIFO, device) before reading it;
   hash it on another thread (stopped when reading fails); read the wanted topics only
   (:mod:`.reader`: MCAP, ULog, ROS 1 bag, ROS 2 bag), with the declared message counts checked;
2. extract numbers (:mod:`.extract`): either ``log.pose`` (one message: PoseStamped /
   TransformStamped / Odometry) or the split topics ``log.position`` (x, y, z field paths) and
   ``log.attitude`` (a quaternion field); the optional ``log.velocity``; commands by field
   path (``-`` negates) times ``log.command.scale``;
3. clocks: each stream's times plus its ``clock_offset``; the median of receive time minus
   the time used is measured per topic, and a topic whose offset differs from the command
   topic's by more than :data:`CLOCK_OFFSET_WARN` is warned about (naming the topic, the
   offset in seconds and the key that corrects it);
4. clean the times (:mod:`.timebase`): backwards time is an error, duplicates dropped;
   non-finite samples and coordinates beyond :data:`MAX_POSITION` dropped (counted, warned); position glitches (a step longer than
   ``max_speed · max(Δt, glitch_window)``) and frozen runs removed (:mod:`.flags`);
5. the τ grid from the first time every stream has data (each stream keeps its own
   times: position, attitude, velocity and commands are resampled separately; commands
   shifted by ``log.command.delay``); samples inside a gap (> ``log.gap``) of any stream
   are dropped and start a new segment;
6. states (:mod:`.states`): frames converted to ENU / FLU (``log.frame``; ``log.pose.up_axis``
   and ``signs`` for mocap); position interpolated linearly at the grid times (a pose stamped
   on a grid time comes back exactly), velocity by the centred local quadratic fit of
   half-width ``log.smoothing`` (or from ``log.velocity``, interpolated), tilt from the
   interpolated quaternion; all in the fixed control frame (``log.control_yaw``, :mod:`tbmpc_cli.core.frames`),
   so both states of a one-step pair are in one frame however the vehicle yaws;
   commands (:mod:`.delay`): zero-order hold, or the step average of the delayed commands, the
   (forward, left) body set-points rotated into the control frame by each sample's (smoothed) heading;
7. flags (bits of the ``flags`` array, :mod:`.flags`, all excluded from ``valid``): auto-hover,
   mocap glitch, frozen mocap, near a gap or an end (within h + τ), sparse pose window
   (< 5 samples), one-sided window (a hole of the pose stream), outside ``log.window``,
   ground and takeoff/landing (airborne detection), yaw rate above ``log.max_yaw_rate``;
8. the sign check of input -> tilt and tilt -> acceleration per axis (warns); with
   ``estimate_delay`` the delay that fits the tilt row best (:func:`.delay.estimate`) is
   applied; a dataset without a single usable pair is refused, naming the flag that
   removed most samples.

Warnings are returned in ``Dataset.meta["warnings"]`` and passed to ``on_warning``;
library code never prints (progress goes to the ``progress`` callback).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from tbmpc_cli.core.config import LogConfig
from tbmpc_cli.logs import delay as D
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.extract import Stream
from tbmpc_cli.logs.reader import RawLog
from tbmpc_cli.core.frames import control_tilts, to_control, world_to_control
from tbmpc_cli.logs.states import (circular_mean, heading_tilts, local_quadratic, log_frame, nlerp, sample_heading,
                                   world_attitude, yaw_of)
from tbmpc_cli.logs.timebase import Timed, bracket_span, clean, in_gap, make_grid, near, segments

#: a grid sample whose smoothing window holds fewer mocap samples is flagged sparse
MIN_WINDOW_SAMPLES = 5
#: the time between logs in the concatenated ``t`` (s); larger than any gap, so no pair spans logs
LOG_SEPARATION = 10.0
#: a topic whose receive-minus-stamp offset differs from the command topic's by more than this (s) is warned
CLOCK_OFFSET_WARN = 0.05




@dataclass(frozen=True)
class IngestSettings:
    """What ingesting takes from the pipeline config: the ``log`` section, τ, the axes, and for the
    dataset's metadata the config file and the digest of its ``log``, ``tau`` and ``axes``."""

    log: LogConfig
    tau: float
    axes: tuple[str, ...]
    config_path: str | None = None
    log_digest: str = ""


@dataclass
class Extracted:
    """One log's streams as numbers: ``pose`` (log.pose mode, (n, 7)) or ``position`` (n, 3) and
    ``attitude`` (n, 4: x, y, z, w); ``command``; optional ``velocity`` and ``landed`` (n, 1: the log's landed
    flag, 0/1, ``log.airborne.landed_topic``); times with clock offsets applied."""

    path: Path
    raw: RawLog
    sha: str
    command: Stream
    pose: Optional[Stream] = None
    position: Optional[Stream] = None
    attitude: Optional[Stream] = None
    velocity: Optional[Stream] = None
    clock: Optional[dict] = None
    landed: Optional[Stream] = None


def clock_offsets(ex: Extracted, opts: IngestSettings, warn: Callable[[str], None]) -> dict:
    """Apply each stream's ``clock_offset``; measure receive minus stamp per topic (module docstring, 3)."""
    lc = opts.log
    keys = {"command": lc.command, "pose": lc.pose, "position": lc.position, "attitude": lc.attitude,
            "velocity": lc.velocity}
    out: dict[str, dict] = {}
    for role in ("command", "pose", "position", "attitude", "velocity"):
        s: Optional[Stream] = getattr(ex, role)
        if s is None:
            continue
        off = float(getattr(keys[role], "clock_offset", 0.0))
        if off:
            s.t_ns = s.t_ns + int(round(off * 1e9))
        measured = (float(np.median(s.log_ns - s.t_ns)) * 1e-9
                    if s.time_source not in ("log", "ulog timestamp") and not s.time_source.startswith("log ") else None)
        out[role] = {"topic": s.topic, "time_source": s.time_source, "clock_offset_s": off,
                     "receive_minus_stamp_s": measured}
    ref = out["command"]["receive_minus_stamp_s"] or 0.0
    for role, c in out.items():
        m = c["receive_minus_stamp_s"]
        if m is None or role == "command" or out["command"]["time_source"] == "ulog timestamp":
            continue
        diff = m - ref
        if abs(diff) > CLOCK_OFFSET_WARN:
            key = f"log.{role}.clock_offset"
            warn(f"{ex.path}: topic '{c['topic']}': its {c['time_source']} times lag the receive times by {diff:+.3f} s "
                 f"more than the command topic '{out['command']['topic']}' (more than {CLOCK_OFFSET_WARN} s: two clocks?); "
                 f"if the clocks differ, set {key}: {c['clock_offset_s'] + diff:.3f}")
    return out


# --------------------------------------------------------------------------- one log: the grid


def _rate(t: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(t))) if len(t) > 2 else 0.0


@dataclass
class _Position:
    """Position samples after the checks: ``t``/``p`` the good ones (world positions), ``t_all`` every
    sample with masks ``glitch`` and ``frozen``."""

    t: np.ndarray
    p: np.ndarray
    t_all: np.ndarray
    glitch: np.ndarray
    frozen: np.ndarray
    nonfinite: int
    duplicates: int


@dataclass
class _Attitude:
    t: np.ndarray
    q: np.ndarray
    nonfinite: int
    duplicates: int


#: a coordinate beyond this is no measurement of a flight (a corrupt field, a wrong unit): dropped like NaN [m]
MAX_POSITION = 1.0e6


def _limits(opts: IngestSettings) -> tuple[float, float, int, str]:
    """(max_speed, glitch_window, frozen_samples, key) of the position stream."""
    src = opts.log.pose if opts.log.pose is not None else opts.log.position
    assert src is not None
    return src.max_speed, src.glitch_window, src.frozen_samples, "log.pose" if opts.log.pose is not None else "log.position"


def _clean_position(path: Path, s: Stream, ref_ns: int, opts: IngestSettings, M: np.ndarray, warn: Callable[[str], None],
                    with_q: bool) -> tuple[_Position, Optional[_Attitude]]:
    """Position (and, for log.pose, the quaternion of the same message) with the checks of the module docstring."""
    max_speed, window, frozen_n, key = _limits(opts)
    P = clean(path, s, ref_ns, key)
    with np.errstate(all="ignore"):  # NaN, Inf and 1e300 are what this looks for
        finite = np.all(np.isfinite(P.values), axis=1) & np.all(np.abs(P.values[:, :3]) <= MAX_POSITION, axis=1)
        if with_q:
            finite &= np.linalg.norm(np.nan_to_num(P.values[:, 3:]), axis=1) > 1e-6
    n_bad = int((~finite).sum())
    what = (f"pose(s) with NaN/Inf, a coordinate beyond {MAX_POSITION:g} m or a zero quaternion" if with_q
            else f"position(s) with NaN/Inf or a coordinate beyond {MAX_POSITION:g} m")
    if n_bad:
        warn(f"{path}: topic '{s.topic}': dropped {n_bad} {what}")
    if not finite.any():
        raise LogError(f"{path}: topic '{s.topic}': no finite {'pose' if with_q else 'position'} at all; "
                       "the stream is unusable")
    pw = P.values[:, :3] @ M.T
    fr = np.zeros(len(P.t), dtype=bool)
    fr[finite] = F.frozen(P.values[finite], frozen_n)
    gl = np.zeros(len(P.t), dtype=bool)  # after the frozen runs: the jump out of a freeze is real motion
    gl[finite & ~fr] = F.glitches(P.t[finite & ~fr], pw[finite & ~fr], max_speed, opts.log.gap, window)
    if gl.any():
        warn(f"{path}: topic '{s.topic}': {int(gl.sum())} glitch sample(s) (a position step longer than "
             f"{key}.max_speed · max(Δt, {key}.glitch_window) = {max_speed} m/s · max(Δt, {window} s)) removed and flagged")
    if fr.any():
        warn(f"{path}: topic '{s.topic}': {int(fr.sum())} frozen sample(s) (runs of ≥ "
             f"{frozen_n} identical {'poses' if with_q else 'positions'}) removed and flagged")
    good = finite & ~gl & ~fr
    if good.sum() < 3:
        raise LogError(f"{path}: topic '{s.topic}': fewer than 3 usable {'poses' if with_q else 'positions'} "
                       "after removing glitches")
    pos = _Position(P.t[good], pw[good], P.t, gl, fr, n_bad, P.duplicates)
    att = _Attitude(P.t[good], P.values[good, 3:], n_bad, P.duplicates) if with_q else None
    return pos, att


def _clean_attitude(path: Path, s: Stream, ref_ns: int, warn: Callable[[str], None]) -> _Attitude:
    A = clean(path, s, ref_ns, "log.attitude")
    ok = np.all(np.isfinite(A.values), axis=1) & (np.linalg.norm(np.nan_to_num(A.values), axis=1) > 1e-6)
    if not ok.all():
        warn(f"{path}: topic '{s.topic}': dropped {int((~ok).sum())} attitude(s) with NaN/Inf or a zero quaternion")
    if ok.sum() < 2:
        raise LogError(f"{path}: topic '{s.topic}' (log.attitude): fewer than 2 finite attitudes")
    return _Attitude(A.t[ok], A.values[ok], int((~ok).sum()), A.duplicates)


def _clean_values(path: Path, s: Stream, ref_ns: int, key: str, warn: Callable[[str], None]) -> tuple[Timed, int]:
    """A command or velocity stream with its non-finite samples dropped (warned)."""
    S = clean(path, s, ref_ns, key)
    ok = np.all(np.isfinite(S.values), axis=1)
    if not ok.all():
        warn(f"{path}: topic '{s.topic}': dropped {int((~ok).sum())} message(s) with NaN/Inf")
    S.t, S.values, S.keep = S.t[ok], S.values[ok], S.keep[ok]
    if len(S.t) < 2:
        raise LogError(f"{path}: topic '{s.topic}' ({key}): fewer than 2 finite messages")
    return S, int((~ok).sum())


def _pose_states(pose: _Position, tg: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World position and velocity at the grid by the local quadratic fit (module docstring of .states;
    ingest takes the velocity and interpolates the position);
    where the window holds < 3 samples, the neighbours are interpolated and differenced."""
    pos, vel, used = local_quadratic(pose.t, pose.p, tg, h)
    thin = used < 3
    if thin.any():
        tp, p = pose.t, pose.p
        j = np.clip(np.searchsorted(tp, tg[thin], side="right") - 1, 0, len(tp) - 2)
        a = np.clip((tg[thin] - tp[j]) / (tp[j + 1] - tp[j]), 0.0, 1.0)[:, None]
        pos[thin] = (1 - a) * p[j] + a * p[j + 1]
        vel[thin] = (p[j + 1] - p[j]) / (tp[j + 1] - tp[j])[:, None]
    return pos, vel, used


def resample(ex: Extracted, opts: IngestSettings, delay: float, warn: Callable[[str], None]) -> dict:
    lc, tau, h, path = opts.log, opts.tau, opts.log.smoothing, ex.path
    pos_stream = ex.pose if ex.pose is not None else ex.position
    assert pos_stream is not None
    cmd_s, vel_s = ex.command, ex.velocity
    present = [s for s in (pos_stream, ex.attitude, cmd_s, vel_s) if s is not None]
    ref_ns = int(min(s.t_ns[0] for s in present))
    M, body = log_frame(opts.log)
    if ex.pose is not None:
        pos, att = _clean_position(path, ex.pose, ref_ns, opts, M, warn, with_q=True)
        assert att is not None
    else:
        assert ex.attitude is not None
        pos, _ = _clean_position(path, pos_stream, ref_ns, opts, M, warn, with_q=False)
        att = _clean_attitude(path, ex.attitude, ref_ns, warn)
    cmd, cmd_bad = _clean_values(path, cmd_s, ref_ns, "log.command", warn)
    hover = cmd_s.marks["auto_hover"][cmd.keep]
    t_cmd_acting = cmd.t + delay
    streams = {"position": pos.t, "command": t_cmd_acting}
    if ex.pose is None:
        streams["attitude"] = att.t
    vel = None
    if vel_s is not None:
        vel, _ = _clean_values(path, vel_s, ref_ns, "log.velocity", warn)
        vel.values = vel.values @ M.T
        streams["velocity"] = vel.t
    # -- grid, gaps, segments, flags
    tg = make_grid(path, streams, tau)
    dropped = np.zeros(len(tg), dtype=bool)
    for t_src in streams.values():
        dropped |= in_gap(t_src, tg, lc.gap)
    keep = ~dropped
    if keep.sum() < 2:
        raise LogError(f"{path}: no grid sample outside the gaps (log.gap = {lc.gap} s); the streams are too sparse")
    n_gaps = int(np.sum(dropped & ~np.concatenate([[False], dropped[:-1]])))
    if n_gaps:
        warn(f"{path}: {n_gaps} gap(s) longer than log.gap = {lc.gap} s: {int(dropped.sum())} grid sample(s) "
             "dropped, a new segment after each gap")
    flags = np.zeros(len(tg), dtype=np.int64)
    flags[near(dropped, int(math.ceil((h + tau) / tau)))] |= F.NEAR_GAP
    flags[F.near_bad(pos.t_all, pos.glitch, tg, h)] |= F.MOCAP_GLITCH
    flags[F.near_bad(pos.t_all, pos.frozen, tg, h)] |= F.MOCAP_FROZEN
    if lc.window is not None:
        flags[(tg < lc.window[0]) | (tg > lc.window[1])] |= F.OUTSIDE_WINDOW
    # -- states in the heading frame of each sample's yaw
    _, dpos, used = _pose_states(pos, tg, h)
    pos_w = np.stack([np.interp(tg, pos.t, pos.p[:, i]) for i in range(3)], axis=1)
    hole_limit = None
    if vel is None:  # the differentiator needs a full, two-sided window; a velocity topic does not
        flags[used < MIN_WINDOW_SAMPLES] |= F.SPARSE_POSE
        one_sided, hole_limit = F.holes(pos.t, tg, h, lc.gap)
        flags[one_sided] |= F.ONE_SIDED
    else:
        dpos = np.stack([np.interp(tg, vel.t, vel.values[:, i]) for i in range(3)], axis=1)
    yaw_att = yaw_of(world_attitude(att.q, M, body))
    psi, dpsi = sample_heading(att.t, yaw_att, tg, lc.heading_smoothing)
    fast_turn = np.abs(dpsi) > lc.max_yaw_rate
    flags[fast_turn] |= F.YAW_RATE
    psi_c = lc.control_yaw
    R_grid = world_attitude(nlerp(att.q, att.t, tg), M, body)
    pos_c, vel_c = world_to_control(pos_w, psi_c), world_to_control(dpos, psi_c)
    tilt = control_tilts(R_grid, psi_c)
    body_tilt = heading_tilts(R_grid)  # pitch and roll: the attitude loop's own frame (the delay estimate)
    # -- airborne detection
    airborne: dict[str, Any] = {"enabled": lc.airborne.enabled}
    if lc.airborne.enabled:
        ab = lc.airborne
        assert (ab.landed_topic is None) == (ex.landed is None), "ingest extracts log.airborne.landed_topic"
        landed = None
        if ex.landed is not None:  # on the clock of the other streams: seconds from ref_ns
            landed = ((ex.landed.t_ns - ref_ns) * 1e-9, ex.landed.values[:, 0] > 0.5)
        on_ground, tl, desc = F.airborne(tg, pos_w[:, 2], dpos[:, 2], pos.t, pos.p[:, 2], ground=ab.ground,
                                         min_height=ab.min_height, margin=ab.margin, max_climb=ab.max_climb,
                                         rest=ab.rest, landed=landed)
        flags[on_ground] |= F.GROUND
        flags[tl] |= F.TAKEOFF_LANDING
        airborne.update(desc)
        if ex.landed is not None:
            airborne.update({"landed_topic": ex.landed.topic, "landed_field": ab.landed_field,
                             "landed_messages": len(ex.landed.t_ns)})
        airborne.update({"ground_samples": int((on_ground & keep).sum()),
                         "takeoff_landing_samples": int((tl & keep).sum()),
                         "airborne_s": float(np.sum(~on_ground & ~tl & keep) * tau)})
        if airborne["ground_samples"] or airborne["takeoff_landing_samples"]:
            def at(v: Optional[float]) -> str:
                return "none" if v is None else f"{v:.2f} s"
            levels = ", ".join("-" if g is None else f"{g:.3f} m" for g in desc["ground_levels_m"])
            warn(f"{path}: airborne detection ({desc['ground_from']}; ground levels {levels}): takeoff "
                 f"{at(desc['takeoff_s'])}, landing {at(desc['landing_s'])}; {airborne['ground_samples']} grid "
                 f"sample(s) on the ground and {airborne['takeoff_landing_samples']} in takeoff/landing flagged "
                 "(log.airborne)")
    # -- commands: zero-order hold, or the step average of the delayed commands
    U_body, j = D.commands_at(cmd.t, cmd.values, tg, tau, delay)
    U = to_control(U_body, psi, psi_c)  # (forward, left) set-points at each sample's heading -> the control frame
    assert np.all(j >= 0), "the grid starts when every stream has data"
    if lc.exclude_auto_hover:
        flags[hover[j]] |= F.AUTO_HOVER
    n_hover = int(hover[j][keep].sum())
    if n_hover:
        warn(f"{path}: topic '{cmd_s.topic}' ({ex.raw.topics.get(cmd_s.topic, 'command')}): {n_hover} grid sample(s) "
             "hold an all-zero Twist (every field 0: a firmware with its own hover mode may fly that instead of the "
             "command)" + ("; flagged auto_hover, so not used as data (log.exclude_auto_hover: false keeps them)"
                           if lc.exclude_auto_hover else "; used as data (log.exclude_auto_hover is false)"))
    n_turn = int((fast_turn & keep).sum())
    if n_turn:
        warn(f"{path}: {n_turn} grid sample(s) turn faster than log.max_yaw_rate = {lc.max_yaw_rate} rad/s "
             f"(up to {float(np.max(np.abs(dpsi[keep]))):.2f} rad/s); flagged yaw_rate")
    X, Ud = {}, {}
    for a in opts.axes:
        ai = 0 if a == "x" else 1
        X[a] = np.stack([pos_c[:, ai], vel_c[:, ai], tilt[:, ai]], axis=1)[keep]
        Ud[a] = U[:, ai][keep]
    if not all(np.all(np.isfinite(x)) for x in X.values()):
        raise LogError(f"{path}: topic '{pos_stream.topic}': the resampled states contain NaN; check the stream")
    interpolated = int(np.sum((bracket_span(pos.t, tg) > 1.5 * np.median(np.diff(pos.t))) & keep))
    counts = {
        "pose_messages": len(pos_stream.t_ns), "command_messages": len(cmd_s.t_ns),
        "duplicates": {"pose": pos.duplicates, "command": cmd.duplicates, **({"velocity": vel.duplicates} if vel else {})},
        "dropped_nonfinite": {"pose": pos.nonfinite, "command": cmd_bad},
        "mocap_glitch_raw": int(pos.glitch.sum()), "mocap_frozen_raw": int(pos.frozen.sum()),
        "grid_dropped_in_gaps": int(dropped.sum()), "gaps": n_gaps, "interpolated": interpolated,
    }
    if ex.pose is None:
        assert ex.attitude is not None
        counts.update({"attitude_messages": len(ex.attitude.t_ns)})
        counts["duplicates"]["attitude"] = att.duplicates
        counts["dropped_nonfinite"]["attitude"] = att.nonfinite
    raw = ex.raw
    if ex.pose is not None:
        topics = {"pose": _topic_info(raw, ex.pose, pos.t)}
    else:
        assert ex.attitude is not None
        topics = {"position": _topic_info(raw, pos_stream, pos.t), "attitude": _topic_info(raw, ex.attitude, att.t)}
    topics["command"] = _topic_info(raw, cmd_s, cmd.t)
    if vel_s is not None and vel is not None:
        topics["velocity"] = _topic_info(raw, vel_s, vel.t)
    psi_mean, spread = circular_mean(psi[keep])
    start_ns = ref_ns + int(round(tg[0] * 1e9))
    source = {
        "path": str(path), "sha256": ex.sha, "format": raw.format, "declared_by": raw.declared_by, "topics": topics,
        "grid_start_unix": start_ns * 1e-9, "grid_start_ns": start_ns, "origin_ns": ref_ns,
        "frame": lc.frame, "clock": ex.clock,
        "yaw": psi_mean, "yaw_spread": spread,
        "heading": {"method": "per sample: local quadratic fit of the unwrapped yaw", "half_width_s": lc.heading_smoothing,
                    "yaw_rate_max": float(np.max(np.abs(dpsi[keep]))), "max_yaw_rate": lc.max_yaw_rate,
                    "yaw_rate_samples": n_turn},
        "airborne": airborne,
        "window": list(lc.window) if lc.window is not None else None,
        "one_sided_hole_s": hole_limit,
        "counts": counts, "metadata": raw.metadata,
    }
    seg = segments(dropped)[keep]
    fl = flags[keep]
    same = seg[:-1] == seg[1:]
    rows = D.TiltRows(tg[keep], body_tilt[keep], (fl[:-1] == 0) & (fl[1:] == 0) & same, cmd.t, cmd.values)
    return {"t": tg[keep] - tg[0], "X": X, "U": Ud, "flags": fl, "segment": seg, "source": source, "tilt_rows": rows}


def _topic_info(raw: RawLog, s: Stream, t: np.ndarray) -> dict:
    tm = raw.messages[s.topic]
    return {"topic": s.topic, "type": s.msgtype, "messages": tm.count, "declared": tm.declared,
            "time_source": s.time_source, "rate_hz": _rate(t)}


# --------------------------------------------------------------------------- all logs


def _refuse_empty(opts: IngestSettings, n: int, flags: np.ndarray, paths: list[str]) -> None:
    """No usable pair: exit 2 naming the flag that removed the most samples and what to do."""
    logs = ", ".join(paths)
    why = F.why_unusable(flags)
    if why is None:
        raise LogError(f"{logs}: no usable pair of consecutive valid samples in {n} grid sample(s); "
                       "the logs are too short for the grid (tau)")
    raise LogError(f"{logs}: no usable pair of consecutive valid samples: {why}")


def concatenate(parts: list[dict], opts: IngestSettings, warnings: list[str], warn: Callable[[str], None],
                 delay_meta: dict) -> Dataset:
    ts, segs, fl = [], [], []
    offset, seg_base = 0.0, 0
    segments_meta = []
    for i, part in enumerate(parts):
        t = part["t"] + offset
        seg = part["segment"] + seg_base
        part["source"]["t_offset"] = offset
        ts.append(t)
        segs.append(seg)
        fl.append(part["flags"])
        for s in np.unique(seg):
            m = seg == s
            segments_meta.append({"id": int(s), "source": i, "samples": int(m.sum()),
                                  "valid": int((part["flags"][m] == 0).sum()),
                                  "t_start": float(t[m][0]), "t_end": float(t[m][-1])})
        offset = float(t[-1]) + LOG_SEPARATION if len(t) else offset
        seg_base = int(seg.max()) + 1 if len(seg) else seg_base
    t = np.concatenate(ts)
    flags = np.concatenate(fl)
    X = {a: np.vstack([p["X"][a] for p in parts]) for a in opts.axes}
    U = {a: np.concatenate([p["U"][a] for p in parts]) for a in opts.axes}
    segment = np.concatenate(segs).astype(np.int64)
    valid = flags == 0
    flagged = {name: int(np.sum((flags & bit) != 0)) for bit, name in F.FLAG_NAMES.items()}
    ds = Dataset(t=t, segment=segment, valid=valid, X=X, U=U, tau=opts.tau, extra={"flags": flags})
    pair = ds.pair_mask()
    if not pair.any():
        _refuse_empty(opts, len(t), flags, [p["source"]["path"] for p in parts])
    sign = {a: F.sign_check(X[a], U[a], pair) for a in opts.axes}
    for a, res in sign.items():
        if res.get("ok") is False:
            hint = "log.pose.signs, log.pose.up_axis" if opts.log.pose is not None else "log.frame"
            warn(f"axis {a}: sign check failed (input -> tilt {res['input_to_tilt']:+.4f}, tilt -> "
                 f"acceleration {res['tilt_to_accel']:+.4f}; both should be > 0): check {hint} "
                 f"and the sign of log.command.{a}")
    airborne = [p["source"]["airborne"] for p in parts]
    ds.meta = {
        "sources": [p["source"] for p in parts],
        "segments": segments_meta,
        "counts": {"samples": int(len(t)), "valid": int(valid.sum()), "usable_pairs": int(pair.sum()),
                   "flagged": flagged,
                   "ground": int(sum(a.get("ground_samples", 0) for a in airborne)),
                   "takeoff_landing": int(sum(a.get("takeoff_landing_samples", 0) for a in airborne)),
                   "outside_window": flagged["outside_window"]},
        "flag_bits": {name: bit for bit, name in F.FLAG_NAMES.items()},
        "sign_check": sign,
        "input_delay": delay_meta,
        "velocity": ({"method": "topic", "topic": opts.log.velocity.topic} if opts.log.velocity else
                     {"method": "centred local quadratic least squares (Savitzky-Golay on irregular times)",
                      "half_width_s": opts.log.smoothing, "lag_s": 0.0,
                      "bandwidth_hz_3db": 1.8 / (2 * math.pi * opts.log.smoothing)}),
        "config": {"path": opts.config_path, "log_digest": opts.log_digest},
        "warnings": list(warnings),
    }
    return ds
