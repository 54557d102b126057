"""Progress bars on stderr (rich, transient), for long stages; nothing when disabled.

Every long computation reports the fraction done (the progress protocol,
:mod:`tbmpc_cli.core.progress`); the bar yields the callback to hand it, or None::

    with progress_bar("simulating", enabled=out.progress) as progress:
        simulate_flight(..., progress=progress)
"""

from __future__ import annotations

import contextlib
from typing import Iterator, Optional

from tbmpc_cli.core.progress import Progress

#: the bars on screen (innermost last): a line printed while one is live goes above it (:func:`echo_above`)
_LIVE: list = []


def echo_above(text: str) -> bool:
    """Print ``text`` on stderr above the live bar, so a warning never lands glued to a bar; False when
    no bar is on screen (the caller prints it itself)."""
    if not _LIVE:
        return False
    _LIVE[-1].console.print(text, markup=False, highlight=False, soft_wrap=True)
    return True


@contextlib.contextmanager
def progress_bar(label: str, enabled: bool) -> Iterator[Optional[Progress]]:
    """A bar from 0 to 1 whose callback sets the fraction done; None when not ``enabled``."""
    if not enabled:
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress as Bars, TextColumn, TimeRemainingColumn

    with Bars(TextColumn(label), BarColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=True) as p:
        task = p.add_task(label, total=1.0)
        _LIVE.append(p)
        try:
            yield lambda done: p.update(task, completed=done)
        finally:
            _LIVE.remove(p)
