"""ingest's progress: the one protocol of every long stage (a callback with the fraction done)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.ingest import ingest_logs

ROOT = Path(__file__).resolve().parents[1]


def test_ingest_reports_the_fraction_of_the_logs_read_monotonically_to_one():
    logs = sorted((ROOT / "data").glob("*.mcap"))
    seen: list[float] = []
    ds = ingest_logs(logs, load_config(ROOT / "pipelines" / "ardrone2.yaml"), progress=seen.append)
    assert len(ds.t) > 1000
    f = np.array(seen)
    assert len(f) >= len(logs) and f[-1] == 1.0
    assert np.all(np.diff(f) >= 0) and np.all((f >= 0) & (f <= 1))
    # each log moves the fraction by about its share of the logs (1/n each)
    assert any(abs(v - 1 / len(logs)) < 0.02 for v in f) and any(abs(v - 2 / len(logs)) < 0.02 for v in f)
