"""The in-memory flight record: what the simulator produces and the log writer writes.

This is the data type where ``tbmpc_cli.sim`` (physics) and ``tbmpc_cli.logs``
(file formats) meet. Times are float seconds on one clock (ROS time, e.g.
starting near 1.7e9). Frames: world is z-up (REP-103); the control frame is the
world rotated by the fixed control yaw ψ_c (tbmpc_cli.core.frames):
``x_c = cos ψ_c x + sin ψ_c y``, ``y_c = −sin ψ_c x + cos ψ_c y``. Per axis the tilt state
is that of the thrust axis in the control frame, signed so that a positive tilt accelerates
along the positive control axis (docs/design.md §3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class TimedArray:
    """A stream: ``stamp`` (n,) header time, ``log_time`` (n,) receive time, ``data`` (n, k)."""

    stamp: np.ndarray
    log_time: np.ndarray
    data: np.ndarray

    def __post_init__(self) -> None:
        self.stamp = np.asarray(self.stamp, dtype=float)
        self.log_time = np.asarray(self.log_time, dtype=float)
        self.data = np.asarray(self.data, dtype=float)
        if self.data.ndim == 1:
            self.data = self.data[:, None]
        n = len(self.stamp)
        if self.log_time.shape != (n,) or self.data.shape[0] != n:
            raise ValueError("stamp, log_time and data must have the same length")


@dataclass
class FlightRecord:
    """Everything one flight log holds.

    * ``pose``: mocap poses, data (n, 7) = position x, y, z (world, z-up) and
      quaternion x, y, z, w — written as geometry_msgs/PoseStamped;
    * ``cmd``: commands, data (m, 6) = linear x, y, z, angular x, y, z —
      geometry_msgs/Twist (no header: only ``log_time`` is written);
    * ``truth``: the simulator's true state in the control frame, data (p, 6) =
      [x, v_x, tilt_x, y, v_y, tilt_y] — std_msgs/Float64MultiArray, for tests;
    * ``reference`` (optional): the waypoint, data (q, 3) — geometry_msgs/PointStamped in
      ``reference_frame``: ``"control"`` (x, y per control axis, exactly what the controller
      tracked; tbmpc's flights), ``"heading"`` (earlier releases' constant-yaw flights) or the
      world frame (``frame_id``);
    * ``nominal`` (optional): data (r, 8) = X̄ of x (3), X̄ of y (3), Ū of x, Ū of y —
      std_msgs/Float64MultiArray (docs/design.md §2);
    * ``yaw``: the initial heading ψ₀ (rad) of the flight.
    """

    pose: TimedArray
    cmd: TimedArray
    truth: TimedArray
    reference: Optional[TimedArray] = None
    nominal: Optional[TimedArray] = None
    yaw: float = 0.0
    frame_id: str = "world"
    #: header.frame_id of /tbmpc/reference: "control", "heading" (earlier releases), or frame_id for world coordinates
    reference_frame: str = "control"
    topics: dict[str, str] = field(
        default_factory=lambda: {
            "pose": "/vrpn_client_node/ardrone/pose",
            "cmd": "/cmd_vel",
            "truth": "/sim/truth",
            "reference": "/tbmpc/reference",
            "nominal": "/tbmpc/nominal",
        }
    )
    #: free-form provenance written into the log's metadata where the format allows
    metadata: dict[str, str] = field(default_factory=dict)
