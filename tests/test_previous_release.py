"""Artifacts of the previous release (tests/data/previous_release, see its README):
``sets.json`` keeps its schema and loads, re-verified, into the same design a fresh ``tbmpc sets``
computes from it; ``controller.json`` /2 is refused with a message naming the change, and a
controller exported again from the old ``sets.json`` flies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tbmpc_cli import TubeMPC
from tbmpc_cli.controller import ControllerError
from tbmpc_cli.core.config import load_config
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.sets.design import design_sets
from tbmpc_cli.stages.export import design_for_config, load_controller, save_controller
from tbmpc_cli.stages.sets import load_sets

OLD = Path(__file__).parent / "data" / "previous_release"
CONFIG = Path(__file__).resolve().parents[1] / "pipelines" / "ardrone2.yaml"


def test_a_previous_sets_json_loads_into_the_design_it_describes() -> None:
    d = load_sets(OLD / "sets.json")
    assert d.feasible and d.condition8 and d.mrpi.s >= 1
    cfg = load_config(CONFIG)
    fresh = design_sets(LinearModel(tau=d.tau, A=d.A, B=d.B), d.W, cfg.controller, cfg.constraints, cfg.sets)
    np.testing.assert_allclose(fresh.Xbar.h, d.Xbar.h, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fresh.Ubar.h, d.Ubar.h, rtol=1e-9, atol=1e-12)
    assert fresh.mrpi.s == d.mrpi.s and fresh.moas_index == d.moas_index
    assert (fresh.tracking.theta_lo, fresh.tracking.theta_hi) == pytest.approx((d.tracking.theta_lo, d.tracking.theta_hi))


def test_a_previous_controller_json_is_refused_naming_the_change(tmp_path) -> None:
    with pytest.raises(ControllerError) as err:
        load_controller(OLD / "controller.json")
    msg = str(err.value)
    assert "tbmpc.controller/2" in msg and "earlier tbmpc" in msg and "held the whole design" in msg
    # the remedy it names works: export again from the previous sets.json
    out = tmp_path / "controller.json"
    save_controller(out, design_for_config(load_sets(OLD / "sets.json"), load_config(CONFIG)))
    ctl = TubeMPC(load_controller(out), axis="x")
    ctl.reset(np.zeros(3), reference=0.0)
    ctl.set_reference(1.0)
    x = np.zeros(3)
    for _ in range(600):
        x = ctl.art.A @ x + ctl.art.B[:, 0] * ctl.step(x)
    assert abs(ctl.nominal_state[0] - 1.0) < 1e-3
