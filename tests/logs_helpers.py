"""Shared set-up of the log and ingest tests (tests/test_ingest_*.py, tests/test_logs_*.py).

:data:`CFG` is the test pipeline config (the paper's topics and controller) as YAML text;
:func:`cfg_with` parses it with some ``log`` keys replaced; :func:`assert_recovers` is the
round-trip contract of ingest against the known truth of :mod:`logs_synth` (RMS position
< 2 mm, velocity < 2 cm/s, tilt < 5 mrad over the valid samples, > 90 % valid). The fixture
``cfg_file`` (tests/conftest.py) writes :data:`CFG` to a temporary file for the CLI tests.
"""

from __future__ import annotations

import numpy as np
import yaml

from logs_synth import T0, truth_at
from tbmpc_cli.core.config import parse_config

CFG = """
name: t
tau: 0.05
log:
  pose: {topic: /vrpn_client_node/ardrone/pose, up_axis: z}
  command: {topic: /cmd_vel, x: linear.x, y: linear.y, scale: 1.0}
controller: {K: [-0.5, -0.4, -1.0], N: 30, Q: [0.8, 1.2, 1.0], R: 5.0}
constraints: {position: [-0.6, 1.8], velocity: 1.0, angle: 0.3, input: 0.56}
"""


def cfg_with(**log):
    """The test config with ``log`` keys replaced (values are YAML text)."""
    doc = yaml.safe_load(CFG)
    doc["log"].update({k: yaml.safe_load(v) if isinstance(v, str) else v for k, v in log.items()})
    return parse_config(yaml.safe_dump(doc))


def rms_errors(ds, truth_fn=truth_at):
    """RMS error of the valid states against the truth, per axis: {axis: [position, velocity, tilt]}."""
    t = ds.meta["sources"][0]["grid_start_unix"] - T0 + ds.t
    tr = truth_fn(t)
    v = ds.valid
    return {a: np.sqrt(np.mean((ds.X[a][v] - tr[v, o:o + 3]) ** 2, axis=0)) for a, o in (("x", 0), ("y", 3))}


def one_error(res, *must: str) -> str:
    """A CLI result refused as the log tests expect: exit 2 with one ``error:`` line holding every text of
    ``must``, no traceback; returns that line."""
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    errors = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, res.output
    for m in must:
        assert m in errors[0], (m, errors[0])
    return errors[0]


def assert_recovers(ds, pos=2e-3, vel=2e-2, tilt=5e-3, truth_fn=truth_at):
    """The round-trip contract: every axis within the tolerances, more than 90 % of the grid valid."""
    for a, e in rms_errors(ds, truth_fn).items():
        assert e[0] < pos and e[1] < vel and e[2] < tilt, (a, e)
    assert ds.valid.mean() > 0.9
