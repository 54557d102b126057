"""Time handling: clean streams, the uniform τ grid, gaps and segments, zero-order hold.

* Times are int64 nanoseconds in the log and become float seconds relative to a
  per-log integer reference (no precision lost to 1.7e9-second epochs).
* Clean: a stream whose time goes backwards is an error (naming the topic and the
  message); exact duplicates (the same time twice) are dropped, the first kept.
* Grid (docs/design.md §5): starts at the first time at which every required stream has
  data, steps by τ, ends at the last time every stream has data.
* Gaps: consecutive samples of a stream further apart than ``log.gap``; grid
  samples strictly inside a gap are dropped and a new segment starts after them.
* Zero-order hold: U at grid time t is the last command with time ≤ t (+1 µs, so a
  command stamped exactly on a grid time despite float rounding reproduces it exactly).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tbmpc_cli.core.config import check_grid_length
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.extract import Stream

HOLD_TOLERANCE = 1e-6


@dataclass
class Timed:
    """A cleaned stream: ``t`` (n,) float seconds from the reference, ``values`` (n, k), ``keep``
    (indices into the original stream), ``duplicates`` dropped."""

    t: np.ndarray
    values: np.ndarray
    keep: np.ndarray
    duplicates: int


def clean(path: Path, s: Stream, ref_ns: int, key: str) -> Timed:
    d = np.diff(s.t_ns)
    back = np.flatnonzero(d < 0)
    if len(back):
        i = int(back[0]) + 1
        hint = ("set log.time: log to use the receive times instead" if s.time_source == "header"
                else "the log is out of order; re-record or re-sort it")
        raise LogError(f"{path}: topic '{s.topic}' ({key}): {s.time_source} time goes backwards by "
                       f"{-d[i - 1] * 1e-9:.6f} s at message {i} ({len(back)} time(s) in all); {hint}")
    keep = np.concatenate([[0], np.flatnonzero(d > 0) + 1]) if len(s.t_ns) else np.zeros(0, dtype=int)
    t = (s.t_ns[keep] - ref_ns) * 1e-9
    return Timed(t, s.values[keep], keep, int(len(s.t_ns) - len(keep)))


def make_grid(path: Path, streams: dict[str, np.ndarray], tau: float) -> np.ndarray:
    """Grid times from the latest start to the earliest end of the ``streams`` (key -> times)."""
    start = max(float(t[0]) for t in streams.values())
    end = min(float(t[-1]) for t in streams.values())
    if end - start < 2 * tau:
        spans = ", ".join(f"{k}: {t[0]:.3f}..{t[-1]:.3f} s" for k, t in streams.items())
        raise LogError(f"{path}: the required streams overlap for {max(end - start, 0):.3f} s only ({spans}); "
                       "nothing to resample: check the topics and the time source (log.time)")
    check_grid_length(end - start, tau, str(path))  # before allocating: tau against the log's span
    n = int(np.floor((end - start) / tau + 1e-9)) + 1
    return start + tau * np.arange(n)


def in_gap(t_src: np.ndarray, t: np.ndarray, gap: float) -> np.ndarray:
    """(m,) bool: grid time t lies strictly inside an interval between consecutive samples longer than ``gap``."""
    j = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, max(len(t_src) - 2, 0))
    if len(t_src) < 2:
        return np.ones(len(t), dtype=bool)
    span = t_src[j + 1] - t_src[j]
    return (span > gap) & (t > t_src[j]) & (t < t_src[j + 1])


def bracket_span(t_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(m,) length of the interval between the samples bracketing each t."""
    j = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, len(t_src) - 2)
    return t_src[j + 1] - t_src[j]


def hold_index(t_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the last sample with time ≤ t (zero-order hold); −1 before the first."""
    return np.searchsorted(t_src, t + HOLD_TOLERANCE, side="right") - 1


def segments(dropped: np.ndarray) -> np.ndarray:
    """Segment id per grid sample (the dropped ones included): a new id after every dropped run."""
    starts = ~dropped & np.concatenate([[False], dropped[:-1]])
    return np.cumsum(starts)


def near(mask: np.ndarray, radius: int) -> np.ndarray:
    """Samples within ``radius`` samples of a True in ``mask`` or of either end of the array."""
    padded = np.concatenate([np.ones(radius, bool), mask, np.ones(radius, bool)])
    c = np.concatenate([[0], np.cumsum(padded)])
    n = len(mask)
    idx = np.arange(n) + radius
    return (c[idx + radius + 1] - c[idx - radius]) > 0
