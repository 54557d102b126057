"""The deployable Tube-Based MPC (docs/design.md §3): the online law's settings on a tube design
(:mod:`.settings`; the ``controller.json`` file is :mod:`tbmpc_cli.stages.export`'s), the nominal QP
of both laws in condensed form (:mod:`.condensed`), its solvers DAQP and OSQP (:mod:`.solvers`), the
online law ``TubeMPC`` (:mod:`.runtime`), the embedded C controller on DAQP (:mod:`.codegen`), the two
laws side by side (:mod:`.compare`) and the simulator policy (:mod:`.policy`).

Modules are imported lazily by their users so that ``import tbmpc_cli.controller``
stays cheap; only the error class lives here.
"""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError


class ControllerError(TbmpcError):
    """A controller artifact or export input is missing, malformed, tampered or inconsistent (exit 2)."""
