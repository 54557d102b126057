"""`tbmpc report`: the build directory's key numbers beside the paper's, with the figures."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.report import ReportError
from tbmpc_cli.stages.report import ReportResult, write_report


def _human(r: ReportResult) -> str:
    lines = [f"wrote {r.markdown}" + (f" and {r.html}" if r.html else "")]
    if r.design_only:
        lines.append("validation flight: none (design only: no replay.json in the build directory)")
    else:
        flown = {True: "simulated", False: "recorded", None: "not recorded whether simulated"}[r.simulated]
        lines.append(f"validation flight ({flown}): " + ("PASS: the guarantee holds and W's coverage is consistent"
                                                         if r.ok else "FAIL: " + "; ".join(r.reasons)))
    if r.missing:
        lines.append("not in the report: " + ", ".join(sorted(n for n in r.missing if n != "replay.json" or not r.design_only)))
    lines += [f"stale: {s}" for s in r.stale]
    return "\n".join(lines)


@app.command("report")
@command
def report_cmd(
    build_dir: Path = typer.Argument(..., metavar="BUILD_DIR", help="Build directory with sets.json (and replay.json and the other artifacts)."),
    out_path: Optional[Path] = typer.Option(None, "--out", "-o", help="Markdown report (default BUILD_DIR/report.md)."),
    html_path: Optional[Path] = typer.Option(None, "--html", help="Self-contained HTML report (default: --out with .html)."),
    no_html: bool = typer.Option(False, "--no-html", help="Write the Markdown report only."),
    redraw: bool = typer.Option(False, "--redraw", help="Draw Figs. 1–4 again from replay.json's series into figures/ beside --out."),
    json_out: bool = JSON_OPTION,
) -> None:
    """The report of a build folder (report.md, report.html).

    A, B, α, β, W, the tube (s, α, ε), X̄, Ū, the terminal sets and the replay's containment beside the
    paper's values, with Figs. 1–4 and the sweep heat-map. Missing optional artifacts are stated in the
    report; a missing or corrupt sets.json (or a corrupt replay.json) is exit 2. Without replay.json the
    report is of the design only. The exit code does not depend on the replay's verdict (tbmpc replay
    gates).

    \b
    Example:
      tbmpc report build/my
      tbmpc report build/my -o /tmp/report.md --no-html
    """
    if no_html and html_path is not None:
        raise ReportError("--html and --no-html exclude each other; give one of them")
    result = write_report(build_dir, out_path, html_path, html_page=not no_html, redraw=redraw)
    out.result(result.summary(), _human(result))
