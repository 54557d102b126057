"""Progress bars on stderr (rich, transient), for long stages; nothing when disabled.

    with progress_bar("simulating", total=1.0, enabled=out.progress) as bar:
        simulate_flight(..., progress=bar.set if bar else None)
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Iterator, Optional


@dataclass
class Bar:
    _progress: Any
    _task: Any

    def set(self, completed: float) -> None:
        """Set the amount done (e.g. a fraction of total = 1.0)."""
        self._progress.update(self._task, completed=completed)

    def advance(self, n: float = 1) -> None:
        """Add ``n`` to the amount done (e.g. grid cells finished)."""
        self._progress.advance(self._task, n)


@contextlib.contextmanager
def progress_bar(label: str, total: float, enabled: bool) -> Iterator[Optional[Bar]]:
    if not enabled:
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    columns = [TextColumn(label), BarColumn()]
    if total != 1.0:
        columns.append(MofNCompleteColumn())
    columns.append(TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as p:
        yield Bar(p, p.add_task(label, total=total))
