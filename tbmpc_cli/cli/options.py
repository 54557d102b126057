"""Parsing of the identification commands' option values (text -> numbers; errors exit 2)."""

from __future__ import annotations

from tbmpc_cli.core.config import MAX_SWEEP_COUNT
from tbmpc_cli.ident.errors import IdentError


def parse_margin(text: str | None) -> tuple[float, float, float] | None:
    """``--inflate m`` or ``--inflate m_pos,m_vel,m_tilt``."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise IdentError(f"--inflate {text!r}: expected a number or three comma-separated numbers (position,velocity,tilt)") from None
    if len(vals) == 1:
        vals = vals * 3
    if len(vals) != 3 or not all(v >= 0 and v == v and v != float("inf") for v in vals):
        raise IdentError(f"--inflate {text!r}: expected one or three finite margins >= 0")
    return (vals[0], vals[1], vals[2])


def parse_grid(text: str | None, name: str) -> list[float] | None:
    """``LO,HI,N``: N values from LO to HI inclusive."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise IdentError(f"--{name}-grid {text!r}: expected LO,HI,N (e.g. 0.90,0.99,20)") from None
    if not (0 <= lo <= hi <= 1 and n >= 1 and (n > 1 or lo == hi)):
        raise IdentError(f"--{name}-grid {text!r}: needs 0 <= LO <= HI <= 1 and N >= 1 (N = 1 needs LO = HI)")
    if n > MAX_SWEEP_COUNT:
        raise IdentError(f"--{name}-grid {text!r}: N = {n} is above {MAX_SWEEP_COUNT} values per axis (MAX_SWEEP_COUNT)")
    return [lo] if n == 1 else [lo + (hi - lo) * i / (n - 1) for i in range(n)]
