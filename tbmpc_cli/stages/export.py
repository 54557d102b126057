"""``tbmpc export``: sets.json + config -> ``controller.json`` (schema ``tbmpc.controller/3``) and the C code.

``controller.json`` holds the tube design of ``sets.json`` and the online
law's settings (axes, law, T, solver; keys in :mod:`.design_file`). With the
precision ``float32`` (``--precision`` or the config's ``controller.c_precision``)
the design is that of W enlarged for the float32 C law's rounding
(:func:`tbmpc_cli.controller.precision.float32_design`, docs/design.md §3, C code)
and the key ``c_code`` states δ, the W it used and what it cost. Its one
writer is :func:`save_controller`, its one loader :func:`load_controller`,
which refuses a file without its checksum or of an older schema (naming the
change) and re-verifies the design's math.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tbmpc_cli.controller import ControllerError
from tbmpc_cli.controller.settings import controller_design
from tbmpc_cli.controller.codegen import c_sources
from tbmpc_cli.core.artifacts import atomic_path, load_json_artifact, write_json_artifact
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.design import PRECISIONS, TubeDesign
from tbmpc_cli.core.errors import DesignError, TbmpcError
from tbmpc_cli.sets.design import constraint_sets
from tbmpc_cli.stages.design_file import check_design, design_from, design_payload
from tbmpc_cli.stages.sets import load_sets

SCHEMA = "tbmpc.controller/3"
#: earlier schemas, refused with a message naming what changed
OLD_SCHEMAS = {
    "tbmpc.controller/1": "before the tracking law (Ω_t, M_θ, T) and the DAQP solver",
    "tbmpc.controller/2": "before controller.json held the whole design of sets.json (condition (8), Z's axis supports)",
}


def save_controller(path: str | Path, d: TubeDesign, inputs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Write ``controller.json`` atomically; return the document written.

    Checked first: the design's consistency and the online law's settings
    (:func:`.design_file.check_design`), not its math again — ``d`` comes from
    :func:`load_sets`, which re-verified it, or from
    :func:`tbmpc_cli.sets.design.design_sets`, which computed it, and only the
    law's settings have changed since; :func:`load_controller` re-verifies the math.
    """
    check_design(d, str(path), ControllerError)
    return write_json_artifact(path, SCHEMA, design_payload(d, with_law=True), inputs)


def load_controller(path: str | Path) -> TubeDesign:
    """Load and check ``controller.json`` (``inputs``: its provenance); every problem is a
    :class:`ControllerError` naming file and key."""
    try:
        doc = load_json_artifact(path, [SCHEMA, *OLD_SCHEMAS])
        if doc.schema in OLD_SCHEMAS:
            raise ControllerError(f"{path}: schema '{doc.schema}' was written by an earlier tbmpc "
                                  f"({OLD_SCHEMAS[doc.schema]}); this version reads '{SCHEMA}': "
                                  "export the controller again (tbmpc export) from a sets.json of this version")
        if "checksum" not in doc:
            raise ControllerError(f"{path}: missing key 'checksum'; a controller must be written by tbmpc export")
        return design_from(doc, with_law=True)
    except ControllerError:
        raise
    except TbmpcError as err:  # ArtifactError / SetsError of the frame: already names file and key
        raise ControllerError(str(err)) from err


def _same(a: Any, b: Any, tol: float = 1e-9) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.size == b.size and bool(np.all(np.abs(a.ravel() - b.ravel()) <= tol * (1 + np.abs(b.ravel()))))


def generate_c_code(art: TubeDesign, folder: str | Path) -> list[str]:
    """Write the embedded C controller of ``art`` (:func:`tbmpc_cli.controller.codegen.c_sources`) into
    ``folder``, atomically, replacing an older folder; return the relative paths written. Nothing is
    written when the controller is refused (:class:`ControllerError`)."""
    files = c_sources(art)
    target = Path(folder)
    if target.exists() and not target.is_dir():
        raise ControllerError(f"{target}: exists and is not a directory; choose another --c-code folder")
    try:
        with atomic_path(target, directory=True) as tmp:
            for rel, data in files.items():
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                (tmp / rel).write_bytes(data)
    except OSError as err:
        raise ControllerError(f"{target}: cannot write the C code ({err})") from err
    return list(files)


