"""``tbmpc inspect LOG...``: what a flight log holds and the ``log:`` section that ingests it.

Per log (any format the readers take: MCAP, ROS 1 bag, ROS 2 bag directory, PX4 ULog), read
through :func:`tbmpc_cli.logs.reader.read_log` only:

1. **topics**: type, message count, mean rate and time span (seconds from the log's first
   message; header stamps where the type has them, else log time; ULog: ``timestamp``).
   Bulky types (:data:`BULKY_TYPES`: images, point clouds) are listed, not read;
2. **roles** by type and field names (:func:`roles_of`): *pose* (PoseStamped,
   TransformStamped, Odometry), *position* (numeric ``x, y, z`` under one prefix that is not a
   quaternion, a twist or an acceleration, or ``position[0..2]``), *velocity* (``vx, vy, vz``,
   ``velocity[0..2]``, TwistStamped), *attitude* (a 4-array ``q``, w first), *command*
   (Twist, TwistStamped, or a topic named like a command or setpoint, :data:`COMMAND_NAME`),
   *landed* (a boolean or integer field ``landed``: PX4's ``vehicle_land_detected``);
3. **frame and up axis**, and **command signs**, from the motion (:mod:`tbmpc_cli.logs.inspect_motion`);
4. the suggested ``log:`` section (:func:`_suggest`, rendered by :func:`render_log_yaml`), with
   the **unit of U** (:func:`command_unit`): radians for a tilt set-point (PX4's
   ``vehicle_attitude_setpoint``, or a ``roll_body`` / ``pitch_body`` field), a fraction of
   ``euler_angle_max`` for a Twist (the AR.Drone's ``cmd_vel``), else the field's own unit; a log
   with a landed flag (PX4's ``vehicle_land_detected``: role *landed*) gets
   ``airborne.landed_topic``: the ingest's airborne detection then follows the flag.

With several logs each is inspected and the first whose frame and command are found gives
the suggestion; a log that disagrees is noted. The suggestion is checked by ingesting every
log with the full starter config (:func:`starter_config`: a template config with its ``log:``
section replaced and ``run.logs`` set to the logs), from the messages inspect read (each log
is listed, then read once and hashed meanwhile: :func:`tbmpc_cli.stages.ingest.read_hashed`).
The template is ``--template``, else ``pipelines/px4.yaml`` when U is in radians and
``pipelines/ardrone2.yaml`` otherwise, so the comments fit the log's format.

**Fitting the vehicle** (:func:`fit_starter`): from that check's dataset (states in the control
frame, U in its unit) the starter config gets the airborne flight's ``constraints`` and an
(α, β) grid containing the unconstrained fit of the log's pairs, by the rules of
:mod:`tbmpc_cli.logs.inspect_motion` (the flight zone: the airborne extent ± 25 % of its span
+ 0.5 m; |v|, |tilt|, |U|: 1.5 × the 99th percentile, at least the largest seen). One exception,
the paper's rule: when the template's constraints are the paper's (AR.Drone 2.0, §5.1: position
[−0.6, 1.8], |v| ≤ 1, |tilt| ≤ 0.3, |U| ≤ 0.56) and U is a fraction of ``euler_angle_max``, each
constraint keeps the paper's value when every airborne sample lies within it, and is otherwise
widened to the flight's (the position on the side the flight leaves, a bound to the larger of the
two): the paper's tube needs
bounds wider than a 1.5 × envelope of an AR.Drone flight, whose W holds the link delay's residuals
(the sample logs' envelope, 0.37 m/s, 0.06 rad, 0.23, leaves no sweep cell feasible).
``identification.alpha`` / ``beta`` keep
the template's value when it lies in the grid, else take the grid's first value at or above the
fit. When the check fails there is no dataset and the template's values stay, with a note.
``--write-config`` writes the config atomically, after it has loaded with the config loader.
"""

from __future__ import annotations

import glob
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np
import yaml

from tbmpc_cli.core import paper
from tbmpc_cli.core.config import MAX_CONFIG_BYTES, Config, ConstraintsConfig
from tbmpc_cli.ident.identify import Regression
from tbmpc_cli.ident.sweep import TubeSettings, constraints_with_room, sweep_alpha_beta
from tbmpc_cli.stages.inputs import hull_options
from tbmpc_cli.core.artifacts import atomic_path, guard_outputs, out_file
from tbmpc_cli.core.errors import ConfigError, TbmpcError
from tbmpc_cli.logs.errors import LogError
from tbmpc_cli.logs.extract import POSE_FIELDS
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.logs.fastdecode import decode_fixed
from tbmpc_cli.logs.inspect_motion import (ENVELOPE_FACTOR, ENVELOPE_PERCENTILE, MAX_INPUT_BOUND, MAX_TILT_BOUND,
                                           MIN_COMMAND_CORR, MIN_SUPPORT,
                                           POSITION_MARGIN_FIXED, POSITION_MARGIN_FRACTION, Envelope, FieldCorr,
                                           FrameScore, FreeFit, Motion, airborne, assign_axes, choose_frame,
                                           command_correlations, flight_envelope, free_fit, grid_around,
                                           starter_bounds)
from tbmpc_cli.logs.reader import RawLog, TopicMessages, read_log
from tbmpc_cli.stages.ingest import read_hashed
from tbmpc_cli.logs.states import wxyz_to_xyzw

#: types listed but never read (their payloads are large and carry no state)
BULKY_TYPES = frozenset({
    "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/PointCloud", "sensor_msgs/msg/LaserScan", "theora_image_transport/msg/Packet",
    "ffmpeg_image_transport_msgs/msg/FFMPEGPacket", "foxglove_msgs/msg/CompressedVideo",
})
#: a topic whose name matches may carry commands
COMMAND_NAME = re.compile(r"(cmd|command|setpoint|set_point|control|ctrl|input|manual|rc_|joy)", re.I)
TWIST_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
#: the float64 fields of the types :func:`tbmpc_cli.logs.fastdecode.decode_fixed` reads, in its order
FAST_COLUMNS = {
    "geometry_msgs/msg/PoseStamped": tuple(f"pose.{a}.{c}" for a, cs in (("position", "xyz"), ("orientation", "xyzw"))
                                           for c in cs),
    "geometry_msgs/msg/TwistStamped": tuple(f"twist.{a}.{c}" for a in ("linear", "angular") for c in "xyz"),
    "geometry_msgs/msg/Twist": tuple(f"{a}.{c}" for a in ("linear", "angular") for c in "xyz"),
}
#: at most this many messages per topic are decoded for the roles and the motion
MAX_DECODE = 200_000
_NOT_POSITION = re.compile(r"(linear|angular|twist|vel|acc|delta|magnet|gyro|force|torque|thrust|rate|wind)", re.I)


def shipped_template(name: str) -> Path:
    """A pipeline config shipped with tbmpc: ``tbmpc_cli/templates/NAME`` in an installed wheel (pyproject.toml
    ships pipelines/ as the package ``tbmpc_cli.templates``), else ``pipelines/NAME`` of the clone (a checkout,
    an editable install)."""
    package = Path(__file__).resolve().parents[1]
    packaged = package / "templates" / name
    return packaged if packaged.is_file() else package.parent / "pipelines" / name


