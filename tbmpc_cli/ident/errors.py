"""The error class of the identification package (exit 2: bad or unusable input data)."""

from __future__ import annotations

from tbmpc_cli.core.errors import DesignError, TbmpcError


class IdentError(TbmpcError):
    """The data cannot identify the model: too few samples, no excitation, all samples flagged,
    inconsistent τ or axes, or an unreadable disturbance artifact."""


class NoFeasibleCell(DesignError):
    """No (α, β) of the sweep grid gives a design satisfying condition (8) (exit 1)."""
