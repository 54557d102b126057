"""The float32 C law (docs/design.md §3, *C code*): exported from the demo's design with
``precision="float32"``, its rounding inside the tube, flown in the loop against adversarial W.

* the export states δ (≥ 2 × the largest |u₃₂ − u₆₄| of its sample, ≥ the re-measured one), η̄, the W it
  used (⊇ W_data ⊕ B [−δ, δ] ⊕ [−η̄, η̄]) and what it cost in X̄ and the waypoint range; the loader
  refuses the key edited;
* the float32 C driver flies far waypoint jumps with the plant pushed by the worst vertex of the
  identified W at every step: X, U and the tube Z hold at every step, no fallback, and at every step
  |u₃₂ − u₆₄| ≤ δ, u₆₄ being the double law (the Python runtime) at the C law's own nominal state;
* the static build (no heap) links without malloc or free (nm), and in double precision equals the
  heap build bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import controller_helpers as h
import test_controller_codegen as tc
from tbmpc_cli import TubeMPC
from tbmpc_cli.controller import ControllerError
from tbmpc_cli.controller.codegen import plan_check_error
from tbmpc_cli.controller.condensed import condense_design
from tbmpc_cli.controller.precision import contains_enlargement, input_rounding, nominal_rounding
from tbmpc_cli.core.config import load_config
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.stages.export import export_controller, generate_c_code, load_controller

CC, MAKE = tc.CC, tc.MAKE
DEMO = h.ROOT / "build" / "demo"
CONFIG = h.ROOT / "pipelines" / "ardrone2.yaml"
pytestmark = [
    pytest.mark.skipif(CC is None or MAKE is None, reason="needs a C compiler and make"),
    pytest.mark.skipif(not (DEMO / "sets.json").is_file(), reason="needs the demo's design: run `make demo` first"),
]


@pytest.fixture(scope="module")
def f32(tmp_path_factory) -> tuple[TubeDesign, Path, Path]:
    """The float32 controller of the demo's sets.json, exported with its C code and built."""
    root = tmp_path_factory.mktemp("f32")
    out = root / "controller.json"
    export_controller(DEMO / "sets.json", load_config(CONFIG), out, root / "c", precision="float32")
    tc.make(root / "c")
    return load_controller(out), out, root / "c"


def test_export_states_delta_the_w_it_used_and_its_cost(f32):
    art, path, folder = f32
    c = art.c_code
    assert c is not None and c.precision == "float32"
    assert c.delta >= 2.0 * c.delta_measured > 0 and c.delta_verified <= c.delta and c.samples >= 1000
    assert c.delta >= input_rounding(art) and np.all(c.eta >= nominal_rounding(art))
    # W ⊇ W_data ⊕ B [−δ, δ] ⊕ [−η̄, η̄], and strictly larger than W_data along B
    assert contains_enlargement(art.W, c.W_data, art.B, c.delta, c.eta) <= 1e-12
    b = art.B[:, 0] / np.linalg.norm(art.B[:, 0])
    assert art.W.support(b) >= c.W_data.support(b) + 0.99 * c.delta * np.linalg.norm(art.B[:, 0])
    # the cost: X̄ and the waypoint range of the float64 design contain the float32 ones
    c64, c32 = c.cost["float64"], c.cost["float32"]
    np.testing.assert_allclose(c32["Xbar"]["lower"], art.x_lo, rtol=0, atol=1e-12)
    assert np.all(np.array(c32["Xbar"]["lower"]) > c64["Xbar"]["lower"])
    assert np.all(np.array(c32["Xbar"]["upper"]) < c64["Xbar"]["upper"])
    assert c64["waypoints"][0] < c32["waypoints"][0] < c32["waypoints"][1] < c64["waypoints"][1]
    # the QP's margin leaves the float32 check its rounding bound three times
    assert art.solver.margin >= 3 * plan_check_error(art, condense_design(art))
    text = (folder / "tbmpc_data.h").read_text()
    assert "#define TBMPC_FLOAT32 1" in text and "#define TBMPC_STATIC_DEFAULT 1" in text
    assert "static const float TBMPC_H[" in text and "static const double TBMPC_H[" not in text
    assert "-DDAQP_SINGLE_PRECISION" in (folder / "tbmpc_config.mk").read_text()


