"""Re-signed design files: edited, their checksum recomputed (docs/design.md §2, §4 *Re-verification on load*).

A checksum guards only against accidents, so every field of ``controller.json`` and
``sets.json`` that a check or the online law reads is edited here, one at a time, on the
files the real pipeline wrote (:func:`robustness_helpers.pristine_build`), and re-signed
(:func:`robustness_helpers.resign`). Each load must be refused with the file and the key
named, within 10 s and 1 GB of allocations — never accepted with a set the others do not
imply (a W whose H is not the hull of its vertices lets the replay's W_k ∈ W test pass a
noisy flight; an Ω_t halved keeps accepting waypoints it cannot reach), and never a crash
or a computation sized by the edit (a horizon of 10⁵, s = 10⁹, T = 1e300). The bounds are
those of :mod:`tbmpc_cli.core.limits`, applied by the config too. An untouched file still
loads, and its load is measured.
"""

from __future__ import annotations

import json
import shutil
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from robustness_helpers import (
    CONFIG,
    assert_untouched,
    assert_user_error,
    config_doc,
    invoke,
    pristine_build,
    resign,
    write_config,
)
from tbmpc_cli.core import limits
from tbmpc_cli.core.errors import SetsError, TbmpcError
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.stages.design_file import check_qp, design_payload
from tbmpc_cli.stages.export import load_controller
from tbmpc_cli.stages.sets import load_sets

#: the refusal must come within these (the brief of the loaders: fast, whatever the edit asks for)
MAX_SECONDS = 10.0
MAX_BYTES = 1 << 30


# --------------------------------------------------------------------------- edits


def _scale(*path: Any, by: float) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        o = doc
        for k in path[:-1]:
            o = o[k]
        o[path[-1]] = (np.asarray(o[path[-1]], dtype=float) * by).tolist()
    return edit


def _set(*path: Any, value: Any) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        o = doc
        for k in path[:-1]:
            o = o[k]
        o[path[-1]] = value
    return edit


def _poly(doc: dict, key: str) -> dict:
    return doc["tracking"]["Omega_t"] if key == "Omega_t" else doc[key]


def _add_rows(key: str, n: int, *, loose: float = 1.0, moas: bool = False) -> Callable[[dict], None]:
    """``n`` rows appended to a polytope: copies of its first rows with h × ``loose`` (1: exact duplicates)."""
    def edit(doc: dict) -> None:
        p = _poly(doc, key)
        m = len(p["h"])
        p["H"] += [p["H"][i % m] for i in range(n)]
        p["h"] += [p["h"][i % m] * loose for i in range(n)]
        if moas:
            doc["moas"]["rows"] = len(p["h"])
    return edit


def _drop_row(key: str) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        p = _poly(doc, key)
        p["H"].pop(0)
        p["h"].pop(0)
    return edit


def _rotate_W(doc: dict) -> None:
    """W's rows turned by 3° about the tilt axis; its vertices kept."""
    c, s = np.cos(np.radians(3)), np.sin(np.radians(3))
    doc["W"]["H"] = (np.asarray(doc["W"]["H"]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])).tolist()


def _xbar_narrowed(doc: dict) -> None:
    """X̄'s velocity upper bound lowered by half its gap to X̄f(0)'s support (so λ(0) stays >= 1)."""
    i = int(np.argmax(np.asarray(doc["Xbar"]["h"]) - np.asarray(doc["Xf0_support"]["Xbar"])))
    doc["Xbar"]["h"][i] -= 0.5 * (doc["Xbar"]["h"][i] - doc["Xf0_support"]["Xbar"][i])


def _x_widened_consistently(doc: dict) -> None:
    """X's position upper bound +0.5 with its vertices moved too: one polytope, but X̄ is no longer X ⊖ Z."""
    doc["X"]["h"][0] += 0.5
    for v in doc["X"]["vertices"]:
        if v[0] > 0:
            v[0] += 0.5


