"""Errors of the invariant-set engine."""

from __future__ import annotations

from tbmpc_cli.errors import DesignError, TbmpcError


class SetsError(TbmpcError):
    """Bad input to the set computations (exit 2): a W without the origin in its interior,
    a non-Schur A_K, an unbounded or empty set where one is needed, ..."""


class InfeasibleDesign(DesignError):
    """The design is infeasible (exit 1): condition (8) fails, X̄ or Ū is empty."""
