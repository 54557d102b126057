"""Errors of the plants of a controlled flight (``tbmpc_cli.plants``)."""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError


class PlantError(TbmpcError):
    """A plant cannot be set up or reached as asked (unknown vehicle or wind, bad address, no
    autopilot answering, RotorPy not installed): exit 2."""


class SafetyStop(TbmpcError):
    """The flight was stopped by a safety check — a stale, lagging, garbled or lost link, a NaN in
    the state, a state outside X — after the hover set-point was sent (exit 1). ``reason`` is a
    short key (``stale``, ``nan``, ``outside_X``, ``link``), ``t`` the flight time of the stop."""

    exit_code = 1

    def __init__(self, message: str, *, reason: str, t: float = float("nan")) -> None:
        super().__init__(message)
        self.reason = reason
        self.t = t