def _many_w_vertices(doc: dict) -> None:
    V = doc["W"]["vertices"]
    doc["W"]["vertices"] = (V * (limits.MAX_W_VERTICES // len(V) + 1))


def _rows_beyond_cap(key: str, cap: int) -> Callable[[dict], None]:
    return _add_rows(key, cap + 1, loose=2.0)


def _omega_supporting_rows(doc: dict) -> None:
    """300 rows added to Ω_t, each a supporting plane of it at a vertex (through the vertex that maximises
    a random direction): the set is unchanged, every row touches it, none is a facet."""
    om = doc["tracking"]["Omega_t"]
    V = Polytope(np.asarray(om["H"]), np.asarray(om["h"])).vertex_enumeration()
    D = np.random.default_rng(0).standard_normal((300, 4))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    om["H"] += D.tolist()
    om["h"] += (V @ D.T).max(axis=0).tolist()


def _omega_cyclic(doc: dict) -> None:
    """Ω_t replaced by the polar of a cyclic polytope, 500 rows and ~1.2·10⁵ vertices, scaled to hold the
    steady states of the admissible range's ends: its vertices are refused when enumerated."""
    t = np.linspace(-1.0, 1.0, 500)
    A = np.c_[t, t**2 - 0.5, t**3, t**4 - 0.3]
    A -= A.mean(axis=0)
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    Mt = np.asarray(doc["tracking"]["Mtheta"])
    ends = np.array([[*(Mt[:3] * th), th] for th in doc["tracking"]["waypoints"]])
    b = float((A @ ends.T).max()) + 1.0
    doc["tracking"]["Omega_t"] = {"H": A.tolist(), "h": [b] * len(A)}


#: case -> (edit of the document, the key the error must name, a phrase it must contain)
CASES: dict[str, tuple[Callable[[dict], None], str, str]] = {
    # W: the set the replay tests every residual against, and the generators of Z
    "W.h x6": (_scale("W", "h", by=6.0), "W", "not touched by the vertices"),
    "W.H rotated": (_rotate_W, "W", "vertices"),
    "W row dropped": (_drop_row("W"), "W", "beyond the hull of the vertices"),
    "W vertices x6": (_scale("W", "vertices", by=6.0), "W", "vertices"),
    "W vertices beyond the cap": (_many_w_vertices, "W", "MAX_W_VERTICES"),
    # Z: its outer polytope and generators
    "Z 500 rows": (_add_rows("Z", 500 - 208, loose=2.0), "Z", "directions"),
    "Z rows beyond the cap": (_rows_beyond_cap("Z", 8 + limits.MAX_DIRECTIONS), "Z", "MAX_DIRECTIONS"),
    "W rows beyond the cap": (_rows_beyond_cap("W", limits.MAX_SET_ROWS), "W", "MAX_SET_ROWS"),
    "Z h x0.5": (_scale("Z", "h", by=0.5), "Z", "support values"),
    "mrpi.s 1e6": (_set("mrpi", "s", value=10**6), "mrpi", "MAX_MRPI_S"),
    "mrpi.s 1e9": (_set("mrpi", "s", value=10**9), "mrpi", "MAX_MRPI_S"),
    "mrpi.s x generators": (_set("mrpi", "s", value=50_000), "mrpi", "MAX_TUBE_GENERATORS"),
    "mrpi.s 1": (_set("mrpi", "s", value=1), "Z", "support values"),  # Z's faces follow from s
    "mrpi.n_directions 1e7": (_set("mrpi", "n_directions", value=10**7), "mrpi", "MAX_DIRECTIONS"),
    "mrpi.alpha 0": (_set("mrpi", "alpha", value=0.0), "Z", "support values"),
    "Z_support_axes": (_scale("Z_support_axes", by=0.5), "Z_support_axes", "support values of Z"),
    "KZ_support": (_scale("KZ_support", by=2.0), "KZ_support", "support values of Z"),
    # X, U and the tightened sets
    "X widened (h only)": (lambda d: d["X"]["h"].__setitem__(0, d["X"]["h"][0] + 0.5), "X", "not touched"),
    "X widened with its vertices": (_x_widened_consistently, "Xbar", "not X ⊖ Z"),
    "U widened (h only)": (_scale("U", "h", by=2.0), "U", "not touched"),
    "Xbar widened": (lambda d: d["Xbar"]["h"].__setitem__(1, d["Xbar"]["h"][1] + 0.1), "Xbar", "not inside X ⊖ Z"),
    "Xbar narrowed": (_xbar_narrowed, "Xbar", "narrower"),
    "Ubar widened": (_scale("Ubar", "h", by=1.5), "Ubar", "not inside U ⊖ K Z"),
    "condition8 slack": (lambda d: d["condition8"][3].update(slack=1.0), "condition8", "slack"),
    "condition8 row dropped": (lambda d: d["condition8"].pop(), "condition8", "rows"),
    # the paper law's terminal set
    "Xf0 h x2": (_scale("Xf0", "h", by=2.0), "Xf0", "terminal set"),
    "Xf0 h x1e-6": (_scale("Xf0", "h", by=1e-6), "Xf0_support", "support values of X̄f(0)"),
    "Xf0 rows repeated": (_add_rows("Xf0", 50, moas=True), "Xf0", "repeats a row"),
    "Xf0 loose rows": (_add_rows("Xf0", 50, loose=3.0, moas=True), "Xf0", "touch no vertex"),
    "Xf0 rows beyond the cap": (_rows_beyond_cap("Xf0", limits.MAX_TERMINAL_ROWS), "Xf0", "MAX_TERMINAL_ROWS"),
    "moas.rows": (_set("moas", "rows", value=3), "moas", "rows"),
    "moas.index 1e9": (_set("moas", "index", value=10**9), "moas", "MAX_MOAS_ITER"),
    "Xf0_support halved": (_scale("Xf0_support", "Xbar", by=0.5), "Xf0_support", "support values"),
    # the tracking law: Ω_t, M_θ, λ_t and the waypoint range
    "Omega_t h x0.5": (_scale("tracking", "Omega_t", "h", by=0.5), "tracking", "steady state"),
    "Omega_t h x1e-6": (_scale("tracking", "Omega_t", "h", by=1e-6), "tracking", "steady state"),
    "Omega_t h x1.5": (_scale("tracking", "Omega_t", "h", by=1.5), "tracking", "not inside the constraints"),
    "Omega_t 200 loose rows": (_add_rows("Omega_t", 200, loose=2.0), "tracking", "touch no vertex"),
    "Omega_t 200 repeated rows": (_add_rows("Omega_t", 200), "tracking", "repeats a row"),
    "Omega_t rows beyond the cap": (_rows_beyond_cap("Omega_t", limits.MAX_TERMINAL_ROWS), "tracking",
                                    "MAX_TERMINAL_ROWS"),
    "Omega_t 300 supporting rows": (_omega_supporting_rows, "tracking", "not facets"),
    "Omega_t of 1e5 vertices": (_omega_cyclic, "tracking", "MAX_TERMINAL_VERTICES"),
    "waypoints widened": (_set("tracking", "waypoints", value=[-0.0658, 1.4]), "tracking", "admissible waypoint range"),
    "waypoints narrowed": (_set("tracking", "waypoints", value=[0.0, 1.0]), "tracking", "admissible waypoint range"),
    "lambda_t": (_set("tracking", "lambda_t", value=0.5), "tracking", "admissible waypoint range"),
    "Mtheta x2": (_scale("tracking", "Mtheta", by=2.0), "tracking", "steady-state map"),
    "tracking.index 1e9": (_set("tracking", "index", value=10**9), "tracking", "MAX_MOAS_ITER"),
    # what sizes the load or conditions the online QP
    "N 1e5": (_set("N", value=100_000), "N", "MAX_HORIZON"),
    "N 2000": (_set("N", value=2000), "N", "MAX_HORIZON"),
    "N 0": (_set("N", value=0), "N", "must be >= 1"),
    "Q x1e9": (_scale("Q", by=1e9), "Q", "MAX_WEIGHT"),
    "R 1e-9": (_set("R", value=[[1e-9]]), "R", "MIN_WEIGHT"),
}
#: edits of the online law's settings (controller.json only)
LAW_CASES: dict[str, tuple[Callable[[dict], None], str, str]] = {
    "T 1e300": (_set("T", value=1e300), "T", "MAX_OFFSET_WEIGHT"),
    "T 1e12": (_set("T", value=1e12), "T", "MAX_OFFSET_WEIGHT"),
    "T -1": (_set("T", value=-1.0), "T", "> 0"),
    "qp max_iter 2^31": (_set("solver", "max_iter", value=2**31), "solver", "MAX_QP_ITER"),
    "qp max_iter 400 digits": (_set("solver", "max_iter", value=10**400), "solver", "max_iter"),
    "qp time_limit 1e9": (_set("solver", "time_limit", value=1e9), "solver", "MAX_QP_TIME_LIMIT"),
    "osqp scaling 1e20": (_set("solver", "scaling", value=10**20), "solver", "scaling"),
    "osqp rho 0": (_set("solver", "rho", value=0.0), "solver", "rho"),
    "qp margin 0.5": (_set("solver", "margin", value=0.5), "solver", "margin"),
}


def _measured(fn: Callable[[], Any]) -> tuple[BaseException | None, float, int]:
    """Run ``fn``: the exception it raised (None), its wall time and its peak of allocations (numpy's
    included: numpy reports its buffers to tracemalloc)."""
    tracemalloc.start()
    t = time.perf_counter()
    err: BaseException | None = None
    try:
        fn()
    except BaseException as e:  # noqa: BLE001 - the test inspects it
        err = e
    dt = time.perf_counter() - t
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return err, dt, peak


def _assert_refused(path: Path, load: Callable[[Path], Any], key: str, phrase: str) -> str:
    err, dt, peak = _measured(lambda: load(path))
    assert err is not None, f"{path.name}: the re-signed edit was loaded"
    assert isinstance(err, TbmpcError) and err.exit_code == 2, f"{type(err).__name__}: {err}"
    msg = str(err)
    assert "\n" not in msg and str(path) in msg and f"key '{key}'" in msg and phrase in msg, msg
    assert dt < MAX_SECONDS and peak < MAX_BYTES, (msg, dt, peak)
    return msg


@pytest.fixture(scope="module")
def build() -> Path:
    return pristine_build()


@pytest.mark.parametrize("case", [*CASES, *LAW_CASES])
def test_resigned_controller_is_refused_naming_the_key(build: Path, tmp_path: Path, case: str) -> None:
    edit, key, phrase = {**CASES, **LAW_CASES}[case]
    bad = resign(build / "controller.json", edit, tmp_path / "controller.json")
    _assert_refused(bad, load_controller, key, phrase)


@pytest.mark.parametrize("case", ["W.h x6", "W row dropped", "Z 500 rows", "mrpi.s 1e9", "Xbar widened",
                                  "Xf0 rows repeated", "Omega_t h x0.5", "waypoints widened", "N 2000", "Q x1e9"])
def test_resigned_sets_is_refused_naming_the_key(build: Path, tmp_path: Path, case: str) -> None:
    edit, key, phrase = CASES[case]
    bad = resign(build / "sets.json", edit, tmp_path / "sets.json")
    msg = _assert_refused(bad, load_sets, key, phrase)
    assert isinstance(_measured(lambda: load_sets(bad))[0], SetsError), msg


def test_untouched_files_load_and_the_load_is_measured(build: Path, tmp_path: Path) -> None:
    """A re-signed copy with no edit is the file itself: it loads, into the design the pipeline wrote."""
    same = resign(build / "controller.json", lambda d: None, tmp_path / "controller.json")
    assert json.loads(same.read_text()) == json.loads((build / "controller.json").read_text())  # the checksum rule
    load_controller(same)
    times: dict[str, float] = {}
    for name, load in (("controller.json", load_controller), ("sets.json", load_sets)):
        load(build / name)  # warm: imports, Qhull
        runs = []
        for _ in range(5):
            t = time.perf_counter()
            load(build / name)
            runs.append(time.perf_counter() - t)
        times[name] = float(np.median(runs))
        err, _, peak = _measured(lambda: load(build / name))
        assert err is None and peak < MAX_BYTES, (err, peak)
    d = load_controller(build / "controller.json")
    stored = json.loads((build / "controller.json").read_text())
    assert d.W.vertices is not None and len(d.W.vertices) == len(stored["W"]["vertices"])
    assert d.Xbar.vertices is None and d.Xf0.vertices is None and d.tracking.omega.vertices is None
    lo, hi = d.waypoint_range
    assert -0.1 < lo < 0.0 and 1.2 < hi < 1.4  # the paper's constraints: X̄'s position range, λ_t = 0.99
    print(f"load (median of 5): controller.json {1e3 * times['controller.json']:.0f} ms, "
          f"sets.json {1e3 * times['sets.json']:.0f} ms")
    assert max(times.values()) < MAX_SECONDS


def test_vertices_listed_beside_untrusted_sets_are_dropped(build: Path, tmp_path: Path) -> None:
    """X̄ with a wrong vertex listed beside it: the vertex is never used (support values of X̄ come from
    its H), so the file loads and the design carries no vertices for X̄."""
    ok = resign(build / "controller.json", lambda d: d["Xbar"].update(vertices=[[0.0, 0.0, 0.0]]),
                tmp_path / "controller.json")
    d = load_controller(ok)
    assert d.Xbar.vertices is None
    np.testing.assert_allclose(d.Xbar.support(np.eye(3)), d.x_hi)


# --------------------------------------------------------------------------- through the commands


def _replay_dir(tmp: Path) -> Path:
    src = pristine_build()
    for name in ("validation.mcap", "controller.json", "replay.json"):
        shutil.copy2(src / name, tmp / name)
    return tmp


@pytest.mark.parametrize("case", ["W.h x6", "Omega_t h x0.5", "N 1e5", "mrpi.s 1e9", "T 1e300"])
def test_replay_refuses_a_resigned_controller(tmp_path: Path, case: str) -> None:
    d = _replay_dir(tmp_path)
    edit, key, phrase = {**CASES, **LAW_CASES}[case]
    resign(d / "controller.json", edit)
    before = (d / "replay.json").read_bytes()
    t = time.perf_counter()
    r = invoke("replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
               "--out", d / "replay.json")
    assert time.perf_counter() - t < MAX_SECONDS
    assert_user_error(r, str(d / "controller.json"), f"key '{key}'", phrase)
    assert_untouched(d / "replay.json", before)


def test_simulate_refuses_a_resigned_controller(tmp_path: Path) -> None:
    d = _replay_dir(tmp_path)
    resign(d / "controller.json", _set("solver", "max_iter", value=2**31))
    r = invoke("simulate", "--config", CONFIG, "--scenario", "validation", "--duration", "1",
               "--controller", d / "controller.json", "--out", d / "validation.mcap")
    assert_user_error(r, str(d / "controller.json"), "key 'solver'", "MAX_QP_ITER")


@pytest.mark.parametrize("case", ["mrpi.s 1e9", "Omega_t h x0.5", "W.h x6"])
def test_export_refuses_resigned_sets(tmp_path: Path, case: str) -> None:
    src = pristine_build()
    shutil.copy2(src / "controller.json", tmp_path / "controller.json")
    edit, key, phrase = CASES[case]
    resign(src / "sets.json", edit, tmp_path / "sets.json")
    before = (tmp_path / "controller.json").read_bytes()
    r = invoke("export", "--sets", tmp_path / "sets.json", "--config", CONFIG, "--out", tmp_path / "controller.json")
    assert_user_error(r, str(tmp_path / "sets.json"), f"key '{key}'", phrase)
    assert_untouched(tmp_path / "controller.json", before)


def test_report_refuses_resigned_sets(tmp_path: Path) -> None:
    src = pristine_build()
    for name in ("sets.json", "replay.json", "controller.json"):
        shutil.copy2(src / name, tmp_path / name)
    resign(tmp_path / "sets.json", CASES["Xbar widened"][0])
    r = invoke("report", tmp_path, "--out", tmp_path / "report.md", "--no-html")
    assert_user_error(r, str(tmp_path / "sets.json"), "key 'Xbar'")
    assert not (tmp_path / "report.md").exists()


@pytest.mark.parametrize("key,value,needle", [
    ("T", 1e300, "MAX_OFFSET_WEIGHT"), ("T", 1e12, "MAX_OFFSET_WEIGHT"),
    ("qp_max_iter", 2**31, "MAX_QP_ITER"), ("qp_time_limit", 1e9, "MAX_QP_TIME_LIMIT"),
    ("Q", [1e9, 1.0, 1.0], "MAX_WEIGHT"), ("R", 1e-9, "MIN_WEIGHT"),
])
def test_config_applies_the_same_bounds(tmp_path: Path, key: str, value: Any, needle: str) -> None:
    """The config's controller section is bounded by the limits the loaders apply; export refuses it
    before reading anything, naming the config and the key."""
    src = pristine_build()
    doc = config_doc()
    doc["controller"][key] = value
    cfg = write_config(tmp_path / "p.yaml", doc)
    shutil.copy2(src / "sets.json", tmp_path / "sets.json")
    r = invoke("export", "--sets", tmp_path / "sets.json", "--config", cfg, "--out", tmp_path / "controller.json")
    assert_user_error(r, str(cfg), f"key 'controller.{key}'", needle)
    assert not (tmp_path / "controller.json").exists()


# --------------------------------------------------------------------------- the parts


def test_bounds_state_their_interval_and_constant() -> None:
    assert limits.HORIZON.problem(30) is None
    assert limits.HORIZON.problem(2000) == "must be <= 500 (MAX_HORIZON), got 2000"
    assert limits.HORIZON.problem(0) == "must be >= 1, got 0"
    assert limits.SOLVER_BOUNDS["eps"].problem(0.5) == "must be in (0, 0.01), got 0.5"
    assert limits.SOLVER_BOUNDS["margin"].problem(0.01) == "must be in [0, 0.01), got 0.01"
    assert limits.OFFSET_WEIGHT.problem(0.0) == "must be > 0, got 0"
    assert limits.WEIGHT.problem(1e-9) == "must be >= 1e-06 (MIN_WEIGHT), got 1e-09"
    assert "digits" in limits.SOLVER_BOUNDS["max_iter"].problem(10**400)
    assert not limits.OFFSET_WEIGHT.holds(float("nan")) and not limits.OFFSET_WEIGHT.holds(float("inf"))


def test_the_writer_refuses_what_a_loader_would(build: Path) -> None:
    """design_payload (both writers) refuses a design beyond the bounds: no file is written that no loader takes."""
    d = load_sets(build / "sets.json")
    design_payload(d, with_law=False)
    for change, key in (({"N": limits.MAX_HORIZON + 1}, "'N'"), ({"T": 1e12}, "'T'"),
                        ({"mrpi": replace(d.mrpi, s=limits.MAX_TUBE_GENERATORS)}, "'mrpi'")):
        with pytest.raises(SetsError, match=key):
            design_payload(replace(d, **change), with_law=False, where="out.json")


def test_check_qp_names_what_daqp_could_not_set_up(build: Path) -> None:
    """The preconditions of DAQP's setup on the condensed QP: H positive definite and well conditioned
    (T blamed when the inputs' block alone is fine), and no row whose tightened bounds cross."""
    d = load_controller(build / "controller.json")
    check_qp(d, "c.json")
    with pytest.raises(TbmpcError, match=r"c\.json: key 'T': the online QP's Hessian has condition number"):
        check_qp(replace(d, T=1e300), "c.json")
    om = d.tracking.omega
    thin = replace(d, tracking=replace(d.tracking, omega=Polytope(om.H, om.h * 1e-3)),
                   solver=replace(d.solver, margin=1e-3))
    with pytest.raises(TbmpcError, match=r"key 'tracking': Ω_t is thinner than twice the solver's margin"):
        check_qp(thin, "c.json")
    h = d.Ubar.h.copy()
    narrow = replace(d, Ubar=Polytope(d.Ubar.H, np.array([h[0], -h[0] + 1e-4])), solver=replace(d.solver, margin=1e-3))
    with pytest.raises(TbmpcError, match=r"key 'Ubar': Ū is thinner"):
        check_qp(narrow, "c.json")


def _leaves(o: Any, pre: tuple = ()) -> list[tuple]:
    """Paths to the values of a document (lists by their first, middle and last entries)."""
    if isinstance(o, dict):
        return [p for k, v in o.items() if k not in ("checksum", "schema") for p in _leaves(v, (*pre, k))]
    if isinstance(o, list):
        idx = sorted({0, len(o) // 2, len(o) - 1}) if o else []
        return [pre, *[p for i in idx for p in _leaves(o[i], (*pre, i))]]
    return [pre]


def test_any_single_value_edit_is_loaded_or_refused_never_a_crash(build: Path, tmp_path: Path) -> None:
    """80 re-signed edits of one value each, anywhere in controller.json, to values of every JSON type
    and extreme numbers: each loads or is refused with exit 2 (a TbmpcError), in the time bound."""
    import random

    doc = json.loads((build / "controller.json").read_text())
    paths = [p for p in _leaves(doc) if p]
    rng = random.Random(7)
    values = [0, -1, 0.5, 7, 2**31, 10**20, 1e300, -1e300, 1e-300, True, None, "x", [], {}, [1.0, 2.0], [[1.0]]]
    refused = 0
    for n in range(80):
        path, value = rng.choice(paths), rng.choice(values)
        bad = resign(build / "controller.json", _set(*path, value=value), tmp_path / f"c{n}.json")
        err, dt, _ = _measured(lambda: load_controller(bad))
        assert err is None or (isinstance(err, TbmpcError) and err.exit_code == 2), (path, value, repr(err))
        assert dt < MAX_SECONDS, (path, value, dt)
        refused += err is not None
    assert refused > 40  # most values of a design cannot change alone
