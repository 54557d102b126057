"""Errors of the flight simulator."""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError


class SimError(TbmpcError):
    """The simulation cannot run as asked (bad scenario, missing controller, inconsistent rates): exit 2."""
