"""Field-like test flights with known truth: a heading that changes, PX4 (NED / FRD) topics as ULog and
px4_msgs, ground time with takeoff and landing, bursty mocap stamps.

The motion is analytic (:func:`logs_synth.truth_at` in the heading frame), so the truth is
known at any time. With a heading ψ(t) that changes, the world position is
``p = Rz(ψ) p_h`` and the states ingest must return are those of the fixed control frame
(tbmpc_cli.core.frames, ψ_c = 0 by default): the world position and velocity ṗ, and the tilts of
the thrust axis in that frame; the attitude is ZYX (ψ, θ = tilt_x, φ = −tilt_y) of the heading
frame (:meth:`Motion.heading_truth`).

PX4 conventions written here: NED world (``p_ned = N p_enu``, N swaps x, y and negates
z), FRD body (``R_ned = N R_enu F``, F = diag(1, −1, −1)), quaternions w, x, y, z;
set-points ``pitch_body = −U_x``, ``roll_body = −U_y`` (forward needs nose-down pitch,
left needs left-down roll), so the config reads ``x: -pitch_body, y: -roll_body``.
PX4 time is µs since boot: ``BOOT_S`` s after boot at ``T0``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from logs_synth import T0, quat_zyx, truth_at
from tbmpc_cli.logs.record import FlightRecord, TimedArray
from tbmpc_cli.logs.writer import ExtraTopic
from tbmpc_cli.sim.px4_msgs import px4_type

BOOT_S = 50.0
N = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FB = np.diag([1.0, -1.0, -1.0])

ROS2_TOPICS = {"position": "/fmu/out/vehicle_local_position", "attitude": "/fmu/out/vehicle_attitude",
               "setpoint": "/fmu/out/vehicle_attitude_setpoint"}

BASE = """
name: t
tau: 0.05
controller: {K: [-0.5, -0.4, -1.0], N: 30, Q: [0.8, 1.2, 1.0], R: 5.0}
constraints: {position: [-0.6, 1.8], velocity: 1.0, angle: 0.3, input: 0.56}
"""


def px4_log_yaml(pos: str, att: str, sp: str, velocity: bool = False, extra: str = "") -> str:
    """The config text of a PX4 log (ULog names or /fmu/out topics), NED, split topics."""
    vel = f"  velocity: {{topic: {pos}, x: vx, y: vy, z: vz}}\n" if velocity else ""
    return (BASE + "log:\n  frame: ned\n"
            f"  position: {{topic: {pos}, x: x, y: y, z: z}}\n{vel}"
            f"  attitude: {{topic: {att}, q: q}}\n"
            f"  command: {{topic: {sp}, x: -pitch_body, y: -roll_body, scale: 1.0}}\n" + extra)


class Motion:
    """Analytic flight: heading-frame truth (``truth_at``), heading ψ(t) = yaw0 + amp sin(w t), height z(t)."""

    def __init__(self, yaw0: float = 0.0, amp: float = 0.0, w: float = 0.3):
        self.yaw0, self.amp, self.w = yaw0, amp, w

    def yaw(self, t: np.ndarray) -> np.ndarray:
        return self.yaw0 + self.amp * np.sin(self.w * t)

    def yaw_rate(self, t: np.ndarray) -> np.ndarray:
        return self.amp * self.w * np.cos(self.w * t)

    def truth(self, t: np.ndarray, psi_c: float = 0.0) -> np.ndarray:
        """(n, 6) control-frame states [x, v_x, tilt_x, y, v_y, tilt_y] (control yaw ``psi_c``)."""
        from tbmpc_cli.core.frames import control_tilts, world_to_control
        from tbmpc_cli.logs.states import quat_to_matrix

        p, v, q = self.world(t)
        pc, vc = world_to_control(p, psi_c), world_to_control(v, psi_c)
        tilt = control_tilts(quat_to_matrix(q), psi_c)
        return np.column_stack([pc[:, 0], vc[:, 0], tilt[:, 0], pc[:, 1], vc[:, 1], tilt[:, 1]])

    def heading_truth(self, t: np.ndarray) -> np.ndarray:
        """(n, 6) heading-frame states [x, v_x, tilt_x, y, v_y, tilt_y] of each sample's own heading."""
        X = truth_at(t).copy()
        r = self.yaw_rate(t)
        vx = X[:, 1] - r * X[:, 3]
        vy = X[:, 4] + r * X[:, 0]
        X[:, 1], X[:, 4] = vx, vy
        return X

    def world(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position (n, 3), velocity (n, 3), quaternion x, y, z, w (n, 4)) in the ENU world."""
        X = truth_at(t)
        psi = self.yaw(t)
        c, s = np.cos(psi), np.sin(psi)
        p = np.column_stack([c * X[:, 0] - s * X[:, 3], s * X[:, 0] + c * X[:, 3], 1.0 + 0.01 * np.sin(t)])
        Xh = self.heading_truth(t)
        v = np.column_stack([c * Xh[:, 1] - s * Xh[:, 4], s * Xh[:, 1] + c * Xh[:, 4], 0.01 * np.cos(t)])
        return p, v, quat_zyx(psi, X[:, 2], -X[:, 5])


def record(motion: Motion, duration: float = 20.0, seed: int = 0, noise: float = 5e-4,
           pose_rate: float = 120.0) -> tuple[FlightRecord, np.ndarray]:
    """(ENU FlightRecord as logs_synth writes it, world velocity at the pose stamps (n, 3))."""
    rng = np.random.default_rng(seed)
    n = int(duration * pose_rate)
    tp = np.arange(n) / pose_rate + rng.uniform(-2e-4, 2e-4, n) + 0.0123
    p, v, q = motion.world(tp)
    p = p + noise * rng.standard_normal((n, 3))
    pose = TimedArray(T0 + tp, T0 + tp + rng.uniform(1e-3, 4e-3, n), np.hstack([p, q]))
    m = int(duration * 20)
    tc = np.arange(m) / 20.0
    cmd = np.zeros((m, 6))
    cmd[:, 0] = 0.5 * np.sin(0.7 * tc)
    cmd[:, 1] = 0.4 * np.cos(1.1 * tc)
    cmd[:, 3] = 0.01
    tt = np.arange(int(duration * 200)) / 200.0
    rec = FlightRecord(pose=pose, cmd=TimedArray(T0 + tc, T0 + tc, cmd),
                       truth=TimedArray(T0 + tt, T0 + tt, motion.heading_truth(tt)), yaw=motion.yaw0)
    return rec, v


def px4_us(t_unix: np.ndarray) -> np.ndarray:
    """PX4 time (µs since boot) of unix times."""
    return np.round((np.asarray(t_unix) - T0 + BOOT_S) * 1e6).astype(np.uint64)


def px4_topics(rec: FlightRecord, vel_enu: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """The flight as PX4 topics (ULog field names): vehicle_local_position (NED), vehicle_attitude
    (q w, x, y, z of FRD in NED), vehicle_attitude_setpoint (pitch_body = −U_x, roll_body = −U_y)."""
    d = rec.pose.data
    p_ned = d[:, :3] @ N.T
    v_ned = vel_enu @ N.T
    R_enu = Rotation.from_quat(d[:, 3:]).as_matrix()
    R_ned = N @ R_enu @ FB
    qx = Rotation.from_matrix(R_ned).as_quat()
    q = np.column_stack([qx[:, 3], qx[:, 0], qx[:, 1], qx[:, 2]]).astype(np.float32)
    f32 = np.float32
    c = rec.cmd.data
    m = len(c)
    return {
        "vehicle_local_position": {"timestamp": px4_us(rec.pose.stamp), "x": p_ned[:, 0].astype(f32),
                                   "y": p_ned[:, 1].astype(f32), "z": p_ned[:, 2].astype(f32),
                                   "vx": v_ned[:, 0].astype(f32), "vy": v_ned[:, 1].astype(f32),
                                   "vz": v_ned[:, 2].astype(f32), "xy_valid": np.ones(len(d), np.bool_)},
        "vehicle_attitude": {"timestamp": px4_us(rec.pose.stamp), "q": q},
        "vehicle_attitude_setpoint": {"timestamp": px4_us(rec.cmd.log_time), "roll_body": (-c[:, 1]).astype(f32),
                                      "pitch_body": (-c[:, 0]).astype(f32), "yaw_body": np.zeros(m, f32),
                                      "q_d": np.tile(np.array([1, 0, 0, 0], f32), (m, 1))},
    }


def px4_ros2_extra(rec: FlightRecord, topics: dict[str, dict[str, np.ndarray]]) -> list[ExtraTopic]:
    """The PX4 topics as px4_msgs messages on /fmu/out/... (log time: the pose receive time, the
    set-point's send time), for ``write_flight(..., extra=..., skip=["pose", "cmd"])``."""
    lp, at, sp = topics["vehicle_local_position"], topics["vehicle_attitude"], topics["vehicle_attitude_setpoint"]
    pos_msgs = [{"timestamp": int(lp["timestamp"][i]), "timestamp_sample": int(lp["timestamp"][i]), "xy_valid": True,
                 **{k: float(lp[k][i]) for k in ("x", "y", "z", "vx", "vy", "vz")}} for i in range(len(lp["x"]))]
    att_msgs = [{"timestamp": int(at["timestamp"][i]), "timestamp_sample": int(at["timestamp"][i]), "q": at["q"][i]}
                for i in range(len(at["q"]))]
    sp_msgs = [{"timestamp": int(sp["timestamp"][i]), "roll_body": float(sp["roll_body"][i]),
                "pitch_body": float(sp["pitch_body"][i]), "q_d": sp["q_d"][i]} for i in range(len(sp["roll_body"]))]
    def topic(role: str, log_time: np.ndarray, msgs: list[dict]) -> ExtraTopic:
        msgtype, msgdef = px4_type(ROS2_TOPICS[role])  # the px4_msgs definitions simulate writes with
        return ExtraTopic(ROS2_TOPICS[role], msgtype, log_time, msgs, msgdef)

    return [topic("position", rec.pose.log_time, pos_msgs), topic("attitude", rec.pose.log_time, att_msgs),
            topic("setpoint", rec.cmd.log_time, sp_msgs)]


def bursty_stamps(t_capture: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Stamps that arrive in bursts of 2–8 frames, 15 µs–2 ms apart: each burst is stamped from the
    capture time of its last frame on (a client that drains its socket now and then)."""
    out = np.empty_like(t_capture)
    i = 0
    while i < len(t_capture):
        k = int(rng.integers(2, 9))
        j = min(i + k, len(t_capture))
        spacing = rng.uniform(15e-6, 2e-3, j - i - 1)
        out[i:j] = t_capture[j - 1] + np.concatenate([[0.0], np.cumsum(spacing)])
        i = j
    return np.maximum.accumulate(out)
