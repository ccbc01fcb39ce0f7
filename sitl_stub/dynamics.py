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

import functools
import math
from dataclasses import dataclass
from typing import Annotated, NamedTuple

import pydantic.dataclasses
from pydantic import Field, Strict

from companion.configs import CONFIG, Finite, NonNegative, Positive
from companion.core.frames import FloatArray

GRAVITY_M_S2 = 9.80665
NAN = float("nan")
Vec3 = tuple[float, float, float]
NAN3: Vec3 = (NAN, NAN, NAN)
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class DynamicsConfig:
    """Physical limits and controller gains of the simulated multirotor (every value finite).

    Attributes:
        max_tilt_deg: largest tilt of the thrust vector from vertical, degrees (0, 80].
        thrust_to_weight: maximum thrust over weight (> 1).
        min_thrust_frac: minimum thrust as a fraction of weight while armed, [0, 1).
        max_accel_h_m_s2: horizontal acceleration command limit, m/s^2 (> 0).
        max_speed_h_m_s: horizontal speed limit of the velocity command, m/s (> 0).
        max_climb_m_s / max_descent_m_s: vertical speed limits of the velocity command, m/s (> 0).
        drag_per_s: linear drag coefficient k (drag acceleration = -k * air velocity), 1/s (>= 0).
        thrust_tau_s: time constant of the thrust/attitude response, s (> 0).
        pos_gain_h_per_s / pos_gain_v_per_s: position loop gains, 1/s (>= 0).
        vel_gain_h_per_s / vel_gain_v_per_s: velocity loop gains, 1/s (>= 0).
        disturbance_tau_s: time constant of the disturbance observer, s (> 0).
        disturbance_limit_m_s2: clamp of the disturbance estimate, m/s^2 (>= 0).
        yaw_gain_per_s: heading loop gain, 1/s (>= 0); max_yaw_rate_deg_s: yaw rate limit, deg/s (> 0).
    """

    max_tilt_deg: Annotated[float, Strict(), Field(gt=0, le=80, allow_inf_nan=False)] = 35.0
    thrust_to_weight: Annotated[float, Strict(), Field(gt=1, allow_inf_nan=False)] = 2.0
    min_thrust_frac: Annotated[float, Strict(), Field(ge=0, lt=1, allow_inf_nan=False)] = 0.1
    max_accel_h_m_s2: Positive = 6.0
    max_speed_h_m_s: Positive = 12.0
    max_climb_m_s: Positive = 3.0
    max_descent_m_s: Positive = 1.5
    drag_per_s: NonNegative = 0.25
    thrust_tau_s: Positive = 0.04
    pos_gain_h_per_s: NonNegative = 1.0
    pos_gain_v_per_s: NonNegative = 1.0
    vel_gain_h_per_s: NonNegative = 3.0
    vel_gain_v_per_s: NonNegative = 4.0
    disturbance_tau_s: Positive = 0.5
    disturbance_limit_m_s2: NonNegative = 5.0
    yaw_gain_per_s: NonNegative = 2.0
    max_yaw_rate_deg_s: Positive = 90.0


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


