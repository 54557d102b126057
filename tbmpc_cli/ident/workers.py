"""Worker processes that never outlive the command that started them (the α/β sweep's pool).

:func:`die_with_parent` runs first in every worker (the pool's initializer):

* SIGINT is ignored: Ctrl-C in a terminal reaches the whole process group, and
  the parent, which gets it too, stops the workers (no traceback per worker);
* SIGTERM gets its default action again (a forked worker inherits the parent's
  Python handler, which would turn it into an exception inside the worker);
* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (called through ctypes) makes
  the kernel kill the worker when its parent dies, also by SIGKILL, which no
  handler sees; elsewhere a daemon thread polls the parent's pid every
  :data:`PARENT_POLL` seconds and exits the worker when it changes. A parent
  that died before the signal was armed is caught by comparing ``getppid()``.

:func:`worker_pool` is the pool itself: a :class:`multiprocessing.pool.Pool`
whose context manager terminates the workers however the block ends (done, a
worker's exception, Ctrl-C, SIGTERM raised as
:class:`tbmpc_cli.core.errors.Interrupted` by the command line).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import multiprocessing.pool
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Sequence

#: prctl option of Linux: deliver a signal to this process when its parent dies
PR_SET_PDEATHSIG = 1
#: how often a worker without PR_SET_PDEATHSIG checks that its parent is alive [s]
PARENT_POLL = 0.5


def parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask Linux to send ``sig`` to this process when its parent dies (False where not available)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL)
    os._exit(1)


def die_with_parent(parent: int) -> None:
    """Bind this (worker) process's life to the process ``parent`` (module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if not parent_death_signal():
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-parent").start()
    if os.getppid() != parent:
        os._exit(1)


def _init(parent: int, initializer: Callable[..., None] | None, initargs: Sequence[Any]) -> None:
    die_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def worker_pool(processes: int, initializer: Callable[..., None] | None = None,
                initargs: Sequence[Any] = ()) -> multiprocessing.pool.Pool:
    """A pool of ``processes`` workers bound to this process (fork where available, else spawn);
    use it as a context manager so that the workers are terminated on the way out."""
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    return ctx.Pool(processes=processes, initializer=_init, initargs=(os.getpid(), initializer, tuple(initargs)))
