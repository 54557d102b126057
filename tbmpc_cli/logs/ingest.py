"""``ingest_logs``: flight logs -> a :class:`~tbmpc_cli.logs.dataset.Dataset` on the uniform τ grid.

Per log (several logs become separate segments, in the order given):

1. read the pose, command (and optional velocity) topics only (:mod:`.reader`),
   with the declared message counts checked;
2. extract numbers (:mod:`.extract`): pose (PoseStamped / TransformStamped /
   Odometry), commands by field path (``-`` negates) times ``log.command.scale``;
3. clean the times (:mod:`.timebase`): backwards time is an error, duplicates
   are dropped; non-finite poses are dropped (counted, warned); mocap glitches
   (a jump faster than ``log.pose.max_speed``) and frozen runs
   (``log.pose.frozen_samples`` identical poses) are removed (:mod:`.flags`);
4. the τ grid from the first time every stream has data; samples inside a gap
   (> ``log.gap``) of any stream are dropped and start a new segment;
5. states (:mod:`.states`): position interpolated linearly at the grid times
   (DESIGN.md §5: a pose stamped on a grid time comes back exactly), velocity by
   the centred local quadratic fit of half-width ``log.smoothing`` (a smoothing
   differentiator; or from ``log.velocity``, interpolated), tilt from the
   interpolated quaternion, all in the heading frame of the mean yaw; commands by
   zero-order hold;
6. flags (bits of the ``flags`` array, all excluded from ``valid``): auto-hover
   (all-zero Twist held; when ``log.exclude_auto_hover``), mocap glitch, frozen
   mocap (grid times within h of a removed sample), near a gap or an end (within h + τ),
   sparse pose window (< 5 samples; below 3 the neighbours are interpolated and differenced);
7. the sign check of input -> tilt and tilt -> acceleration per axis (warns).

Warnings are returned in ``Dataset.meta["warnings"]`` and passed to ``on_warning``;
library code never prints (a progress bar is drawn only with ``progress=True``).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from tbmpc_cli.artifacts import sha256_file
from tbmpc_cli.config import Config
from tbmpc_cli.logs import flags as F
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.extract import Stream, extract_command, extract_pose, extract_velocity
from tbmpc_cli.logs.reader import RawLog, read_log
from tbmpc_cli.logs.states import (circular_mean, frame_matrix, heading_tilts, local_quadratic, nlerp, rot_z,
                                   world_attitude, yaw_of)
from tbmpc_cli.logs.timebase import Timed, bracket_span, clean, hold_index, in_gap, make_grid, near, segments

#: a grid sample whose smoothing window holds fewer mocap samples is flagged sparse
MIN_WINDOW_SAMPLES = 5
#: yaw spread (circular std, rad) above which the constant-heading assumption is questioned
YAW_SPREAD_WARN = 0.2
#: the time between logs in the concatenated ``t`` (s); larger than any gap, so no pair spans logs
LOG_SEPARATION = 10.0

Warn = Optional[Callable[[str], None]]


def ingest_logs(paths: Sequence[str | Path], cfg: Config, *, recover: bool = False, progress: bool = False,
                on_warning: Warn = None) -> Dataset:
    """Ingest ``paths`` (MCAP files, ROS 1 bags, ROS 2 bag directories) with ``cfg.log`` into a Dataset."""
    if not paths:
        raise LogError("no log given; pass one or more .mcap/.bag files or ROS 2 bag directories")
    warnings: list[str] = []

    def warn(msg: str) -> None:
        warnings.append(msg)
        if on_warning is not None:
            on_warning(msg)

    parts = []
    with _Progress(progress) as bar:
        for i, path in enumerate(paths):
            parts.append(_ingest_one(Path(path), cfg, recover, warn, bar.callback(Path(path).name, i, len(paths))))
    return _concatenate(parts, cfg, warnings, warn)


class _Progress:
    """A rich progress bar over the bytes of each log (only when asked for)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self._bar: Any = None

    def __enter__(self) -> "_Progress":
        if self.enabled:
            from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TimeRemainingColumn
            from rich.console import Console

            self._bar = Progress(TextColumn("reading {task.description}"), BarColumn(), DownloadColumn(),
                                 TimeRemainingColumn(), console=Console(stderr=True), transient=True)
            self._bar.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def callback(self, name: str, i: int, n: int) -> Optional[Callable[[int, int], None]]:
        if self._bar is None:
            return None
        task = self._bar.add_task(f"{name} ({i + 1}/{n})", total=None)
        return lambda done, total: self._bar.update(task, completed=done, total=total)


