"""The generated C controller (tbmpc_data.h + the C law on DAQP) against the Python runtime.

Both laws are generated, compiled with the generated Makefile and flown through the driver over
a manoeuvre (waypoint jumps across the admissible range, adversarial vertices of W, a few kicks
of the measured state off the tube), from the states the Python runtime visited: the C inputs
equal TubeMPC's to 1e-9, with the same refusals, fallbacks, clipping and tube excess (DAQP's
iterations are C's own: its solve defers rows and takes its own path to the same optimum; also with
an adversarial row order, and at fallbacks forced by the iteration limit). Then the guards, the pipe protocol, the no-allocation claim of tbmpc_step, and the
refusal of C code for OSQP.
"""

from __future__ import annotations

import dataclasses
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import controller_helpers as h
import paper
from tbmpc_cli.controller.condensed import condense_design
from tbmpc_cli import TubeMPC
from tbmpc_cli.controller import ControllerError
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.controller.codegen import REFUSE_SOLVER
from tbmpc_cli.stages.export import generate_c_code

CC = shutil.which("cc") or shutil.which("gcc")
MAKE = shutil.which("make")
pytestmark = pytest.mark.skipif(CC is None or MAKE is None, reason="needs a C compiler and make")

LAWS = ("tracking", "paper")
#: driver status codes (tbmpc_controller.h)
OK, REF_OUTSIDE, REF_NO_TERMINAL, UNREACHABLE, E_STATE, E_NOT_RESET, E_RESET_FAILED = range(7)


def law_artifact(law: str, **solver) -> TubeDesign:
    art = h.law_controller(law, **solver)  # no time limit: the C code has no clock
    # the default offset weight (1000): far jumps ride the bounds of X̄ and Ū with many active-set
    # changes per step, the hardest case for C and Python to agree on
    art.T = 1000.0
    return art


def make(folder: Path, daqp_from: Path | None = None) -> None:
    """``make`` in a generated folder; DAQP's objects (which do not depend on the law) may be taken
    from another build, to keep the suite fast."""
    if daqp_from is not None:
        for o in (daqp_from / "daqp" / "src").glob("*.o"):
            shutil.copy(o, folder / "daqp" / "src" / o.name)
    r = subprocess.run([MAKE, "-s", "-j2", f"CC={CC}"], cwd=folder, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, tuple[TubeDesign, Path]]:
    """Both laws generated and built with the generated Makefile."""
    root = tmp_path_factory.mktemp("ccode")
    out: dict[str, tuple[TubeDesign, Path]] = {}
    for law in LAWS:
        art = law_artifact(law)
        folder = root / f"controller_c_{law}"
        files = generate_c_code(art, folder)
        assert {"Makefile", "tbmpc_data.h", "tbmpc_controller.c", "tbmpc_controller.h", "tbmpc_driver.c",
                "daqp/LICENSE", "daqp/README.md", "daqp/src/daqp.c", "daqp/include/api.h"} <= set(files)
        make(folder, daqp_from=out["tracking"][1] if out else None)
        out[law] = (art, folder)
    return out