#: the template of --write-config for a Twist command (U a fraction of euler_angle_max)
DEFAULT_TEMPLATE = shipped_template("ardrone2.yaml")
#: the template when U is a tilt set-point in radians (PX4)
PX4_TEMPLATE = shipped_template("px4.yaml")
#: the paper's constraints (AR.Drone 2.0, §5.1), kept by a starter config when the flight lies within them
PAPER_CONSTRAINTS = {"position": (float(paper.X_LO[0]), float(paper.X_HI[0])), "velocity": float(paper.X_HI[1]),
                     "angle": float(paper.X_HI[2]), "input": float(paper.U_MAX)}
#: U's unit -> (its words in a comment, whether bounds are capped at 1: radians or a fraction of a tilt limit)
UNITS = {"rad": ("rad: the tilt set-point", True), "fraction": ("fraction of euler_angle_max", True),
         "field": ("the command field's unit times log.command.scale", False)}
_SAFE_SCALAR = re.compile(r"^-?[A-Za-z_/][A-Za-z0-9_/.\[\]\-]*$")
#: a topic named like this is a reference or set-point, not a measured position
_NOT_MEASURED = re.compile(r"(ref|setpoint|set_point|target|goal|waypoint|nominal|desired|cmd|command)", re.I)
_COMMAND_PX4 = ("roll_body", "pitch_body")
#: a topic named like this, with a boolean or integer field ``landed``, is a land detector (PX4)
_LANDED_NAME = "vehicle_land_detected"


class InspectError(LogError):
    """``tbmpc inspect`` cannot read or write what it was asked to (exit 2)."""


# --------------------------------------------------------------------------- one topic as numbers


@dataclass
class TopicData:
    """A topic's times (s from the log's first message) and numeric leaf fields by path."""

    topic: str
    msgtype: str
    count: int
    t: np.ndarray
    #: path -> (n,) values; ``kinds[path]`` is "f" (floating) or "i" (integer / bool)
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    kinds: dict[str, str] = field(default_factory=dict)
    read: bool = True
    time_source: str = "log"
    roles: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def span(self) -> tuple[float, float]:
        return (float(self.t[0]), float(self.t[-1])) if len(self.t) else (math.nan, math.nan)

    @property
    def rate(self) -> float:
        lo, hi = self.span
        return (self.count - 1) / (hi - lo) if self.count > 1 and hi > lo else 0.0

    def summary(self) -> dict[str, Any]:
        lo, hi = self.span
        return {"topic": self.topic, "type": self.msgtype, "count": self.count, "rate_hz": self.rate,
                "start_s": None if math.isnan(lo) else lo, "end_s": None if math.isnan(hi) else hi,
                "time": self.time_source, "read": self.read, "roles": self.roles}


def _leaves(msg: Any, prefix: str, out: list[tuple[str, Any]]) -> None:
    names = [n for n in getattr(msg, "__dataclass_fields__", {}) if not n.startswith("__")]
    for name in names:
        v = getattr(msg, name)
        path = f"{prefix}{name}"
        if isinstance(v, (bool, int, float, np.number, np.bool_)):
            out.append((path, v))
        elif isinstance(v, np.ndarray):
            if v.ndim == 1 and v.dtype.kind in "biuf" and len(v) <= 16:
                out.extend((f"{path}[{i}]", v[i]) for i in range(len(v)))
        elif hasattr(v, "__dataclass_fields__"):
            _leaves(v, path + ".", out)


