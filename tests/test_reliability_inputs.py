"""Nothing passes on nothing; input-borne errors are exit 2 (real logs through the real CLI).

The validation flights are the paper's linear model under the TBMPC written as
real MCAP logs (tests/replay_helpers.py), then damaged: the controlled part
outside ``log.window`` (valid samples exist, none under control), NaN rows in
``/tbmpc/nominal`` (the runtime's ``nominal_input`` is NaN before its first step),
every nominal row NaN; a pose at 1e300 m is dropped like a NaN one. The sweep grid and the τ grid of a
log are bounded by the limits of :mod:`tbmpc_cli.core.config`.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

import replay_helpers as rh
from robustness_helpers import CONFIG, LOGS, assert_user_error, invoke, pristine_build, temp_leftovers

from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs.record import TimedArray

N_STEPS = 200


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("inputs")
    cfg_path = rh.replay_config(tmp)
    art, ctl = rh.controller_for(load_config(cfg_path), tmp)
    _, rec = rh.fly(art, n=N_STEPS, seed=1)
    rh.write(rec, tmp / "clean.mcap")
    return {"tmp": tmp, "cfg": cfg_path, "ctl": ctl, "rec": rec}


def _replay(env: dict, log: Path, out: Path, *extra: str, cfg: Path | None = None):
    return invoke("replay", log, "--controller", env["ctl"], "--config", cfg or env["cfg"], "--out", out, *extra)


def _variant(env: dict, tmp: Path, name: str, change) -> Path:
    rec = copy.deepcopy(env["rec"])
    change(rec)
    return rh.write(rec, tmp / name)


def _summary(r) -> dict:
    assert r.exit_code == 0, r.stderr
    return json.loads(r.stdout)


def test_a_flight_with_nothing_to_check_is_refused(env: dict, tmp_path: Path) -> None:
    """The controller ran only in the first 4 s and log.window keeps 6..9.5 s: 71 valid samples, none
    under control. Exit 2 naming the flag and what to do; no replay.json, no figures folder."""
    n = 80

    def early(rec) -> None:
        for key in ("nominal", "reference"):
            s = getattr(rec, key)
            setattr(rec, key, TimedArray(s.stamp[:n], s.log_time[:n], s.data[:n]))

    log = _variant(env, tmp_path, "early.mcap", early)
    cfg = tmp_path / "window.yaml"
    cfg.write_text(env["cfg"].read_text().replace("log:\n", "log:\n  window: [6.0, 9.5]\n", 1))
    r = _replay(env, log, tmp_path / "replay.json", "--figures", str(tmp_path / "figs"), cfg=cfg)
    assert_user_error(r, str(log), "no sample to check", "under control", "outside_window", "log.window")
    assert not (tmp_path / "replay.json").exists() and not (tmp_path / "figs").exists()
    assert not temp_leftovers(tmp_path)
    # the control: the same log without the window is checked (and holds)
    s = _summary(_replay(env, log, tmp_path / "replay.json", "--json"))
    assert s["ok"] and s["tube"]["total"] > 0


def test_nan_nominal_rows_are_skipped_with_a_warning(env: dict, tmp_path: Path) -> None:
    """Ū NaN in the first row (nominal_input before the first step) and a whole NaN row mid-flight:
    exit 0, one warning line naming the topic and the count, and exactly those steps not checked."""
    clean = _summary(_replay(env, env["tmp"] / "clean.mcap", tmp_path / "clean.json", "--json"))

    def nan_rows(rec) -> None:
        rec.nominal.data[0, 6:] = np.nan
        rec.nominal.data[100, :] = np.nan

    log = _variant(env, tmp_path, "nan.mcap", nan_rows)
    r = _replay(env, log, tmp_path / "nan.json", "--json")
    s = _summary(r)
    warnings = [ln for ln in r.stderr.splitlines() if "/tbmpc/nominal" in ln]
    assert len(warnings) == 1 and warnings[0].startswith("warning: ") and "2 message(s)" in warnings[0], r.stderr
    assert "RuntimeWarning" not in r.stderr
    assert s["ok"]
    # row 100 was a checked step on both axes in the clean replay; row 0 is not checked in either
    assert s["tube"]["total"] == clean["tube"]["total"] - 2
    assert s["state_constraints"]["total"] == clean["state_constraints"]["total"] - 2


def test_a_nominal_that_is_nan_throughout_is_refused(env: dict, tmp_path: Path) -> None:
    log = _variant(env, tmp_path, "nan-all.mcap", lambda rec: rec.nominal.data.fill(np.nan))
    r = _replay(env, log, tmp_path / "replay.json")
    assert_user_error(r, str(log), "no grid step carries a nominal state")
    assert not (tmp_path / "replay.json").exists()


def test_a_pose_at_1e300_m_is_dropped_like_nan_and_named(env: dict, tmp_path: Path) -> None:
    """A number far beyond any flight zone in one pose is no measurement: the sample is dropped like a
    NaN one, with one warning naming the file, the topic and the bound (never exit 3, no stray numpy
    warning); the rest of the flight is checked as usual."""
    def huge(rec) -> None:
        rec.pose.data[50, 0] = 1e300

    log = _variant(env, tmp_path, "huge.mcap", huge)
    for r in (_replay(env, log, tmp_path / "replay.json"),
              invoke("ingest", log, "--config", env["cfg"], "--out", tmp_path / "d.npz")):
        assert r.exit_code == 0, r.stderr
        warnings = [ln for ln in r.stderr.splitlines() if "dropped" in ln]
        assert len(warnings) == 1 and str(log) in warnings[0] and "/vrpn_client_node/ardrone/pose" in warnings[0]
        assert "dropped 1 pose(s)" in warnings[0] and "beyond 1e+06 m" in warnings[0]
        assert "Warning" not in r.stderr, r.stderr
    assert (tmp_path / "d.npz").is_file() and (tmp_path / "replay.json").is_file()


def test_the_sweep_grid_of_the_command_line_is_bounded(tmp_path: Path) -> None:
    ds = pristine_build() / "dataset.npz"
    r = invoke("sweep-alpha-beta", ds, "--config", CONFIG, "--out", tmp_path / "s.json", "--alpha-grid", "0,1,100000")
    assert_user_error(r, "--alpha-grid", "MAX_SWEEP_COUNT")
    r = invoke("sweep-alpha-beta", ds, "--config", CONFIG, "--out", tmp_path / "s.json",
               "--alpha-grid", "0.5,0.99,200", "--beta-grid", "0.5,0.99,200")
    assert_user_error(r, "40000 cells", "MAX_SWEEP_CELLS")
    assert list(tmp_path.iterdir()) == []


def test_the_tau_grid_of_a_log_is_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """duration / tau above MAX_GRID_SAMPLES: refused before the grid is allocated, naming the bound (the
    bound lowered to 1000 samples so that a 90 s log at tau = 0.05 s exceeds it)."""
    import tbmpc_cli.core.config as config

    monkeypatch.setattr(config, "MAX_GRID_SAMPLES", 1000)
    r = invoke("ingest", LOGS[0], "--config", CONFIG, "--out", tmp_path / "d.npz")
    assert_user_error(r, str(LOGS[0]), "grid samples", "MAX_GRID_SAMPLES", "1,000")
    assert list(tmp_path.iterdir()) == []
