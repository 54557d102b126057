"""tbmpc: quadrotor flight logs to a deployable Tube-Based MPC, and its validation.

The runtime controller is importable as ``from tbmpc_cli import TubeMPC``
(loaded lazily, so that the command line starts fast).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["TubeMPC", "__version__"]


def __getattr__(name: str):
    if name == "TubeMPC":
        from tbmpc_cli.controller.runtime import TubeMPC

        return TubeMPC
    raise AttributeError(f"module 'tbmpc_cli' has no attribute {name!r}")
