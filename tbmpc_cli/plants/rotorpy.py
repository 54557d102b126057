"""RotorPy (``pip install rotorpy``, the optional extra ``rotorpy``) as a plant: a multirotor with
the full rigid body, rotor drag, induced inflow and translational lift, parasitic drag, first-order
motor lag and its own attitude loop, commanded as collective thrust + attitude.

RotorPy's ``Multirotor(quad_params, initial_state, control_abstraction="cmd_ctatt")`` takes, per
step, ``{"cmd_thrust": N, "cmd_q": [x, y, z, w]}``: its attitude loop turns the attitude error into a
moment (``kp_att``, ``kd_att`` of the vehicle's parameters), the allocation into motor speeds, and
its ``_s_dot_fn(t, s, cmd_rotor_speeds)`` is the state's derivative (x, v, q, w, wind, rotor speeds;
world z up, FLU body). ``Multirotor.step`` integrates it with scipy's ``solve_ivp`` (RK45), which
costs about 4 ms a step here (the motor lag and the attitude loop make it stiff: ~8 ms per 5 ms
step measured, slower than real time); the plant integrates the same derivative with the classical
fixed-step RK4 at ``rate`` instead (the commanded motor speeds clipped to their range and held over
the step, the quaternion renormalised after it: what ``step`` does). RK4 is stable for
|λ| Δt < 2.78; the stiffest modes are the motor lag 1/τ_m (200 /s for the Hummingbird) and the
attitude loop's fast pole, so Δt = 5 ms holds them. Vehicles: RotorPy's parameter sets ``hummingbird`` (AscTec
Hummingbird, 0.5 kg), ``crazyflie`` (Crazyflie 2.0, 30 g) and ``px4_sih`` (PX4's SIH quadrotor,
1 kg; its parameter set has no cmd_ctatt gains, and RotorPy's defaults kp_att = 3000, kd_att = 360
saturate its slow motors, τ_m = 50 ms, so that it sinks 0.6 m in 1 s of a 0.1 rad tilt: the plant
gives it kp_att = 200, kd_att = 30, poles −10 and −20 /s). Winds (world frame, m/s, updated before every step as ``rotorpy.simulate`` does): none,
``constant`` (wx, wy, wz), ``gusts`` (mean wx, wy, wz, σ, T: a mean wind plus a clipped
Ornstein–Uhlenbeck gust per horizontal axis of stationary σ and correlation time T, clipped at 3σ,
:func:`tbmpc_cli.sim.disturbance.gust_series`, in m/s), ``dryden`` (mean wx, wy, wz and the
turbulence σ: RotorPy's ``DrydenGust``, which needs PyTorch; its draws come from a private random
state seeded per flight), ``sinusoid`` (amplitude, frequency [Hz] on x and y).

The set-points: the body tilts (forward, left) = ``tilt_per_unit`` · (u_f, u_l), at the yaw held
since the start, as the attitude ``Rz(ψ) Ry(tilt_f) Rx(−tilt_l)``; the thrust m·a from the altitude
loop (:class:`~tbmpc_cli.plants.attitude.AltitudeHold`) on the measured height. The measurement:
mocap frames every 1/``mocap_rate`` s (position noise σ_p per coordinate, attitude noise σ_a per
axis, from the flight's seed) into the project's ground-station estimator
(:class:`tbmpc_cli.sim.estimator.MocapEstimator`: the control-frame state by a causal line fit, and
the yaw). RotorPy is imported only when a plant is made, so tbmpc runs without it.
"""

from __future__ import annotations

import contextlib
import importlib
import math
from dataclasses import dataclass
from typing import Any, Iterator, Optional

import numpy as np

from tbmpc_cli.core.frames import control_to_world
from tbmpc_cli.plants.attitude import AltitudeHold, matrix_xyzw, quat_xyzw, rot_zyx, tilt_attitude, yaw_of
from tbmpc_cli.plants.errors import PlantError
from tbmpc_cli.plants.loop import IntegratedPlant, Observation, PoseSample
from tbmpc_cli.sim.estimator import MocapEstimator

