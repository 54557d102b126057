"""Command line of tbmpc: one module per stage registers its command on :data:`app`."""

from __future__ import annotations

from tbmpc_cli.cli.app import app

# Each stage's command module registers itself on import (add one line per stage).
from tbmpc_cli.cli import sets as _sets  # noqa: F401,E402
from tbmpc_cli.cli import ingest as _ingest  # noqa: F401,E402
from tbmpc_cli.cli import simulate as _simulate  # noqa: F401,E402
from tbmpc_cli.cli import export as _export  # noqa: F401,E402
from tbmpc_cli.cli import identify as _identify, sweep as _sweep, hull as _hull  # noqa: F401,E402
from tbmpc_cli.cli import replay as _replay  # noqa: F401,E402
from tbmpc_cli.cli import run as _run  # noqa: F401,E402
from tbmpc_cli.cli import report as _report  # noqa: F401,E402
from tbmpc_cli.cli import inspect as _inspect  # noqa: F401,E402


def main() -> None:
    app()
