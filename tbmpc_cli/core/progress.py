"""The progress protocol of every long computation: a callback given the fraction done.

``progress(f)`` is called with f in [0, 1], non-decreasing, and with 1.0 at
the end; the stages turn it into a bar on stderr (:mod:`tbmpc_cli.stages.progress`).
The domain never draws or prints.
"""

from __future__ import annotations

from typing import Callable

Progress = Callable[[float], None]
