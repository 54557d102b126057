"""The stated coverage of W and W calibrated to a coverage (tbmpc_cli.ident.coverage), against
independent computations: brute-force leave-one-out by LPs, the HiGHS ∞-distance, Qhull's Delaunay
point location, and simulated flights W never saw."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, Delaunay
from typer.testing import CliRunner

from ident_helpers import PAPER_A, PAPER_B, simulate_dataset
from tbmpc_cli.stages.sweep import tube_settings
from tbmpc_cli.stages.inputs import hull_options
from tbmpc_cli.core.artifacts import write_json_artifact
from tbmpc_cli.cli import app
from tbmpc_cli.core.config import load_config
from tbmpc_cli.core.errors import ConfigError
from tbmpc_cli.ident.coverage import (
    box_distance,
    box_shape,
    calibrate,
    disturbance_set,
    disturbance_with_coverage,
    loo_outside_count,
    pair_groups,
)
from tbmpc_cli.stages.hull import load_disturbance, save_disturbance, stated_coverage
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.identify import identify
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.stages.identify import save_model
from tbmpc_cli.ident.sweep import HullOptions, sweep_alpha_beta
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.stages.ingest import save_dataset
from tbmpc_cli.replay.data import Section
from tbmpc_cli.report.compose import coverage_rows, coverage_sentence
from tbmpc_cli.stages.replay import coverage_summary
from tbmpc_cli.stages.report import WORDING
from tbmpc_cli.core.tube import sum_of_hulls_distance

CONFIG = Path("pipelines/ardrone2.yaml")
runner = CliRunner()


def in_hull_lp(p: np.ndarray, V: np.ndarray) -> bool:
    """p ∈ conv(V) by a feasibility LP (HiGHS): p = Vᵀλ, λ >= 0, Σλ = 1."""
    A_eq = np.vstack([V.T, np.ones(len(V))])
    res = linprog(np.zeros(len(V)), A_eq=A_eq, b_eq=np.r_[p, 1.0], bounds=[(0, None)] * len(V), method="highs")
    return res.status == 0


def lp_distance(p: np.ndarray, V: np.ndarray, shape: np.ndarray) -> float:
    """min_{u ∈ conv V} ‖D⁻¹(p − u)‖_∞ by the HiGHS LP of the invariant-set engine."""
    return sum_of_hulls_distance(p / shape, (V / shape)[None, :, :])


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    return np.random.default_rng(3).standard_t(df=5, size=(150, 3)) * [1e-4, 3e-3, 1.4e-3]


# --------------------------------------------------------------------------- leave-one-out


def test_loo_is_the_vertex_fraction_against_brute_force(cloud: np.ndarray) -> None:
    brute = sum(not in_hull_lp(cloud[i], np.delete(cloud, i, axis=0)) for i in range(len(cloud)))
    assert brute == loo_outside_count(cloud) == len(ConvexHull(cloud).vertices)  # Efron: outside = vertices
    assert 0 < brute < len(cloud) // 2
    # a duplicated vertex is inside the hull of the others (its copy): both copies leave the count
    v = ConvexHull(cloud).vertices[0]
    dup = np.vstack([cloud, cloud[v]])
    assert loo_outside_count(dup) == brute - 1
    assert sum(not in_hull_lp(dup[i], np.delete(dup, i, axis=0)) for i in range(len(dup))) == brute - 1


def test_loo_of_an_inflated_w_against_brute_force(cloud: np.ndarray) -> None:
    m = np.array([2e-5, 6e-4, 3e-4])
    # outside conv(others) ⊕ box(m) ⇔ the (m-scaled) ∞-distance to conv(others) exceeds 1
    brute = sum(lp_distance(cloud[i], np.delete(cloud, i, axis=0), m) > 1 + 1e-9 for i in range(len(cloud)))
    got = loo_outside_count(cloud, m)
    assert got == brute
    assert 0 < got < loo_outside_count(cloud)
    d = disturbance_with_coverage(cloud, inflate=m)
    assert d.coverage["loo_outside_W"] == pytest.approx(brute / len(cloud))
    assert d.coverage["loo_vertices"] == len(ConvexHull(cloud).vertices)


# --------------------------------------------------------------------------- distances, calibration


def test_box_distance_equals_the_lp_distance(cloud: np.ndarray) -> None:
    rng = np.random.default_rng(4)
    shape = box_shape(cloud)
    V = cloud[ConvexHull(cloud).vertices]
    pts = rng.normal(size=(60, 3)) * cloud.std(axis=0) * 2.5
    ref = np.array([lp_distance(p, V, shape) for p in pts])
    assert (ref > 0).sum() > 10 and (ref == 0).sum() > 5
    np.testing.assert_allclose(box_distance(V, pts, shape), ref, rtol=1e-7, atol=1e-9)
    # a flat W (exact kinematic row: zero position residual) gets the same exact distances
    flat = V.copy()
    flat[:, 0] = 0.0
    ref = np.array([lp_distance(p, flat, shape) for p in pts])
    np.testing.assert_allclose(box_distance(flat, pts, shape), ref, rtol=1e-7, atol=1e-9)


def test_calibrate_is_the_smallest_theta() -> None:
    d = np.r_[np.zeros(900), np.linspace(0.01, 2.0, 100)]
    for p in (0.9, 0.95, 0.999, 1.0):
        k = int(np.floor((1 - p) * len(d) + 1e-9))
        th = calibrate(d, p)
        assert (d > th).sum() <= k
        smaller = d[d < th]
        assert len(smaller) == 0 or (d > smaller.max()).sum() > k
    assert calibrate(d, 1.0) == 2.0 and calibrate(d, 0.85) == 0.0


def test_calibrated_w_reaches_p_and_no_smaller_margin_does() -> None:
    ds = simulate_dataset(n=3000, noise=(1e-4, 3e-3, 1.4e-3), segments=6, seed=5)
    model = LinearModel(tau=0.05, A=PAPER_A, B=PAPER_B)
    p = 0.995
    d = disturbance_set(ds, model, ds.axes, coverage=p)
    c = d.coverage
    n = c["n"]
    k = int(np.floor((1 - p) * n + 1e-9))
    assert c["block"]["by"] == "segment" and c["block"]["folds"] == 6
    assert c["block"]["outside"] <= k < c["block"]["plain_outside"]
    assert c["predicted_outside"] == c["block"]["outside_fraction"] <= 1 - p
    inf = c["inflation"]
    assert inf["method"] == "scaled box" and inf["theta"] > 0
    np.testing.assert_allclose(d.inflate, inf["theta"] * np.array(inf["shape"]), rtol=1e-15)
    np.testing.assert_allclose(inf["shape"], _residuals(ds, model).std(axis=0), rtol=1e-12)  # σ_j of the residuals
    # the explicit margin θ·σ rebuilds the same W; 0.1 % less margin misses p on the same folds
    same = disturbance_set(ds, model, ds.axes, inflate=d.inflate)
    np.testing.assert_allclose(same.W.support(np.eye(3)), d.W.support(np.eye(3)), rtol=1e-12)
    assert same.coverage["block"]["outside"] == c["block"]["outside"]
    assert same.coverage["inflation"]["method"] == "explicit box"
    less = disturbance_set(ds, model, ds.axes, inflate=d.inflate * 0.999)
    assert less.coverage["block"]["outside"] > k
    with pytest.raises(IdentError, match="not both"):
        disturbance_set(ds, model, ds.axes, coverage=p, inflate=1e-4)
    with pytest.raises(IdentError, match="coverage 0: must be in"):
        disturbance_set(ds, model, ds.axes, coverage=0.0)


def _residuals(ds: Dataset, model: LinearModel) -> np.ndarray:
    X, U, Xn = ds.pairs()
    return Xn - X @ model.A.T - U[:, None] * model.B.T


def test_block_estimate_is_an_independent_leave_one_fold_out_count() -> None:
    ds = simulate_dataset(n=800, noise=(1e-4, 3e-3, 1.4e-3), segments=4, seed=6)
    model = LinearModel(tau=0.05, A=PAPER_A, B=PAPER_B)
    Wk = _residuals(ds, model)
    labels, by = pair_groups(ds, ds.axes)
    d = disturbance_set(ds, model, ds.axes)
    # Qhull's Delaunay point location of each held-out residual in the hull of the other segments
    out = sum(int((Delaunay(Wk[labels != g]).find_simplex(Wk[labels == g]) < 0).sum()) for g in np.unique(labels))
    assert by == "segment" and d.coverage["block"]["plain_outside"] == d.coverage["block"]["outside"] == out > 0
    assert d.coverage["loo_outside"] == pytest.approx(len(ConvexHull(Wk).vertices) / len(Wk))


def test_pair_groups_logs_segments_blocks() -> None:
    ds = simulate_dataset(n=600, segments=3, seed=1)
    labels, by = pair_groups(ds, ds.axes)
    m = ds.pair_mask().sum()
    assert by == "segment" and len(labels) == 2 * m and np.array_equal(labels[:m], labels[m:])
    ds.meta = {"segments": [{"id": 0, "source": 0}, {"id": 1, "source": 0}, {"id": 2, "source": 1}]}
    labels, by = pair_groups(ds, ds.axes)
    assert by == "log" and set(labels) == {0, 1}
    ds.meta = {"segments": [{"id": 0, "source": "x"}]}  # malformed: segments, not logs
    assert pair_groups(ds, ds.axes)[1] == "segment"
    one = simulate_dataset(n=600, segments=1, seed=1)
    labels, by = pair_groups(one, ["x"])
    assert by == "block" and np.array_equal(np.bincount(labels), [120, 120, 120, 120, 119])
    assert np.all(np.diff(labels) >= 0)  # contiguous in time


# --------------------------------------------------------------------------- tbmpc hull, config


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_hull_holdout_counts_equal_an_independent_count(tmp_path: Path) -> None:
    ident = simulate_dataset(n=1500, noise=(1e-4, 3e-3, 1.4e-3), segments=5, seed=7)
    save_dataset(tmp_path / "ident.npz", ident)
    held = simulate_dataset(n=900, noise=(1e-4, 3e-3, 1.4e-3), segments=2, seed=8)
    held.valid[100:130] = False  # flagged samples are not residuals
    save_dataset(tmp_path / "held.npz", held)
    model = LinearModel(tau=0.05, A=PAPER_A, B=PAPER_B)
    save_model(tmp_path / "model.json", model)
    out = tmp_path / "disturbance.json"
    r = run("hull", tmp_path / "ident.npz", "--model", tmp_path / "model.json", "--config", CONFIG, "--out", out,
            "--holdout", tmp_path / "held.npz", "--coverage", "0.99")
    assert r.exit_code == 0, r.output
    assert "leave one segment out (5 folds)" in r.output and "holdout (never used for W)" in r.output
    assert "Efron 1965" in r.output and "calibrated to coverage 0.99" in r.output
    doc = json.loads(out.read_text())
    h = doc["coverage"]["holdout"]
    assert h["inputs"] == [str(tmp_path / "held.npz")]
    assert str(tmp_path / "held.npz") in [i["path"] for i in doc["inputs"]]
    # independently: the residuals by hand, membership in W (from the file) by Qhull's Delaunay
    # point location over its vertices, and by LP for the residuals it puts outside
    Wh = _residuals(held, model)
    assert h["n"] == len(Wh) == 2 * int(held.pair_mask().sum())
    W = load_disturbance(out).W
    out_W = Delaunay(W.vertices).find_simplex(Wh) < 0
    assert h["outside"] == int(out_W.sum()) and not any(in_hull_lp(w, W.vertices) for w in Wh[out_W])
    train = _residuals(ident, model)
    assert h["plain_outside"] == int((Delaunay(train).find_simplex(Wh) < 0).sum()) > h["outside"]
    assert doc["inflate"] == doc["coverage"]["inflation"]["margin"] and doc["coverage"]["target"] == 0.99
    # bad values: one line, exit 2, the artifact untouched
    before = out.read_bytes()
    for extra in (["--coverage", "0"], ["--coverage", "0.99", "--inflate", "1e-4"], ["--holdout", tmp_path / "none.npz"]):
        r = run("hull", tmp_path / "ident.npz", "--model", tmp_path / "model.json", "--config", CONFIG, "--out", out, *extra)
        assert r.exit_code == 2 and r.output.count("\n") == 1 and "Traceback" not in r.output, r.output
    assert out.read_bytes() == before


def test_config_coverage_key(tmp_path: Path) -> None:
    cfg = load_config(CONFIG)
    assert cfg.identification.coverage == 0.999 and cfg.identification.inflate == (0.0, 0.0, 0.0)
    text = CONFIG.read_text()
    for bad, msg in (("coverage: 1.5", "must be in (0, 1]"), ("coverage: 0.999\n  inflate: [1.0e-4, 0, 0]", "not both")):
        p = tmp_path / "bad.yaml"
        p.write_text(text.replace("coverage: 0.999", bad))
        with pytest.raises(ConfigError, match=r"identification\.coverage.*" + msg.replace("(", r"\(").replace("]", r"\]")):
            load_config(p)
    opts = hull_options(cfg)
    assert opts.coverage == 0.999 and opts.inflate == (0.0, 0.0, 0.0)
    assert hull_options(cfg, inflate=(1e-4, 0, 0)).coverage is None  # an explicit margin overrides
    assert hull_options(cfg, coverage=0.99).coverage == 0.99


def test_sweep_uses_the_calibrated_w() -> None:
    cfg = load_config(CONFIG)
    ds = simulate_dataset(n=1500, noise=(1e-4, 3e-3, 1.4e-3), segments=4, seed=9)
    res = sweep_alpha_beta(ds, tube_settings(cfg), axes=ds.axes, alphas=[0.94, 0.97], betas=[0.92, 0.95], hull=hull_options(cfg))
    assert res.payload()["hull"]["coverage"] == 0.999
    for c in res.cells:
        m = identify(ds, alpha=c.alpha, beta=c.beta).model
        d = disturbance_set(ds, m, ds.axes, coverage=0.999)
        np.testing.assert_allclose(c.w_inflate, d.inflate, rtol=1e-9)
        assert c.w_vertices == d.n_vertices
    plain = sweep_alpha_beta(ds, tube_settings(cfg), axes=ds.axes, alphas=[0.94], betas=[0.92], hull=HullOptions())
    assert plain.cells[0].w_inflate == [0.0, 0.0, 0.0]
    assert plain.cells[0].z_position_width < res.cells[0].z_position_width


# --------------------------------------------------------------------------- replay and report


def test_replay_finds_the_stated_coverage_through_the_provenance(tmp_path: Path, cloud: np.ndarray) -> None:
    ds_labels = np.repeat(np.arange(3), 50)
    d = disturbance_with_coverage(cloud, ds_labels, "log", coverage=0.98)
    dist = tmp_path / "build" / "disturbance.json"
    save_disturbance(dist, d.W, d.n_points, d.summary())
    sets = tmp_path / "build" / "sets.json"
    write_json_artifact(sets, "tbmpc.sets/2", {"W": d.W.to_dict()}, [dist])
    ctl = tmp_path / "build" / "controller.json"
    write_json_artifact(ctl, "tbmpc.controller/3", {"N": 30}, [sets])
    found = stated_coverage(ctl)
    assert found is not None and found[1] == dist and found[0]["target"] == 0.98
    s = coverage_summary(Section(total=400, inside=397), ctl)
    assert s["outside"] == 3 and s["observed_outside"] == 3 / 400
    assert s["predicted_outside"] == d.coverage["predicted_outside"] and s["predicted_by"] == "leave one log out"
    # a moved build folder: found by name beside the file that records it
    moved = tmp_path / "moved"
    (tmp_path / "build").rename(moved)
    assert stated_coverage(moved / "controller.json")[1] == moved / "disturbance.json"
    # another disturbance.json than the one the sets were made from (sha256 differs): not claimed
    save_disturbance(moved / "disturbance.json", d.W, d.n_points + 1, d.summary())
    assert stated_coverage(moved / "controller.json") is None
    assert coverage_summary(Section(total=0, inside=0), moved / "controller.json")["predicted_outside"] is None


def test_report_shows_observed_next_to_predicted(cloud: np.ndarray) -> None:
    d = disturbance_with_coverage(cloud, np.repeat(np.arange(3), 50), "log", coverage=0.98, holdout=cloud[:20] * 1.5)
    rows = coverage_rows(d.coverage)
    text = " | ".join(" ".join(r) for r in rows)
    assert "Efron 1965" in text and "leave one log out (3 folds)" in text and "holdout" in text
    assert f"{d.coverage['block']['outside']} of 150" in text and "θ =" in text
    assert coverage_rows({"inflation": {"margin": ["x", 1, 2]}, "loo_outside": "?"})  # malformed: no crash
    replay = SimpleNamespace(sections={"disturbance": Section(total=2354, inside=2352)},
                             coverage={"predicted_outside": 0.00096, "predicted_by": "leave one log out"})
    b = SimpleNamespace(replay=replay, disturbance=None, wording=WORDING)
    assert coverage_sentence(b) == ("Residuals of this flight outside W: observed 2 of 2354 (0.085 %); predicted "
                                     "0.096 % (leave one log out estimate of tbmpc hull).")
    replay.coverage = None  # an older replay.json: the build's disturbance.json states it
    b.disturbance = {"coverage": d.coverage}
    assert f"predicted {100 * d.coverage['predicted_outside']:.3f} %" in coverage_sentence(b)


# --------------------------------------------------------------------------- flights W never saw


def test_calibrated_w_on_an_unseen_simulated_flight(tmp_path: Path) -> None:
    """The acceptance of benchmarks/coverage.py on shorter flights: three 30 s identification flights
    (seeds 81–83) with coverage 0.999, a fourth (seed 84) unseen. A 30 s flight has ~1150 residuals
    (one is 0.087 %) and W is calibrated on a third of the data of the 90 s benchmark, so the bound
    is 0.3 % + 0.2 percentage points; the plain hull misses at least three times as many."""
    from tbmpc_cli.stages.inputs import load_inputs
    from tbmpc_cli.stages.simulate import simulate_to_log

    cfg = load_config(CONFIG)
    logs = [tmp_path / f"ident-seed{s}.mcap" for s in (81, 82, 83, 84)]
    for s, p in zip((81, 82, 83, 84), logs):
        simulate_to_log(cfg, "identification", s, 30.0, p)
    ds, unseen = load_inputs(logs[:3], cfg), load_inputs(logs[3:], cfg)
    model = identify(ds, alpha=cfg.identification.alpha, beta=cfg.identification.beta).model
    d = disturbance_set(ds, model, ds.axes, coverage=cfg.identification.coverage, holdout=unseen)
    c = d.coverage
    assert c["block"]["by"] == "log" and c["block"]["folds"] == 3
    h = c["holdout"]
    assert h["n"] > 1000
    assert h["outside_fraction"] <= 0.003 + 0.002
    assert 3 * h["outside"] <= h["plain_outside"]
    # the holdout never entered W: the same W without it
    np.testing.assert_array_equal(disturbance_set(ds, model, ds.axes, coverage=0.999).W.h, d.W.h)


def test_tbmpc_run_passes_a_recorded_validation_log_as_holdout(tmp_path: Path) -> None:
    from tbmpc_cli.stages import pipeline
    from tbmpc_cli.stages.inputs import load_inputs
    from tbmpc_cli.stages.ingest import ingest_logs
    from tbmpc_cli.stages.simulate import simulate_to_log

    cfg = load_config(CONFIG)
    ident, flight = tmp_path / "ident.mcap", tmp_path / "flight.mcap"
    simulate_to_log(cfg, "identification", 91, 30.0, ident)
    simulate_to_log(cfg, "identification", 92, 20.0, flight)  # stands for a recorded validation flight
    run = dataclasses.replace(cfg.run, validation=dataclasses.replace(cfg.run.validation, log=str(flight)))
    cfg = dataclasses.replace(cfg, run=run)
    build = tmp_path / "build"
    save_dataset(build / "dataset.npz", ingest_logs([ident], cfg))
    model = identify(load_inputs([build / "dataset.npz"], cfg), alpha=cfg.identification.alpha, beta=cfg.identification.beta).model
    save_model(build / "model.json", model)
    ctx = pipeline.Context(cfg=cfg, build=build, logs=[ident], validation_log=flight, say=print, warn=lambda _m: None)
    hull_stage = next(s for s in pipeline.STAGES if s.name == "hull")
    assert flight in hull_stage.inputs(ctx)  # a new validation log re-runs the hull stage
    summary = hull_stage.run(ctx)
    h = json.loads((build / "disturbance.json").read_text())["coverage"]["holdout"]
    held = load_inputs([flight], cfg)
    assert h["inputs"] == [str(flight)] and h["n"] == 2 * int(held.pair_mask().sum())
    assert f"holdout {h['outside']}/{h['n']} outside" in summary and "predicted" in summary
    # without a recorded log (the simulated validation flight comes after the hull) there is no holdout
    ctx.cfg = load_config(CONFIG)
    assert hull_stage.inputs(ctx) == [build / "dataset.npz", build / "model.json"]
