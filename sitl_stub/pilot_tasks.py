"""Setpoint generators of the autopilot's own tasks: hold, takeoff, land, return (pure).

Each task turns the vehicle state (and time, for the takeoff ramp) into a
:class:`~sitl_stub.dynamics.Setpoint` for the tracking controller:

* hold: the position the vehicle stops at (current position + velocity x 1 s, which the
  position loop reaches without overshoot), current heading;
* takeoff: a vertical position ramp at ``takeoff_speed_m_s`` with velocity feed-forward up to
  the target altitude; done within 0.15 m and 0.3 m/s of it;
* land: horizontal position held, descent at ``land_fast_speed_m_s`` above
  ``land_slow_alt_m`` and ``land_speed_m_s`` below;
* return: climb vertically to the return altitude (never descend to it), fly home at
  ``return_speed_m_s``, then land at home.
"""

from __future__ import annotations

import math

from sitl_stub.autopilot_types import AutopilotConfig
from sitl_stub.dynamics import NAN, Setpoint, Vec3, VehicleState

HOLD_LOOKAHEAD_S = 1.0
TAKEOFF_DONE_M, TAKEOFF_DONE_M_S = 0.15, 0.3
TAKEOFF_SLOWDOWN_M = 1.0
HOME_REACHED_M, HOME_REACHED_M_S = 1.0, 0.5


