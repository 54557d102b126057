"""Round trip with the flight simulator: simulate -> write (every format) -> ingest -> the truth on the τ grid.

The accuracy contract of ingest on simulated flights: RMS position < 2 mm, velocity < 2 cm/s, tilt < 5 mrad for bare
MCAP, ROS 1 bag, ROS 2 bag (sqlite3 and mcap storage), and at yaw = 1.2 rad in the
heading frame. The simulator's truth topic (``/sim/truth``, heading frame
[x, v_x, tilt_x, y, v_y, tilt_y]) is interpolated at the grid times.
"""

from __future__ import annotations

import numpy as np
import pytest

from tbmpc_cli.stages.simulate import fly
from tbmpc_cli.stages.ingest import ingest_logs
from tbmpc_cli.logs.writer import write_flight

sim = pytest.importorskip("tbmpc_cli.sim")


@pytest.fixture(scope="module")
def flights(paper_cfg):
    return {yaw: fly(paper_cfg, "identification", 11, 40.0, yaw=yaw) for yaw in (0.0, 1.2)}


def truth_errors(ds, rec):
    t_abs = ds.meta["sources"][0]["grid_start_unix"] + ds.t
    tr = np.stack([np.interp(t_abs, rec.truth.log_time, rec.truth.data[:, i]) for i in range(6)], axis=1)
    v = ds.valid
    return {a: np.sqrt(np.mean((ds.X[a][v] - tr[v, o:o + 3]) ** 2, axis=0)) for a, o in (("x", 0), ("y", 3))}


@pytest.mark.parametrize("yaw,fmt,storage,name", [
    (0.0, "mcap", "sqlite3", "f.mcap"), (0.0, "bag", "sqlite3", "f.bag"), (0.0, "rosbag2", "sqlite3", "f_bag"),
    (0.0, "rosbag2", "mcap", "f_bag"), (1.2, "mcap", "sqlite3", "f.mcap"), (1.2, "rosbag2", "mcap", "f_bag"),
])
def test_simulator_round_trip(tmp_path, paper_cfg, flights, yaw, fmt, storage, name):
    rec = flights[yaw]
    path = tmp_path / name
    write_flight(rec, path, fmt, storage)
    ds = ingest_logs([path], paper_cfg)
    for a, (pos, vel, tilt) in truth_errors(ds, rec).items():
        assert pos < 2e-3 and vel < 2e-2 and tilt < 5e-3, (a, pos, vel, tilt)
    assert ds.meta["sources"][0]["yaw"] == pytest.approx(yaw, abs=0.01)
    assert ds.valid.mean() > 0.9
    # the simulator flies the paper's law: the input -> tilt and tilt -> acceleration signs are right
    assert all(res["ok"] for res in ds.meta["sign_check"].values()), ds.meta["sign_check"]
    assert not [w for w in ds.meta["warnings"] if "sign check" in w]
