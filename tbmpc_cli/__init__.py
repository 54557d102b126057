"""tbmpc: quadrotor flight logs to a deployable Tube-Based MPC, and its validation.

The runtime controller and its file::

    from tbmpc_cli import TubeMPC, load_controller
    ctl = TubeMPC(load_controller("build/controller.json"), axis="x")

(loaded lazily, so that the command line starts fast).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["TubeMPC", "load_controller", "__version__"]


def __getattr__(name: str):
    if name == "TubeMPC":
        from tbmpc_cli.controller.runtime import TubeMPC

        return TubeMPC
    if name == "load_controller":
        from tbmpc_cli.stages.export import load_controller

        return load_controller
    raise AttributeError(f"module 'tbmpc_cli' has no attribute {name!r}")
