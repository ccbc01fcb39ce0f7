"""Point-mass quadrotor dynamics in local NED with a PX4-style cascaded tracking controller.

Pure and deterministic: ``step(state, setpoint, dt_s, config, wind_ned_m_s)`` returns the next
state. Vectors are ``(north, east, down)`` tuples of floats (faster than numpy for 3 elements
in a 250 Hz loop). Frames follow :mod:`companion.core.frames`: altitude above home is ``-down``,
flat ground at ``down = 0``.

Controller (per axis, NaN = "not commanded", as PX4's trajectory setpoint):

* velocity command ``v_cmd = Kp * (p_sp - p) + v_ff`` where a position is given, ``v_ff``
  alone where only a velocity is given; horizontal speed is clipped to ``max_speed_h_m_s`` and
  vertical speed to ``[-max_climb_m_s, max_descent_m_s]``;
* acceleration command ``a_cmd = a_ff + Kv * (v_cmd - v)``, or ``a_ff`` alone on an axis
  with neither position nor velocity; the horizontal part clipped to ``max_accel_h_m_s2``;
* specific thrust ``f = a_cmd - g + drag * v - d_hat``: drag feed-forward on ground velocity,
  and ``d_hat`` a disturbance observer (the IMU's acceleration minus the model's, low-passed
  with ``disturbance_tau_s``) that removes wind and any other unmodelled force without the
  slow tail of a velocity integrator; saturated like a multirotor: vertical thrust first
  within ``[min_thrust, thrust_to_weight] * g``, then horizontal thrust by the tilt limit and
  the total thrust limit;
* the thrust vector follows its command with a first-order lag ``thrust_tau_s`` (the attitude
  loop), and the point mass integrates ``a = f + g - drag * (v - wind)`` (semi-implicit Euler).

Attitude (roll, pitch) is the tilt of the thrust vector at the current yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.core.frames import FloatArray

GRAVITY_M_S2 = 9.80665
NAN = float("nan")
Vec3 = tuple[float, float, float]
NAN3: Vec3 = (NAN, NAN, NAN)
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DynamicsConfig:
    """Physical limits and controller gains of the simulated multirotor.

    Attributes:
        max_tilt_deg: largest tilt of the thrust vector from vertical, degrees (0, 80].
        thrust_to_weight: maximum thrust over weight (> 1).
        min_thrust_frac: minimum thrust as a fraction of weight while armed, [0, 1).
        max_accel_h_m_s2: horizontal acceleration command limit, m/s^2.
        max_speed_h_m_s: horizontal speed limit of the velocity command, m/s.
        max_climb_m_s / max_descent_m_s: vertical speed limits of the velocity command, m/s.
        drag_per_s: linear drag coefficient k (drag acceleration = -k * air velocity), 1/s.
        thrust_tau_s: time constant of the thrust/attitude response, s.
        pos_gain_h_per_s / pos_gain_v_per_s: position loop gains, 1/s.
        vel_gain_h_per_s / vel_gain_v_per_s: velocity loop gains, 1/s.
        disturbance_tau_s: time constant of the disturbance observer, s.
        disturbance_limit_m_s2: clamp of the disturbance estimate, m/s^2.
        yaw_gain_per_s: heading loop gain, 1/s; max_yaw_rate_deg_s: yaw rate limit, deg/s.
    """

    max_tilt_deg: float = 35.0
    thrust_to_weight: float = 2.0
    min_thrust_frac: float = 0.1
    max_accel_h_m_s2: float = 6.0
    max_speed_h_m_s: float = 12.0
    max_climb_m_s: float = 3.0
    max_descent_m_s: float = 1.5
    drag_per_s: float = 0.25
    thrust_tau_s: float = 0.04
    pos_gain_h_per_s: float = 1.0
    pos_gain_v_per_s: float = 1.0
    vel_gain_h_per_s: float = 3.0
    vel_gain_v_per_s: float = 4.0
    disturbance_tau_s: float = 0.5
    disturbance_limit_m_s2: float = 5.0
    yaw_gain_per_s: float = 2.0
    max_yaw_rate_deg_s: float = 90.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"DynamicsConfig.{name} must be a finite number >= 0, got {value!r}")
        if not 0 < self.max_tilt_deg <= 80:
            raise ValueError(f"DynamicsConfig.max_tilt_deg must be in (0, 80], got {self.max_tilt_deg!r}")
        if self.thrust_to_weight <= 1:
            raise ValueError(f"DynamicsConfig.thrust_to_weight must be > 1, got {self.thrust_to_weight!r}")
        if self.min_thrust_frac >= 1:
            raise ValueError(f"DynamicsConfig.min_thrust_frac must be < 1, got {self.min_thrust_frac!r}")
        for name in (
            "thrust_tau_s",
            "disturbance_tau_s",
            "max_speed_h_m_s",
            "max_climb_m_s",
            "max_descent_m_s",
            "max_accel_h_m_s2",
            "max_yaw_rate_deg_s",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"DynamicsConfig.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Setpoint:
    """What the flight controller tracks; NaN components are not commanded (see module doc).

    Attributes:
        pos_ned_m / vel_ned_m_s / acc_ned_m_s2: per-axis targets, NaN where not commanded.
        yaw_rad: heading target (NaN: none); yaw_rate_rad_s: used when yaw_rad is NaN.
        max_speed_h_m_s: horizontal speed limit for this setpoint (auto modes' cruise speed);
            NaN uses the vehicle's limit.
    """

    pos_ned_m: Vec3 = NAN3
    vel_ned_m_s: Vec3 = NAN3
    acc_ned_m_s2: Vec3 = NAN3
    yaw_rad: float = NAN
    yaw_rate_rad_s: float = NAN
    max_speed_h_m_s: float = NAN


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of the point mass (all NED, SI units).

    Attributes:
        t_s: simulation time, s.
        pos_ned_m / vel_ned_m_s: position from home (m) and velocity (m/s).
        acc_ned_m_s2: kinematic acceleration of the last step, m/s^2 (for the power model).
        thrust_ned_m_s2: specific thrust vector (thrust / mass), m/s^2; (0, 0, -g) is hover.
        disturbance_ned_m_s2: the disturbance observer's estimate, m/s^2.
        yaw_rad: heading, rad in (-pi, pi]; yaw_rate_rad_s: rad/s.
        roll_rad / pitch_rad: tilt of the thrust vector, rad; rates in rad/s.
        on_ground: resting on the ground (down >= 0 and not climbing).
        touchdown_speed_m_s: vertical speed at the last ground contact, m/s.
    """

    t_s: float = 0.0
    pos_ned_m: Vec3 = ZERO3
    vel_ned_m_s: Vec3 = ZERO3
    acc_ned_m_s2: Vec3 = ZERO3
    thrust_ned_m_s2: Vec3 = ZERO3
    disturbance_ned_m_s2: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    on_ground: bool = True
    touchdown_speed_m_s: float = 0.0

    @property
    def altitude_m(self) -> float:
        """Height above home (= -down), metres."""
        return -self.pos_ned_m[2]

    def pos_array(self) -> FloatArray:
        """Position as a numpy array (3,), metres."""
        import numpy as np

        return np.asarray(self.pos_ned_m, dtype=np.float64)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def _velocity_command(state: VehicleState, sp: Setpoint, cfg: DynamicsConfig) -> list[float]:
    """Per-axis velocity command (NaN where the axis has no position or velocity target)."""
    out = [NAN, NAN, NAN]
    for i in range(3):
        p_sp, v_sp = sp.pos_ned_m[i], sp.vel_ned_m_s[i]
        kp = cfg.pos_gain_h_per_s if i < 2 else cfg.pos_gain_v_per_s
        if math.isfinite(p_sp):
            out[i] = kp * (p_sp - state.pos_ned_m[i]) + (v_sp if math.isfinite(v_sp) else 0.0)
        elif math.isfinite(v_sp):
            out[i] = v_sp
    limit = sp.max_speed_h_m_s if math.isfinite(sp.max_speed_h_m_s) else cfg.max_speed_h_m_s
    limit = min(limit, cfg.max_speed_h_m_s)
    if math.isfinite(out[0]) and math.isfinite(out[1]):
        speed = math.hypot(out[0], out[1])
        if speed > limit:
            out[0] *= limit / speed
            out[1] *= limit / speed
    if math.isfinite(out[2]):
        out[2] = min(max(out[2], -cfg.max_climb_m_s), cfg.max_descent_m_s)
    return out


def _accel_command(state: VehicleState, sp: Setpoint, cfg: DynamicsConfig) -> list[float]:
    """Acceleration command (3,), m/s^2, horizontal part clipped to max_accel_h_m_s2."""
    v_cmd = _velocity_command(state, sp, cfg)
    acc = [0.0, 0.0, 0.0]
    for i in range(3):
        a_ff = sp.acc_ned_m_s2[i]
        acc[i] = a_ff if math.isfinite(a_ff) else 0.0
        if math.isfinite(v_cmd[i]):
            kv = cfg.vel_gain_h_per_s if i < 2 else cfg.vel_gain_v_per_s
            acc[i] += kv * (v_cmd[i] - state.vel_ned_m_s[i])
    a_h = math.hypot(acc[0], acc[1])
    if a_h > cfg.max_accel_h_m_s2:
        acc[0] *= cfg.max_accel_h_m_s2 / a_h
        acc[1] *= cfg.max_accel_h_m_s2 / a_h
    return acc


def _saturate_thrust(f: list[float], cfg: DynamicsConfig) -> Vec3:
    """Vertical thrust first, then horizontal by tilt and total thrust (multirotor priority)."""
    f_max = cfg.thrust_to_weight * GRAVITY_M_S2
    f_d = min(max(f[2], -f_max), -cfg.min_thrust_frac * GRAVITY_M_S2)
    h_max = min(math.tan(math.radians(cfg.max_tilt_deg)) * -f_d, math.sqrt(max(f_max**2 - f_d**2, 0.0)))
    f_h = math.hypot(f[0], f[1])
    scale = h_max / f_h if f_h > h_max else 1.0
    return (f[0] * scale, f[1] * scale, f_d)


def _yaw_rate_command(state: VehicleState, sp: Setpoint, cfg: DynamicsConfig) -> float:
    max_rate = math.radians(cfg.max_yaw_rate_deg_s)
    if math.isfinite(sp.yaw_rad):
        rate = cfg.yaw_gain_per_s * wrap_pi(sp.yaw_rad - state.yaw_rad)
    elif math.isfinite(sp.yaw_rate_rad_s):
        rate = sp.yaw_rate_rad_s
    else:
        rate = 0.0
    return min(max(rate, -max_rate), max_rate)


def tilt_from_thrust(thrust_ned_m_s2: Vec3, yaw_rad: float) -> tuple[float, float]:
    """(roll, pitch) in rad of a thrust vector at a heading (ZYX Euler, body z opposite thrust)."""
    fn, fe, fd = thrust_ned_m_s2
    t = math.sqrt(fn * fn + fe * fe + fd * fd)
    if t < 1e-9:
        return 0.0, 0.0
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    fx = fn * c + fe * s
    fy = -fn * s + fe * c
    roll = math.asin(max(-1.0, min(1.0, fy / t)))
    pitch = math.atan2(-fx, -fd)
    return roll, pitch


def _thrust_and_yaw_rate(state: VehicleState, sp: Setpoint | None, cfg: DynamicsConfig) -> tuple[Vec3, float]:
    """Commanded specific thrust (NED, m/s^2) and yaw rate (rad/s); zero thrust when disarmed."""
    if sp is None:
        return ZERO3, 0.0
    g, k = GRAVITY_M_S2, cfg.drag_per_s
    v, d_hat = state.vel_ned_m_s, state.disturbance_ned_m_s2
    a = _accel_command(state, sp, cfg)
    f = [a[0] + k * v[0] - d_hat[0], a[1] + k * v[1] - d_hat[1], a[2] - g + k * v[2] - d_hat[2]]
    return _saturate_thrust(f, cfg), _yaw_rate_command(state, sp, cfg)


def _observe_disturbance(
    state: VehicleState, f: Vec3, acc: list[float], dt_s: float, cfg: DynamicsConfig
) -> Vec3:
    """Disturbance observer: the measured acceleration minus what the model explains, low-passed."""
    k, v, d_hat = cfg.drag_per_s, state.vel_ned_m_s, state.disturbance_ned_m_s2
    beta = 1.0 - math.exp(-dt_s / cfg.disturbance_tau_s)
    lim = cfg.disturbance_limit_m_s2
    model = (f[0] - k * v[0], f[1] - k * v[1], f[2] + GRAVITY_M_S2 - k * v[2])
    return (
        min(max(d_hat[0] + beta * (acc[0] - model[0] - d_hat[0]), -lim), lim),
        min(max(d_hat[1] + beta * (acc[1] - model[1] - d_hat[1]), -lim), lim),
        min(max(d_hat[2] + beta * (acc[2] - model[2] - d_hat[2]), -lim), lim),
    )


def _ground_contact(
    state: VehicleState, pos: list[float], vel: list[float], acc: list[float]
) -> tuple[bool, float]:
    """Apply flat ground at down = 0 in place; (resting on it, touchdown speed m/s)."""
    touchdown = state.touchdown_speed_m_s
    if pos[2] < 0.0:
        return False, touchdown
    if vel[2] > 0.0 and state.pos_ned_m[2] < 0.0:  # arriving from the air
        touchdown = vel[2]
    pos[2], vel[2] = 0.0, min(vel[2], 0.0)  # the ground pushes back
    if acc[2] < 0.0:  # thrust above weight: lifting off
        return False, touchdown
    pos[0], pos[1] = state.pos_ned_m[0], state.pos_ned_m[1]  # resting: the skids hold
    vel[:] = [0.0, 0.0, 0.0]
    acc[:] = [0.0, 0.0, 0.0]
    return True, touchdown


def step(
    state: VehicleState,
    setpoint: Setpoint | None,
    dt_s: float,
    config: DynamicsConfig,
    wind_ned_m_s: Vec3 = ZERO3,
) -> VehicleState:
    """Advance the vehicle by dt_s seconds.

    Args:
        state: current state.
        setpoint: what to track; None means motors off (disarmed: no thrust).
        dt_s: time step, s (> 0; 0.004 s in the simulator).
        config: limits and gains.
        wind_ned_m_s: air velocity over ground, m/s (drag acts on velocity relative to the air).
    """
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    k, v, w, p = config.drag_per_s, state.vel_ned_m_s, wind_ned_m_s, state.pos_ned_m
    f_cmd, yaw_rate = _thrust_and_yaw_rate(state, setpoint, config)
    alpha = 1.0 - math.exp(-dt_s / config.thrust_tau_s)
    f0 = state.thrust_ned_m_s2
    f = (
        f0[0] + alpha * (f_cmd[0] - f0[0]),
        f0[1] + alpha * (f_cmd[1] - f0[1]),
        f0[2] + alpha * (f_cmd[2] - f0[2]),
    )
    acc = [f[0] - k * (v[0] - w[0]), f[1] - k * (v[1] - w[1]), f[2] + GRAVITY_M_S2 - k * (v[2] - w[2])]
    vel = [v[0] + acc[0] * dt_s, v[1] + acc[1] * dt_s, v[2] + acc[2] * dt_s]
    pos = [p[0] + vel[0] * dt_s, p[1] + vel[1] * dt_s, p[2] + vel[2] * dt_s]
    dist = _observe_disturbance(state, f, acc, dt_s, config)
    on_ground, touchdown = _ground_contact(state, pos, vel, acc)
    if on_ground:
        yaw_rate, dist = 0.0, ZERO3
    yaw = wrap_pi(state.yaw_rad + yaw_rate * dt_s)
    roll, pitch = (0.0, 0.0) if on_ground else tilt_from_thrust(f, yaw)
    rates = ((roll - state.roll_rad) / dt_s, (pitch - state.pitch_rad) / dt_s)
    p3, v3, a3 = (pos[0], pos[1], pos[2]), (vel[0], vel[1], vel[2]), (acc[0], acc[1], acc[2])
    t = state.t_s + dt_s
    return VehicleState(t, p3, v3, a3, f, dist, yaw, yaw_rate, roll, pitch, *rates, on_ground, touchdown)


def at_rest(position_ned_m: Vec3 = ZERO3, yaw_rad: float = 0.0, t_s: float = 0.0) -> VehicleState:
    """A vehicle standing still on the ground at a (north, east) position (down forced to 0)."""
    return replace(
        VehicleState(),
        t_s=t_s,
        pos_ned_m=(position_ned_m[0], position_ned_m[1], 0.0),
        yaw_rad=wrap_pi(yaw_rad),
    )


@dataclass(frozen=True)
class WindConfig:
    """Steady wind plus Ornstein-Uhlenbeck gusts (per axis), all in m/s over ground.

    Attributes:
        mean_ned_m_s: steady wind velocity (where the air moves to), m/s.
        gust_sigma_m_s: standard deviation of the gust velocity per axis, m/s (0: no gusts).
        gust_tau_s: correlation time of the gusts, s (> 0).
    """

    mean_ned_m_s: Vec3 = ZERO3
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 5.0

    def __post_init__(self) -> None:
        if len(self.mean_ned_m_s) != 3 or not all(math.isfinite(v) for v in self.mean_ned_m_s):
            raise ValueError(
                f"WindConfig.mean_ned_m_s must be three finite numbers, got {self.mean_ned_m_s!r}"
            )
        if not (math.isfinite(self.gust_sigma_m_s) and self.gust_sigma_m_s >= 0):
            raise ValueError(
                f"WindConfig.gust_sigma_m_s must be finite and >= 0, got {self.gust_sigma_m_s!r}"
            )
        if not (math.isfinite(self.gust_tau_s) and self.gust_tau_s > 0):
            raise ValueError(f"WindConfig.gust_tau_s must be finite and > 0, got {self.gust_tau_s!r}")


def gust_step(gust_ned_m_s: Vec3, config: WindConfig, dt_s: float, normals: Vec3) -> Vec3:
    """Exact OU update of the gust velocity over dt_s given three standard normal draws."""
    decay = math.exp(-dt_s / config.gust_tau_s)
    kick = config.gust_sigma_m_s * math.sqrt(1.0 - decay * decay)
    return (
        gust_ned_m_s[0] * decay + kick * normals[0],
        gust_ned_m_s[1] * decay + kick * normals[1],
        gust_ned_m_s[2] * decay + kick * normals[2],
    )