class TaskTargets:
    """The targets of the task in progress (at most one of takeoff, land, return)."""

    def __init__(self, config: AutopilotConfig) -> None:
        self.config = config
        self.clear()

    def clear(self) -> None:
        self._hold: Vec3 = (NAN, NAN, NAN)
        self._hold_yaw = NAN
        self._hold_speed_m_s = NAN
        self._takeoff: tuple[float, float, float, float, float] | None = None  # n, e, start_d, target_d, t0
        self._land_ne: tuple[float, float] | None = None
        self._return_d: float | None = None
        self._return_climb = False

    @property
    def taking_off(self) -> bool:
        return self._takeoff is not None

    @property
    def landing(self) -> bool:
        return self._land_ne is not None

    @property
    def returning(self) -> bool:
        return self._return_d is not None

    # ---------------------------------------------------------------- hold
    def hold_here(self, vehicle: VehicleState) -> None:
        p, v = vehicle.pos_ned_m, vehicle.vel_ned_m_s
        down = min(p[2] + v[2] * HOLD_LOOKAHEAD_S, 0.0)
        self.clear()
        self._hold = (p[0] + v[0] * HOLD_LOOKAHEAD_S, p[1] + v[1] * HOLD_LOOKAHEAD_S, down)
        self._hold_yaw = vehicle.yaw_rad

    def hold_at(self, pos_ned_m: Vec3, yaw_rad: float, max_speed_h_m_s: float = NAN) -> None:
        """Fly to pos_ned_m and hold there (at most max_speed_h_m_s on the way; NaN: no limit)."""
        self.clear()
        self._hold, self._hold_yaw, self._hold_speed_m_s = pos_ned_m, yaw_rad, max_speed_h_m_s

    def hold_setpoint(self) -> Setpoint:
        if not math.isfinite(self._hold[0]):
            return self.ground_idle()
        return Setpoint(pos_ned_m=self._hold, yaw_rad=self._hold_yaw, max_speed_h_m_s=self._hold_speed_m_s)

    def ground_idle(self) -> Setpoint:
        """Armed on the ground: push gently into it (idle thrust), keep the heading."""
        return Setpoint(vel_ned_m_s=(0.0, 0.0, self.config.land_speed_m_s))

    # ---------------------------------------------------------------- takeoff
    def start_takeoff(self, vehicle: VehicleState, target_down_m: float, now_s: float) -> None:
        p = vehicle.pos_ned_m
        self.clear()
        self._takeoff = (p[0], p[1], p[2], target_down_m, now_s)
        self._hold_yaw = vehicle.yaw_rad

    def takeoff_setpoint(self, now_s: float, vehicle: VehicleState) -> tuple[Setpoint, bool]:
        """The ramp setpoint, and whether the takeoff altitude is reached (the task then ends)."""
        assert self._takeoff is not None
        n, e, start_d, target_d, t0 = self._takeoff
        speed = self.config.takeoff_speed_m_s
        ramp_d = start_d - speed * (now_s - t0)
        if ramp_d > target_d + TAKEOFF_SLOWDOWN_M:  # climbing: ramp with velocity feed-forward
            sp = Setpoint((n, e, ramp_d), (0.0, 0.0, -speed), yaw_rad=self._hold_yaw)
        else:  # the last metre: the position loop alone brings it in without overshoot
            sp = Setpoint((n, e, max(ramp_d, target_d)), yaw_rad=self._hold_yaw)
        done = (
            abs(vehicle.pos_ned_m[2] - target_d) < TAKEOFF_DONE_M
            and abs(vehicle.vel_ned_m_s[2]) < TAKEOFF_DONE_M_S
        )
        if done:
            self.hold_at((n, e, target_d), self._hold_yaw)
        return sp, done

    # ---------------------------------------------------------------- land
    def start_land(self, vehicle: VehicleState, at_ne_m: tuple[float, float] | None = None) -> None:
        p = vehicle.pos_ned_m
        self.clear()
        self._land_ne = (
            at_ne_m
            if at_ne_m is not None
            else (
                p[0] + vehicle.vel_ned_m_s[0] * HOLD_LOOKAHEAD_S,
                p[1] + vehicle.vel_ned_m_s[1] * HOLD_LOOKAHEAD_S,
            )
        )
        self._hold_yaw = vehicle.yaw_rad

    def land_setpoint(self, vehicle: VehicleState) -> Setpoint:
        assert self._land_ne is not None
        alt = vehicle.altitude_m
        speed = (
            self.config.land_speed_m_s
            if alt < self.config.land_slow_alt_m
            else self.config.land_fast_speed_m_s
        )
        return Setpoint((self._land_ne[0], self._land_ne[1], NAN), (NAN, NAN, speed), yaw_rad=self._hold_yaw)

    # ---------------------------------------------------------------- return
    def start_return(
        self, vehicle: VehicleState, home_ned_m: Vec3, climb_at_ne_m: tuple[float, float] | None = None
    ) -> None:
        """Return home; the climb holds climb_at_ne_m (default: where the vehicle stops)."""
        self.hold_here(vehicle)
        if climb_at_ne_m is not None:
            self._hold = (climb_at_ne_m[0], climb_at_ne_m[1], self._hold[2])
        self._return_d = min(vehicle.pos_ned_m[2], home_ned_m[2] - self.config.return_alt_m)
        self._return_climb = vehicle.pos_ned_m[2] > self._return_d + 0.5

    def return_setpoint(self, vehicle: VehicleState, home_ned_m: Vec3) -> Setpoint:
        if self._land_ne is not None:
            return self.land_setpoint(vehicle)
        assert self._return_d is not None
        p, v = vehicle.pos_ned_m, vehicle.vel_ned_m_s
        if self._return_climb:
            if abs(p[2] - self._return_d) < 0.5:
                self._return_climb = False
            return Setpoint((self._hold[0], self._hold[1], self._return_d), yaw_rad=self._hold_yaw)
        if math.hypot(p[0] - home_ned_m[0], p[1] - home_ned_m[1]) < HOME_REACHED_M and math.hypot(
            v[0], v[1]
        ) < (HOME_REACHED_M_S):
            yaw = self._hold_yaw
            self.start_land(vehicle, (home_ned_m[0], home_ned_m[1]))
            self._return_d, self._hold_yaw = None, yaw
            return self.land_setpoint(vehicle)
        return Setpoint(
            (home_ned_m[0], home_ned_m[1], self._return_d),
            yaw_rad=self._hold_yaw,
            max_speed_h_m_s=self.config.return_speed_m_s,
        )