def design_for_config(design: TubeDesign, cfg: Config, where: str = "sets.json") -> TubeDesign:
    """The controller of ``design`` for the pipeline config (N, τ, axes and the solver settings come
    from ``cfg.controller``).

    Refuses (``ControllerError``, exit 2) a design made with another τ, K, Q, R
    or other constraints than the config, and (``DesignError``, exit 1, by
    :func:`tbmpc_cli.controller.settings.controller_design`) a design for which
    condition (8) fails.
    """
    c = cfg.controller
    cfg_name = cfg.path or "config"
    tau = float(design.tau)
    if abs(tau - cfg.tau) > 1e-12:  # A, B (and so every set) are for the design's sampling period
        raise ControllerError(f"{where}: key 'tau' is {tau:g} s but {cfg_name} key 'tau' is {cfg.tau:g} s; "
                              "rerun tbmpc identify and tbmpc sets with this config")
    checks = {"K": (design.K, c.K), "Q": (np.diag(np.asarray(design.Q, dtype=float)), c.Q), "R": (design.R, c.R)}
    for key, (found, want) in checks.items():
        if not _same(found, want):
            raise ControllerError(
                f"{where}: was designed with {key} = {np.asarray(found).ravel().tolist()} but {cfg_name} "
                f"key 'controller.{key}' is {np.asarray(want, dtype=float).ravel().tolist()}; rerun tbmpc sets with this config"
            )
    require_config_constraints(design, cfg, where)
    return controller_design(design, c, tuple(cfg.axes), where)


def require_config_constraints(design: TubeDesign, cfg: Config, where: str) -> None:
    """Refuse (``ControllerError``, exit 2) a design whose X, U are not the config's ``constraints``, by
    support values of the config's box rows (a consistent, re-signed file for other constraints is what
    no re-verification of the file alone can catch)."""
    X_cfg, U_cfg, _, _ = constraint_sets(cfg.constraints)
    if not (_same(design.X.support(X_cfg.H), X_cfg.h) and _same(design.U.support(U_cfg.H), U_cfg.h)):
        raise ControllerError(
            f"{where}: keys 'X', 'U' (its constraint sets) differ from {cfg.path or 'config'} key 'constraints'; "
            "rerun tbmpc sets and tbmpc export with this config, or replay with the config it was made with"
        )


@dataclass
class ExportResult:
    out: Path
    art: TubeDesign
    c_code: Path | None = None
    c_files: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        a = self.art
        cc = a.c_code
        prec = {"precision": cc.precision if cc else "float64"}
        if cc is not None and cc.precision == "float32":
            prec.update(delta=cc.delta, delta_measured=cc.delta_measured, delta_verified=cc.delta_verified,
                        samples=cc.samples, eta=np.asarray(cc.eta).tolist(), cost=cc.cost, margin=a.solver.margin)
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
            "c_precision": prec,
        }

    def human(self) -> str:
        a = self.art
        lines = [
            f"wrote {self.out} (axes {', '.join(a.axes)}, N = {a.N}, tau = {a.tau:g} s)",
            "X̄: " + ", ".join(f"{lo:.4f} <= {n} <= {hi:.4f}" for n, lo, hi in zip(("pos", "vel", "ang"), a.x_lo, a.x_hi)),
            f"Ū: {a.u_lo:.4f} <= u <= {a.u_hi:.4f}; terminal set X̄f(0): {len(a.Xf0.h)} rows",
            _solver_line(a),
        ]
        cc = a.c_code
        if cc is not None and cc.precision == "float32":
            c64, c32 = cc.cost["float64"], cc.cost["float32"]
            lines.append(
                f"float32 C law: |u32 − u64| <= delta {cc.delta:.3g} ({cc.delta_factor:g} × {cc.delta_measured:.3g}, the "
                f"largest of {cc.samples} sampled states and waypoints; {cc.delta_verified:.3g} on this design); W "
                f"enlarged by B·[−delta, delta] and the nominal rounding; cost: X̄ position "
                f"[{c64['Xbar']['lower'][0]:.4f}, {c64['Xbar']['upper'][0]:.4f}] -> [{c32['Xbar']['lower'][0]:.4f}, "
                f"{c32['Xbar']['upper'][0]:.4f}], waypoints [{c64['waypoints'][0]:.4f}, {c64['waypoints'][1]:.4f}] -> "
                f"[{c32['waypoints'][0]:.4f}, {c32['waypoints'][1]:.4f}], QP margin {a.solver.margin:g}")
        if self.c_code:
            lines.append(f"C code: {self.c_code} ({len(self.c_files)} files; build with `make -C {self.c_code}`)")
        return "\n".join(lines)


