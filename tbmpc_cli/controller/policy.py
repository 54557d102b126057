"""The TBMPC as a simulator policy (``tbmpc_cli.sim.policy.Policy``): one :class:`TubeMPC` per axis.

* ``reset(states, references)`` (start of every active phase): X̄_0 := X_meas per axis,
  tracking the scheduled waypoint — or, when it is not admissible from there, the measured
  position clipped into X̄ (then the scheduled one as soon as it is admissible);
* ``command(t, states, references)``: a scheduled waypoint that differs from the tracked
  one is tried with ``set_reference``, again every :data:`RETRY_STEPS` steps until it is
  admissible (the tracked waypoint lags the schedule meanwhile), then ``U = TubeMPC.step(X_meas)``;
* the QP runs without the solver's wall-clock limit (``solver.time_limit``): in simulation the
  flight must be deterministic per seed, whatever the machine's load;
* ``reference()`` and ``nominal()`` give what the flight logs on ``/tbmpc/reference`` and
  ``/tbmpc/nominal``: the tracked waypoint and (X̄_k, Ū_k) of the last command.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from tbmpc_cli.controller import ControllerError
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.controller.runtime import TubeMPC

SIM_AXES = ("x", "y")
#: a waypoint refused by set_reference is tried again after this many steps (0.25 s at τ = 0.05 s):
#: each refusal of the paper law costs a trial solve (the tracking law refuses in closed form)
RETRY_STEPS = 5


class TubePolicy:
    """Both horizontal axes flown by the Tube-Based MPC of one controller artifact."""

    def __init__(self, art: TubeDesign, source: str = "controller.json"):
        art = art.without_time_limit()  # simulated time is not wall time: deterministic per seed
        missing = [a for a in SIM_AXES if a not in art.axes]
        if missing:
            raise ControllerError(f"{source}: key 'axes' lacks {missing[0]}; the simulator flies both x and y")
        self.source = source
        self.tau = float(art.tau)  #: the sampling period it was designed for (the simulator checks it)
        self.ctl = {a: TubeMPC(art, axis=a) for a in SIM_AXES}
        self._xbar: dict[str, np.ndarray] = {}
        self._ubar: dict[str, float] = {}
        self._wait: dict[str, int] = {a: 0 for a in SIM_AXES}  # steps until a refused waypoint is tried again

    @property
    def fallbacks(self) -> int:
        return sum(c.fallbacks for c in self.ctl.values())

    def reset(self, states: Mapping[str, np.ndarray], references: Mapping[str, float]) -> None:
        for a, ctl in self.ctl.items():
            x0 = np.asarray(states[a], dtype=float)
            try:
                ctl.reset(x0, reference=float(references[a]))
            except ValueError:
                art = ctl.art
                hold = float(np.clip(x0[0], art.x_lo[0], art.x_hi[0]))
                try:
                    ctl.reset(x0, reference=hold)
                except ValueError as err:
                    raise ControllerError(
                        f"{self.source}: axis {a}: the {art.law} law's QP is infeasible from the measured state "
                        f"{np.round(x0, 3).tolist()} ({err}); the flight starts outside the feasible region"
                    ) from err

    def command(self, t: float, states: Mapping[str, np.ndarray], references: Mapping[str, float]) -> dict[str, float]:
        out: dict[str, float] = {}
        for a, ctl in self.ctl.items():
            r = float(references[a])
            if r != ctl.reference and self._wait[a] <= 0:
                try:
                    ctl.set_reference(r)
                except ValueError:  # not admissible yet: keep tracking the previous waypoint, retry later
                    self._wait[a] = RETRY_STEPS
            self._wait[a] -= 1
            self._xbar[a] = ctl.nominal_state
            out[a] = ctl.step(np.asarray(states[a], dtype=float))
            self._ubar[a] = ctl.nominal_input
        return out

    def reference(self) -> dict[str, float]:
        return {a: ctl.reference for a, ctl in self.ctl.items()}

    def nominal(self) -> dict[str, tuple[np.ndarray, float]]:
        return {a: (self._xbar[a], self._ubar[a]) for a in self.ctl}
