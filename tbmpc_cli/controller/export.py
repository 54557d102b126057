"""``tbmpc export``: sets.json + config -> controller.json (+ the embedded C code)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tbmpc_cli.core.config import Config
from tbmpc_cli.controller import ControllerError
from tbmpc_cli.controller.artifact import ControllerArtifact, from_design, save_controller
from tbmpc_cli.core.errors import DesignError, TbmpcError
from tbmpc_cli.sets.design import load_sets


@dataclass
class ExportResult:
    out: Path
    art: ControllerArtifact
    c_code: Path | None = None
    c_files: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        a = self.art
        return {
            "out": str(self.out),
            "axes": list(a.axes),
            "N": a.N,
            "tau": a.tau,
            "Xbar": {"lower": a.x_lo.tolist(), "upper": a.x_hi.tolist()},
            "Ubar": {"lower": a.u_lo, "upper": a.u_hi},
            "terminal_rows": int(len(a.Xf0.h)),
            "lambda_at_origin": a.terminal_lambda(np.zeros(3)),
            "solver": asdict(a.solver),
            "c_code": str(self.c_code) if self.c_code else None,
            "c_files": len(self.c_files),
        }

    def human(self) -> str:
        a = self.art
        lines = [
            f"wrote {self.out} (axes {', '.join(a.axes)}, N = {a.N}, tau = {a.tau:g} s)",
            "X̄: " + ", ".join(f"{lo:.4f} <= {n} <= {hi:.4f}" for n, lo, hi in zip(("pos", "vel", "ang"), a.x_lo, a.x_hi)),
            f"Ū: {a.u_lo:.4f} <= u <= {a.u_hi:.4f}; terminal set X̄f(0): {len(a.Xf0.h)} rows",
            _solver_line(a),
        ]
        if self.c_code:
            lines.append(f"C code: {self.c_code} ({len(self.c_files)} files; build with `make -C {self.c_code}`)")
        return "\n".join(lines)


def _solver_line(a: ControllerArtifact) -> str:
    s = a.solver
    limit = f"time limit {s.time_limit:g} s per step (Python runtime)" if s.time_limit > 0 else "no time limit"
    if s.name == "daqp":
        return f"law {a.law}; QP solver DAQP (dual active set, exact): max_iter {s.max_iter}, {limit}"
    return f"law {a.law}; QP solver OSQP (ADMM): eps {s.eps:g}, max_iter {s.max_iter}, {limit}; no C code (DAQP only)"


def export_controller(
    sets_path: str | Path, cfg: Config, out: str | Path, c_code: str | Path | None = None
) -> ExportResult:
    """Assemble the controller from ``sets.json`` and the config and write it (and the C code).
    Nothing is written when any input is refused."""
    try:
        design = load_sets(sets_path)
    except DesignError:
        raise
    except TbmpcError as err:
        raise ControllerError(f"{err}; rerun tbmpc sets") from err
    art = from_design(design, cfg, where=str(sets_path))
    files: list[str] = []
    if c_code is not None:
        from tbmpc_cli.controller.codegen import REFUSE_SOLVER, generate_c_code

        if art.solver.name != "daqp":
            raise ControllerError(f"{cfg.path or 'config'}: key 'controller.solver' is {art.solver.name}: "
                                  f"{REFUSE_SOLVER}; set it to daqp or export without --c-code")

        files = generate_c_code(art, c_code)
    inputs = [sets_path] + ([cfg.path] if cfg.path and Path(cfg.path).is_file() else [])
    save_controller(out, art, inputs)
    return ExportResult(out=Path(out), art=art, c_code=Path(c_code) if c_code else None, c_files=files)
