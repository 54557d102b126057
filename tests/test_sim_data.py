"""data/: the committed sample logs are small, documented, and exactly what their recorded
provenance (MCAP metadata, Makefile target, data/README.md) says the simulator makes."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from tbmpc_cli.core.config import load_config
from tbmpc_cli.logs.messages import seconds_to_ns
from tbmpc_cli.logs.reader import read_log
from tbmpc_cli.stages.simulate import fly

DATA = Path("data")
LOGS = sorted(DATA.glob("*.mcap"))
CFG = load_config("pipelines/ardrone2.yaml")


def make_data_commands() -> dict[str, dict[str, str]]:
    """The `make data` recipe: out file -> its simulate options."""
    text = Path("Makefile").read_text()
    recipe = text.split("\ndata:", 1)[1].split("\n\n", 1)[0]
    out = {}
    for line in recipe.splitlines()[1:]:
        args = shlex.split(line.replace("$(DATA_SIM)", ""))
        opts = dict(zip(args[::2], args[1::2]))
        out[Path(opts["--out"]).name] = opts
    return out


def test_sample_logs_exist_are_small_and_documented():
    assert len(LOGS) >= 2
    assert sum(p.stat().st_size for p in LOGS) < 10 * 2**20
    readme = (DATA / "README.md").read_text()
    cmds = make_data_commands()
    assert set(cmds) == {p.name for p in LOGS}
    for p in LOGS:
        assert p.name in readme
        opts = cmds[p.name]
        # the README gives the exact command line of the Makefile
        line = re.search(rf"^tbmpc .*--out data/{re.escape(p.name)}$", readme, re.M)
        assert line is not None
        assert f"--seed {opts['--seed']} " in line.group(0) and f"--duration {opts['--duration']} " in line.group(0)


@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_sample_log_is_what_its_provenance_says(path):
    log = read_log(path, {"/sim/truth", "/cmd_vel"})
    meta = {k.removeprefix("tbmpc."): v for k, v in log.metadata.items()}
    opts = make_data_commands()[path.name]
    assert meta["scenario"] == "identification" and meta["seed"] == opts["--seed"]
    assert float(meta["duration"]) == float(opts["--duration"])
    assert float(meta["yaw"]) == float(opts.get("--yaw", 0.0))
    rec = fly(CFG, meta["scenario"], int(meta["seed"]), float(meta["duration"]), yaw=float(meta["yaw"]))
    m = log.messages["/sim/truth"]
    truth = np.array([m.decode(b).data for b in m.data])
    assert truth.shape == rec.truth.data.shape, "data/ is stale: run `make data` and commit the logs"
    np.testing.assert_allclose(truth, rec.truth.data, atol=1e-9, err_msg="data/ is stale: run `make data`")
    c = log.messages["/cmd_vel"]
    np.testing.assert_array_equal(c.log_ns, seconds_to_ns(rec.cmd.log_time))
    lo, hi = CFG.constraints.position
    assert truth[:, [0, 3]].min() > lo and truth[:, [0, 3]].max() < hi
