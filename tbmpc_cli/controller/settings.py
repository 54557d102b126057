"""The online law's settings on a tube design: :func:`controller_design`.

A :class:`tbmpc_cli.core.design.TubeDesign` from :func:`tbmpc_cli.sets.design.design_sets`
carries default online settings; this gives it those of a
:class:`tbmpc_cli.core.config.ControllerConfig` (law, offset weight T, horizon N —
the sets do not depend on it — and QP solver) and the axes it drives — no file and no pipeline config needed
(docs/design.md §3, §9). ``tbmpc export`` (:mod:`tbmpc_cli.stages.export`)
first checks the design against the pipeline config.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

from tbmpc_cli.controller import ControllerError
from tbmpc_cli.core.config import ControllerConfig
from tbmpc_cli.core.design import LAWS, SOLVERS, SolverSettings, TubeDesign
from tbmpc_cli.core.errors import DesignError


def controller_design(design: TubeDesign, controller: ControllerConfig, axes: Sequence[str] = ("x", "y"),
                      where: str = "design") -> TubeDesign:
    """``design`` with the online settings of ``controller`` for ``axes``; refuses (``DesignError``, exit 1)
    a design for which condition (8) fails and (``ControllerError``) an unknown law, solver or axis."""
    c = controller
    if not design.feasible:
        raise DesignError(f"{where}: condition (8) fails (Z ⊄ X or K Z ⊄ U); there is no controller to export")
    if c.law not in LAWS or c.solver not in SOLVERS:
        raise ControllerError(f"{where}: law {c.law!r} / solver {c.solver!r}: expected a law of {', '.join(LAWS)} "
                              f"and a solver of {', '.join(SOLVERS)}")
    axes = tuple(axes)
    if not axes or any(a not in ("x", "y") for a in axes) or len(set(axes)) != len(axes):
        raise ControllerError(f"{where}: axes {list(axes)}: expected distinct axes from [x, y]")
    solver = SolverSettings(name=c.solver, eps=c.qp_eps, max_iter=c.qp_max_iter, time_limit=c.qp_time_limit,
                            margin=c.qp_margin)
    return replace(design, axes=axes, N=int(c.N), law=c.law, T=float(c.T), solver=solver)
