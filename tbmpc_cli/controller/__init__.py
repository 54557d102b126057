"""The deployable Tube-Based MPC (DESIGN.md §2–3): the ``controller.json``
artifact (:mod:`.artifact`), QP (10) as a sparse OSQP problem built once
(:mod:`.qp`), the online law ``TubeMPC`` (:mod:`.runtime`), the embedded C
controller (:mod:`.codegen`) and the simulator policy (:mod:`.policy`).

Modules are imported lazily by their users so that ``import tbmpc_cli.controller``
stays cheap; only the error class lives here.
"""

from __future__ import annotations

from tbmpc_cli.errors import TbmpcError


class ControllerError(TbmpcError):
    """A controller artifact or export input is missing, malformed, tampered or inconsistent (exit 2)."""