def _solver_line(a: TubeDesign) -> str:
    s = a.solver
    limit = f"time limit {s.time_limit:g} s per step (Python runtime)" if s.time_limit > 0 else "no time limit"
    if s.name == "daqp":
        return f"law {a.law}; QP solver DAQP (dual active set, exact): max_iter {s.max_iter}, {limit}"
    return f"law {a.law}; QP solver OSQP (ADMM): eps {s.eps:g}, max_iter {s.max_iter}, {limit}; no C code (DAQP only)"


def export_precision(cfg: Config, precision: str | None) -> str:
    """The C law's precision: ``precision`` (the command line) or the config's ``controller.c_precision``
    (``float64`` without it); refused (``ControllerError``, exit 2) when it is not one of PRECISIONS."""
    prec = precision if precision is not None else getattr(cfg.controller, "c_precision", "float64")
    if prec not in PRECISIONS:
        raise ControllerError(f"precision {prec!r}: expected one of {', '.join(PRECISIONS)} "
                              "(--precision or controller.c_precision)")
    return prec


def export_controller(
    sets_path: str | Path, cfg: Config, out: str | Path, c_code: str | Path | None = None,
    precision: str | None = None, progress: Any = None,
) -> ExportResult:
    """Assemble the controller from ``sets.json`` and the config and write it (and the C code).
    ``precision`` (:func:`export_precision`): with ``float32`` the design is recomputed from W enlarged
    for the float32 law's rounding (module docstring; needs a C compiler to measure δ). Nothing is written
    when any input is refused."""
    try:
        design = load_sets(sets_path)
    except DesignError:
        raise
    except TbmpcError as err:
        raise ControllerError(f"{err}; rerun tbmpc sets") from err
    art = design_for_config(design, cfg, where=str(sets_path))
    prec = export_precision(cfg, precision)
    if prec == "float32":
        from tbmpc_cli.controller.precision import float32_design

        if art.solver.name != "daqp":
            raise ControllerError(f"{cfg.path or 'config'}: key 'controller.solver' is {art.solver.name}: the float32 "
                                  "C law is DAQP's; set it to daqp or export in float64")
        art, _ = float32_design(art, cfg.controller, cfg.constraints, cfg.sets, tuple(cfg.axes), progress=progress)
    files: list[str] = []
    if c_code is not None:
        from tbmpc_cli.controller.codegen import REFUSE_SOLVER

        if art.solver.name != "daqp":
            raise ControllerError(f"{cfg.path or 'config'}: key 'controller.solver' is {art.solver.name}: "
                                  f"{REFUSE_SOLVER}; set it to daqp or export without --c-code")

        files = generate_c_code(art, c_code)
    inputs = [sets_path] + ([cfg.path] if cfg.path and Path(cfg.path).is_file() else [])
    save_controller(out, art, inputs)
    return ExportResult(out=Path(out), art=art, c_code=Path(c_code) if c_code else None, c_files=files)