def _columns_of_messages(msgs: list[Any]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    if not msgs:
        return {}, {}
    first: list[tuple[str, Any]] = []
    _leaves(msgs[0], "", first)
    paths = [p for p, _ in first]
    kinds = {p: ("f" if isinstance(v, (float, np.floating)) else "i") for p, v in first}
    rows = np.full((len(msgs), len(paths)), np.nan)
    for i, m in enumerate(msgs):
        leaf: list[tuple[str, Any]] = []
        _leaves(m, "", leaf)
        if len(leaf) == len(paths):
            rows[i] = [float(v) for _, v in leaf]
        else:
            got = dict(leaf)
            rows[i] = [float(got.get(p, np.nan)) for p in paths]
    return {p: rows[:, k] for k, p in enumerate(paths)}, kinds


def topic_data(path: Path, tm: TopicMessages, ref_ns: int) -> TopicData:
    """Decode (at most :data:`MAX_DECODE` messages of) one topic into numeric columns."""
    n = tm.count
    if tm.columns is not None:  # ULog: columns already
        cols = {k: np.asarray(v) for k, v in tm.columns.items()}
        kinds = {k: ("f" if v.dtype.kind == "f" else "i") for k, v in cols.items()}
        t = (np.asarray(tm.log_ns, dtype=np.int64) - ref_ns) * 1e-9
        cols = {k: v.astype(float) for k, v in cols.items() if k != "timestamp"}
        return TopicData(tm.topic, tm.msgtype, n, t, cols, kinds, time_source="timestamp")
    k = min(len(tm.data), MAX_DECODE)
    fast = decode_fixed(tm.msgtype, tm.encoding, tm.data[:k])  # PoseStamped, TwistStamped, Twist: vectorised
    if fast is not None:
        values, stamps = fast
        names = FAST_COLUMNS[tm.msgtype]
        cols = {name: values[:, i] for i, name in enumerate(names)}
        log_ns = np.asarray(tm.log_ns[:k], dtype=np.int64)
        t_ns, src = (stamps, "header") if stamps is not None and np.any(stamps != 0) else (log_ns, "log")
        return TopicData(tm.topic, tm.msgtype, n, (t_ns - ref_ns) * 1e-9, cols, {c: "f" for c in cols}, time_source=src)
    msgs = []
    for i in range(k):
        try:
            msgs.append(tm.decode(tm.data[i]))
        except Exception as err:  # rosbags SerdeError, struct.error on a damaged payload
            raise InspectError(f"{path}: topic '{tm.topic}': message {i} cannot be decoded as {tm.msgtype} "
                               f"({type(err).__name__}); the log is damaged") from err
    cols, kinds = _columns_of_messages(msgs)
    log_ns = np.asarray(tm.log_ns[:k], dtype=np.int64)
    t_ns, src = log_ns, "log"
    if "header.stamp.sec" in cols and "header.stamp.nanosec" in cols:
        h = cols["header.stamp.sec"].astype(np.int64) * 1_000_000_000 + cols["header.stamp.nanosec"].astype(np.int64)
        if np.any(h != 0):
            t_ns, src = h, "header"
    cols = {p: v for p, v in cols.items() if not p.startswith("header.")}
    return TopicData(tm.topic, tm.msgtype, n, (t_ns - ref_ns) * 1e-9, cols, kinds, time_source=src)


# --------------------------------------------------------------------------- roles


def _xyz_prefixes(cols: dict[str, np.ndarray]) -> list[str]:
    out = []
    for p in cols:
        if p.endswith("x") and (p == "x" or p.endswith(".x")):
            pre = p[:-1]
            if f"{pre}y" in cols and f"{pre}z" in cols and f"{pre}w" not in cols:
                out.append(pre)
    return out


def roles_of(td: TopicData) -> dict[str, dict[str, str]]:
    """The roles a topic can play, each with its config fields (module docstring)."""
    cols, roles = td.columns, {}
    if td.msgtype in POSE_FIELDS and not _NOT_MEASURED.search(td.topic):
        roles["pose"] = {"topic": td.topic}
    elif not _NOT_MEASURED.search(td.topic):
        for pre in _xyz_prefixes(cols):
            if not _NOT_POSITION.search(pre) and "orientation" not in pre and "rotation" not in pre:
                roles.setdefault("position", {"topic": td.topic, "x": f"{pre}x", "y": f"{pre}y", "z": f"{pre}z"})
        if "position" not in roles and all(f"position[{i}]" in cols for i in range(3)):
            roles["position"] = {"topic": td.topic, "x": "position[0]", "y": "position[1]", "z": "position[2]"}
        if all(f"q[{i}]" in cols for i in range(4)) and "q[4]" not in cols:
            roles["attitude"] = {"topic": td.topic, "q": "q"}
    if all(v in cols for v in ("vx", "vy", "vz")):
        roles["velocity"] = {"topic": td.topic, "x": "vx", "y": "vy", "z": "vz"}
    elif all(f"velocity[{i}]" in cols for i in range(3)) and "velocity_frame" not in cols:
        roles["velocity"] = {"topic": td.topic, "x": "velocity[0]", "y": "velocity[1]", "z": "velocity[2]"}
    elif td.msgtype == "geometry_msgs/msg/TwistStamped" and not COMMAND_NAME.search(td.topic):
        roles["velocity"] = {"topic": td.topic, "x": "twist.linear.x", "y": "twist.linear.y", "z": "twist.linear.z"}
    if td.kinds.get("landed") == "i" and "landed" in td.columns and not roles:
        roles["landed"] = {"topic": td.topic, "field": "landed"}
    if td.msgtype in TWIST_TYPES or (COMMAND_NAME.search(td.topic) and "pose" not in roles
                                     and "position" not in roles and "attitude" not in roles):
        if command_fields(td):
            roles["command"] = {"topic": td.topic}
    return roles


def command_fields(td: TopicData) -> dict[str, np.ndarray]:
    """The floating scalar fields of a topic that could carry a tilt command (not a quaternion's
    components, not an angular rate of a Twist)."""
    out = {}
    for p, v in td.columns.items():
        if td.kinds.get(p) != "f" or re.search(r"(^|\.)q\w*\[\d\]$", p) or p.startswith("angular.") \
                or ".angular." in p or p.endswith("timestamp"):
            continue
        if np.all(np.isfinite(v)) and np.ptp(v) > 0:
            out[p] = v
    return out


# --------------------------------------------------------------------------- one log


@dataclass
class LogInspection:
    path: Path
    format: str
    duration: float
    topics: list[TopicData]
    #: the log as read (every topic not in BULKY_TYPES) and its sha256: the check ingests it without reading again
    read: tuple[RawLog, str] = field(repr=False)
    frame: Optional[FrameScore] = None
    frames: list[FrameScore] = field(default_factory=list)
    command: dict[str, Optional[FieldCorr]] = field(default_factory=dict)
    section: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: U's unit (:func:`command_unit`): "rad", "fraction" or "field"
    unit: str = "field"

    def summary(self) -> dict[str, Any]:
        cmd = {a: (None if f is None else {"topic": f.topic, "field": f.path, "corr": f.corr, "lag_s": f.lag})
               for a, f in self.command.items()}
        return {"path": str(self.path), "format": self.format, "duration_s": self.duration,
                "topics": [t.summary() for t in self.topics],
                "frame": None if self.frame is None else self.frame.summary(),
                "frame_candidates": [f.summary() for f in self.frames], "command": cmd,
                "log": self.section, "input_unit": self.unit, "notes": self.notes}


def _by_role(topics: list[TopicData], role: str) -> list[TopicData]:
    """Topics that can play ``role``, the most likely first: PX4's own name, then the most messages."""
    px4 = {"position": "vehicle_local_position", "attitude": "vehicle_attitude", "velocity": "vehicle_local_position",
           "command": "vehicle_attitude_setpoint"}.get(role, "")
    cands = [t for t in topics if role in t.roles]
    return sorted(cands, key=lambda t: (t.topic.rsplit("/", 1)[-1] != px4, -t.count))


def _quat_xyzw(td: TopicData, role: dict[str, str]) -> np.ndarray:
    c = td.columns
    if "q" in role:
        return wxyz_to_xyzw(np.stack([c[f"q[{i}]"] for i in range(4)], axis=1))
    pre = POSE_FIELDS[td.msgtype][1] + "."
    return np.stack([c[pre + k] for k in "xyzw"], axis=1)


def _motion(pos: TopicData, pos_role: dict[str, str], att: TopicData, att_role: dict[str, str],
            vel: Optional[TopicData], vel_role: Optional[dict[str, str]]) -> Optional[Motion]:
    if pos_role.get("x"):
        p = np.stack([pos.columns[pos_role[k]] for k in "xyz"], axis=1)
    else:
        pre = POSE_FIELDS[pos.msgtype][0] + "."
        p = np.stack([pos.columns[pre + k] for k in "xyz"], axis=1)
    q = _quat_xyzw(att, att_role)
    okp = np.all(np.isfinite(p), axis=1)
    okq = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 1e-6)
    if okp.sum() < 20 or okq.sum() < 20:
        return None
    q = q[okq] / np.linalg.norm(q[okq], axis=1, keepdims=True)
    tp, tq = _increasing(pos.t[okp]), _increasing(att.t[okq])
    m = Motion(pos.t[okp][tp], p[okp][tp], att.t[okq][tq], q[tq])
    if vel is not None and vel_role is not None:
        v = np.stack([vel.columns[vel_role[k]] for k in "xyz"], axis=1)
        ok = np.all(np.isfinite(v), axis=1)
        tv = _increasing(vel.t[ok])
        if ok.sum() >= 20:
            m.t_v, m.v = vel.t[ok][tv], v[ok][tv]
    return m


def _increasing(t: np.ndarray) -> np.ndarray:
    """Indices of a strictly increasing subsequence (stable sort, duplicates dropped)."""
    order = np.argsort(t, kind="stable")
    keep = np.concatenate([[True], np.diff(t[order]) > 0]) if len(t) else np.zeros(0, bool)
    return order[keep]


def inspect_log(path: str | Path, *, recover: bool = False) -> LogInspection:
    """Inspect one log (module docstring, steps 1–3) and suggest its ``log:`` section."""
    p = Path(path)
    listing = read_log(p, set(), recover=recover)
    wanted = {t for t, ty in listing.topics.items() if ty not in BULKY_TYPES}
    raw, sha = read_hashed(p, wanted, recover=recover)
    firsts = [int(tm.log_ns[0]) for tm in raw.messages.values() if len(tm.log_ns)]
    if not firsts:
        raise InspectError(f"{p}: no messages in any topic ({len(raw.topics)} topic(s) declared); nothing to inspect")
    ref = min(firsts)
    topics = []
    for name, ty in sorted(raw.topics.items()):
        tm = raw.messages.get(name)
        if tm is None:
            topics.append(TopicData(name, ty, 0, np.zeros(0), read=False))
            continue
        td = topic_data(p, tm, ref)
        td.roles = roles_of(td)
        topics.append(td)
    last = max((t.span[1] for t in topics if len(t.t)), default=0.0)
    ins = LogInspection(p, raw.format, float(last), topics, (raw, sha), notes=list(raw.warnings))
    _suggest(ins)
    return ins


