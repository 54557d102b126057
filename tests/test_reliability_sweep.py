"""The sweep's worker processes die with the command, however it ends (real subprocesses).

``tbmpc sweep-alpha-beta --jobs 2`` is started as a real process with its
stdout and stderr on pipes, on a grid large enough to run for minutes; once its
two workers exist it gets SIGTERM, SIGKILL or (as Ctrl-C in a terminal does)
SIGINT to its whole process group. Afterwards no worker may be left and the
pipes must reach end-of-file (a surviving worker would hold them open: the
caller's ``communicate()`` would never return). SIGTERM and SIGINT end the
command like Ctrl-C (exit 143 / 130, one line, no sweep.json, no temporary file).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robustness_helpers import CONFIG, pristine_build, temp_leftovers

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


def _start(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    """The sweep on a 40×200 grid (minutes of work; a worker takes seconds per grid row of 200 cells)
    with two workers; returns once both run."""
    ds = pristine_build() / "dataset.npz"
    out = tmp_path / "sweep.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tbmpc_cli", "sweep-alpha-beta", str(ds), "--config", str(CONFIG), "--out", str(out),
         "--jobs", "2", "--alpha-grid", "0.5,0.99,40", "--beta-grid", "0.5,0.99,200"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )
    deadline = time.monotonic() + 60
    workers: list[int] = []
    while time.monotonic() < deadline and len(workers) < 2:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
        workers = _children(proc.pid)
    assert len(workers) == 2, "the sweep did not start its two workers"
    time.sleep(0.5)  # the workers are computing cells now
    return proc, workers


#: the workers must be gone this soon after the signal [s]: far less than a grid row takes, so that a
#: worker that merely stops at the end of its row (a pool's worker finding its parent gone) fails
PROMPT = 1.0


def _finish(proc: subprocess.Popen, workers: list[int], sent: float) -> tuple[int, str]:
    """Wait for the command and for EOF on its pipes (no worker holds them); no worker is left
    :data:`PROMPT` seconds after the signal was ``sent``."""
    while time.monotonic() < sent + PROMPT and any(_alive(w) for w in workers):
        time.sleep(0.02)
    left = [w for w in workers if _alive(w)]
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        proc.kill()
        pytest.fail("the pipes stayed open: a worker outlived the sweep")
    assert not left, f"worker(s) {left} still ran {PROMPT} s after the signal"
    return proc.returncode, err.decode()


@pytest.mark.parametrize("how,code", [("SIGTERM", 143), ("SIGINT to the group", 130)])
def test_a_terminated_sweep_stops_its_workers(tmp_path: Path, how: str, code: int) -> None:
    proc, workers = _start(tmp_path)
    if how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole foreground group
    rc, err = _finish(proc, workers, time.monotonic())
    assert rc == code, err
    assert "Traceback" not in err and "earlier artifacts are untouched" in err, err
    assert not (tmp_path / "sweep.json").exists() and not temp_leftovers(tmp_path)


def test_a_killed_sweep_leaves_no_worker(tmp_path: Path) -> None:
    """SIGKILL: no handler runs in the parent; the kernel kills the workers (PR_SET_PDEATHSIG)."""
    proc, workers = _start(tmp_path)
    proc.send_signal(signal.SIGKILL)
    rc, _ = _finish(proc, workers, time.monotonic())
    assert rc == -signal.SIGKILL


def test_a_worker_whose_parent_died_exits_by_polling(tmp_path: Path) -> None:
    """Without PR_SET_PDEATHSIG (other systems) the worker's watch thread notices the parent's death."""
    code = (
        "import os, time\n"
        "from tbmpc_cli.ident import workers\n"
        "workers.parent_death_signal = lambda sig=None: False\n"
        "workers.PARENT_POLL = 0.05\n"
        "middle = os.fork()\n"
        "if middle == 0:\n"
        "    if os.fork() == 0:\n"
        "        print(os.getpid(), flush=True)\n"
        "        workers.die_with_parent(os.getppid())\n"
        "        time.sleep(60)\n"
        "        os._exit(0)\n"
        "    time.sleep(0.5)\n"
        "    os._exit(0)\n"  # the worker's parent dies; the worker must follow
        "os.waitpid(middle, 0)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=20)  # EOF only once the worker is gone
    assert p.returncode == 0, err
    worker = int(out.split()[0])
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _alive(worker):
        time.sleep(0.05)
    assert not _alive(worker)
