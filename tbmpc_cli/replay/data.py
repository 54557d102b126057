"""The data a replay produces: what ``replay.json`` holds and what the figures draw.

Every figure and report number is drawn from these arrays, so a test can check
that the plotted series equal the replay's data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Section:
    """One check of docs/design.md §2 ``replay.json``: counts, worst excess, every event."""

    total: int = 0
    inside: int = 0
    max_excess: float = 0.0
    #: [{"axis": "x", "k": 17, "t": 0.85, "excess": 0.003}, ...]
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.inside == self.total

    def to_dict(self) -> dict[str, Any]:
        return {"total": self.total, "inside": self.inside, "max_excess": self.max_excess, "events": self.events}


@dataclass
class AxisTrace:
    """One axis of the validation flight on the τ grid (control frame, tbmpc_cli.core.frames).

    ``t`` (K,) s from the grid start; ``X`` (K, 3) measured [position, velocity, tilt];
    ``U`` (K,) applied input; ``Xbar`` (K, 3) nominal state X̄_k; ``Ubar`` (K,) nominal
    move Ū_k; ``reference`` (K,) waypoint position r_k; ``controlled`` (K,) bool: a
    nominal exists at k (the controller was running); ``checked`` (K,) bool: sample
    used in the checks (controlled and valid); ``W_meas`` (m, 3) disturbance
    realisations W_k^m = X_{k+1} − A X_k − B U_k and ``W_k`` (m,) their grid indices;
    ``tube_error`` (K, 3) X_k − X̄_k (NaN where not controlled).
    """

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    Xbar: np.ndarray
    Ubar: np.ndarray
    reference: np.ndarray
    controlled: np.ndarray
    checked: np.ndarray
    W_meas: np.ndarray
    W_k: np.ndarray

    @property
    def tube_error(self) -> np.ndarray:
        err = self.X - self.Xbar
        err[~self.controlled] = np.nan
        return err


SECTIONS = ("disturbance", "tube", "state_constraints", "input_constraints")
#: file stems of the replay's figures (tbmpc_cli.replay.figures.figure_makers; Fig. 3 needs both axes), here so
#: that naming them does not import matplotlib
FIGURES = ("fig1_disturbance", "fig2_tube", "fig3_trajectory", "fig4_x", "fig4_y")
#: the per-axis arrays of ``series`` in replay.json (written by tbmpc_cli.stages.replay, read by the report)
SERIES_KEYS = ("t", "X", "U", "Xbar", "Ubar", "reference", "controlled", "checked", "W_meas", "W_k")


@dataclass
class ReplayRecord:
    """``replay.json`` as loaded (its one loader is :func:`tbmpc_cli.stages.replay.load_replay`):
    the four sections, how they were checked and, when asked for, the flight's arrays."""

    sections: dict[str, Section]
    tolerance: float | None
    log: str
    axes: list[str]
    #: the provenance recorded in the file ([{path, sha256}, ...])
    inputs: list[dict[str, str]]
    #: where X̄ came from ("logged" / "rebuilt" ...) and the logged-vs-rebuilt difference, when recorded
    nominal_source: str = ""
    rebuild_max_diff: float | None = None
    #: observed vs predicted fraction of residuals outside W (replay.json ``coverage``), when recorded
    coverage: dict[str, Any] | None = None
    #: how the waypoints and nominal states were put on the grid's clock (replay.json ``alignment``), when recorded
    alignment: dict[str, Any] | None = None
    #: the per-axis traces of ``series``; None when the loader was not asked for them
    traces: dict[str, AxisTrace] | None = None
    #: replay.json ``flight``: the validation log's format, command type, metadata, simulated or not
    flight: dict[str, Any] | None = None

    @property
    def verdict(self) -> Any:
        """The guarantee and W's coverage test of the sections and ``coverage``
        (:func:`tbmpc_cli.replay.checks.judge`), so a file written before the verdict was recorded reads the same."""
        from tbmpc_cli.replay.checks import judge  # checks builds on these types

        return judge(self.sections, self.coverage)

    @property
    def ok(self) -> bool:
        """The verdict: the guarantee holds and W's coverage test does not fail (the exit code's 0)."""
        return bool(self.verdict.ok)