def _suggest(ins: LogInspection) -> None:
    poses, positions, attitudes = (_by_role(ins.topics, r) for r in ("pose", "position", "attitude"))
    velocities = _by_role(ins.topics, "velocity")
    section: dict[str, Any] = {}
    motion = None
    if poses:
        pose = poses[0]
        motion = _motion(pose, pose.roles["pose"], pose, pose.roles["pose"], None, None)
        section["pose"] = {"topic": pose.topic}
        used = {pose.topic}
        if len(poses) > 1:
            ins.notes.append(f"several pose topics; {pose.topic} has the most messages ("
                             + ", ".join(t.topic for t in poses[1:]) + " also look like poses)")
    elif positions and attitudes:
        pos, att = positions[0], attitudes[0]
        vel = next((v for v in velocities if v.topic == pos.topic), velocities[0] if velocities else None)
        motion = _motion(pos, pos.roles["position"], att, att.roles["attitude"], vel,
                         vel.roles["velocity"] if vel else None)
        section["position"] = dict(pos.roles["position"])
        if vel is not None:
            section["velocity"] = dict(vel.roles["velocity"])
        section["attitude"] = dict(att.roles["attitude"])
        used = {pos.topic, att.topic, *(() if vel is None else (vel.topic,))}
    else:
        ins.notes.append("no pose topic, and no position + attitude pair: cannot suggest the state topics "
                         "(a pose type, or numeric x, y, z and a 4-array q)")
        ins.section = section
        return
    if motion is None:
        ins.notes.append("the state topics hold fewer than 20 finite samples: no frame or command evidence")
        ins.section = section
        return
    ins.frame, ins.frames = choose_frame(motion)
    fs = ins.frame
    if fs is None:
        ins.notes.append("no frame candidate fits the motion (too short, or every attitude far from level); "
                         "frame enu, up axis z assumed")
        frame, up = "enu", "z"
    else:
        frame, up = fs.candidate.frame, fs.candidate.up_axis
        if fs.score < MIN_SUPPORT:
            ins.notes.append(f"weak frame evidence (tilt/acceleration correlation {fs.corr[0]:+.2f}, "
                             f"{fs.corr[1]:+.2f}); fly with more horizontal motion, or check log.frame")
    ordered: dict[str, Any] = {"frame": frame}
    if "pose" in section and frame == "enu":
        section["pose"]["up_axis"] = up
    elif frame == "enu" and up != "z":
        ins.notes.append(f"the data look like ENU with up axis {up}, which split position/attitude topics cannot "
                         "state; frame enu (up z) is suggested")
    ordered.update(section)
    # commands
    cands = [t for t in _by_role(ins.topics, "command") if t.topic not in used]
    fields = {(t.topic, f): (t.t, v) for t in cands for f, v in command_fields(t).items()}
    pick: dict[str, Optional[FieldCorr]] = {"x": None, "y": None}
    if fs is not None and fields:
        assert fs.grid is not None
        corrs = command_correlations(fs.grid, fields)
        pick = _pick_command(cands, corrs)
    ins.command = pick
    fx, fy = pick["x"], pick["y"]
    if fx is None or fy is None or min(abs(fx.corr), abs(fy.corr)) < MIN_COMMAND_CORR:
        best = cands[0] if cands else None
        if best is None:
            ins.notes.append("no command topic found (a Twist, or a topic named like cmd/command/setpoint)")
        else:
            ins.notes.append(f"no command field follows the tilts clearly (|corr| < {MIN_COMMAND_CORR}); "
                             f"{best.topic} suggested with default fields: check log.command")
            ordered["command"] = _default_command(best)
            ins.unit = command_unit(best, ordered["command"])
    else:
        td = next(t for t in cands if t.topic == fx.topic)
        ins.unit = command_unit(td, {"x": fx.path, "y": fy.path})
        scale = _scale(fields[(fx.topic, fx.path)][1], fields[(fy.topic, fy.path)][1], ins.unit)
        ordered["command"] = {"topic": fx.topic, "x": _signed(fx), "y": _signed(fy), "scale": scale}
    # airborne detection: by the log's own landed flag where it has one (role "landed"), else the ingest
    # flags ground and takeoff/landing by the heights (log.airborne's defaults)
    landed = [t for t in _by_role(ins.topics, "landed") if t.topic not in used]
    if landed:
        ordered["airborne"] = {"landed_topic": landed[0].topic}
    ins.section = ordered


def command_unit(td: TopicData, command: dict[str, Any]) -> str:
    """U's unit for the command fields ``command["x"]``, ``command["y"]`` of topic ``td``: "rad" for a
    tilt set-point (PX4's ``vehicle_attitude_setpoint``, or fields ``roll_body`` / ``pitch_body``),
    "fraction" (of ``euler_angle_max``) for a Twist (the AR.Drone's ``cmd_vel``), else "field"."""
    names = {str(command.get(k, "")).lstrip("-").rsplit(".", 1)[-1] for k in ("x", "y")}
    if td.topic.rsplit("/", 1)[-1].startswith("vehicle_attitude_setpoint") or names <= set(_COMMAND_PX4):
        return "rad"
    return "fraction" if td.msgtype in TWIST_TYPES else "field"


def _command_rank(td: TopicData) -> tuple[int, int]:
    """Tilt commands first: PX4's attitude set-point, then Twist (the AR.Drone's tilt command), then the rest."""
    base = td.topic.rsplit("/", 1)[-1]
    return (0 if base.startswith("vehicle_attitude_setpoint") else 1 if td.msgtype in TWIST_TYPES else 2, -td.count)


def _pick_command(cands: list[TopicData], corrs: dict[str, list[FieldCorr]]) -> dict[str, Optional[FieldCorr]]:
    """The first topic in :func:`_command_rank` order whose two fields both follow the tilts with
    |corr| ≥ MIN_SUPPORT (an acceleration or rate set-point can correlate as well as a tilt command,
    but U is a tilt command); else the best pair of any topic."""
    for td in sorted(cands, key=_command_rank):
        pick = assign_axes({a: [f for f in fs if f.topic == td.topic] for a, fs in corrs.items()})
        if pick["x"] is not None and pick["y"] is not None and min(abs(pick["x"].corr), abs(pick["y"].corr)) >= MIN_SUPPORT:
            return pick
    return assign_axes(corrs)


def _signed(f: FieldCorr) -> str:
    return f.path if f.corr >= 0 else f"-{f.path}"


def _default_command(td: TopicData) -> dict[str, Any]:
    if td.msgtype == "geometry_msgs/msg/TwistStamped":
        return {"topic": td.topic, "x": "twist.linear.x", "y": "twist.linear.y", "scale": 1.0}
    if all(k in td.columns for k in _COMMAND_PX4):
        return {"topic": td.topic, "x": "-pitch_body", "y": "-roll_body", "scale": 1.0}
    return {"topic": td.topic, "x": "linear.x", "y": "linear.y", "scale": 1.0}


def _scale(ux: np.ndarray, uy: np.ndarray, unit: str) -> float:
    """1.0 for a tilt set-point in radians, and unless the commands exceed 1 (U is then taken as a
    fraction of a tilt limit): 1 / the rounded-up 99.9th percentile of |field|, so that U stays
    within [−1, 1]."""
    m = float(np.percentile(np.abs(np.concatenate([ux, uy])), 99.9))
    if unit == "rad" or m <= 1.0:
        return 1.0
    return float(1.0 / (10 ** math.ceil(math.log10(m)) if m > 10 else math.ceil(m)))


# --------------------------------------------------------------------------- fitting the vehicle


