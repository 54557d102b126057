"""Errors of the replay stage."""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError


class ReplayError(TbmpcError):
    """A validation log or controller that cannot be replayed (exit 2)."""
