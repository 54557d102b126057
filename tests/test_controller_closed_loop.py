"""The TBMPC in the loop of the truth simulator (validation scenario), through the Policy protocol."""

from __future__ import annotations

import numpy as np
import pytest

import controller_helpers as h
from tbmpc_cli.controller.policy import TubePolicy
from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.sim.policy import Policy


@pytest.fixture(scope="module")
def flight():
    cfg = h.paper_config()
    art = h.paper_controller()
    policy = TubePolicy(art)
    record = fly(cfg, "validation", 3, 45.0, policy=policy)
    return cfg, art, policy, record


def test_policy_satisfies_the_simulator_protocol(flight):
    _, _, policy, _ = flight
    assert isinstance(policy, Policy)


def test_validation_flight_respects_the_constraints_and_logs_reference_and_nominal(flight):
    cfg, art, policy, rec = flight
    sim = cfg.simulate
    T = rec.truth.data
    lo, hi = cfg.constraints.position
    assert T[:, [0, 3]].min() >= lo and T[:, [0, 3]].max() <= hi
    assert np.abs(T[:, [1, 4]]).max() <= cfg.constraints.velocity
    assert np.abs(T[:, [2, 5]]).max() <= cfg.constraints.angle
    assert np.abs(rec.cmd.data[:, :2]).max() <= cfg.constraints.input
    # /tbmpc/nominal: X̄_k of x, of y, Ū_k of x, of y at every active command
    N = rec.nominal.data
    assert N.shape[1] == 8 and len(N) >= len(rec.cmd.stamp) - int(sim.hover_start / cfg.tau) - 1
    assert np.all(np.isfinite(N))
    # the nominal evolves on its own between commands: X̄_{k+1} = A X̄_k + B Ū_k
    for a, (i, j) in {"x": (0, 6), "y": (3, 7)}.items():
        pred = N[:-1, i : i + 3] @ art.A.T + np.outer(N[:-1, j], art.B[:, 0])
        np.testing.assert_allclose(N[1:, i : i + 3], pred, atol=1e-12)
    # /tbmpc/reference: the tracked waypoints, which visit the validation schedule
    R = rec.reference.data
    visited = {tuple(np.round(r[:2], 6)) for r in R}
    assert {tuple(w) for w in sim.validation_waypoints} <= visited
    # the drone ends near the last waypoint reached, and the QP was solved nearly always
    assert policy.fallbacks <= 0.02 * len(N)
    final = np.array([T[-1, 0], T[-1, 3]])
    assert np.abs(final - R[-1, :2]).max() < 0.1


def test_cli_simulate_validation_with_controller_logs_tbmpc_topics(tmp_path):
    import subprocess
    import sys

    from mcap.reader import make_reader

    from tbmpc_cli.stages.export import save_controller

    ctl = tmp_path / "controller.json"
    save_controller(ctl, h.paper_controller())
    log = tmp_path / "validation.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "tbmpc_cli", "simulate", "--config", str(h.ROOT / "pipelines/ardrone2.yaml"),
         "--scenario", "validation", "--controller", str(ctl), "--duration", "10", "--out", str(log), "--json"],
        capture_output=True, text=True, cwd=h.ROOT,
    )
    assert r.returncode == 0, r.stderr
    with open(log, "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
    assert counts["/tbmpc/reference"] == counts["/cmd_vel"] > 150
    assert 150 < counts["/tbmpc/nominal"] <= counts["/cmd_vel"]