class VehicleState(NamedTuple):
    """Kinematic state of the point mass (all NED, SI units); a NamedTuple, built every physics step.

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


class Dynamics:
    """The controller and the point mass of one DynamicsConfig at one time step dt_s.

    The constants (lag factors, thrust and tilt limits) are computed once; :meth:`step` is the
    whole physics step in scalar arithmetic with no helper calls, lists or numpy (it runs 250x
    per simulated second). Vectors are (north, east, down) tuples.
    """

    def __init__(self, config: DynamicsConfig, dt_s: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        c = config
        self.config, self.dt_s = c, dt_s
        self._gains = (c.pos_gain_h_per_s, c.pos_gain_v_per_s, c.vel_gain_h_per_s, c.vel_gain_v_per_s)
        self._speed = (c.max_speed_h_m_s, -c.max_climb_m_s, c.max_descent_m_s, c.max_accel_h_m_s2)
        f_max = c.thrust_to_weight * GRAVITY_M_S2
        # vertical thrust limits [-f_max, -min_thrust g], tilt slope, f_max^2 (the horizontal limit)
        tilt_slope = math.tan(math.radians(c.max_tilt_deg))
        self._thrust = (f_max, -c.min_thrust_frac * GRAVITY_M_S2, tilt_slope, f_max**2)
        self._yaw = (c.yaw_gain_per_s, math.radians(c.max_yaw_rate_deg_s))
        self._alpha = 1.0 - math.exp(-dt_s / c.thrust_tau_s)  # the thrust lag over one step
        self._beta = 1.0 - math.exp(-dt_s / c.disturbance_tau_s)  # the observer's low pass over one step

    def step(
        self, state: VehicleState, setpoint: Setpoint | None, wind_ned_m_s: Vec3 = ZERO3
    ) -> VehicleState:
        """The state dt_s later (setpoint None: motors off); see the module docstring."""
        isfinite = math.isfinite
        dt = self.dt_s
        k = self.config.drag_per_s
        g = GRAVITY_M_S2
        (t0, (pn, pe, pd), (vn, ve, vd), _, (f0n, f0e, f0d), (dn, de, dd), yaw0,
         _, roll0, pitch0, _, _, _, touchdown) = state
        if setpoint is None:
            fcn = fce = fcd = 0.0
            yaw_rate = 0.0
        else:
            # velocity command per axis (NaN: the axis has neither position nor velocity target)
            (spn, spe, spd), (svn, sve, svd), (san, sae, sad) = (
                setpoint.pos_ned_m, setpoint.vel_ned_m_s, setpoint.acc_ned_m_s2
            )
            kp_h, kp_v, kv_h, kv_v = self._gains
            max_h, min_v, max_v, max_acc_h = self._speed
            if isfinite(spn):
                cn = kp_h * (spn - pn) + (svn if isfinite(svn) else 0.0)
            elif isfinite(svn):
                cn = svn
            else:
                cn = NAN
            if isfinite(spe):
                ce = kp_h * (spe - pe) + (sve if isfinite(sve) else 0.0)
            elif isfinite(sve):
                ce = sve
            else:
                ce = NAN
            if isfinite(spd):
                cd = kp_v * (spd - pd) + (svd if isfinite(svd) else 0.0)
            elif isfinite(svd):
                cd = svd
            else:
                cd = NAN
            limit = setpoint.max_speed_h_m_s
            if not isfinite(limit) or max_h < limit:
                limit = max_h
            if isfinite(cn) and isfinite(ce):
                speed = math.hypot(cn, ce)
                if speed > limit:
                    cn *= limit / speed
                    ce *= limit / speed
            if isfinite(cd):
                if min_v > cd:
                    cd = min_v
                if max_v < cd:
                    cd = max_v
            # acceleration command: feed-forward plus velocity feedback, horizontal part clipped
            an = san if isfinite(san) else 0.0
            ae = sae if isfinite(sae) else 0.0
            ad = sad if isfinite(sad) else 0.0
            if isfinite(cn):
                an += kv_h * (cn - vn)
            if isfinite(ce):
                ae += kv_h * (ce - ve)
            if isfinite(cd):
                ad += kv_v * (cd - vd)
            a_h = math.hypot(an, ae)
            if a_h > max_acc_h:
                an *= max_acc_h / a_h
                ae *= max_acc_h / a_h
            # specific thrust with drag feed-forward and the disturbance estimate removed,
            # saturated vertical first, then horizontal by the tilt and total thrust limits
            fn = an + k * vn - dn
            fe = ae + k * ve - de
            fcd = ad - g + k * vd - dd
            f_max, f_min_d, tilt_slope, f_max_sq = self._thrust
            if -f_max > fcd:
                fcd = -f_max
            if f_min_d < fcd:
                fcd = f_min_d
            h_max = tilt_slope * -fcd
            h_thrust = f_max_sq - fcd**2
            h_thrust = math.sqrt(0.0 if h_thrust < 0.0 else h_thrust)
            if h_thrust < h_max:
                h_max = h_thrust
            f_h = math.hypot(fn, fe)
            scale = h_max / f_h if f_h > h_max else 1.0
            fcn, fce = fn * scale, fe * scale
            # heading: to the yaw target, else at the commanded rate, limited
            yaw_gain, max_rate = self._yaw
            if isfinite(setpoint.yaw_rad):
                yaw_rate = yaw_gain * wrap_pi(setpoint.yaw_rad - yaw0)
            elif isfinite(setpoint.yaw_rate_rad_s):
                yaw_rate = setpoint.yaw_rate_rad_s
            else:
                yaw_rate = 0.0
            if -max_rate > yaw_rate:
                yaw_rate = -max_rate
            if max_rate < yaw_rate:
                yaw_rate = max_rate
        # the thrust follows its command with a first-order lag; semi-implicit Euler
        alpha = self._alpha
        fn = f0n + alpha * (fcn - f0n)
        fe = f0e + alpha * (fce - f0e)
        fd = f0d + alpha * (fcd - f0d)
        an = fn - k * (vn - wind_ned_m_s[0])
        ae = fe - k * (ve - wind_ned_m_s[1])
        ad = fd + g - k * (vd - wind_ned_m_s[2])
        v1n, v1e, v1d = vn + an * dt, ve + ae * dt, vd + ad * dt
        p1n, p1e, p1d = pn + v1n * dt, pe + v1e * dt, pd + v1d * dt
        # disturbance observer: the measured acceleration minus what the model explains, low-passed,
        # clamped to +-lim (as min(max(x, -lim), lim))
        beta, lim = self._beta, self.config.disturbance_limit_m_s2
        x = dn + beta * (an - (fn - k * vn) - dn)
        dist_n = (-lim if -lim > x else x) if not lim < x else lim
        x = de + beta * (ae - (fe - k * ve) - de)
        dist_e = (-lim if -lim > x else x) if not lim < x else lim
        x = dd + beta * (ad - (fd + g - k * vd) - dd)
        dist_d = (-lim if -lim > x else x) if not lim < x else lim
        # flat ground at down = 0: it pushes back; resting on it the skids hold
        on_ground = False
        if not p1d < 0.0:
            if v1d > 0.0 and pd < 0.0:  # arriving from the air
                touchdown = v1d
            p1d = 0.0
            if v1d > 0.0:
                v1d = 0.0
            if not ad < 0.0:  # thrust not above weight: resting
                on_ground = True
                p1n, p1e = pn, pe
                v1n = v1e = v1d = 0.0
                an = ae = ad = 0.0
        if on_ground:
            yaw_rate = 0.0
            dist: Vec3 = ZERO3
            roll = pitch = 0.0
            yaw = wrap_pi(yaw0 + yaw_rate * dt)
        else:
            dist = (dist_n, dist_e, dist_d)
            yaw = wrap_pi(yaw0 + yaw_rate * dt)
            roll, pitch = tilt_from_thrust((fn, fe, fd), yaw)
        return VehicleState(
            t0 + dt,
            (p1n, p1e, p1d),
            (v1n, v1e, v1d),
            (an, ae, ad),
            (fn, fe, fd),
            dist,
            yaw,
            yaw_rate,
            roll,
            pitch,
            (roll - roll0) / dt,
            (pitch - pitch0) / dt,
            on_ground,
            touchdown,
        )


def step(
    state: VehicleState,
    setpoint: Setpoint | None,
    dt_s: float,
    config: DynamicsConfig,
    wind_ned_m_s: Vec3 = ZERO3,
) -> VehicleState:
    """Advance the vehicle by dt_s seconds (a loop over many steps keeps one :class:`Dynamics`).

    Args:
        state: current state.
        setpoint: what to track; None means motors off (disarmed: no thrust).
        dt_s: time step, s (> 0; 0.004 s in the simulator).
        config: limits and gains.
        wind_ned_m_s: air velocity over ground, m/s (drag acts on velocity relative to the air).
    """
    return _dynamics_of(config, dt_s).step(state, setpoint, wind_ned_m_s)


@functools.lru_cache(maxsize=16)
def _dynamics_of(config: DynamicsConfig, dt_s: float) -> Dynamics:
    return Dynamics(config, dt_s)


def at_rest(position_ned_m: Vec3 = ZERO3, yaw_rad: float = 0.0, t_s: float = 0.0) -> VehicleState:
    """A vehicle standing still on the ground at a (north, east) position (down forced to 0)."""
    pos = (position_ned_m[0], position_ned_m[1], 0.0)
    return VehicleState(t_s=t_s, pos_ned_m=pos, yaw_rad=wrap_pi(yaw_rad))


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class WindConfig:
    """Steady wind plus Ornstein-Uhlenbeck gusts (per axis), all in m/s over ground.

    Attributes:
        mean_ned_m_s: steady wind velocity (where the air moves to), m/s (three finite numbers).
        gust_sigma_m_s: standard deviation of the gust velocity per axis, m/s (>= 0; 0: no gusts).
        gust_tau_s: correlation time of the gusts, s (> 0).
    """

    mean_ned_m_s: tuple[Finite, Finite, Finite] = ZERO3
    gust_sigma_m_s: NonNegative = 0.0
    gust_tau_s: Positive = 5.0


def gust_step(gust_ned_m_s: Vec3, config: WindConfig, dt_s: float, normals: Vec3) -> Vec3:
    """Exact OU update of the gust velocity over dt_s given three standard normal draws."""
    decay = math.exp(-dt_s / config.gust_tau_s)
    kick = config.gust_sigma_m_s * math.sqrt(1.0 - decay * decay)
    return (
        gust_ned_m_s[0] * decay + kick * normals[0],
        gust_ned_m_s[1] * decay + kick * normals[1],
        gust_ned_m_s[2] * decay + kick * normals[2],
    )