VEHICLES = {
    "hummingbird": "rotorpy.vehicles.hummingbird_params",
    "crazyflie": "rotorpy.vehicles.crazyflie_params",
    "px4_sih": "rotorpy.vehicles.px4_sihsim_quadx_params",
}
WINDS = {"none": 0, "constant": 3, "gusts": 5, "dryden": 4, "sinusoid": 2}


@dataclass(frozen=True)
class RotorpySettings:
    """The RotorPy plant's settings (module docstring)."""

    vehicle: str = "hummingbird"
    wind: str = "none"
    wind_args: tuple[float, ...] = ()
    tilt_per_unit: float = 1.0  #: tilt set-point per unit of U [rad]
    max_tilt: float = 0.6  #: set-points clipped to this [rad]
    rate: float = 200.0  #: RK4 steps per second (a multiple of 1/τ and of mocap_rate)
    mocap_rate: float = 100.0  #: mocap frames per second
    mocap_noise: float = 2e-4  #: position noise σ_p [m]
    mocap_angle_noise: float = 1e-3  #: attitude noise σ_a [rad]
    estimator_window: float = 0.1  #: the estimator's line-fit window [s]
    altitude: float = 1.0  #: the height held [m]
    yaw: float = 0.0  #: the initial (held) heading [rad]
    start_offset: float = 0.05  #: random start offset per axis [m]
    start_time: float = 1.7e9  #: log time of the first mocap frame [s]
    lead: float = 0.2  #: mocap-only time before the first control instant [s]


def rotorpy_available() -> Optional[str]:
    """None when RotorPy imports, else the reason."""
    try:
        importlib.import_module("rotorpy.vehicles.multirotor")
    except Exception as err:  # ImportError, or a broken dependency of RotorPy
        return f"{type(err).__name__}: {err}"
    return None


@contextlib.contextmanager
def _private_random(state: dict[str, Any]) -> Iterator[None]:
    """Run with numpy's global random state set to ``state`` (saved back after), so that RotorPy's
    draws from ``np.random`` are a function of the flight's seed and leave the caller's untouched."""
    saved = np.random.get_state()
    np.random.set_state(state["s"])
    try:
        yield
    finally:
        state["s"] = np.random.get_state()
        np.random.set_state(saved)


class GustWind:
    """A mean wind plus clipped Ornstein–Uhlenbeck gusts on x and y, drawn in advance (module docstring)."""

    def __init__(self, mean: tuple[float, float, float], sigma: float, time_constant: float, dt: float,
                 n: int, rng: np.random.Generator) -> None:
        from tbmpc_cli.sim.disturbance import gust_series

        self.mean = np.asarray(mean, dtype=float)
        self.dt = dt
        self.series = np.column_stack([gust_series(rng, n, dt, sigma, time_constant, 3 * sigma) for _ in range(2)])

    def update(self, t: float, position: np.ndarray) -> np.ndarray:
        i = min(int(round(t / self.dt)), len(self.series) - 1)
        return self.mean + np.r_[self.series[i], 0.0]


