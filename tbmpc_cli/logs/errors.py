"""Errors of the log layer (reading and writing flight logs)."""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError


class LogError(TbmpcError):
    """A flight log is unreadable, corrupt, truncated or does not match the config (exit 2).

    The message names the file and, where it applies, the topic, and says what to do.
    """