@pytest.mark.parametrize("edit", ["halve delta", "shrink eta", "grow W_data", "cost"])
def test_loader_refuses_an_edited_c_code(f32, tmp_path, edit):
    from tbmpc_cli.core.artifacts import write_json_artifact
    from tbmpc_cli.stages.export import SCHEMA

    _, path, _ = f32
    doc = json.loads(path.read_text())
    cc = doc["c_code"]
    if edit == "halve delta":
        cc["delta"] = cc["delta_measured"]
    elif edit == "shrink eta":
        cc["eta"] = [0.0, 0.0, 0.0]
    elif edit == "grow W_data":
        cc["W_data"]["vertices"] = (1.05 * np.array(cc["W_data"]["vertices"])).tolist()
        cc["W_data"]["h"] = (1.05 * np.array(cc["W_data"]["h"])).tolist()
    else:
        cc["cost"]["float32"]["waypoints"][1] += 0.01
    body = {k: v for k, v in doc.items() if k not in ("schema", "created_by", "inputs", "checksum")}
    out = tmp_path / "edited.json"
    write_json_artifact(out, SCHEMA, body, [])
    with pytest.raises(ControllerError, match="c_code"):
        load_controller(out)


class Pipe:
    """The driver as a subprocess, one command and one answer line at a time."""

    def __init__(self, exe: Path, axis: str = "x"):
        self.p = subprocess.Popen([str(exe), axis], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)

    def __call__(self, cmd: str) -> list[str]:
        assert self.p.stdin and self.p.stdout
        self.p.stdin.write(cmd + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().split()

    def close(self) -> None:
        assert self.p.stdin
        self.p.stdin.close()
        assert self.p.wait(timeout=30) == 0


def fly(art: TubeDesign, drive, steps: int, seed: int) -> dict[str, np.ndarray]:
    """The C law in the loop (``drive``: a command -> its answer): far waypoint jumps every 60 steps
    (edge to edge, then anywhere), the plant X⁺ = A X + B U + w with w the vertex of the identified W
    (W_data) pushing hardest toward the closest face of X. Returns per step x, u, X̄_k, r, fallback,
    tube_excess, clipped."""
    W = art.c_code.W_data if art.c_code else art.W
    lo, hi = art.waypoint_range
    rng = np.random.default_rng(seed)
    x = np.array([0.5 * (lo + hi), 0.0, 0.0])
    r = float(x[0])
    assert drive("reset %r %r %r %r" % (*map(float, x), r))[1] == "0"
    xb = x.copy()
    out: dict[str, list] = {k: [] for k in ("x", "u", "xbar", "r", "fallback", "excess", "clipped")}
    for k in range(steps):
        if k % 60 == 59:
            j = k // 60
            r = [lo + 0.002 * (hi - lo), hi - 0.002 * (hi - lo)][j % 2] if j % 3 else float(rng.uniform(lo, hi))
            assert drive("ref %r" % r)[1] == "0"
        ln = drive("step %r %r %r" % tuple(map(float, x)))
        assert ln[1] == "0", ln
        u = float(ln[2])
        for key, v in (("x", x.copy()), ("u", u), ("xbar", xb.copy()), ("r", r), ("fallback", int(ln[7])),
                       ("excess", float(ln[11])), ("clipped", int(ln[10]))):
            out[key].append(v)
        xb = np.array([float(v) for v in ln[4:7]])
        x_next = art.A @ x + art.B[:, 0] * u
        i = int(np.argmin((art.X.h - art.X.H @ x_next) / art.X.h))
        x = x_next + W.vertices[np.argmax(W.vertices @ art.X.H[i])]
    return {k: np.array(v) for k, v in out.items()}


def test_float32_c_in_the_loop_keeps_x_u_and_the_tube_and_agrees_within_delta(f32):
    art, _, folder = f32
    pipe = Pipe(folder / "tbmpc_driver")
    try:
        run = fly(art, pipe, 1500, seed=11)
    finally:
        pipe.close()
    x, u, xb = run["x"], run["u"], run["xbar"]
    # the manoeuvre is not trivial: the nominal state crossed most of the range and the input rode Ū
    lo, hi = art.waypoint_range
    assert np.ptp(xb[:, 0]) > 0.9 * (hi - lo) and np.abs(u).max() > 0.95 * art.u_hi
    # X, U and the tube, at every step
    assert np.max(x @ art.X.H.T - art.X.h) <= 0.0
    assert np.all(np.abs(u) <= art.U.h[0]) and run["clipped"].sum() == 0
    e = x - xb
    assert np.max(e @ art.Z.H.T - art.Z.h) <= 1e-12 and np.all(run["excess"] == 0.0)
    assert np.max(xb @ art.Xbar.H.T - art.Xbar.h) <= 0.0  # the rounded nominal state stays in X̄
    assert run["fallback"].sum() == 0
    # the double law at the C law's own nominal state (a reset there: the QP's optimum is path-free)
    # — where the double law has a plan there: on the edge of its domain of attraction (the plan riding a
    # tightened bound) the float32 data's rounding can leave the float32 QP a plan the double one lacks
    # by a rounding; the C plan still passed its exact check (no fallback above)
    ctl = TubeMPC(art.without_time_limit(), axis="x")
    du, edge = [], 0
    for k in range(len(u)):
        try:
            ctl.reset(xb[k], reference=float(run["r"][k]))
        except ValueError:
            edge += 1
            continue
        du.append(abs(u[k] - ctl.step(x[k])))
    assert max(du) <= art.c_code.delta
    assert max(du) > 0  # float32 is not float64
    assert edge <= 0.05 * len(u), edge


def test_static_memory_links_without_the_heap_and_equals_the_heap_build(tmp_path):
    """TBMPC_STATIC: every DAQP array in the tbmpc_t. `make nm-check` links the law alone with
    --gc-sections and finds no malloc, calloc, realloc or free (the heap build fails the same check);
    in double precision the static build answers a manoeuvre bit for bit as the heap build."""
    art = tc.law_artifact("tracking")
    outs = {}
    for static in (0, 1):
        folder = tmp_path / f"s{static}"
        generate_c_code(art, folder)
        r = subprocess.run([MAKE, "-s", "-j2", f"CC={CC}", f"CFLAGS=-O2 -DTBMPC_STATIC={static}", "tbmpc_driver",
                            "nm-check"], cwd=folder, capture_output=True, text=True, timeout=300)
        if static:
            assert r.returncode == 0 and "no malloc" in r.stdout, r.stdout + r.stderr
            nm = subprocess.run(["nm", str(folder / "tbmpc_static_check")], capture_output=True, text=True).stdout
            assert not any(s in nm for s in (" U malloc", " U free", " U calloc", " U realloc"))
            assert subprocess.run([str(folder / "tbmpc_static_check")]).returncode == 0
        else:
            assert r.returncode != 0 and "references the heap" in r.stdout
        cmds, _, _ = tc.manoeuvre(art, 400, seed=9)
        outs[static] = subprocess.run([str(folder / "tbmpc_driver"), "x"], input="\n".join(cmds) + "\n",
                                      capture_output=True, text=True, timeout=60).stdout
    assert outs[0] == outs[1] and outs[0].count("step 0") == 400


def test_float32_without_a_compiler_is_refused(monkeypatch, tmp_path):
    """δ is measured on the compiled law: without a C compiler the float32 export is refused, nothing
    written."""
    import tbmpc_cli.controller.precision as pr

    monkeypatch.setattr(pr.shutil, "which", lambda name: None)
    out = tmp_path / "controller.json"
    with pytest.raises(ControllerError, match="C compiler"):
        export_controller(DEMO / "sets.json", load_config(CONFIG), out, tmp_path / "c", precision="float32")
    assert not out.exists() and not (tmp_path / "c").exists()