@dataclass
class Starter:
    """The starter config's constraints and (α, β) grid, and what they came from (:func:`fit_starter`)."""

    #: position (lo, hi), velocity, angle, input
    constraints: dict[str, Any]
    #: "log" (the flight's), "paper" (the paper's, kept: the template's, and the flight within them),
    #: "paper, widened" (the paper's where the flight lies within, else widened to the flight's) or "template"
    source: str
    unit: str
    envelope: Optional[Envelope]
    fit: Optional[FreeFit]
    #: "alpha" / "beta" -> (lo, hi, count)
    sweep: dict[str, tuple[float, float, int]]
    #: "alpha" / "beta" -> the template's grid was kept
    kept: dict[str, bool]
    #: identification.alpha and .beta
    bounds: dict[str, float]
    notes: list[str] = field(default_factory=list)
    #: constraint -> "log", "paper" or "widened" (the paper's widened to the flight's)
    origin: dict[str, str] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        c = dict(self.constraints, position=list(self.constraints["position"]))
        return {"constraints": c, "source": self.source, "origin": self.origin, "input_unit": self.unit,
                "envelope": None if self.envelope is None else self.envelope.summary(),
                "unconstrained_fit": None if self.fit is None else self.fit.summary(),
                "sweep": {k: list(v) for k, v in self.sweep.items()}, "grid_kept": self.kept,
                "identification": self.bounds, "notes": self.notes}


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(np.allclose(np.asarray(a[k], dtype=float), np.asarray(b[k], dtype=float), rtol=0, atol=1e-12) for k in b)


def fit_starter(ds: Optional[Dataset], cfg: Config, unit: str) -> Starter:
    """Constraints and (α, β) grid of the starter config from the dataset ``ds`` of the check ingest
    (module docstring, *Fitting the vehicle*); ``cfg``: the template config with the suggested log
    section; ``unit``: U's (:func:`command_unit`). ``ds`` None: the template's values, with a note."""
    c, ident = cfg.constraints, cfg.identification
    template = {"position": tuple(c.position), "velocity": c.velocity, "angle": c.angle, "input": c.input}
    sweep = {"alpha": tuple(ident.sweep.alpha), "beta": tuple(ident.sweep.beta)}
    bounds = {"alpha": ident.alpha, "beta": ident.beta}
    if ds is None:
        return Starter(template, "template", unit, None, None, sweep, {"alpha": True, "beta": True}, bounds,
                       ["the logs did not ingest: constraints and the alpha/beta grid are the template's"])
    axes = [a for a in cfg.axes if a in ds.X]
    env = flight_envelope(ds, axes)
    notes = [] if env.airborne_only else [f"only {int(airborne(ds).sum())} airborne samples: the constraints "
                                          "span every sample, on the ground too"]
    paper_like = unit == "fraction" and _same(template, PAPER_CONSTRAINTS)
    values = starter_bounds(env, UNITS[unit][1])
    origin = dict.fromkeys(values, "log")
    source = "log"
    if paper_like:
        outside = env.outside(**PAPER_CONSTRAINTS)
        for q, paper_value in PAPER_CONSTRAINTS.items():
            if q not in outside:
                values[q], origin[q] = paper_value, "paper"
            elif q == "position":
                (p_lo, p_hi), (d_lo, d_hi) = paper_value, values[q]  # widened only on the side the flight leaves
                values[q] = (min(p_lo, d_lo) if env.position[0] < p_lo else p_lo,
                             max(p_hi, d_hi) if env.position[1] > p_hi else p_hi)
                origin[q] = "widened"
            else:
                values[q], origin[q] = max(paper_value, values[q]), "widened"
        source = "paper, widened" if outside else "paper"
        if outside:
            notes.append("the flight leaves the paper's constraints (" + "; ".join(outside.values()) + "): those "
                         "are widened to the flight's")
    capped = env.outside(values["position"], *(values[q] * 1.001 for q in ("velocity", "angle", "input")))
    if capped:
        notes.append("the flight exceeds the largest bounds written (" + "; ".join(capped.values()) + ")")
    fit = free_fit(ds, axes)
    kept = {"alpha": True, "beta": True}
    if fit is None:
        notes.append("too few or unexcited pairs for the unconstrained fit: the alpha/beta grid is the template's")
    else:
        for key, value, name in (("alpha", fit.a_v, "a_v"), ("beta", fit.a_phi, "a_phi")):
            grid, kept[key] = grid_around(value, sweep[key])
            sweep[key] = grid
            lo, hi, n = grid
            step = (hi - lo) / (n - 1) if n > 1 else 0.0
            if not lo + step <= value <= hi - step:  # grids stay in [0, 1]
                notes.append(f"the unconstrained fit has {name} = {value:.4f}: the {key} grid [{lo:g}, {hi:g}] "
                             "(within [0, 1]) cannot hold it a step inside its ends")
            if not lo <= bounds[key] <= hi:
                values_grid = [lo + step * i for i in range(n)]
                bounds[key] = round(next((v for v in values_grid if v >= value), hi), 6)
    sized = size_for_tube(ds, axes, cfg, values, env, sweep, bounds, unit)
    if sized is not None:
        values, why = sized
        for q in why:
            origin[q] = "tube"
        if why:
            notes.append("no cell of the grid holds its tube in the flight's bounds: "
                         + ", ".join(f"{q} widened to {why[q]}" for q in why))
    return Starter(values, source, unit, env, fit, sweep, kept, bounds, notes, origin)


