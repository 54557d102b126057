"""Command line of tbmpc: one module per stage registers its command on :data:`app`.

``tbmpc --help`` lists the commands in :data:`PIPELINE` order (docs/design.md §1: a user's logs go
through them top to bottom; ``run`` does them all), each with its line of :data:`PIPELINE`.
"""

from __future__ import annotations

from tbmpc_cli.cli.app import app

# Each stage's command module registers itself on import (add one line per stage, and its line below).
from tbmpc_cli.cli import inspect as _inspect  # noqa: F401,E402
from tbmpc_cli.cli import ingest as _ingest  # noqa: F401,E402
from tbmpc_cli.cli import identify as _identify  # noqa: F401,E402
from tbmpc_cli.cli import sweep as _sweep  # noqa: F401,E402
from tbmpc_cli.cli import hull as _hull  # noqa: F401,E402
from tbmpc_cli.cli import sets as _sets  # noqa: F401,E402
from tbmpc_cli.cli import export as _export  # noqa: F401,E402
from tbmpc_cli.cli import simulate as _simulate  # noqa: F401,E402
from tbmpc_cli.cli import fly as _fly  # noqa: F401,E402
from tbmpc_cli.cli import replay as _replay  # noqa: F401,E402
from tbmpc_cli.cli import report as _report  # noqa: F401,E402
from tbmpc_cli.cli import run as _run  # noqa: F401,E402

#: the commands in pipeline order with the line ``tbmpc --help`` gives each (short enough not to be cut
#: at 80 columns)
PIPELINE: dict[str, str] = {
    "inspect": "What logs hold; a log: section and a starter config.",
    "ingest": "Logs to a dataset on the τ grid (dataset.npz).",
    "identify": "A, B for given α, β: problem (12) (model.json).",
    "sweep-alpha-beta": "Choose α, β: the narrowest feasible tube (sweep.json).",
    "hull": "The disturbance set W and its coverage.",
    "sets": "Tube Z, X̄, Ū, P, terminal sets (sets.json).",
    "export": "The deployable controller (controller.json, C code).",
    "simulate": "A simulated flight log (identification, validation).",
    "fly": "Fly the controller against a plant (sim, RotorPy, MAVLink).",
    "replay": "Check a validation flight against the guarantees.",
    "report": "The report of a build folder (report.md, .html).",
    "run": "Every stage above into one build folder.",
}


def _in_pipeline_order() -> None:
    order = list(PIPELINE)
    registered = {c.name for c in app.registered_commands}
    if registered != set(order):  # a command without its line, or a line without its command
        raise RuntimeError(f"tbmpc_cli.cli.PIPELINE lists {sorted(order)}, the commands are {sorted(registered)}")
    app.registered_commands.sort(key=lambda c: order.index(c.name))
    for c in app.registered_commands:
        c.short_help = PIPELINE[c.name]


_in_pipeline_order()


def main(prog_name: str | None = None) -> None:
    """The ``tbmpc`` console script (``prog_name``: the name its help and errors give the command)."""
    app(prog_name=prog_name)