def _wind(kind: str, args: tuple[float, ...], dt: float, altitude: float, n: int, rng: np.random.Generator) -> Any:
    from rotorpy.wind import default_winds

    if kind not in WINDS:
        raise PlantError(f"unknown RotorPy wind '{kind}'; use one of {', '.join(WINDS)}")
    a = tuple(float(v) for v in args)
    if len(a) != WINDS[kind] or not all(math.isfinite(v) for v in a):
        raise PlantError(f"RotorPy wind '{kind}' takes {WINDS[kind]} finite numbers, got {list(args)}")
    if kind == "none":
        return default_winds.NoWind()
    if kind == "constant":
        return default_winds.ConstantWind(*a)
    if kind == "sinusoid":
        return default_winds.SinusoidWind(amplitudes=np.array([a[0], a[0], 0.0]), frequencies=np.array([a[1], a[1], 1.0]))
    if kind == "gusts":
        if a[3] < 0 or a[4] <= 0:
            raise PlantError(f"RotorPy wind 'gusts': σ must be >= 0 and T > 0, got {a[3]}, {a[4]}")
        return GustWind((a[0], a[1], a[2]), a[3], a[4], dt, n, rng)
    if a[3] < 0:
        raise PlantError(f"RotorPy wind 'dryden': the turbulence σ must be >= 0, got {a[3]}")
    try:
        from rotorpy.wind import dryden_winds
    except ImportError as err:
        raise PlantError(f"RotorPy's Dryden wind needs PyTorch ({err}); use the wind 'gusts' instead") from err
    return dryden_winds.DrydenGust(dt=dt, avg_wind=np.array(a[:3]), sig_wind=np.full(3, a[3]), altitude=max(altitude, 1.0))