# --------------------------------------------------------------------------- one log


def _topic_error(path: Path, raw: RawLog, topic: str, key: str, cfg: Config) -> LogError:
    listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(raw.topics.items())) or "none"
    where = f" in {cfg.path}" if cfg.path else ""
    return LogError(f"{path}: topic '{topic}' ({key}) is not in the log; set {key}{where} to one of: {listing}")


def _ingest_one(path: Path, cfg: Config, recover: bool, warn: Callable[[str], None], progress) -> dict:
    lc = cfg.log
    roles = {"pose": (lc.pose.topic, "log.pose.topic"), "command": (lc.command.topic, "log.command.topic")}
    if lc.velocity is not None:
        roles["velocity"] = (lc.velocity.topic, "log.velocity.topic")
    with ThreadPoolExecutor(max_workers=1) as pool:  # sha256 of the log on the other core while reading it
        digest = pool.submit(sha256_file, path)
        raw = read_log(path, {t for t, _ in roles.values()}, recover=recover, progress=progress)
        sha = digest.result()
    for w in raw.warnings:
        warn(w)
    for role, (topic, key) in roles.items():
        if topic not in raw.topics:
            raise _topic_error(path, raw, topic, key, cfg)
        tm = raw.messages.get(topic)
        if tm is None or len(tm.data) == 0:
            raise LogError(f"{path}: topic '{topic}' ({key}) has 0 messages; the {role} stream was not recorded")
    pose = extract_pose(path, raw.messages[lc.pose.topic], lc.time, "log.pose")
    cmd_fields = {a: getattr(lc.command, a) for a in cfg.axes}
    cmd = extract_command(path, raw.messages[lc.command.topic], lc.time, cmd_fields, lc.command.scale, "log.command")
    vel = (extract_velocity(path, raw.messages[lc.velocity.topic], lc.time, "log.velocity")
           if lc.velocity is not None else None)
    part = _resample(path, raw, cfg, pose, cmd, vel, warn)
    part["source"]["sha256"] = sha
    return part


def _rate(t: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(t))) if len(t) > 2 else 0.0


@dataclass
class _Pose:
    """Mocap samples after the checks: ``t``/``p``/``q`` the good ones (world positions, raw
    quaternions), ``t_all`` every sample with masks ``glitch`` and ``frozen``."""

    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    t_all: np.ndarray
    glitch: np.ndarray
    frozen: np.ndarray
    nonfinite: int
    duplicates: int


def _clean_pose(path: Path, pose: Stream, ref_ns: int, cfg: Config, M: np.ndarray, warn: Callable[[str], None]) -> _Pose:
    lp, gap = cfg.log.pose, cfg.log.gap
    P = clean(path, pose, ref_ns, "log.pose")
    finite = np.all(np.isfinite(P.values), axis=1) & (np.linalg.norm(np.nan_to_num(P.values[:, 3:]), axis=1) > 1e-6)
    n_bad = int((~finite).sum())
    if n_bad:
        warn(f"{path}: topic '{pose.topic}': dropped {n_bad} pose(s) with NaN/Inf or a zero quaternion")
    if not finite.any():
        raise LogError(f"{path}: topic '{pose.topic}': no finite pose at all; the mocap stream is unusable")
    pw = P.values[:, :3] @ M.T
    fr = np.zeros(len(P.t), dtype=bool)
    fr[finite] = F.frozen(P.values[finite], lp.frozen_samples)
    gl = np.zeros(len(P.t), dtype=bool)  # after the frozen runs: the jump out of a freeze is real motion
    gl[finite & ~fr] = F.glitches(P.t[finite & ~fr], pw[finite & ~fr], lp.max_speed, gap)
    if gl.any():
        warn(f"{path}: topic '{pose.topic}': {int(gl.sum())} mocap glitch sample(s) (a jump faster than "
             f"log.pose.max_speed = {lp.max_speed} m/s) removed and flagged")
    if fr.any():
        warn(f"{path}: topic '{pose.topic}': {int(fr.sum())} frozen mocap sample(s) (runs of ≥ "
             f"{lp.frozen_samples} identical poses) removed and flagged")
    good = finite & ~gl & ~fr
    if good.sum() < 3:
        raise LogError(f"{path}: topic '{pose.topic}': fewer than 3 usable poses after removing glitches")
    return _Pose(P.t[good], pw[good], P.values[good, 3:], P.t, gl, fr, n_bad, P.duplicates)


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