def drive(folder: Path, cmds: list[str], axis: str = "x") -> list[list[str]]:
    r = subprocess.run([str(folder / "tbmpc_driver"), axis], input="\n".join(cmds) + "\n", capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return [ln.split() for ln in r.stdout.splitlines()]


def _code(err: ValueError) -> int:
    """The C status of a Python refusal (by its message)."""
    msg = str(err)
    if "outside the admissible range" in msg or "finite number" in msg:
        return REF_OUTSIDE
    if "leaves no terminal set" in msg:
        return REF_NO_TERMINAL
    return UNREACHABLE


def answer(ctl: TubeMPC, u: float) -> list[float]:
    """The Python runtime's step in the driver's format: U, Ū, X̄ (3), fallback, iterations, clipped,
    tube_excess, θ, λ."""
    s = ctl.last
    return [u, ctl.nominal_input, *ctl.nominal_state, s.fallback, s.iterations, s.clipped, s.tube_excess, s.theta,
            s.lam]


def manoeuvre(art: TubeDesign, steps: int, seed: int, kicks: bool = True):
    """The Python runtime over a manoeuvre; returns the driver commands, the Python answers
    (the refusal codes and one row per step) in the driver's format."""
    ctl = TubeMPC(art, axis="x")
    rng = np.random.default_rng(seed)
    lo, hi = ctl.waypoint_range
    x = np.array([0.05, -0.02, 0.01])
    ctl.reset(x, reference=0.2)
    cmds, codes, rows = ["reset %r %r %r %r" % (*map(float, x), 0.2)], [], []
    far = [lo + 0.01, hi - 0.01]
    for k in range(steps):
        if k % 40 == 39:
            j = k // 40
            if art.law == "tracking":  # far jumps: edge to edge, then anywhere; one outside the range
                r = far[j % 2] if j % 3 else float(rng.uniform(lo, hi))
                r = hi + 0.05 if j == 7 else r
            else:  # the paper law: steps of up to 0.6 m (far ones are refused), an edge and outside
                r = float(np.clip(ctl.reference + rng.uniform(-0.6, 0.6), lo, hi))
                r = {5: hi, 7: hi + 0.05}.get(j, r)
            cmds.append("ref %r" % r)
            try:
                ctl.set_reference(r)
                codes.append(OK)
            except ValueError as err:
                codes.append(_code(err))
        meas = x.copy()
        if kicks and k % 97 == 50:  # the measured state far off the tube: U is clipped, tube_excess > 0
            meas[0] += 1.2 * (1 if k % 2 else -1)
        cmds.append("step %r %r %r" % tuple(map(float, meas)))
        u = ctl.step(meas)
        rows.append(answer(ctl, u))
        x_next = art.A @ x + art.B[:, 0] * u
        x = x_next + h.adversary(art, x_next)
    return cmds, codes, np.array(rows, dtype=float)


def compare(lines: list[list[str]], codes: list[int], py: np.ndarray) -> np.ndarray:
    """The C answers equal the Python ones; returns the C rows [U, Ū, X̄ (3), fallback, iterations,
    clipped, tube_excess, θ, λ, resolves]. DAQP's iterations are not compared: the C solve defers
    rows (tbmpc_controller.c: solve) and takes its own path to the same optimum."""
    c_codes = [int(ln[1]) for ln in lines if ln[0] == "ref"]
    assert c_codes == codes
    steps = [ln for ln in lines if ln[0] == "step"]
    assert all(ln[1] == "0" for ln in steps)
    c = np.array([[float(v) for v in ln[2:]] for ln in steps])
    assert c.shape == (len(py), 13)
    c = np.delete(c, 7, axis=1)  # DAQP's exit flag (Python: the status string)
    np.testing.assert_allclose(c[:, 0], py[:, 0], rtol=0, atol=1e-9)  # U_k
    np.testing.assert_allclose(c[:, 1:5], py[:, 1:5], rtol=0, atol=1e-9)  # Ū_k, X̄_{k+1}
    np.testing.assert_array_equal(c[:, 5], py[:, 5])  # fallback
    assert np.all(c[:, 6] >= 1)  # DAQP's iterations (all rounds)
    np.testing.assert_array_equal(c[:, 7], py[:, 7])  # clipped
    np.testing.assert_allclose(c[:, 8:11], py[:, 8:], rtol=0, atol=1e-9)  # tube_excess, θ, λ (NaN where Python's)
    assert np.all(c[:, 11] >= 0)
    return c


def replay(art: TubeDesign, cmds: list[str], refuse: set[int]) -> tuple[list[int], np.ndarray]:
    """The Python runtime fed the driver commands (the same measured states), its solver's answer
    refused (as at DAQP's iteration limit) at the steps in ``refuse``; answers as :func:`manoeuvre`'s."""
    ctl = TubeMPC(art, axis="x")
    solve, k = ctl.solver.solve, [-1]

    def refusing(f, lo, hi, time_limit=0.0):
        sol = solve(f, lo, hi, time_limit)
        return dataclasses.replace(sol, ok=False, status="iteration limit") if k[0] in refuse else sol

    ctl.solver.solve = refusing
    codes, rows = [], []
    for cmd in cmds:
        head, *v = cmd.split()
        if head == "reset":
            ctl.reset([float(a) for a in v[:3]], reference=float(v[3]))
        elif head == "ref":
            try:
                ctl.set_reference(float(v[0]))
                codes.append(OK)
            except ValueError as err:
                codes.append(_code(err))
        else:
            k[0] += 1
            rows.append(answer(ctl, ctl.step([float(a) for a in v])))
    return codes, np.array(rows, dtype=float)


@pytest.mark.parametrize("law", LAWS)
def test_c_equals_python_runtime_over_a_manoeuvre(built, law):
    art, folder = built[law]
    cmds, codes, py = manoeuvre(art, 1200, seed={"tracking": 1, "paper": 2}[law])
    c = compare(drive(folder, cmds, axis="y" if law == "paper" else "x"), codes, py)
    # the manoeuvre is not trivial: jumps were taken (and, for the paper law, refused), the nominal
    # state crossed the range, the input saturated Ū, kicks were clipped and left the tube
    lo, hi = art.waypoint_range
    assert codes.count(REF_OUTSIDE) == 1 and codes.count(OK) >= 10
    if law == "tracking":  # far jumps saturate Ū
        assert len(codes) == 30 and np.ptp(py[:, 2]) > 0.9 * (hi - lo)
        assert np.abs(py[:, 1]).max() > 0.99 * art.u_hi
    else:
        assert codes.count(UNREACHABLE) + codes.count(REF_NO_TERMINAL) >= 3 and np.ptp(py[:, 2]) > 0.3
    assert py[:, 7].sum() >= 5 and (py[:, 8] > 0.1).sum() >= 5
    assert py[:, 6].max() >= (10 if law == "tracking" else 2)
    if law == "tracking":  # the deferred rows were needed at some steps (a second round of DAQP)
        assert c[:, 11].sum() >= 5 and c[:, 6].max() >= 10


def test_c_equals_python_when_every_row_is_deferred(built, tmp_path, monkeypatch):
    """An adversarial row order (tbmpc_cli.controller.codegen.daqp_rows): DAQP's first round has the
    simple bounds only, the second the velocity rows, the third the terminal rows, the last the
    other state rows; every step on the velocity bound needs further rounds, some two (the
    terminal rows too), and the inputs still equal the Python runtime's (which solves with all rows
    at once) to 1e-9."""
    import tbmpc_cli.controller.codegen as codegen

    def deferred(art, qp):
        g = np.arange(qp.m - qp.ms)
        n_state = 3 * (qp.N - 1)
        vel, term = g[(g < n_state) & (g % 3 == 1)], g[n_state:]
        rest = g[(g < n_state) & (g % 3 != 1)]
        return np.concatenate([vel, term, rest]), [qp.ms, qp.ms + len(vel), qp.ms + len(vel) + len(term), qp.m]

    monkeypatch.setattr(codegen, "daqp_rows", deferred)
    art = law_artifact("tracking")
    folder = tmp_path / "c"
    generate_c_code(art, folder)
    assert "#define TBMPC_NTIERS 4" in (folder / "tbmpc_data.h").read_text()
    make(folder, daqp_from=built["tracking"][1])
    cmds, codes, py = manoeuvre(art, 500, seed=5)
    c = compare(drive(folder, cmds), codes, py)
    assert (c[:, 11] >= 1).sum() >= 100 and c[:, 11].max() >= 2


def test_c_fallbacks_equal_python_when_daqp_hits_its_iteration_limit(built, tmp_path):
    """With a tiny iteration limit the far jumps of the tracking law end in DAQP's iteration limit
    in C, which then falls back to the shifted plan extended by the terminal law. The C solve takes
    its own path (deferred rows), so the steps where it hits the limit are its own: the Python
    runtime, fed the same states with its solve refused at exactly those steps, gives the same
    inputs at every step — the fallback plans, and the optimum everywhere else. (The paper law's QP
    needs 2-3 iterations per solve, its trial solve the same: its fallback is not reached by an
    iteration limit.)"""
    art = law_artifact("tracking", max_iter=6)
    folder = tmp_path / "c"
    generate_c_code(art, folder)
    make(folder, daqp_from=built["tracking"][1])
    cmds, _, _ = manoeuvre(art, 600, seed=3, kicks=False)
    lines = drive(folder, cmds)
    fell = {k for k, ln in enumerate(ln for ln in lines if ln[0] == "step") if ln[7] == "1"}
    assert len(fell) >= 5  # fallbacks happened
    assert any(k + 1 in fell for k in fell)  # also in a row: the shifted plan of a fallback
    codes, py = replay(law_artifact("tracking"), cmds, fell)
    compare(lines, codes, py)


def test_data_header_holds_the_condensed_qp_exactly(built):
    art, folder = built["tracking"]
    text = (folder / "tbmpc_data.h").read_text()
    qp = condense_design(art)

    def array(name: str) -> np.ndarray:
        m = re.search(rf"static const double {name}\[(\d+)\] = \{{(.*?)\}};", text, re.S)
        assert m, name
        vals = np.array([float.fromhex(v) for v in m.group(2).replace("\n", " ").split(",")])
        assert len(vals) == int(m.group(1))
        return vals

    def ints(name: str) -> np.ndarray:
        m = re.search(rf"static const int {name}\[(\d+)\] = \{{(.*?)\}};", text, re.S)
        assert m, name
        vals = np.array([int(v) for v in m.group(2).replace("\n", " ").split(",")])
        assert len(vals) == int(m.group(1))
        return vals

    # DAQP's row order: a permutation of G's rows, in tiers ending at m
    rows, ends = ints("TBMPC_ROWS"), ints("TBMPC_TIER_END")
    np.testing.assert_array_equal(np.sort(rows), np.arange(qp.m - qp.ms))
    assert ends[-1] == qp.m and np.all(np.diff(ends) > 0) and qp.ms <= ends[0] < qp.m
    assert f"#define TBMPC_NTIERS {len(ends)}" in text
    n_state = 3 * (art.N - 1)
    assert np.all(rows[: ends[0] - qp.ms] < n_state)  # tier 1: state rows (those that bind in the profile)
    assert (rows[: ends[0] - qp.ms] % 3 == 1).sum() >= art.N // 2  # the velocity bound of most stages
    order = np.concatenate([np.arange(qp.ms), qp.ms + rows])
    for name, want in [("TBMPC_H", qp.H), ("TBMPC_F", qp.F), ("TBMPC_G_DAQP", qp.G[rows]), ("TBMPC_S", qp.S[order]),
                       ("TBMPC_SR", qp.Sr[order]), ("TBMPC_BLO0", qp.b_lo0[order]), ("TBMPC_BHI0", qp.b_hi0[order]),
                       ("TBMPC_ZH", art.Z.H), ("TBMPC_K", art.K), ("TBMPC_MTHETA", art.tracking.Mtheta)]:
        np.testing.assert_array_equal(array(name), np.asarray(want, dtype=float).ravel())  # bit for bit
    lo, hi = art.waypoint_range
    assert f"#define TBMPC_R_LO {lo.hex()}" in text and f"#define TBMPC_R_HI {hi.hex()}" in text
    assert f"#define TBMPC_M {qp.m}" in text and "#define TBMPC_LAW_TRACKING 1" in text
    # DAQP: the vendored C library is the version of the Python package the runtime runs
    import daqp  # noqa: F401
    from importlib.metadata import version

    assert version("daqp") == "0.11.0"
    assert "Version 0.11.0" in (folder / "daqp" / "README.md").read_text()
    assert "MIT License" in (folder / "daqp" / "LICENSE").read_text()
    assert 'daqp==0.11.0' in (h.ROOT / "pyproject.toml").read_text()


@pytest.mark.parametrize("law", LAWS)
def test_the_c_plan_rows_propagation_forms_the_qps_rows(built, law):
    """The C plan check forms G z by propagation (tbmpc_controller.c: plan_rows) from the constants
    of tbmpc_data.h: ξ_0 = 0, ξ_{k+1} = A ξ_k + B u_k gives the state rows ξ_1..ξ_{N−1}, and the
    terminal rows are H_term ξ_N (+ H_θ θ, tracking); that is G z of the condensed QP."""
    art, folder = built[law]
    text = (folder / "tbmpc_data.h").read_text()
    qp = condense_design(art)

    def array(name: str, shape: tuple[int, ...]) -> np.ndarray:
        body = re.search(rf"static const double {name}\[\d+\] = \{{(.*?)\}};", text, re.S).group(1)
        return np.array([float.fromhex(v) for v in body.replace("\n", " ").split(",")]).reshape(shape)

    A, B, Ht = array("TBMPC_A", (3, 3)), array("TBMPC_B", (3,)), array("TBMPC_HTERM", (-1, 3))
    Hth = array("TBMPC_HTHETA", (-1,)) if law == "tracking" else np.zeros(len(Ht))
    assert len(Ht) == qp.n_term and qp.nz == art.N + (law == "tracking")
    for z in np.random.default_rng(0).uniform(-1.0, 1.0, size=(5, qp.nz)):
        xi, prop = np.zeros(3), []
        for k in range(art.N):
            xi = A @ xi + B * z[k]
            if k < art.N - 1:
                prop.extend(xi)
        theta = z[art.N] if law == "tracking" else 0.0
        prop = np.r_[prop, Ht @ xi + Hth * theta]
        np.testing.assert_allclose(prop, qp.G @ z, rtol=0, atol=1e-12 * (1 + np.abs(qp.G).max()))


def test_guards_equal_the_python_runtimes_refusals(built):
    art, folder = built["tracking"]
    bad_x0 = [1.40, 0.36, 0.13]  # at X̄'s corner, moving out: no plan into Ω_t
    ctl = TubeMPC(art)
    with pytest.raises(RuntimeError):
        ctl.step([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="domain of attraction"):
        ctl.reset(bad_x0, reference=0.3)
    with pytest.raises(RuntimeError):
        ctl.step([0.0, 0.0, 0.0])
    lines = drive(folder, [
        "step 0 0 0",              # before any reset
        "ref 0.3",
        "reset nan 0 0 0.3",       # a non-finite state: refused, nothing changes
        "step 0 0 0",
        "reset 0 0 0 5.0",         # a waypoint outside the range
        "reset %r %r %r 0.3" % tuple(bad_x0),  # outside the domain of attraction
        "step 0 0 0",              # after the refused reset
        "ref 0.4",
        "reset 0 0 0 0.3",         # a good reset
        "step inf 0 0",            # a non-finite state: refused, the controller is unchanged
        "step 0 nan 0",
        "step 0 0 0",
        "ref nan",
        "step 0 0 0",
    ])
    heads = [(ln[0], int(ln[1])) for ln in lines]
    assert heads == [("step", E_NOT_RESET), ("ref", E_NOT_RESET), ("reset", E_STATE), ("step", E_NOT_RESET),
                     ("reset", REF_OUTSIDE), ("reset", UNREACHABLE), ("step", E_RESET_FAILED),
                     ("ref", E_RESET_FAILED), ("reset", OK), ("step", E_STATE), ("step", E_STATE), ("step", OK),
                     ("ref", REF_OUTSIDE), ("step", OK)]
    for ln in lines:  # every refusal and error is one line with its message
        if ln[1] != "0":
            assert ln[2] in ("error:", "refused:") and len(ln) > 4
    # the steps after the refused states are the Python runtime's first two steps
    ctl.reset([0.0, 0.0, 0.0], reference=0.3)
    with pytest.raises(ValueError):
        ctl.step([np.inf, 0.0, 0.0])
    with pytest.raises(ValueError):
        ctl.reset([np.nan, 0.0, 0.0], reference=0.3)
    u = [ctl.step([0.0, 0.0, 0.0]) for _ in range(2)]
    got = [float(ln[2]) for ln in lines if ln[0] == "step" and ln[1] == "0"]
    np.testing.assert_allclose(got, u, rtol=0, atol=1e-9)
    # no NaN ever: a huge state gives a clipped, finite input
    lines = drive(folder, ["reset 0 0 0 0.3", "step 1e308 -1e308 1e308", "step -1e308 1e308 -1e308"])
    for ln in lines[1:]:
        assert ln[1] == "0" and np.isfinite(float(ln[2])) and abs(float(ln[2])) == pytest.approx(art.U.h[0])
        assert ln[10] == "1"  # clipped


def _reader(stream, q: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        q.put(line)


def test_driver_answers_each_line_through_a_pipe_at_once(built):
    _, folder = built["paper"]
    p = subprocess.Popen([str(folder / "tbmpc_driver"), "x"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, bufsize=1)
    q: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(p.stdout, q), daemon=True).start()
    try:
        for cmd, head in [("range", "range"), ("reset 0 0 0 0.3", "reset 0"), ("step 0.01 0 0", "step 0"),
                          ("ref 0.35", "ref 0"), ("step 0 0 0", "step 0"), ("step nan 0 0", "step 4")]:
            p.stdin.write(cmd + "\n")
            p.stdin.flush()
            answer = q.get(timeout=10)  # the answer arrives while stdin is still open
            assert answer.startswith(head), answer
    finally:
        p.stdin.close()
        p.wait(timeout=10)
    assert p.returncode == 0


def test_driver_usage_and_bad_lines_exit_2(built):
    _, folder = built["tracking"]
    for args, stdin, msg in [(["z"], "", "usage"), (["x", "--fast"], "", "usage"),
                             (["x"], "reset 0 0 0.3\n", "cannot read"), (["x"], "fly 1\n", "cannot read")]:
        r = subprocess.run([str(folder / "tbmpc_driver"), *args], input=stdin, capture_output=True, text=True,
                           timeout=10)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bench_mode_times_every_step_and_summarises(built):
    art, folder = built["tracking"]
    cmds, _, _ = manoeuvre(art, 200, seed=4, kicks=False)
    r = subprocess.run([str(folder / "tbmpc_driver"), "x", "--bench"], input="\n".join(cmds) + "\n",
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = [ln.split() for ln in r.stdout.splitlines()]
    ns = np.array([float(ln[-1]) for ln in lines if ln[0] == "step"])
    assert len(ns) == 200 and np.all(ns > 0)
    head, n, med, p99, worst, it = lines[-1]
    assert head == "bench" and int(n) == 200 and float(worst) == ns.max() and float(med) <= float(p99) <= float(worst)
    assert float(med) == np.sort(ns)[100] and float(p99) == np.sort(ns)[197]
    assert int(it) == max(int(ln[8]) for ln in lines if ln[0] == "step")


COUNTER_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include "tbmpc_controller.h"
static long n_alloc = 0;
void *__real_malloc(size_t); void *__real_calloc(size_t, size_t); void *__real_realloc(void *, size_t);
void *__wrap_malloc(size_t n) { n_alloc++; return __real_malloc(n); }
void *__wrap_calloc(size_t n, size_t m) { n_alloc++; return __real_calloc(n, m); }
void *__wrap_realloc(void *p, size_t n) { n_alloc++; return __real_realloc(p, n); }
int main(void) {
    static tbmpc_t c;
    double x[3] = {0.0, 0.0, 0.0}, u, lo, hi;
    tbmpc_init(&c);
    long a0 = n_alloc;
    if (tbmpc_reset(&c, x, 0.2) != 0) return 3;
    long a1 = n_alloc, during = 0, later = 0;
    int refs = 0;
    tbmpc_waypoint_range(&lo, &hi);
    for (int k = 0; k < 600; k++) {
        if (k % 50 == 49) {
            long b = n_alloc;
            tbmpc_set_reference(&c, (k / 50) % 2 ? lo + 0.3 * (hi - lo) : lo + 0.7 * (hi - lo));
            if (refs++ == 0) a1 += n_alloc - b;  /* the paper law's first trial sets up its probe */
            else later += n_alloc - b;           /* every later one reuses it */
        }
        long b = n_alloc;
        if (tbmpc_step(&c, x, &u) != 0) return 4;
        during += n_alloc - b;
        x[0] = c.xbar[0] + 0.002; x[1] = c.xbar[1]; x[2] = c.xbar[2];
    }
    long steps = c.steps, r = n_alloc;
    if (tbmpc_reset(&c, x, 0.2) != 0) return 5;  /* a second reset only empties the working set */
    later += n_alloc - r;
    printf("%ld %ld %ld %ld\n", a1 - a0, during, steps, later);
    tbmpc_free(&c);
    return 0;
}
"""


@pytest.mark.parametrize("law", LAWS)
def test_step_never_allocates(built, tmp_path, law):
    """malloc, calloc and realloc wrapped at link time (GNU ld --wrap): the first reset allocates DAQP's
    workspace (and the paper law's first trial its probe); tbmpc_step, later waypoints and a second
    reset never allocate."""
    _, folder = built[law]
    src = tmp_path / "count.c"
    src.write_text(COUNTER_C)
    exe = tmp_path / "count"
    r = subprocess.run([CC, "-O2", f"-I{folder}", f"-I{folder / 'daqp' / 'include'}", str(src), str(folder / "libtbmpc.a"),
                        "-lm", "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc", "-o", str(exe)],
                       capture_output=True, text=True)
    if r.returncode != 0 and "wrap" in r.stderr:
        pytest.skip("the linker has no --wrap")
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    setup, during, steps, later = map(int, out.stdout.split())
    assert setup > 0 and steps == 600
    assert during == 0 and later == 0


def test_c_code_is_refused_for_osqp(tmp_path):
    art = law_artifact("tracking", name="osqp")
    with pytest.raises(ControllerError, match=re.escape(REFUSE_SOLVER)):
        generate_c_code(art, tmp_path / "c")
    assert not (tmp_path / "c").exists()
    # and through the CLI: exit 2, one line, nothing written
    from tbmpc_cli.stages.sets import save_sets

    sets = tmp_path / "sets.json"
    save_sets(sets, h.paper_design(), [])
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text((h.ROOT / paper.CONFIG).read_text().replace("controller:\n", "controller:\n  solver: osqp\n", 1))
    out = tmp_path / "controller.json"
    r = subprocess.run([sys.executable, "-m", "tbmpc_cli", "export", "--sets", str(sets), "--config", str(cfg),
                        "--out", str(out), "--c-code", str(tmp_path / "c")], capture_output=True, text=True,
                       cwd=h.ROOT, env={**os.environ, "COLUMNS": "200"})
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and REFUSE_SOLVER in lines[0] and "Traceback" not in r.stderr
    assert not out.exists() and not (tmp_path / "c").exists()


def test_c_body_setpoints_equal_the_control_frame_rotation(built):
    """tbmpc_to_body (driver: ``body UX UY YAW YAWC``) is core.frames.to_body; its inverse to_control
    brings the body set-points back; a NaN yaw is refused with 0, 0."""
    from tbmpc_cli.core.frames import to_body, to_control

    _, folder = built["tracking"]
    rng = np.random.default_rng(7)
    cases = np.column_stack([rng.uniform(-0.3, 0.3, (40, 2)), rng.uniform(-4, 4, (40, 2))])
    lines = drive(folder, [f"body {ux:.17g} {uy:.17g} {yaw:.17g} {yc:.17g}" for ux, uy, yaw, yc in cases] + ["body 0.1 0.1 nan 0"])
    got = np.array([[float(v) for v in ln[2:4]] for ln in lines[:-1]])
    want = np.array([to_body(c[:2], c[2], c[3]) for c in cases])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    back = np.array([to_control(g, c[2], c[3]) for g, c in zip(got, cases)])
    np.testing.assert_allclose(back, cases[:, :2], rtol=0, atol=1e-15)
    # a quarter turn: the control x input is the body's right (negative left) when the nose points along +y
    np.testing.assert_allclose(to_body(np.array([1.0, 0.0]), np.pi / 2, 0.0), [0.0, -1.0], atol=1e-15)
    assert lines[-1][:2] == ["body", str(4)]