def size_for_tube(ds: Dataset, axes: list[str], cfg: Config, values: dict[str, Any], env: Envelope,
                  sweep: dict[str, tuple[float, float, int]], bounds: dict[str, float],
                  unit: str) -> Optional[tuple[dict[str, Any], dict[str, str]]]:
    """The starter's constraints, widened where the tube needs it: the cells of the starter's grid at its
    ends and middle (3 × 3) are evaluated under ``values``; when none is feasible, the closest (the smallest
    violation of condition (8))
    gets constraints that hold its tube Z and leave the nominal state the flight's envelope
    (:func:`tbmpc_cli.ident.sweep.constraints_with_room`: h_i ≥ h_Z(H_i) + margin + the flight's extent or
    99th percentile), so that ``tbmpc run`` finds a controller. Returns (values, constraint -> what it
    became) or None when the design cannot be tried (too few pairs, no excitation)."""
    ic = cfg.identification
    cons = ConstraintsConfig(position=tuple(values["position"]), velocity=values["velocity"], angle=values["angle"],
                             input=values["input"])
    tube = TubeSettings(K=tuple(cfg.controller.K), constraints=cons, sets=cfg.sets)
    try:
        hull = hull_options(cfg).with_folds(ds, axes)
        # the grid's ends and middle per axis (at most 3 × 3 cells: a check of the constraints, not the
        # sweep itself, which tbmpc run makes on the whole grid)
        grid = {k: sorted({lo + (hi - lo) * i / (n - 1) if n > 1 else lo for i in (0, (n - 1) // 2, n - 1)})
                for k, (lo, hi, n) in sweep.items()}
        result = sweep_alpha_beta(ds, tube, axes=axes, alphas=grid["alpha"], betas=grid["beta"], hull=hull,
                                  trim=ic.hover_trim, velocity_input=ic.velocity_input)
        if result.best is not None:
            return values, {}
        closest = result.closest
        if closest is None:
            return None
        # the closest cell's model and residuals: what its re-evaluations under widened constraints need
        reg = Regression.from_dataset(ds, axes, trim=ic.hover_trim, velocity_input=ic.velocity_input)
        A, B, W, _ = reg.fit_with_trim(closest.alpha, closest.beta)
    except TbmpcError:
        return None
    room = [env.position[1], env.percentile("velocity"), env.percentile("angle"), -env.position[0],
            env.percentile("velocity"), env.percentile("angle"), env.percentile("input"), env.percentile("input")]
    caps = {"angle": MAX_TILT_BOUND, **({"input": MAX_INPUT_BOUND} if UNITS[unit][1] else {})}
    new, _ = constraints_with_room(closest, A, B, W, tube, hull, room, caps)
    out = dict(values, position=tuple(new.position), velocity=new.velocity, angle=new.angle, input=new.input)
    why = {q: (f"[{out[q][0]:g}, {out[q][1]:g}]" if q == "position" else f"{out[q]:g}")
           for q in ("position", "velocity", "angle", "input") if out[q] != values[q]}
    return out, why


def _line(text: str, note: str = "") -> str:
    return text + (f"{' ' * max(1, 34 - len(text))}# {note}" if note else "")


def _num(v: float) -> str:
    return repr(float(v))


def render_constraints_yaml(st: Starter, control_yaw: float) -> str:
    """The ``constraints:`` section of the starter config, each value with where it came from."""
    env, words = st.envelope, UNITS[st.unit][0]
    lo, hi = st.constraints["position"]
    text = [f"  position: [{_num(lo)}, {_num(hi)}]", f"  velocity: {_num(st.constraints['velocity'])}",
            f"  angle: {_num(st.constraints['angle'])}", f"  input: {_num(st.constraints['input'])}"]
    assert env is not None
    head = f"X and U of (3), in the control frame (the world axes turned by log.control_yaw = {control_yaw:g} rad)"
    how = {"log": f"  # from the airborne flight ({env.n} samples of the logs)",
           "paper": f"  # the paper's values (AR.Drone 2.0): the airborne flight ({env.n} samples) lies within them",
           "paper, widened": (f"  # the paper's values (AR.Drone 2.0) where the airborne flight ({env.n} samples) lies "
                              "within them, else the flight's")}[st.source]
    p, f = f"{ENVELOPE_PERCENTILE:g}th percentile", f"{ENVELOPE_FACTOR:g} x"
    derived = {
        "position": (f"the flight's extent [{env.position[0]:.3g}, {env.position[1]:.3g}] (both axes) widened by "
                     f"{POSITION_MARGIN_FRACTION:.0%} of its span + {POSITION_MARGIN_FIXED:g} m each side"),
        **{q: (f"{f} the {p} of |{name}| ({env.percentile(q):.3g}), at least its largest ({env.largest(q):.3g})")
           for q, name in (("velocity", "v"), ("angle", "tilt"), ("input", "U"))}}
    seen = {"position": f"the flight spans [{env.position[0]:.3g}, {env.position[1]:.3g}]",
            **{q: f"the flight's largest {env.largest(q):.3g}" for q in ("velocity", "angle", "input")}}
    units = {"position": "m", "velocity": "m/s", "angle": "rad", "input": words}
    notes = []
    for q in ("position", "velocity", "angle", "input"):
        origin = st.origin.get(q, "log")
        tube = (f"what the tube Z of the grid's closest cell needs plus the flight's room ({derived[q]} is too "
                "tight for every cell)")
        notes.append(f"[{units[q]}] " + {"log": derived[q], "paper": f"the paper's; {seen[q]}", "tube": tube,
                                         "widened": f"the paper's widened to {derived[q]}"}[origin])
    return "\n".join([_line("constraints:", head), how] + [_line(t, n) for t, n in zip(text, notes)]) + "\n"


def _identification_lines(st: Starter) -> list[str]:
    out = [_line(f"  alpha: {_num(st.bounds['alpha'])}", "upper bound on a_v in (12)"),
           _line(f"  beta: {_num(st.bounds['beta'])}", "upper bound on a_phi in (12)"),
           _line("  sweep:", "grid for the alpha/beta sweep: [lo, hi, count]")]
    for key, name, value in (("alpha", "a_v", st.fit and st.fit.a_v), ("beta", "a_phi", st.fit and st.fit.a_phi)):
        lo, hi, n = st.sweep[key]
        if st.fit is None:
            note = "the template's (no unconstrained fit)"
        else:
            how = "the template's, which contains" if st.kept[key] else "around"
            note = f"{how} the unconstrained fit {name} = {value:.4f}"
        out.append(_line(f"    {key}: [{_num(lo)}, {_num(hi)}, {int(n)}]", note))
    return out


@dataclass
class _Key:
    """One top-level key of a config's text: its name (quotes removed), the line of the key, and the
    YAML nodes of key and value (their marks locate the text)."""

    name: str
    line: int
    key: yaml.Node
    value: yaml.Node


#: the YAML composer of the template: libyaml's where available (nesting capped at 1000 levels)
_Composer: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _top_level(lines: list[str], where: str) -> list[_Key]:
    """The top-level keys of a config's lines, in order, located by the YAML parser (a quoted key is a
    key, a ``#`` in a quoted value is not a comment). Refuses, naming ``where`` and the line, a text
    that is not YAML, is not one block mapping, or has a top-level key that is not a plain name at
    column 0 or is given twice: the editing below replaces whole lines of a top-level section."""
    try:
        root = yaml.compose("\n".join(lines), Loader=_Composer)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise InspectError(f"{where}: not valid YAML{at} ({getattr(err, 'problem', None) or err}); "
                           "fix the template or pass another --template") from None
    except RecursionError:
        raise InspectError(f"{where}: nested too deeply; a pipeline config is a few levels of keys") from None
    if root is None:
        return []
    if not isinstance(root, yaml.MappingNode):
        raise InspectError(f"{where}: line {root.start_mark.line + 1}: not a mapping of keys, so there is no top-level "
                           "'log:' section to replace; pass --template CONFIG (a pipeline config)")
    if root.flow_style:
        raise InspectError(f"{where}: line {root.start_mark.line + 1}: the template is not a block mapping of keys "
                           "(name: ..., log: ...); write one key per line")
    keys: list[_Key] = []
    for k, v in root.value:
        line = k.start_mark.line
        if not isinstance(k, yaml.ScalarNode) or not isinstance(k.value, str) or not k.value:
            raise InspectError(f"{where}: line {line + 1}: a top-level key that is not a name; write `key: value`")
        if k.start_mark.column != 0:
            raise InspectError(f"{where}: line {line + 1}: the top-level key '{k.value}' is indented; "
                               "start top-level keys at column 0")
        first = next((x for x in keys if x.name == k.value), None)
        if first is not None:
            raise InspectError(f"{where}: the key '{k.value}' is given twice (lines {first.line + 1} and {line + 1}); "
                               "keep one of them")
        keys.append(_Key(k.value, line, k, v))
    return keys


def _span(lines: list[str], key: str, trim_comments: bool = False, where: str = "the template") -> Optional[tuple[int, int]]:
    """[start, end) of the top-level section ``key`` (its key's line to the next top-level key's line,
    :func:`_top_level`), without trailing blank lines (and, with ``trim_comments``, column-0 comments:
    they introduce what follows)."""
    keys = _top_level(lines, where)
    i = next((j for j, k in enumerate(keys) if k.name == key), None)
    if i is None:
        return None
    start = keys[i].line
    end = keys[i + 1].line if i + 1 < len(keys) else len(lines)
    while end > start + 1 and (not lines[end - 1].strip() or (trim_comments and lines[end - 1].startswith("#"))):
        end -= 1
    return start, end


def _replace_section(lines: list[str], key: str, new: list[str], where: str = "the template") -> list[str]:
    span = _span(lines, key, trim_comments=True, where=where)
    if span is None:
        return lines + [""] + new
    return lines[:span[0]] + new + lines[span[1]:]


def _set_name(lines: list[str], name: str, where: str) -> list[str]:
    """``name:`` set to ``name`` (a one-line value is replaced in place, keeping the line's comment; a
    longer one with its section; inserted before the first key when the template has none)."""
    keys = _top_level(lines, where)
    k = next((k for k in keys if k.name == "name"), None)
    new = _scalar(name)
    if k is None:
        at = keys[0].line if keys else len(lines)
        return lines[:at] + [f"name: {new}"] + lines[at:]
    v = k.value
    if isinstance(v, yaml.ScalarNode) and v.start_mark.line == v.end_mark.line == k.line and v.value:
        text = lines[k.line]
        return lines[:k.line] + [text[:v.start_mark.column] + new + text[v.end_mark.column:]] + lines[k.line + 1:]
    return _replace_section(lines, "name", [f"name: {new}"], where)


def _edit_identification(lines: list[str], st: Starter, where: str = "the template") -> list[str]:
    """The template's ``identification:`` section with ``alpha``, ``beta`` and ``sweep`` set to ``st``'s
    (its other keys and comments kept; a flow-style section is rewritten key by key). The keys are
    found by the YAML parser (quoted or not); a key's lines run to the next line at its indentation."""
    new = _identification_lines(st)
    span = _span(lines, "identification", trim_comments=True, where=where)
    if span is None:
        return lines + ["", "identification:"] + new
    start, end = span
    node = next(k for k in _top_level(lines, where) if k.name == "identification").value
    if isinstance(node, yaml.ScalarNode) and node.tag.endswith(":null"):  # `identification:` alone
        return lines[:start] + ["identification:"] + new + lines[start + 1:end] + lines[end:]
    if not isinstance(node, yaml.MappingNode):
        raise InspectError(f"{where}: line {start + 1}: 'identification' is not a mapping of keys (alpha, beta, "
                           "sweep, ...); fix the template or pass another --template")
    if node.flow_style or node.start_mark.line == start:  # flow style: keep the other keys as JSON
        doc = yaml.safe_load("\n".join(lines[start:end])) or {}
        rest = {k: v for k, v in (doc.get("identification") or {}).items() if k not in ("alpha", "beta", "sweep")}
        body = [f"  {k}: {json.dumps(v)}" for k, v in rest.items()]
        return lines[:start] + ["identification:"] + new + body + lines[end:]
    children = [(k.value if isinstance(k, yaml.ScalarNode) else None, k.start_mark.line, k.start_mark.column)
                for k, _ in node.value]
    drop: set[int] = set()
    for j, (name, line, ind) in enumerate(children):
        if name not in ("alpha", "beta", "sweep"):
            continue
        stop = children[j + 1][1] if j + 1 < len(children) else end
        i = line + 1
        while i < stop and not (lines[i].strip() and len(lines[i]) - len(lines[i].lstrip()) <= ind):
            i += 1  # the value's lines and deeper comments; a comment at the key's indentation introduces the next
        drop.update(range(line, i))
    kept = [l for i, l in enumerate(lines[start + 1:end], start + 1) if i not in drop]
    return lines[:start + 1] + new + kept + lines[end:]


# --------------------------------------------------------------------------- several logs, the config


@dataclass
class InspectResult:
    logs: list[LogInspection]
    section: dict[str, Any]
    yaml: str
    config_text: str
    #: the trial ingest with the starter config: samples, valid, usable_pairs (or the error)
    check: dict[str, Any]
    written: Optional[Path] = None
    notes: list[str] = field(default_factory=list)
    #: the template the starter config is based on, and its constraints and grid (:func:`fit_starter`)
    template: Optional[Path] = None
    starter: Optional[Starter] = None

    def summary(self) -> dict[str, Any]:
        return {"logs": [i.summary() for i in self.logs], "log": self.section, "yaml": self.yaml,
                "check": self.check, "config": None if self.written is None else str(self.written),
                "template": None if self.template is None else str(self.template),
                "starter": None if self.starter is None else self.starter.summary(), "notes": self.notes}


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    s = str(v)
    return s if _SAFE_SCALAR.match(s) and s not in ("true", "false", "null", "yes", "no", "on", "off") else json.dumps(s)


def render_log_yaml(section: dict[str, Any], comments: Optional[dict[str, str]] = None) -> str:
    """The ``log:`` section as YAML text (block style, a comment per key where given)."""
    comments = comments or {}
    lines = ["log:"]

    def emit(key: str, value: Any, indent: int, where: str) -> None:
        pad = " " * indent
        note = comments.get(where)
        if isinstance(value, dict):
            lines.append(f"{pad}{key}:" + (f"  # {note}" if note else ""))
            for k, v in value.items():
                emit(k, v, indent + 2, f"{where}.{k}")
        else:
            text = f"{pad}{key}: {_scalar(value)}"
            lines.append(text + (f"{' ' * max(1, 34 - len(text))}# {note}" if note else ""))

    for k, v in section.items():
        emit(k, v, 2, k)
    return "\n".join(lines) + "\n"


def _comments(ins: LogInspection) -> dict[str, str]:
    c: dict[str, str] = {}
    fs = ins.frame
    if fs is not None:
        others = ", ".join(f"{s.candidate.name} {min(s.corr):+.2f}" for s in ins.frames if s is not fs and not s.rejected)
        c["frame"] = (f"tilt/acceleration correlation {fs.corr[0]:+.2f} (x), {fs.corr[1]:+.2f} (y)"
                      + (f"; {others}" if others else ""))
        rest = (f"at rest ({fs.rest_samples} samples) the body z axis is {math.degrees(fs.rest_tilt):.1f}° "
                "from the vertical" if fs.rest_tilt is not None else "never at rest")
        c["pose.up_axis"] = (f"vertical speed RMS {fs.vertical_rms:.3g} m/s vs {fs.horizontal_rms:.3g} m/s "
                             f"horizontal; {rest}")
        c["attitude"] = rest
    for axis, f in ins.command.items():
        if f is not None and "command" in ins.section:
            c[f"command.{axis}"] = f"corr {f.corr:+.2f} with tilt_{axis} at lag {f.lag:.2f} s"
    if "airborne" in ins.section:
        c["airborne.landed_topic"] = "the log's landed flag: the ground samples, not the heights"
    if "command" in ins.section:
        c["command.scale"] = {"rad": "U = sign * scale * field: the tilt set-point [rad]",
                              "fraction": "U = sign * scale * field, a fraction of euler_angle_max in [-1, 1]",
                              "field": "U = sign * scale * field, in the field's unit (scaled into [-1, 1])"}[ins.unit]
    return c


def starter_config(template: str | Path, section_yaml: str, logs: Sequence[str | Path], name: str,
                   starter: Optional[Starter] = None, control_yaw: float = 0.0) -> str:
    """The template config's text with its ``log:`` section replaced by ``section_yaml``, ``name``
    set and ``run.logs`` listing ``logs`` (comments elsewhere kept); with ``starter`` (not the
    template's own values) also its ``constraints:`` section and the ``alpha``, ``beta`` and ``sweep``
    of ``identification:``."""
    tp = Path(template)
    try:
        if tp.is_file() and tp.stat().st_size > MAX_CONFIG_BYTES:
            raise InspectError(f"{tp}: the template is larger than {MAX_CONFIG_BYTES} bytes; pass a pipeline config "
                               "as --template")
        text = tp.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise InspectError(f"{tp}: cannot read the template config ({getattr(err, 'strerror', None) or err}); "
                           "pass --template CONFIG") from err
    lines = text.splitlines()
    keys = _top_level(lines, str(tp))
    if "run" in {k.name for k in keys}:
        line = next(k.line for k in keys if k.name == "run")
        raise InspectError(f"{tp}: line {line + 1}: the template has a 'run:' section; tbmpc inspect writes run.logs "
                           "itself: pass a template without it")
    span = _span(lines, "log", trim_comments=True, where=str(tp))
    if span is None:
        raise InspectError(f"{tp}: the template has no top-level 'log:' section to replace; pass --template CONFIG")
    out = lines[:span[0]] + section_yaml.rstrip("\n").splitlines() + lines[span[1]:]
    if starter is not None and starter.source != "template":
        out = _replace_section(out, "constraints", render_constraints_yaml(starter, control_yaw).rstrip("\n").splitlines(),
                               str(tp))
        out = _edit_identification(out, starter, str(tp))
    out = _set_name(out, name, str(tp))
    out += ["", "run:", "  logs:                   # the logs tbmpc inspect read, glob-escaped (tbmpc run CONFIG ingests them)"]
    out += [f"    - {_scalar(glob.escape(str(p)))}" for p in logs]
    return "\n".join(out) + "\n"


def _check_output(out: Path, inputs: Sequence[Path], force: bool) -> None:
    """Refuse, before any log is read, a --write-config path that cannot or must not be written
    (:func:`tbmpc_cli.core.artifacts.guard_outputs`: its suffix, one of the ``inputs``, not a regular
    file, a parent that is a file), or an existing config without ``force``."""
    guard_outputs([out_file(out, "--write-config", (".yaml", ".yml"), "a pipeline config")], inputs)
    if out.exists() and not force:
        raise InspectError(f"--write-config {out}: exists; pass --force to replace it, or give another path")


def _name_of(paths: Sequence[Path]) -> str:
    stem = paths[0].name.split(".")[0] if paths else "inspected"
    clean = re.sub(r"[^A-Za-z0-9_.-]+", "-", stem).strip("-.") or "inspected"
    return clean[:60]


def inspect_logs(paths: Sequence[str | Path], *, template: str | Path | None = None,
                 write_config: str | Path | None = None, force: bool = False, recover: bool = False,
                 on_warning: Optional[Callable[[str], None]] = None) -> InspectResult:
    """Inspect ``paths``, suggest one ``log:`` section, check it by ingesting every log with the
    starter config, and write that config to ``write_config`` (module docstring)."""
    from tbmpc_cli.core.config import parse_config
    from tbmpc_cli.stages.ingest import ingest_logs

    def parsed(text: str, template_keys: bool = True) -> Config:
        """The starter config loaded; an error in a key taken from the template as it is (the first
        load: every key but log, name and run) blames the template."""
        try:
            return parse_config(text, source=str(out_path or "<starter config>"))
        except ConfigError as err:
            key = re.search(r"key '([^'.\[]+)", str(err))
            if template_keys and key is not None and key.group(1) not in ("log", "run", "name"):
                raise InspectError(f"the starter config does not load ({err}); the key comes from the template {tp}: "
                                   "fix it there or pass another --template") from err
            raise InspectError(f"the suggested config does not load ({err}); inspect's suggestion is wrong here: "
                               "write the log section by hand (README: Bringing your own logs)") from err

    if not paths:
        raise InspectError("no log given; pass one or more .mcap/.ulg/.bag files or ROS 2 bag directories")
    logs = [Path(p) for p in paths]
    out_path = Path(write_config) if write_config is not None else None
    if out_path is not None:
        _check_output(out_path, [*logs, *([Path(template)] if template is not None else [DEFAULT_TEMPLATE, PX4_TEMPLATE])],
                      force)
    found = [inspect_log(p, recover=recover) for p in logs]
    lead = next((i for i in found if i.frame is not None and "command" in i.section and i.command.get("x")), found[0])
    if not ({"pose", "position"} & set(lead.section)):
        raise InspectError(f"{lead.path}: {lead.notes[-1] if lead.notes else 'no state topics'}; "
                           "write log.pose or log.position + log.attitude by hand (README: Bringing your own logs)")
    if "command" not in lead.section:
        raise InspectError(f"{lead.path}: no command topic found (a Twist, or a topic named like cmd/command/setpoint); "
                           "write log.command by hand (README: Bringing your own logs)")
    notes = [f"{i.path}: {n}" for i in found for n in i.notes]
    for i in found:
        if i is not lead and i.section != lead.section:
            notes.append(f"{i.path}: its own suggestion differs from that of {lead.path}: "
                         + json.dumps(i.section, sort_keys=True))
    tp = Path(template) if template is not None else PX4_TEMPLATE if lead.unit == "rad" else DEFAULT_TEMPLATE
    yaml_text = render_log_yaml(lead.section, _comments(lead))
    yaml_text = (f"# log section suggested by tbmpc inspect from {', '.join(str(p) for p in logs)}\n"
                 "# (more log keys: window, airborne, command.delay, ...: README, Bringing your own logs)\n" + yaml_text
                 + "  # control_yaw: 0.0              # [rad] the control frame, the world axes turned by this: states,\n"
                 "  #                               # inputs, waypoints and constraints (rerun tbmpc inspect after a change)\n")
    config_text = starter_config(tp, yaml_text, logs, _name_of(logs))
    cfg = parsed(config_text)
    ds: Optional[Dataset] = None
    try:
        ds = ingest_logs(logs, cfg, recover=recover, read=[i.read for i in found])
        c = ds.meta["counts"]
        check = {"ok": c["usable_pairs"] > 0, "samples": c["samples"], "valid": c["valid"],
                 "usable_pairs": c["usable_pairs"], "flagged": c["flagged"]}
    except TbmpcError as err:
        check = {"ok": False, "error": str(err)}
    if not check["ok"]:
        why = check.get("error", "no usable one-step pair")
        if out_path is not None:  # a starter config that does not ingest its own run.logs is not written
            raise InspectError(f"--write-config {out_path}: not written: the suggested config does not ingest these logs "
                               f"({why}); inspect logs of one vehicle and one format together, or write the log "
                               "section by hand (README: Bringing your own logs)")
        notes.append("the suggested config does not ingest these logs: " + why)
    starter = fit_starter(ds if check["ok"] else None, cfg, lead.unit)
    notes += starter.notes
    if starter.source != "template":
        config_text = starter_config(tp, yaml_text, logs, _name_of(logs), starter, cfg.log.control_yaw)
        parsed(config_text, template_keys=False)
    for n in notes:
        if on_warning is not None:
            on_warning(n)
    if out_path is not None:
        with atomic_path(out_path) as tmp:
            tmp.write_text(config_text, encoding="utf-8")
    return InspectResult(found, lead.section, yaml_text, config_text, check, out_path, notes, tp, starter)
