"""The generated C controller (OSQP codegen + step function) against the Python runtime."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import controller_helpers as h
from tbmpc_cli import TubeMPC
from tbmpc_cli.controller.artifact import ControllerArtifact
from tbmpc_cli.controller.codegen import generate_c_code

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None or shutil.which("make") is None, reason="needs a C compiler and make")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[ControllerArtifact, Path]:
    art = h.paper_controller()
    art.solver = dataclasses.replace(art.solver, time_limit=0.0)  # the C code has no clock
    folder = tmp_path_factory.mktemp("ccode") / "controller_c"
    files = generate_c_code(art, folder)
    assert {"Makefile", "tbmpc_controller.c", "tbmpc_data.h", "tbmpc_x_workspace.c", "tbmpc_y_workspace.c"} <= set(files)
    r = subprocess.run(["make", "-s", "-j2", f"CC={CC}"], cwd=folder, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    return art, folder / "tbmpc_driver"


def _closed_loop(art: ControllerArtifact, axis: str, seed: int):
    """A 500-step closed loop of the Python runtime on the model; the commands for the C driver."""
    ctl = TubeMPC(art, axis=axis)
    rng = np.random.default_rng(seed)
    V = art.W.vertices
    x = np.array([0.05, -0.02, 0.01])
    ctl.reset(x, reference=0.2)
    cmds = ["reset %r %r %r %r" % (*map(float, x), 0.2)]
    codes, rows = [], []
    refs = {80: 0.45, 160: 1.3, 170: 0.7, 260: 0.5, 330: float(art.x_hi[0]) + 0.1, 400: 0.3}
    for k in range(500):
        if k in refs:
            cmds.append("ref %r" % refs[k])
            try:
                ctl.set_reference(refs[k])
                codes.append(0)
            except ValueError:
                codes.append(1)
        cmds.append("step %r %r %r" % tuple(map(float, x)))
        u = ctl.step(x)
        rows.append([u, ctl.nominal_input, *ctl.nominal_state, ctl.last.fallback, ctl.last.iterations])
        x = art.A @ x + art.B[:, 0] * u + V[rng.integers(len(V))] * rng.uniform(0.3, 1.0)
    return cmds, codes, np.array(rows)


@pytest.mark.parametrize("axis", ["x", "y"])
def test_c_inputs_equal_python_runtime_over_500_steps(built, axis):
    art, driver = built
    cmds, codes, py = _closed_loop(art, axis, seed={"x": 1, "y": 2}[axis])
    r = subprocess.run([str(driver), axis], input="\n".join(cmds) + "\n", capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = [ln.split() for ln in r.stdout.splitlines()]
    c_codes = [int(ln[1]) for ln in lines if ln[0] == "ref"]
    assert [c != 0 for c in c_codes] == [c != 0 for c in codes]
    assert sum(codes) == 2  # one unreachable, one outside X̄: refused by both
    c = np.array([[float(v) for v in ln[1:]] for ln in lines if ln[0] == "step"])
    assert c.shape == (500, 7)
    assert np.abs(c[:, 0] - py[:, 0]).max() <= 1e-6  # applied inputs U_k
    assert np.abs(c[:, 1:5] - py[:, 1:5]).max() <= 1e-6  # Ū_k and X̄_{k+1}
    np.testing.assert_array_equal(c[:, 5], py[:, 5])  # fallbacks
    assert np.abs(py[:, 0]).max() > 0.05 and np.ptp(py[:, 2]) > 0.4  # the loop is not trivial


def test_c_driver_refuses_unknown_axis(built):
    _, driver = built
    r = subprocess.run([str(driver), "z"], input="", capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "usage" in r.stderr
