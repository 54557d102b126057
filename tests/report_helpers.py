"""Shared set-ups of the figure and report tests (not a conftest): a short validation flight of
the paper's system under TubeMPC on the linear model X⁺ = A X + B U + W, with W_k drawn inside W,
turned into the AxisTraces a replay produces."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

import controller_helpers as ch
from tbmpc_cli import TubeMPC
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.replay.data import AxisTrace

#: waypoints per axis (switch every SWITCH steps), the paper's "references close to one another"
WAYPOINTS = {"x": [0.0, 0.3, 0.6, 0.9], "y": [0.0, 0.25, 0.5, 0.25]}
STEPS = 240
SWITCH = 60


def closed_loop(art: TubeDesign, axis: str, seed: int, steps: int = STEPS, kick: dict[int, np.ndarray] | None = None) -> AxisTrace:
    """Fly ``steps`` steps from rest at the first waypoint; W_k a random convex combination of W's
    vertices (plus ``kick[k]`` at chosen steps). Returns the trace with the real disturbances."""
    rng = np.random.default_rng(seed)
    V = art.W.vertices
    ctl = TubeMPC(art, axis=axis)
    refs = WAYPOINTS[axis]
    x = np.array([refs[0], 0.0, 0.0])
    ctl.reset(x, reference=refs[0])
    X = np.empty((steps, 3))
    U = np.empty(steps)
    Xbar = np.empty((steps, 3))
    Ubar = np.empty(steps)
    ref = np.empty(steps)
    for k in range(steps):
        if k and k % SWITCH == 0:
            ctl.set_reference(refs[(k // SWITCH) % len(refs)])
        X[k] = x
        Xbar[k] = ctl.nominal_state
        ref[k] = ctl.reference
        U[k] = ctl.step(x)
        Ubar[k] = ctl.nominal_input
        w = rng.dirichlet(np.ones(len(V)) * 0.02) @ V  # spread out to W's boundary
        if kick and k in kick:
            w = w + kick[k]
        x = art.A @ x + art.B[:, 0] * U[k] + w
    W_meas = X[1:] - X[:-1] @ art.A.T - U[:-1, None] * art.B[:, 0]
    return AxisTrace(
        t=np.arange(steps) * art.tau, X=X, U=U, Xbar=Xbar, Ubar=Ubar, reference=ref,
        controlled=np.ones(steps, bool), checked=np.ones(steps, bool), W_meas=W_meas, W_k=np.arange(steps - 1),
    )


@functools.lru_cache(maxsize=None)
def flight() -> tuple[TubeDesign, dict[str, AxisTrace]]:
    art = ch.paper_controller()
    # no wall-clock limit on the QP: the flight must not depend on the machine's load (as in the guarantee test)
    art.solver = dataclasses.replace(art.solver, time_limit=0.0)
    return art, {"x": closed_loop(art, "x", seed=11), "y": closed_loop(art, "y", seed=12)}


def sections_of(traces: dict[str, AxisTrace], art: TubeDesign, tol: float = 1e-9) -> dict[str, dict]:
    """The four replay sections computed here, independently of tbmpc_cli.replay.checks: W and X by
    their faces, Z by exact membership (LP over its generators), U by its bound."""
    Z = art.mrpi
    out = {}
    u_max = float(art.U.h[0])
    for name in ("disturbance", "tube", "state_constraints", "input_constraints"):
        total, inside, worst, events = 0, 0, 0.0, []
        for axis, tr in traces.items():
            if name == "disturbance":
                pts, ks = tr.W_meas, tr.W_k
                exc = np.max(pts @ art.W.H.T - art.W.h, axis=1)
                ok = art.W.contains(pts, tol=tol)
            elif name == "tube":
                pts, ks = tr.tube_error, np.arange(len(tr.t))
                ok = Z.contains(pts, tol=tol)
                exc = np.where(ok, 0.0, np.max(pts @ art.Z.H.T - art.Z.h, axis=1))
            elif name == "state_constraints":
                pts, ks = tr.X, np.arange(len(tr.t))
                exc = np.max(pts @ art.X.H.T - art.X.h, axis=1)
                ok = exc <= tol
            else:
                ks = np.arange(len(tr.t))
                exc = np.abs(tr.U) - u_max
                ok = exc <= tol
            total += len(ks)
            inside += int(np.sum(ok))
            for i in np.flatnonzero(~np.asarray(ok)):
                events.append({"axis": axis, "k": int(ks[i]), "t": float(tr.t[ks[i]]), "excess": float(max(exc[i], 0.0))})
                worst = max(worst, float(exc[i]))
        out[name] = {"total": total, "inside": inside, "max_excess": worst, "events": events}
    return out


def series_of(tr: AxisTrace) -> dict[str, object]:
    """``series`` of replay.json as tbmpc replay writes it (tbmpc_cli/stages/replay.py): the arrays of
    the trace, X̄, Ū and the reference 0 where not controlled (JSON has no NaN)."""
    zero = lambda a: np.nan_to_num(np.asarray(a, dtype=float), nan=0.0).tolist()  # noqa: E731
    return {"t": tr.t.tolist(), "X": tr.X.tolist(), "U": tr.U.tolist(), "Xbar": zero(tr.Xbar), "Ubar": zero(tr.Ubar),
            "reference": zero(tr.reference), "controlled": tr.controlled.tolist(), "checked": tr.checked.tolist(),
            "W_meas": tr.W_meas.tolist(), "W_k": tr.W_k.tolist()}


def write_build(folder, *, kick: dict[int, np.ndarray] | None = None, optional: bool = True) -> dict[str, object]:
    """A build directory as the pipeline leaves it: sets.json, controller.json, replay.json (the
    four sections of the flight above), figures/ and — with ``optional`` — model.json,
    disturbance.json, sweep.json and heatmap.png. Returns what was written and the flight."""
    from pathlib import Path

    import paper
    from tbmpc_cli.core.artifacts import write_json_artifact
    from tbmpc_cli.stages.export import save_controller
    from tbmpc_cli.stages.hull import save_disturbance
    from tbmpc_cli.core.model import LinearModel
    from tbmpc_cli.stages.identify import save_model
    from tbmpc_cli.stages.figures import draw_figures, save_figure
    from tbmpc_cli.replay.figures import _new_figure
    from tbmpc_cli.stages.sets import save_sets

    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    design = ch.paper_design()
    art, traces = flight()
    if kick:
        traces = dict(traces)
        traces["x"] = closed_loop(art, "x", seed=11, kick=kick)
    if optional:
        save_model(root / "model.json", LinearModel(tau=paper.TAU, A=paper.A, B=paper.B, alpha=0.97, beta=0.97,
                                                    n_samples=400, residual_rms=np.array([0.001, 0.006, 0.004])))
        save_disturbance(root / "disturbance.json", design.W, 400, {"n_vertices": len(design.W.vertices)},
                         inputs=[root / "model.json"])
    save_sets(root / "sets.json", design, inputs=[root / "model.json"] if optional else [])
    save_controller(root / "controller.json", art, inputs=[root / "sets.json"])
    secs = sections_of(traces, art)
    write_json_artifact(root / "replay.json", "tbmpc.replay/1",
                        {**secs, "tolerance": 1e-9, "log": "validation.mcap", "axes": list(traces),
                         "series": {a: series_of(tr) for a, tr in traces.items()},
                         "ok": all(s["inside"] == s["total"] for s in secs.values()),
                         "nominal": {"source": "logged", "rebuild_max_diff": 3e-13}},
                        inputs=[root / "controller.json"])
    figs = draw_figures(traces, art, root / "figures")
    if optional:
        grid = [0.96, 0.97, 0.98]
        cells = [{"alpha": a, "beta": b, "A": paper.A.tolist(), "B": paper.B.tolist(),
                  "z_position_width": 1.0 + abs(a - 0.97) + abs(b - 0.97), "feasible": not (a == 0.98 and b == 0.98)}
                 for a in grid for b in grid]
        write_json_artifact(root / "sweep.json", "tbmpc.sweep/1", {"cells": cells, "best": {"alpha": 0.97, "beta": 0.97}})
        fig = _new_figure((3, 2))
        fig.add_subplot().imshow(np.array([[c["z_position_width"] for c in cells]]).reshape(3, 3))
        save_figure(fig, root / "heatmap.png")
    return {"root": root, "art": art, "traces": traces, "sections": secs, "figures": figs}