def _pose_states(pose: _Pose, tg: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def _resample(path: Path, raw: RawLog, cfg: Config, pose_s: Stream, cmd_s: Stream, vel_s: Optional[Stream],
              warn: Callable[[str], None]) -> dict:
    lc, tau, h = cfg.log, cfg.tau, cfg.log.smoothing
    ref_ns = int(min(s.t_ns[0] for s in (pose_s, cmd_s, vel_s) if s is not None))
    M = frame_matrix(lc.pose.up_axis, lc.pose.signs)
    pose = _clean_pose(path, pose_s, ref_ns, cfg, M, warn)
    cmd, cmd_bad = _clean_values(path, cmd_s, ref_ns, "log.command", warn)
    hover = cmd_s.marks["auto_hover"][cmd.keep]
    streams = {"pose": pose.t, "command": cmd.t}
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
    flags[F.near_bad(pose.t_all, pose.glitch, tg, h)] |= F.MOCAP_GLITCH
    flags[F.near_bad(pose.t_all, pose.frozen, tg, h)] |= F.MOCAP_FROZEN
    # -- states in the heading frame of the mean yaw
    _, dpos, used = _pose_states(pose, tg, h)
    pos = np.stack([np.interp(tg, pose.t, pose.p[:, i]) for i in range(3)], axis=1)
    if vel is None:  # the differentiator needs a full window; a velocity topic does not
        flags[used < MIN_WINDOW_SAMPLES] |= F.SPARSE_POSE
    psi, spread = circular_mean(yaw_of(world_attitude(pose.q, M)))
    if spread > YAW_SPREAD_WARN:
        warn(f"{path}: topic '{pose_s.topic}': yaw varies (circular std {spread:.2f} rad around {psi:.2f} rad); "
             "the heading frame assumes a constant yaw")
    Rh = rot_z(-psi)
    if vel is not None:
        dpos = np.stack([np.interp(tg, vel.t, vel.values[:, i]) for i in range(3)], axis=1)
    pos_h, vel_h = pos @ Rh.T, dpos @ Rh.T
    tilt = heading_tilts(world_attitude(nlerp(pose.q, pose.t, tg), M), psi)
    # -- commands: zero-order hold
    j = hold_index(cmd.t, tg)
    assert np.all(j >= 0), "the grid starts when every stream has data"
    U = cmd.values[j]
    if lc.exclude_auto_hover:
        flags[hover[j]] |= F.AUTO_HOVER
    n_hover = int(hover[j][keep].sum())
    if n_hover:
        warn(f"{path}: topic '{cmd_s.topic}': {n_hover} grid sample(s) hold an all-zero Twist (AR.Drone auto-hover)"
             + ("; flagged, excluded from identification" if lc.exclude_auto_hover else ""))
    X, Ud = {}, {}
    for k, a in enumerate(cfg.axes):
        ai = 0 if a == "x" else 1
        X[a] = np.stack([pos_h[:, ai], vel_h[:, ai], tilt[:, ai]], axis=1)[keep]
        Ud[a] = U[:, k][keep]
    if not all(np.all(np.isfinite(x)) for x in X.values()):
        raise LogError(f"{path}: topic '{pose_s.topic}': the resampled states contain NaN; check the mocap stream")
    interpolated = int(np.sum((bracket_span(pose.t, tg) > 1.5 * np.median(np.diff(pose.t))) & keep))
    counts = {
        "pose_messages": len(pose_s.t_ns), "command_messages": len(cmd_s.t_ns),
        "duplicates": {"pose": pose.duplicates, "command": cmd.duplicates, **({"velocity": vel.duplicates} if vel else {})},
        "dropped_nonfinite": {"pose": pose.nonfinite, "command": cmd_bad},
        "mocap_glitch_raw": int(pose.glitch.sum()), "mocap_frozen_raw": int(pose.frozen.sum()),
        "grid_dropped_in_gaps": int(dropped.sum()), "gaps": n_gaps, "interpolated": interpolated,
    }
    topics = {"pose": _topic_info(raw, pose_s, pose.t), "command": _topic_info(raw, cmd_s, cmd.t)}
    if vel_s is not None and vel is not None:
        topics["velocity"] = _topic_info(raw, vel_s, vel.t)
    start_ns = ref_ns + int(round(tg[0] * 1e9))
    source = {
        "path": str(path), "sha256": "", "format": raw.format, "declared_by": raw.declared_by, "topics": topics,
        "grid_start_unix": start_ns * 1e-9, "grid_start_ns": start_ns,
        "yaw": psi, "yaw_spread": spread, "counts": counts, "metadata": raw.metadata,
    }
    return {"t": tg[keep] - tg[0], "X": X, "U": Ud, "flags": flags[keep], "segment": segments(dropped)[keep],
            "source": source}


def _topic_info(raw: RawLog, s: Stream, t: np.ndarray) -> dict:
    tm = raw.messages[s.topic]
    return {"topic": s.topic, "type": s.msgtype, "messages": len(tm.data), "declared": tm.declared,
            "time_source": s.time_source, "rate_hz": _rate(t)}


# --------------------------------------------------------------------------- all logs


def _concatenate(parts: list[dict], cfg: Config, warnings: list[str], warn: Callable[[str], None]) -> Dataset:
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
    X = {a: np.vstack([p["X"][a] for p in parts]) for a in cfg.axes}
    U = {a: np.concatenate([p["U"][a] for p in parts]) for a in cfg.axes}
    segment = np.concatenate(segs).astype(np.int64)
    valid = flags == 0
    flagged = {name: int(np.sum((flags & bit) != 0)) for bit, name in F.FLAG_NAMES.items()}
    ds = Dataset(t=t, segment=segment, valid=valid, X=X, U=U, tau=cfg.tau, extra={"flags": flags})
    pair = ds.pair_mask()
    sign = {a: F.sign_check(X[a], U[a], pair) for a in cfg.axes}
    for a, res in sign.items():
        if res.get("ok") is False:
            warn(f"axis {a}: sign check failed (input -> tilt {res['input_to_tilt']:+.4f}, tilt -> "
                            f"acceleration {res['tilt_to_accel']:+.4f}; both should be > 0): check log.pose.signs, "
                            f"log.pose.up_axis and the sign of log.command.{a}")
    ds.meta = {
        "sources": [p["source"] for p in parts],
        "segments": segments_meta,
        "counts": {"samples": int(len(t)), "valid": int(valid.sum()), "usable_pairs": int(pair.sum()),
                   "flagged": flagged},
        "flag_bits": {name: bit for bit, name in F.FLAG_NAMES.items()},
        "sign_check": sign,
        "velocity": ({"method": "topic", "topic": cfg.log.velocity.topic} if cfg.log.velocity else
                     {"method": "centred local quadratic least squares (Savitzky-Golay on irregular times)",
                      "half_width_s": cfg.log.smoothing, "lag_s": 0.0,
                      "bandwidth_hz_3db": 1.8 / (2 * math.pi * cfg.log.smoothing)}),
        "config": {"path": cfg.path, "log_digest": cfg.section_digest("log", "tau", "axes")},
        "warnings": list(warnings),
    }
    return ds