class RotorpyPlant(IntegratedPlant):
    """A RotorPy multirotor flown by tilt set-points (module docstring)."""

    name = "rotorpy"

    def __init__(self, s: RotorpySettings, tau: float, control_yaw: float, seed: int, duration: float,
                 start: tuple[float, float] = (0.0, 0.0)) -> None:
        why = rotorpy_available()
        if why is not None:
            raise PlantError(f"the rotorpy plant needs RotorPy (pip install rotorpy, or the extra [rotorpy]): {why}")
        if s.vehicle not in VEHICLES:
            raise PlantError(f"unknown RotorPy vehicle '{s.vehicle}'; use one of {', '.join(VEHICLES)}")
        from rotorpy.vehicles.multirotor import Multirotor

        self.s = s
        self.tau = float(tau)
        self.control_yaw = float(control_yaw)
        per = s.rate * tau
        self.per_cmd = int(round(per))
        self.per_frame = int(round(s.rate / s.mocap_rate))
        if self.per_cmd < 1 or abs(per - self.per_cmd) > 1e-6 or self.per_frame < 1 \
                or abs(s.rate / s.mocap_rate - self.per_frame) > 1e-6:
            raise PlantError(f"RotorPy plant: rate {s.rate:g} Hz must be a multiple of 1/tau and of the mocap rate "
                             f"{s.mocap_rate:g} Hz")
        self.dt = 1.0 / s.rate
        params = dict(importlib.import_module(VEHICLES[s.vehicle]).quad_params)
        if s.vehicle == "px4_sih":
            params.setdefault("kp_att", 200.0)
            params.setdefault("kd_att", 30.0)
        self._speed_range = (float(params["rotor_speed_min"]), float(params["rotor_speed_max"]))
        self.mass = float(params["mass"])
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x70707]))
        self._noise = rng
        self._random = {"s": np.random.RandomState(int(rng.integers(2 ** 31))).get_state()}
        with _private_random(self._random):
            self.wind = _wind(s.wind, s.wind_args, self.dt, s.altitude,
                              int((duration + s.lead) * s.rate) + 2 * self.per_cmd + 2, rng)
        omega = math.sqrt(self.mass * 9.81 / (params["num_rotors"] * params["k_eta"]))
        off = rng.uniform(-s.start_offset, s.start_offset, 2)
        p0 = control_to_world(np.array([[start[0] + off[0], start[1] + off[1], 0.0]]), self.control_yaw)[0]
        self.vehicle = Multirotor(params, control_abstraction="cmd_ctatt", aero=True, enable_ground=False)
        self._pack, self._unpack = Multirotor._pack_state, Multirotor._unpack_state
        self.state = {"x": np.array([p0[0], p0[1], s.altitude]), "v": np.zeros(3),
                      "q": quat_xyzw(rot_zyx(s.yaw, 0.0, 0.0)), "w": np.zeros(3), "wind": np.zeros(3),
                      "rotor_speeds": np.full(params["num_rotors"], omega)}
        self._alt = AltitudeHold(z_ref=s.altitude)
        self._yaw_hold = float(s.yaw)
        self._tilts = (0.0, 0.0)
        self._estimator = MocapEstimator(self.control_yaw, s.estimator_window)
        self._poses: list[PoseSample] = []
        self._n = 0
        self.n_lead = int(round(s.lead * s.rate))
        self.clock_offset = s.start_time + self.n_lead * self.dt
        self._expose()
        self._integrate(self.n_lead)

    @property
    def t(self) -> float:
        return (self._n - self.n_lead) * self.dt

    def observe(self) -> Observation:
        try:
            X = self._estimator.estimate(self._n * self.dt)
        except ValueError:
            raise PlantError("no mocap frame received yet") from None
        return Observation(t=self.t, states=X, yaw=float(self._estimator.yaw))

    def send(self, u_body: np.ndarray) -> None:
        G, lim = self.s.tilt_per_unit, self.s.max_tilt
        self._tilts = (min(max(G * float(u_body[0]), -lim), lim), min(max(G * float(u_body[1]), -lim), lim))

    def hover(self) -> None:
        self._tilts = (0.0, 0.0)

    def truth(self) -> np.ndarray:
        R = matrix_xyzw(self.state["q"])
        from tbmpc_cli.plants.attitude import control_state

        X = control_state(self.state["x"], self.state["v"], R, self.control_yaw)
        return np.r_[X["x"], X["y"]]

    def close(self) -> None:
        return None

    def _expose(self) -> None:
        if self._n % self.per_frame:
            return
        st, s, rng = self.state, self.s, self._noise
        pos = st["x"] + rng.standard_normal(3) * s.mocap_noise
        R = matrix_xyzw(st["q"]) @ rot_zyx(*(rng.standard_normal(3) * s.mocap_angle_noise))
        pose = np.r_[pos, quat_xyzw(R)]
        t = self._n * self.dt
        self._estimator.add(t, t, pose)
        stamp = s.start_time + t
        self._poses.append(PoseSample(stamp, stamp, pose, self.truth(), st["v"].copy()))

    def _integrate(self, count: int) -> None:
        for _ in range(count):
            st = self.state
            R = matrix_xyzw(st["q"])
            tf, tl = self._tilts
            q_des = quat_xyzw(tilt_attitude(tf, tl, self._yaw_hold))
            a = self._alt.acceleration(float(st["x"][2]), float(st["v"][2]), float(R[2, 2]))
            with _private_random(self._random):
                st["wind"] = np.asarray(self.wind.update(self._n * self.dt, st["x"]), dtype=float)
            self.state = self._rk4(st, {"cmd_thrust": self.mass * a, "cmd_q": q_des})
            if not np.isfinite(self.state["x"]).all():
                raise PlantError(f"RotorPy's state became non-finite at t = {self.t:.2f} s")
            self._n += 1
            self._expose()

    def _rk4(self, state: dict[str, np.ndarray], control: dict[str, Any]) -> dict[str, np.ndarray]:
        """One classical RK4 step of RotorPy's derivative with the motor command held (module docstring)."""
        v, dt = self.vehicle, self.dt
        cmd = np.clip(v.get_cmd_motor_speeds(state, control), *self._speed_range)
        s0 = self._pack(state)
        k1 = v._s_dot_fn(0.0, s0, cmd)
        k2 = v._s_dot_fn(0.0, s0 + 0.5 * dt * k1, cmd)
        k3 = v._s_dot_fn(0.0, s0 + 0.5 * dt * k2, cmd)
        k4 = v._s_dot_fn(0.0, s0 + dt * k3, cmd)
        s1 = s0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out = self._unpack(s1)
        out["q"] = out["q"] / np.linalg.norm(out["q"])
        out["rotor_speeds"] = np.clip(out["rotor_speeds"], *self._speed_range)
        return out

    @property
    def yaw(self) -> float:
        return yaw_of(matrix_xyzw(self.state["q"]))


__all__ = ["RotorpyPlant", "RotorpySettings", "VEHICLES", "WINDS", "rotorpy_available"]
