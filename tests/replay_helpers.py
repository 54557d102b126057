"""A validation flight of the paper's linear model, written as a real log.

The closed loop X⁺ = A X + B U + w with the TBMPC (TubePolicy) in the loop; the
log carries pose (positions, tilts as pitch / −roll), a world-frame velocity
topic, the commands, /tbmpc/reference and /tbmpc/nominal, all stamped on the
τ grid, so that ingest reproduces X exactly and W_k^m equals the injected w_k.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tbmpc_cli.core.config import Config, load_config
from tbmpc_cli.stages.export import design_for_config, save_controller
from tbmpc_cli.controller.policy import TubePolicy
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.logs.record import FlightRecord, TimedArray
from tbmpc_cli.logs.writer import ExtraTopic, write_flight
from tbmpc_cli.sets.design import design_sets
from tbmpc_cli.core.polytope import Polytope

from paper import A, B, CONFIG, TAU, residual_cloud

T0 = 1_700_000_000.0
VELOCITY_TOPIC = "/vrpn_client_node/ardrone/twist"


def replay_config(tmp: Path) -> Path:
    """The paper's config with the velocity topic (exact velocities) and no QP time limit
    (so the rebuilt nominal is deterministic whatever the machine load)."""
    text = Path(CONFIG).read_text()
    text = text.replace("    scale: 1.0 ", f"    scale: 1.0\n  velocity: {{topic: {VELOCITY_TOPIC}}}\n   ", 1)
    text = text.replace("  R: 5.0 ", "  R: 5.0\n  qp_time_limit: 0.0\n ", 1)
    p = tmp / "replay.yaml"
    p.write_text(text)
    return p


def controller_for(cfg: Config, tmp: Path):
    design = design_sets(LinearModel(tau=TAU, A=A, B=B), Polytope.from_points(residual_cloud()), cfg.controller, cfg.constraints,
                          cfg.sets)
    art = design_for_config(design, cfg)
    path = tmp / "controller.json"
    save_controller(path, art)
    return art, path


@dataclass
class Flight:
    X: dict[str, np.ndarray]  # (n+1, 3)
    U: dict[str, np.ndarray]  # (n,)
    w: dict[str, np.ndarray]  # (n, 3)
    kicks: list[int]


def fly(art, n: int = 600, kicks: dict[int, np.ndarray] | None = None, seed: int = 0) -> tuple[Flight, FlightRecord]:
    rng = np.random.default_rng(seed)
    V = art.W.vertices
    pol = TubePolicy(art)
    X = {"x": [np.array([0.2, 0.0, 0.0])], "y": [np.array([0.3, 0.0, 0.0])]}
    U, Wd = {"x": [], "y": []}, {"x": [], "y": []}
    refs, noms = [], []
    schedule = lambda k: {"x": 0.2 if k < n // 3 else (0.35 if k < 2 * n // 3 else 0.5), "y": 0.3 if k < n // 2 else 0.45}  # noqa: E731
    pol.reset({a: X[a][0] for a in X}, schedule(0))
    for k in range(n):
        u = pol.command(k * TAU, {a: X[a][-1] for a in X}, schedule(k))
        refs.append(pol.reference())
        noms.append(pol.nominal())
        for a in ("x", "y"):
            lam = rng.dirichlet(np.ones(len(V)))
            w = 0.95 * lam @ V  # strictly inside W
            if kicks and k in kicks:
                w = w + kicks[k]
            U[a].append(u[a])
            Wd[a].append(w)
            X[a].append(A @ X[a][-1] + B.ravel() * u[a] + w)
    Xa = {a: np.array(v) for a, v in X.items()}
    Ua = {a: np.array(v) for a, v in U.items()}
    flight = Flight(X=Xa, U=Ua, w={a: np.array(v) for a, v in Wd.items()}, kicks=sorted(kicks or {}))
    return flight, _record(flight, refs, noms)


def _quaternion(pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """ZYX with yaw 0: q = q_y(pitch) ⊗ q_x(roll), as x, y, z, w."""
    cp, sp, cr, sr = np.cos(pitch / 2), np.sin(pitch / 2), np.cos(roll / 2), np.sin(roll / 2)
    return np.column_stack([cp * sr, sp * cr, -sp * sr, cp * cr])


def _record(f: Flight, refs, noms) -> FlightRecord:
    n = len(f.U["x"])
    t_pose = T0 + TAU * np.arange(n + 1)
    t_cmd = t_pose[:n]
    x, y = f.X["x"], f.X["y"]
    # control-frame tilts (tbmpc_cli.core.frames) at yaw 0: pitch θ = tilt_x, roll φ = −atan(tan(tilt_y) cos θ)
    q = _quaternion(x[:, 2], -np.arctan(np.tan(y[:, 2]) * np.cos(x[:, 2])))
    pose = np.column_stack([x[:, 0], y[:, 0], np.ones(n + 1), q])
    cmd = np.zeros((n, 6))
    cmd[:, 0], cmd[:, 1] = f.U["x"], f.U["y"]
    truth = np.column_stack([x, y])
    ref = np.array([[r["x"], r["y"], 1.0] for r in refs])
    nom = np.array([np.r_[m["x"][0], m["y"][0], m["x"][1], m["y"][1]] for m in noms])
    rec = FlightRecord(
        pose=TimedArray(t_pose, t_pose, pose),
        cmd=TimedArray(t_cmd, t_cmd, cmd),
        truth=TimedArray(t_pose, t_pose, truth),
        reference=TimedArray(t_cmd, t_cmd, ref),
        nominal=TimedArray(t_cmd, t_cmd, nom),
    )
    rec.velocity_extra = ExtraTopic(  # type: ignore[attr-defined]
        topic=VELOCITY_TOPIC,
        msgtype="geometry_msgs/msg/TwistStamped",
        log_time=t_pose,
        messages=[{"header": {"stamp": t, "frame_id": "world"}, "twist": {"linear": {"x": vx, "y": vy, "z": 0.0}}}
                  for t, vx, vy in zip(t_pose, x[:, 1], y[:, 1])],
    )
    return rec


def write(rec: FlightRecord, path: Path, skip=()) -> Path:
    write_flight(rec, path, "mcap", extra=[rec.velocity_extra], skip=skip)  # type: ignore[attr-defined]
    return path
