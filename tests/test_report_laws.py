"""`tbmpc report`: the tracking law beside the paper law — admissible waypoints, the two terminal
sets (with their figure) and the jumps each law accepts, computed independently here."""

from __future__ import annotations

import re

import numpy as np
import pytest

import controller_helpers as ch
import report_helpers as rh
from tbmpc_cli import TubeMPC
from tbmpc_cli.stages.report import write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("laws")
    rh.write_build(root, optional=False)
    res = write_report(root)
    return root, res.markdown.read_text()


def _row(md: str, first: str) -> list[str]:
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == first:
            return cells[1:]
    raise AssertionError(f"no row '{first}'")


def accepted_jumps(law: str) -> int:
    """The 13 × 13 jumps from rest, counted here with the runtime directly."""
    art = ch.paper_controller()
    art.law = law
    art = art.without_time_limit()
    lo, hi = art.tracking.theta_lo, art.tracking.theta_hi  # the tracking law's range, for both laws
    pts = np.linspace(lo, hi, 15)[1:-1]
    ctl = TubeMPC(art, axis="x")
    n = 0
    for p in pts:
        for q in pts:
            try:
                ctl.reset([p, 0.0, 0.0], reference=float(p))
                ctl.set_reference(float(q))
                n += 1
            except ValueError:
                pass
    return n


def test_the_report_shows_both_laws_with_independently_counted_jumps(report):
    root, md = report
    assert "## Online law: tube MPC for tracking beside the paper law" in md
    assert "controller.json flies the tracking law" in md
    d = ch.paper_design()
    wp = _row(md, "admissible waypoints [m]")
    assert wp[0].startswith(f"[{d.tracking.theta_lo:.4g}, {d.tracking.theta_hi:.4g}]")
    term = _row(md, "terminal set")
    assert f"{len(d.tracking.omega.h)} rows" in term[0] and f"{len(d.Xf0.h)} rows" in term[1]
    jumps = _row(md, "jumps accepted from rest (13 × 13 points of the range)")
    counts = [int(re.match(r"(\d+)/169", c).group(1)) for c in jumps]
    assert counts == [accepted_jumps("tracking"), accepted_jumps("paper")]
    assert counts[0] == 169 and counts[1] < 169  # the paper law refuses the long jumps


def test_the_terminal_sets_figure_is_drawn_and_linked(report):
    root, md = report
    png = root / "terminal_sets.png"
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000
    assert "terminal_sets.png" in md
    html = (root / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 1
