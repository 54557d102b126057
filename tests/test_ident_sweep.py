"""The α/β sweep: fast path = straightforward path, the choice rule, consistency with `tbmpc sets`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ident_helpers import simulate_dataset
from tbmpc_cli.stages.inputs import hull_options
from tbmpc_cli.stages.sweep import tube_settings
from tbmpc_cli.ident.errors import NoFeasibleCell
from tbmpc_cli.ident.coverage import disturbance_set
from tbmpc_cli.ident.identify import identify
from tbmpc_cli.ident.sweep import BOUND_TOL, HullOptions, SweepResult, evaluate_cell, sweep_alpha_beta
from tbmpc_cli.sets.design import constraint_sets
from ident_helpers import sweep_naive
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.sets.design import design_sets

GRID_A = [0.90, 0.94, 0.97, 0.99]
GRID_B = [0.90, 0.93, 0.96]


@pytest.fixture(scope="module")
def ds() -> Dataset:
    return simulate_dataset(n=1200, noise=(1e-3, 4e-3, 2e-3), seed=11)


@pytest.fixture(scope="module")
def fast(ds: Dataset, paper_cfg) -> SweepResult:
    return sweep_alpha_beta(ds, tube_settings(paper_cfg), axes=ds.axes, alphas=GRID_A, betas=GRID_B, hull=hull_options(paper_cfg))


def _key(c):
    return (c.alpha, c.beta)


@pytest.mark.parametrize("trim", [True, False])
def test_fast_path_equals_straightforward_path(ds: Dataset, paper_cfg, trim: bool) -> None:
    fast = sweep_alpha_beta(ds, tube_settings(paper_cfg), axes=ds.axes, alphas=GRID_A, betas=GRID_B,
                            hull=hull_options(paper_cfg), trim=trim)
    naive = sweep_naive(ds, tube_settings(paper_cfg), axes=ds.axes, alphas=GRID_A, betas=GRID_B,
                        hull=hull_options(paper_cfg), trim=trim)
    assert [_key(c) for c in fast.cells] == [_key(c) for c in naive.cells]
    for f, n in zip(fast.cells, naive.cells):
        np.testing.assert_allclose(f.A, n.A, atol=1e-10)
        np.testing.assert_allclose(f.B, n.B, atol=1e-10)
        assert f.feasible == n.feasible and f.mrpi_s == n.mrpi_s
        assert f.z_position_width == pytest.approx(n.z_position_width, rel=1e-8)


def test_process_pool_gives_the_same_cells(ds: Dataset, paper_cfg, fast: SweepResult) -> None:
    ticks: list[float] = []
    par = sweep_alpha_beta(ds, tube_settings(paper_cfg), axes=ds.axes, alphas=GRID_A, betas=GRID_B, jobs=2, progress=ticks.append, hull=hull_options(paper_cfg))
    assert len(ticks) == len(GRID_A) and ticks == sorted(ticks) and ticks[-1] == 1.0  # the fraction of rows done
    assert [c.to_dict() for c in par.cells] == [c.to_dict() for c in fast.cells]


def test_cells_are_the_identification_of_their_bounds(ds: Dataset, fast: SweepResult) -> None:
    for c in fast.cells[::5]:
        m = identify(ds, alpha=c.alpha, beta=c.beta).model
        np.testing.assert_allclose(c.A, m.A, atol=1e-12)
        np.testing.assert_allclose(c.B, m.B, atol=1e-12)


def test_choice_rule_and_payload(fast: SweepResult) -> None:
    best = fast.best
    assert best is not None and best.feasible
    feasible = [c.z_position_width for c in fast.cells if c.feasible]
    assert best.z_position_width == pytest.approx(min(feasible), rel=1e-9)
    first = next(c for c in fast.cells if c.feasible and c.z_position_width <= min(feasible) * (1 + 1e-9))
    assert best is first  # ties go to the first cell in grid order
    p = fast.payload()
    assert p["best"] == {"alpha": best.alpha, "beta": best.beta}
    assert len(p["cells"]) == len(GRID_A) * len(GRID_B)
    for c in p["cells"]:
        assert {"alpha", "beta", "A", "B", "z_position_width", "feasible"} <= set(c)
        assert np.asarray(c["A"]).shape == (3, 3) and np.asarray(c["B"]).shape == (3, 1)
        assert c["z_position_width"] == pytest.approx(c["z_support"][0] + c["z_support"][3])
    # the width grows when the bound on a_v is tightened below the unconstrained value
    w = fast.width_grid()
    assert w[0, -1] > w[-1, -1]


def test_sweep_cell_is_what_tbmpc_sets_computes(ds: Dataset, paper_cfg, fast: SweepResult) -> None:
    best = fast.best
    assert best is not None
    model = identify(ds, alpha=best.alpha, beta=best.beta).model
    ic = paper_cfg.identification
    W = disturbance_set(ds, model, ds.axes, inflate=ic.inflate if ic.coverage is None else None, coverage=ic.coverage).W
    d = design_sets(model, W, paper_cfg.controller, paper_cfg.constraints, paper_cfg.sets)
    assert d.feasible and d.mrpi.s == best.mrpi_s
    hz = d.z_axis_support()
    np.testing.assert_allclose(np.r_[hz[0], hz[1]], best.z_support, rtol=1e-12)
    # and independently of the MRPI class: h_Z(±e1) = (1 − α)⁻¹ Σ_{i<s} max_v ±(A_K^i w_v)_1
    AK, V = d.AK, W.vertices
    tot_p = tot_m = 0.0
    P = np.eye(3)
    for _ in range(d.mrpi.s):
        x1 = (V @ P.T)[:, 0]
        tot_p, tot_m = tot_p + x1.max(), tot_m + (-x1).max()
        P = AK @ P
    width = (tot_p + tot_m) / (1 - d.mrpi.alpha)
    assert best.z_position_width == pytest.approx(width, rel=1e-12)


def test_infeasible_and_failed_cells(ds: Dataset, paper_cfg, fast: SweepResult) -> None:
    tight = dataclasses.replace(paper_cfg, constraints=dataclasses.replace(paper_cfg.constraints, position=(-0.1, 0.1)))
    res = sweep_alpha_beta(ds, tube_settings(tight), axes=ds.axes, alphas=GRID_A[:2], betas=GRID_B[:2], hull=hull_options(tight))
    assert not any(c.feasible for c in res.cells)
    assert all("condition (8) fails on 'position" in c.reason for c in res.cells)
    with pytest.raises(NoFeasibleCell, match=r"no cell of the 2×2 grid .* satisfies condition \(8\); the closest") as err:
        res.require_best()
    assert err.value.exit_code == 1
    # a W with no interior (flat residual cloud) is a failed cell with the reason, not a crash
    c = fast.cells[0]
    flat = np.c_[np.zeros(200), np.random.default_rng(0).normal(size=(200, 2)) * 1e-3]
    cell = evaluate_cell(c.alpha, c.beta, c.A, c.B, flat, tube_settings(paper_cfg), HullOptions())
    assert not cell.feasible and cell.z_position_width is None and "interior" in cell.reason
    inflated = evaluate_cell(c.alpha, c.beta, c.A, c.B, flat, tube_settings(paper_cfg), HullOptions(inflate=(1e-4, 1e-4, 1e-4)))
    assert inflated.z_position_width is not None
    # a K that does not stabilise: A_K not Schur
    bad = dataclasses.replace(paper_cfg, controller=dataclasses.replace(paper_cfg.controller, K=(0.5, 0.4, 1.0)))
    cell = evaluate_cell(c.alpha, c.beta, c.A, c.B, flat, tube_settings(bad), HullOptions(inflate=(1e-4, 1e-4, 1e-4)))
    assert "not Schur" in cell.reason and not cell.feasible


def test_edge_of_grid_is_reported_only_where_the_bound_is_active(ds: Dataset, paper_cfg, fast: SweepResult) -> None:
    best = fast.best
    assert best is not None
    notes = fast.edge_notes()
    active = [fast.bound_active("alpha", best.alpha), fast.bound_active("beta", best.beta)]
    on_edge = [best.alpha in (GRID_A[0], GRID_A[-1]) and active[0], best.beta in (GRID_B[0], GRID_B[-1]) and active[1]]
    assert len(notes) == sum(on_edge)
    assert all("value of the grid; a better cell may lie outside it" in n for n in notes)
    assert fast.payload()["notes"] == notes
    # two values per axis: the choice is always on an edge; the free fit is a_v ≈ 0.97, a_φ ≈ 0.939
    tube, hull = tube_settings(paper_cfg), hull_options(paper_cfg)
    above = sweep_alpha_beta(ds, tube, axes=ds.axes, alphas=[0.985, 0.995], betas=[0.95, 0.99], hull=hull)
    assert all(c.A[1, 1] < c.alpha - BOUND_TOL and c.A[2, 2] < c.beta - BOUND_TOL for c in above.cells)
    assert above.best is not None and above.best.alpha == 0.985 and above.best.beta == 0.95  # ties: first in grid order
    assert not above.bound_active("alpha", 0.985) and not above.bound_active("beta", 0.95)
    assert above.edge_notes() == []  # every cell is the same model: the grid's values are not binding
    below = sweep_alpha_beta(ds, tube, axes=ds.axes, alphas=[0.985, 0.995], betas=[0.86, 0.90], hull=hull)
    assert all(c.A[2, 2] == c.beta for c in below.cells)  # the bound on a_φ is active in every cell
    assert below.best is not None
    beta_notes = [n for n in below.edge_notes() if n.startswith("the chosen beta")]
    side = "lowest" if below.best.beta == 0.86 else "highest"
    assert beta_notes == [f"the chosen beta = {below.best.beta:g} is the {side} value of the grid; a better cell may lie "
                          "outside it (a_φ = β there: the bound is active; widen identification.sweep.beta)"]
    assert not any(n.startswith("the chosen alpha") for n in below.edge_notes())


@pytest.fixture(scope="module")
def tight(ds: Dataset, paper_cfg):
    """A sweep where no cell is feasible: position [-0.1, 0.1], velocity 0.03 (both far inside Z)."""
    cfg = dataclasses.replace(paper_cfg, constraints=dataclasses.replace(paper_cfg.constraints, position=(-0.1, 0.1),
                                                                         velocity=0.03))
    res = sweep_alpha_beta(ds, tube_settings(cfg), axes=ds.axes, alphas=GRID_A[:3], betas=GRID_B[:2], hull=hull_options(cfg))
    return cfg, res


def test_violation_and_the_closest_cell(tight) -> None:
    cfg, res = tight
    assert res.best is None and all(c.violation is not None and c.violation > 0 for c in res.cells)
    X, U, _, _ = constraint_sets(cfg.constraints)
    bounds = np.r_[X.h, U.h]
    lo, hi = cfg.constraints.position
    ranges = np.array([hi - lo, 0.06, 0.6, hi - lo, 0.06, 0.6, 1.12, 1.12])
    for c in res.cells:  # Σ max(0, h_Z + margin − h) / range, by hand
        excess = np.maximum(0.0, np.r_[c.z_support, c.kz_support] + cfg.sets.margin - bounds)
        assert c.violation == pytest.approx(float(np.sum(excess / ranges)), rel=1e-12)
    viol = [c.violation for c in res.cells]
    assert res.closest is res.cells[int(np.argmin(viol))]
    p = res.payload()
    assert p["best"] is None and p["n_feasible"] == 0
    assert (p["closest"]["alpha"], p["closest"]["beta"], p["closest"]["feasible"]) == (res.closest.alpha, res.closest.beta, False)
    assert [c["violation"] for c in p["cells"]] == viol


def test_remedy_widens_every_failing_row_and_is_checked(ds: Dataset, tight) -> None:
    cfg, res = tight
    rem, c = res.remedy, res.closest
    assert rem is not None and c is not None and (rem.alpha, rem.beta) == (c.alpha, c.beta)
    sup = np.r_[c.z_support, c.kz_support]
    failing = {r["name"] for r in rem.failing}
    assert failing == {"position <= 0.1", "position >= -0.1", "velocity <= 0.03", "velocity >= -0.03"}
    assert rem.failing[0]["relative"] == max(r["relative"] for r in rem.failing)  # the binding row first
    assert [w.key for w in rem.widenings] == ["position", "velocity"]
    lo, hi = rem.constraints.position
    m = cfg.sets.margin
    # each bound moved out to at least its support value plus the margin, by less than one rounding step more
    assert sup[3] + m <= -lo < sup[3] + m + 1e-3 + 1e-6 and sup[0] + m <= hi < sup[0] + m + 1e-3 + 1e-6
    assert max(sup[1], sup[4]) + m <= rem.constraints.velocity < max(sup[1], sup[4]) + m + 1e-3 + 1e-6
    assert (rem.constraints.angle, rem.constraints.input) == (cfg.constraints.angle, cfg.constraints.input)
    # the check is real: the cell, evaluated again under the widened constraints, is feasible
    widened = dataclasses.replace(cfg, constraints=rem.constraints)
    again = sweep_alpha_beta(ds, tube_settings(widened), axes=ds.axes, alphas=[c.alpha], betas=[c.beta],
                             hull=hull_options(widened))
    assert rem.verified and again.cells[0].feasible and again.remedy is None
    assert again.cells[0].slack == pytest.approx(rem.after.slack, rel=1e-9)
    # the widened bounds are not wider than needed: two rounding steps (1e-3) less on a bound fail it
    narrower = dataclasses.replace(rem.constraints, position=(lo + 2e-3, hi))
    short = sweep_alpha_beta(ds, tube_settings(dataclasses.replace(cfg, constraints=narrower)), axes=ds.axes,
                             alphas=[c.alpha], betas=[c.beta], hull=hull_options(cfg))
    assert not short.cells[0].feasible and "position >= " in short.cells[0].reason
    with pytest.raises(NoFeasibleCell) as err:
        res.require_best()
    msg = str(err.value)
    assert f"the closest, α = {c.alpha:g}, β = {c.beta:g}" in msg and f"'{rem.failing[0]['name']}' by" in msg
    assert f"widen constraints.position to [{lo:g}, {hi:g}] and constraints.velocity to {rem.constraints.velocity:g}" in msg
    assert "checked: that cell then satisfies condition (8)" in msg and "\n" not in msg
