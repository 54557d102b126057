"""The error hierarchy every package of tbmpc raises.

Each package has its own subclass and wraps what it calls
(``raise LogError(...) from err``), so the command line can turn every user
error into one clear line and the exit code of docs/design.md §2:

* exit 2 — bad input or usage (:class:`TbmpcError` and subclasses by default);
* exit 1 — the check or the design failed (:class:`DesignError`, :class:`CheckFailed`).
"""

from __future__ import annotations


class TbmpcError(Exception):
    """A user-facing error: the message is one or two plain lines naming the file,
    key or topic and what to do.

    ``remedy`` names a remedy that is a command-line option (e.g. ``"recover"``: read a damaged
    log in recovery mode); the library never names flags, so the command line appends the
    option's wording (:mod:`tbmpc_cli.stages.remedies`)."""

    exit_code: int = 2

    def __init__(self, *args: object, remedy: str | None = None) -> None:
        super().__init__(*args)
        self.remedy = remedy


class ConfigError(TbmpcError):
    """The pipeline config is missing, unreadable or invalid."""


class ArtifactError(TbmpcError):
    """An artifact (JSON/NPZ written by a stage) is missing, tampered or malformed."""


class DesignError(TbmpcError):
    """The design is infeasible (condition (8) fails, no feasible sweep cell, ...)."""

    exit_code = 1


class CheckFailed(TbmpcError):
    """A validation check failed (replay found a violation)."""

    exit_code = 1


class Interrupted(KeyboardInterrupt):
    """SIGTERM (or another terminating signal) while a command runs: handled as Ctrl-C is, so
    temporary files are removed and worker processes stopped; the exit code is 128 + the signal."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = signum


class SetsError(TbmpcError):
    """Bad input to the set computations (exit 2): a W without the origin in its interior,
    a non-Schur A_K, an unbounded or empty set where one is needed, ..."""


class InfeasibleDesign(DesignError):
    """The design is infeasible (exit 1): condition (8) fails, X̄ or Ū is empty."""
