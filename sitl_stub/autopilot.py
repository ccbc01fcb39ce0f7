"""The autopilot's mode, arming and failsafe logic as a state machine with time passed in.

Pure: no sockets, no clocks. The protocol layer feeds it commands and setpoints with the
current simulation time and vehicle state; the simulator calls :meth:`Autopilot.update` once
per physics step and flies the :class:`~sitl_stub.dynamics.Setpoint` it returns (``None``:
motors off). Results of commands are MAV_RESULT codes; what a real autopilot would say in a
STATUSTEXT is queued in :attr:`Autopilot.events`.

Failsafes (each announced with a STATUSTEXT, each clears when the operator selects a mode):

* offboard loss: in the offboard mode (PX4 OFFBOARD; ArduPilot GUIDED once a setpoint stream
  has started), no accepted setpoint for ``offboard_loss_timeout_s`` -> hold, land or return;
* battery: the first time the charge falls to LOW / CRITICAL / EMERGENCY while flying ->
  ``battery_low_action`` (warn, return or land) / ``battery_critical_action`` (return or land)
  / land. From CRITICAL on, only landing, returning and disarming are accepted. At 0 % the
  motors stop wherever the vehicle is;
* geofence (:mod:`sitl_stub.geofence`, enabled by ``fence_enabled``): while flying (not
  in a return or a landing), the predicted position ``FENCE_PREDICT_S`` ahead
  (``geofence.stop_point``) leaving the fence triggers ``fence_action`` once (hold at the
  last stop point inside, or return, or land from there); arming is refused with home
  outside the fence.
"""

from __future__ import annotations

import collections
import dataclasses
import math

from sitl_stub.autopilot_types import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_NOTICE,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    AutopilotConfig,
    BatteryAction,
    CommandResult,
    Failsafe,
    FenceAction,
    LandedState,
    LossAction,
    StatusText,
)
from sitl_stub.battery import BatteryLevel, BatteryState
from sitl_stub.dynamics import Setpoint, Vec3, VehicleState
from sitl_stub.geofence import Fence, stop_point
from sitl_stub.mission_flight import MissionRunner, MissionStep, StepKind
from sitl_stub.modes import Behaviour, Flavour, FlightMode
from sitl_stub.pilot_tasks import HOLD_LOOKAHEAD_S, TaskTargets

# the geofence is checked at the point the vehicle reaches in this time at its velocity, half a
# second beyond where the hold controller stops it: the margin absorbs the tracking overshoot
FENCE_PREDICT_S = HOLD_LOOKAHEAD_S + 0.5
# and every FENCE_CHECK_S of simulated time (25 Hz: a 256-vertex fence costs little), well
# inside that margin
FENCE_CHECK_S = 0.04

__all__ = [
    "ACCEPTED",
    "DENIED",
    "FAILED",
    "FORCE_MAGIC",
    "SEV_CRITICAL",
    "SEV_INFO",
    "SEV_NOTICE",
    "SEV_WARNING",
    "TEMPORARILY_REJECTED",
    "UNSUPPORTED",
    "Autopilot",
    "AutopilotConfig",
    "BatteryAction",
    "CommandResult",
    "Failsafe",
    "FenceAction",
    "LandedState",
    "LossAction",
    "StatusText",
]


class Autopilot:
    """Modes, arming, takeoff/land/return and failsafes of one vehicle (see module docstring)."""

    def __init__(self, config: AutopilotConfig, flavour: Flavour, now_s: float = 0.0) -> None:
        self.config = config
        self.flavour = flavour
        self.armed = False
        self.mode: FlightMode = flavour.mode(flavour.boot_mode)
        self.failsafe = Failsafe.NONE
        self.home_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.events: collections.deque[StatusText] = collections.deque(maxlen=64)
        self.boot_s = now_s
        self.tasks = TaskTargets(config)
        self._ground_since_s: float | None = now_s - config.land_detect_s
        self._landed = True
        self._armed_at_s = now_s
        self._took_off = False
        self._offboard_sp: Setpoint | None = None
        self._last_sp_s = -math.inf
        self._stream_started = False
        self._battery_handled = BatteryLevel.OK
        self.uploaded_fence = Fence(inclusion_rule=self._inclusion_rule)
        self.fence = self._effective_fence()
        self._update_fence_on()
        self.fence_breaches = 0
        self._fence_outside = False
        self._fence_last_inside: Vec3 | None = None
        self._fence_next_check_s = -math.inf
        self.last_fence_breach: tuple[float, str] | None = None  # (time s, reason)
        self.mission_steps: tuple[MissionStep, ...] = ()
        self.mission_index = 0
        # ("reached", seq) / ("current", seq) for MISSION_ITEM_REACHED / MISSION_CURRENT
        self.mission_progress: collections.deque[tuple[str, int]] = collections.deque(maxlen=256)
        self._runner: MissionRunner | None = None
        self._mission_done = False
        self._mission_flown = False

    def reconfigure(self, config: AutopilotConfig) -> None:
        """Take new parameters (already validated: AutopilotConfig checks itself)."""
        self.config = config
        self.tasks.config = config
        self.fence = self._effective_fence()
        self._update_fence_on()

    # ----------------------------------------------------------------- mission
    def set_mission(self, steps: tuple[MissionStep, ...]) -> None:
        """A newly uploaded (or cleared) mission; flying restarts at its first item."""
        self.mission_steps = steps
        self.mission_index = 0
        self._mission_done = False
        self._mission_flown = False
        if self._runner is not None:
            self._runner = MissionRunner(steps, 0, self.config.return_speed_m_s)

    def set_mission_index(self, index: int) -> None:
        """MISSION_SET_CURRENT: fly item index next."""
        self.mission_index = index
        self._mission_done = False
        if self._runner is not None:
            self._runner = MissionRunner(self.mission_steps, index, self.config.return_speed_m_s)

    def _mission_setpoint(self, now_s: float, vehicle: VehicleState) -> Setpoint:
        if self._mission_done:
            return self.tasks.hold_setpoint()
        runner = self._runner
        if runner is None:
            runner = self._runner = MissionRunner(
                self.mission_steps, self.mission_index, self.config.return_speed_m_s
            )
            self._mission_flown = True
        sp, task = runner.setpoint(now_s, vehicle)
        if task is not None:
            runner.finish_task()
        self._report_progress(runner)
        if task is StepKind.RETURN:
            self._enter(self.flavour.mode(self.flavour.return_mode), now_s, vehicle)
            return self.tasks.return_setpoint(vehicle, self.home_ned_m)
        if task is StepKind.LAND:
            self._enter(self.flavour.mode(self.flavour.land_mode), now_s, vehicle)
            return self.tasks.land_setpoint(vehicle)
        if sp is not None:
            return sp
        self._say(SEV_INFO, "Mission finished")
        if self.flavour.name == "px4":
            self._enter(self.flavour.mode(self.flavour.hold_mode), now_s, vehicle)
        else:  # ArduPilot stays in AUTO, holding where the last item left it
            self.tasks.hold_here(vehicle)
            self._mission_done = True
        return self.tasks.hold_setpoint()

    @property
    def mission_state(self) -> int:
        """MISSION_STATE for MISSION_CURRENT: 1 none, 2 not started, 3 active, 4 paused, 5 complete."""
        if not any(st.kind is not StepKind.SKIP for st in self.mission_steps):
            return 1
        if self.mission_index >= len(self.mission_steps):
            return 5
        if self.mode.behaviour is Behaviour.MISSION:
            return 3
        return 4 if self._mission_flown else 2

    def _report_progress(self, runner: MissionRunner) -> None:
        for seq in runner.reached:
            self.mission_progress.append(("reached", seq))
        runner.reached.clear()
        if runner.index != self.mission_index and self.mission_steps:
            self.mission_index = runner.index
            last = self.mission_steps[min(runner.index, len(self.mission_steps) - 1)]
            self.mission_progress.append(("current", last.seq))  # past the end: the last item

    # ----------------------------------------------------------------- geofence
    @property
    def _inclusion_rule(self) -> str:
        return "any" if self.flavour.name == "px4" else "all"

    def set_fence(self, fence: Fence) -> None:
        """Zones uploaded with the mission protocol (an empty Fence clears them)."""
        self.uploaded_fence = dataclasses.replace(fence, inclusion_rule=self._inclusion_rule)
        self.fence = self._effective_fence()
        self._update_fence_on()
        self._fence_outside = False

    def _effective_fence(self) -> Fence:
        """What is enforced: the uploaded zones and the flavour's own limits (PX4 GF_MAX_*_DIST,
        ArduPilot FENCE_TYPE's altitude and circle)."""
        up, cfg = self.uploaded_fence, self.config
        if self.flavour.name == "px4":
            return dataclasses.replace(
                up,
                max_alt_m=cfg.fence_max_ver_dist_m if cfg.fence_max_ver_dist_m > 0 else math.inf,
                home_radius_m=cfg.fence_max_hor_dist_m if cfg.fence_max_hor_dist_m > 0 else math.inf,
            )
        types = int(cfg.fence_types)
        return dataclasses.replace(
            up if types & 4 else Fence(inclusion_rule=up.inclusion_rule),
            max_alt_m=cfg.fence_max_alt_m if types & 1 and cfg.fence_max_alt_m > 0 else math.inf,
            home_radius_m=cfg.fence_radius_m if types & 2 and cfg.fence_radius_m > 0 else math.inf,
        )

    @property
    def fence_breached(self) -> bool:
        """Whether the vehicle is (predicted) outside the enforced fence now."""
        return self._fence_outside

    def fence_active(self) -> bool:
        """Whether a fence is enforced now (cached: checked every physics step)."""
        return self._fence_on

    def _update_fence_on(self) -> None:
        self._fence_on = (
            self.config.fence_enabled
            and self.config.fence_action is not FenceAction.NONE
            and not self.fence.empty
        )

    def fence_violation(self, pos_ned_m: Vec3) -> str:
        """Why a position breaches the enforced fence ('' inside, or with the fence off)."""
        if not self.fence_active():
            return ""
        home = self.home_ned_m
        return self.fence.violation((pos_ned_m[0], pos_ned_m[1]), home[2] - pos_ned_m[2], (home[0], home[1]))

    def enable_fence(self, enable: bool) -> CommandResult:
        """MAV_CMD_DO_FENCE_ENABLE (and ArduPilot's FENCE_ENABLE parameter)."""
        self.reconfigure(dataclasses.replace(self.config, fence_enabled=enable))
        self._fence_outside = False
        self._say(SEV_INFO, f"Fence {'enabled' if enable else 'disabled'}")
        return CommandResult(ACCEPTED)

    def _check_fence(self, now_s: float, vehicle: VehicleState) -> None:
        if not self._fence_on or not self.armed or self._landed:
            self._fence_outside = False
            return
        if now_s < self._fence_next_check_s:  # most steps: not yet time to check
            return
        if self.mode.behaviour in (Behaviour.RETURN, Behaviour.LAND) or self.tasks.landing:
            return
        self._fence_next_check_s = now_s + FENCE_CHECK_S
        p, v = vehicle.pos_ned_m, vehicle.vel_ned_m_s
        n, e = stop_point((p[0], p[1]), (v[0], v[1]), FENCE_PREDICT_S)
        reason = self.fence_violation((n, e, p[2] + v[2] * FENCE_PREDICT_S))
        if not reason:
            self._fence_outside = False
            n, e = stop_point((p[0], p[1]), (v[0], v[1]), HOLD_LOOKAHEAD_S)
            self._fence_last_inside = (n, e, min(p[2] + v[2] * HOLD_LOOKAHEAD_S, 0.0))
            return
        if self._fence_outside:  # already handled this breach
            return
        self._fence_outside = True
        self.fence_breaches += 1
        self.last_fence_breach = (now_s, reason)
        action = self.config.fence_action
        self._say(SEV_CRITICAL, f"Geofence breach: {reason}, {action.value}")
        if action is FenceAction.WARN:
            return
        target = {
            FenceAction.HOLD: self.flavour.hold_mode,
            FenceAction.LAND: self.flavour.land_mode,
            FenceAction.RETURN: self.flavour.return_mode,
        }[action]
        self._enter(self.flavour.mode(target), now_s, vehicle)
        self.failsafe = Failsafe.GEOFENCE
        inside = self._fence_last_inside
        if inside is None:
            return
        # come to rest at the last stop point that was inside, not where the breach was seen
        if action is FenceAction.HOLD:
            self.tasks.hold_at(inside, vehicle.yaw_rad)
        elif action is FenceAction.LAND:
            self.tasks.start_land(vehicle, (inside[0], inside[1]))
        else:
            self.tasks.start_return(vehicle, self.home_ned_m, (inside[0], inside[1]))

    # ----------------------------------------------------------------- queries
    @property
    def landed(self) -> bool:
        return self._landed

    def landed_state(self) -> LandedState:
        if self._landed:
            return LandedState.ON_GROUND
        if self.tasks.taking_off:
            return LandedState.TAKEOFF
        if self.mode.behaviour is Behaviour.LAND or self.tasks.landing:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def gps_ready(self, now_s: float) -> bool:
        return now_s - self.boot_s >= self.config.gps_ready_after_s

    @property
    def last_setpoint_s(self) -> float:
        """Time of the last accepted external setpoint, s (-inf: none yet)."""
        return self._last_sp_s

    def setpoint_fresh(self, now_s: float) -> bool:
        return now_s - self._last_sp_s <= self.config.offboard_loss_timeout_s

    def _say(self, severity: int, text: str) -> None:
        self.events.append(StatusText(severity, text))

    # ----------------------------------------------------------------- inputs
    def offer_setpoint(self, setpoint: Setpoint, now_s: float) -> CommandResult:
        """An external setpoint (already validated by sitl_stub.setpoints)."""
        if self.flavour.name == "ardupilot" and self.mode.behaviour is not Behaviour.OFFBOARD:
            return CommandResult(DENIED, "setpoints are ignored outside GUIDED")
        if self.mode.behaviour is Behaviour.OFFBOARD and self.tasks.taking_off:
            return CommandResult(TEMPORARILY_REJECTED, "takeoff in progress")
        self._offboard_sp = setpoint
        self._last_sp_s = now_s
        if self.mode.behaviour is Behaviour.OFFBOARD:
            self._stream_started = True
        return CommandResult(ACCEPTED)

    def request_mode(self, custom_mode: int, now_s: float, vehicle: VehicleState) -> CommandResult:
        """An operator's mode change (DO_SET_MODE or SET_MODE)."""
        mode = self.flavour.by_custom_mode(custom_mode)
        if mode is None:
            return CommandResult(DENIED, f"unknown {self.flavour.name} custom_mode {custom_mode:#x}")
        if mode.behaviour is Behaviour.NEEDS_RC:
            return CommandResult(DENIED, f"mode {mode.name} needs an RC transmitter (none simulated)")
        if mode == self.mode:  # re-selecting the current mode acknowledges a failsafe
            self.failsafe = Failsafe.NONE
            return CommandResult(ACCEPTED)
        if (
            self._battery_handled.value >= BatteryLevel.CRITICAL.value
            and mode.behaviour in (Behaviour.OFFBOARD, Behaviour.TAKEOFF, Behaviour.HOLD, Behaviour.MISSION)
            and self.armed
        ):
            return CommandResult(DENIED, f"battery {self._battery_handled.name.lower()}: only land or return")
        if (
            mode.behaviour is Behaviour.OFFBOARD
            and self.flavour.name == "px4"
            and not self.setpoint_fresh(now_s)
        ):
            return CommandResult(TEMPORARILY_REJECTED, "no offboard setpoint stream")
        if mode.behaviour is Behaviour.TAKEOFF and not self.armed:
            return CommandResult(DENIED, "takeoff needs the vehicle armed")
        if mode.behaviour is Behaviour.MISSION and not any(
            st.kind is not StepKind.SKIP for st in self.mission_steps
        ):
            return CommandResult(DENIED, "no mission to fly (upload one first)")
        self.failsafe = Failsafe.NONE
        self._enter(mode, now_s, vehicle)
        return CommandResult(ACCEPTED)

    def arm(
        self, arm: bool, force: bool, now_s: float, vehicle: VehicleState, battery: BatteryState
    ) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        if arm == self.armed:
            return CommandResult(ACCEPTED)
        if not arm:
            if not self._landed and not force:
                return CommandResult(DENIED, "disarm refused: vehicle is flying")
            self._disarm("operator")
            return CommandResult(ACCEPTED)
        reason = "" if force else self.arming_check(now_s, battery)
        if reason:
            self._say(SEV_CRITICAL, f"Arming denied: {reason}")
            return CommandResult(DENIED, reason)
        self.armed, self._armed_at_s, self._took_off = True, now_s, False
        self._say(SEV_INFO, "Armed")
        if self.mode.behaviour is Behaviour.HOLD:
            self.tasks.hold_here(vehicle)
        return CommandResult(ACCEPTED)

    def arming_check(self, now_s: float, battery: BatteryState) -> str:
        """Why arming would be refused now (empty: it would be allowed)."""
        if not self._landed:
            return "vehicle is not on the ground"
        if not self.gps_ready(now_s):
            return "no GPS fix yet"
        if not self.mode.armable:
            return f"mode {self.mode.name} is not armable"
        fence = self.fence_violation(self.home_ned_m)
        if fence:
            return f"home is outside the geofence ({fence})"
        if (
            self.mode.behaviour is Behaviour.OFFBOARD
            and self.flavour.name == "px4"
            and not self.setpoint_fresh(now_s)
        ):
            return "no offboard setpoint stream"
        if battery.level.value >= BatteryLevel.CRITICAL.value:
            return f"battery {battery.level.name.lower()} ({battery.remaining_pct:.0f} %)"
        return ""

    def takeoff(self, altitude_m: float, now_s: float, vehicle: VehicleState) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF to altitude_m above home (NaN: the configured default)."""
        alt = self.config.takeoff_alt_m if math.isnan(altitude_m) else altitude_m
        if not (math.isfinite(alt) and 0.5 <= alt <= 1000.0):
            return CommandResult(DENIED, f"param7: takeoff altitude {alt!r} m is outside [0.5, 1000]")
        if not self.armed:
            return CommandResult(DENIED, "takeoff needs the vehicle armed")
        if not self._landed:
            return CommandResult(DENIED, "already flying")
        if self._battery_handled.value >= BatteryLevel.CRITICAL.value:
            return CommandResult(DENIED, "battery critical")
        if self.flavour.name == "ardupilot" and self.mode.behaviour is not Behaviour.OFFBOARD:
            return CommandResult(DENIED, "takeoff needs GUIDED")
        if self.mode.name != self.flavour.takeoff_mode:
            self._enter(self.flavour.mode(self.flavour.takeoff_mode), now_s, vehicle)
        self.tasks.start_takeoff(vehicle, self.home_ned_m[2] - alt, now_s)
        self.failsafe = Failsafe.NONE
        return CommandResult(ACCEPTED)

    def land(self, now_s: float, vehicle: VehicleState) -> CommandResult:
        """MAV_CMD_NAV_LAND at the current position."""
        self.failsafe = Failsafe.NONE
        self._enter(self.flavour.mode(self.flavour.land_mode), now_s, vehicle)
        return CommandResult(ACCEPTED)

    def return_to_launch(self, now_s: float, vehicle: VehicleState) -> CommandResult:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        self.failsafe = Failsafe.NONE
        self._enter(self.flavour.mode(self.flavour.return_mode), now_s, vehicle)
        return CommandResult(ACCEPTED)

    def reposition(
        self, target_ned_m: Vec3, yaw_rad: float, speed_m_s: float, change_mode: bool, vehicle: VehicleState
    ) -> CommandResult:
        """MAV_CMD_DO_REPOSITION: fly to a point and hold there (PX4: in AUTO.LOITER; ArduPilot: GUIDED).

        yaw_rad NaN keeps the heading; speed_m_s <= 0 or NaN flies at the cruise speed.
        """
        if not self.armed or self._landed:
            return CommandResult(DENIED, "reposition needs the vehicle flying")
        if self._battery_handled.value >= BatteryLevel.CRITICAL.value:
            return CommandResult(DENIED, "battery critical: only land or return")
        fence = self.fence_violation(target_ned_m)
        if fence:
            return CommandResult(DENIED, f"param5/6: target is outside the geofence ({fence})")
        px4 = self.flavour.name == "px4"
        target_mode = self.flavour.mode(self.flavour.hold_mode if px4 else self.flavour.offboard_mode)
        if self.mode != target_mode and not change_mode:
            return CommandResult(
                DENIED, f"param2: not in {target_mode.name} and MAV_DO_REPOSITION_FLAGS_CHANGE_MODE not set"
            )
        if self.mode != target_mode:
            self._enter(target_mode, 0.0, vehicle)
        self.failsafe = Failsafe.NONE
        yaw = vehicle.yaw_rad if math.isnan(yaw_rad) else yaw_rad
        speed = speed_m_s if math.isfinite(speed_m_s) and speed_m_s > 0 else self.config.return_speed_m_s
        if px4:
            self.tasks.hold_at(target_ned_m, yaw, speed)
        else:
            self.tasks.clear()
            self._offboard_sp = Setpoint(pos_ned_m=target_ned_m, yaw_rad=yaw, max_speed_h_m_s=speed)
        return CommandResult(ACCEPTED)

    def set_home(self, home_ned_m: Vec3) -> CommandResult:
        if not all(math.isfinite(v) for v in home_ned_m):
            return CommandResult(DENIED, "home position must be finite")
        self.home_ned_m = home_ned_m
        self._say(SEV_INFO, "Home position set")
        return CommandResult(ACCEPTED)

    # ----------------------------------------------------------------- the step
    def update(self, now_s: float, vehicle: VehicleState, battery: BatteryState) -> Setpoint | None:
        """Advance the mode logic to now_s; the setpoint to fly (None: motors off)."""
        self._update_landed(now_s, vehicle)
        if self.armed and not self._landed:
            self._took_off = True
        if battery.level is not self._battery_handled:  # (the checks' own first tests, per step)
            self._check_battery(now_s, vehicle, battery)
        self._check_fence(now_s, vehicle)
        if self.armed and self.mode.behaviour is Behaviour.OFFBOARD:
            self._check_offboard_loss(now_s, vehicle)
        if self.armed and self._landed:
            self._check_auto_disarm(now_s)
        if self.armed and battery.depleted:  # the pack is empty: the motors stop, wherever it is
            self._say(SEV_CRITICAL, "Battery depleted: motors stopped")
            self._disarm("battery depleted")
        if not self.armed:
            return None
        return self._behaviour_setpoint(now_s, vehicle)

    def _update_landed(self, now_s: float, vehicle: VehicleState) -> None:
        if not vehicle.on_ground:
            self._ground_since_s = None
        elif self._ground_since_s is None:
            self._ground_since_s = now_s
        was = self._landed
        self._landed = self._ground_since_s is not None and (
            now_s - self._ground_since_s >= self.config.land_detect_s
        )
        if self._landed and not was and self.armed:
            self._say(SEV_INFO, "Landing detected")

    def _check_auto_disarm(self, now_s: float) -> None:
        if not self.armed or not self._landed:
            return
        since_landed = now_s - (self._ground_since_s if self._ground_since_s is not None else now_s)
        if self._took_off and since_landed >= self.config.disarm_after_land_s + self.config.land_detect_s:
            self._disarm("landed")
            if self.flavour.name == "px4":
                self._enter(self.flavour.mode(self.flavour.hold_mode), now_s, None)
            elif self.mode.behaviour in (Behaviour.RETURN, Behaviour.LAND):
                # RTL and LAND are not armable, and MAVSDK's arm() switches them to its "hold",
                # BRAKE, which is not armable either: leave the vehicle in an armable mode, as PX4
                # does after an autonomous landing (ArduPilot itself would stay in RTL / LAND).
                self._enter(self.flavour.mode(self.flavour.landed_mode), now_s, None)
        elif (
            not self._took_off
            and self.config.disarm_preflight_s > 0
            and now_s - self._armed_at_s >= self.config.disarm_preflight_s
            and not self.tasks.taking_off
        ):
            self._disarm("no takeoff")

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.tasks.clear()
        self._say(SEV_INFO, f"Disarmed ({why})")

    def _check_offboard_loss(self, now_s: float, vehicle: VehicleState) -> None:
        if not self.armed or self.mode.behaviour is not Behaviour.OFFBOARD or self.tasks.taking_off:
            return
        if self.flavour.name == "ardupilot" and not self._stream_started:
            return
        if self.setpoint_fresh(now_s):
            return
        action = self.config.offboard_loss_action
        target = {
            LossAction.HOLD: self.flavour.hold_mode,
            LossAction.LAND: self.flavour.land_mode,
            LossAction.RETURN: self.flavour.return_mode,
        }[action]
        self._say(
            SEV_CRITICAL,
            f"Failsafe: offboard setpoints lost for > "
            f"{self.config.offboard_loss_timeout_s:g} s, {action.value}",
        )
        self._enter(self.flavour.mode(target), now_s, vehicle)
        self.failsafe = Failsafe.OFFBOARD_LOSS

    def _check_battery(self, now_s: float, vehicle: VehicleState, battery: BatteryState) -> None:
        level = battery.level
        if level is self._battery_handled or level.value <= self._battery_handled.value:
            return  # (the identity first: an enum's .value is a slow property, read every step)
        self._battery_handled = level
        action = {
            BatteryLevel.LOW: self.config.battery_low_action,
            BatteryLevel.CRITICAL: self.config.battery_critical_action,
            BatteryLevel.EMERGENCY: BatteryAction.LAND,
        }.get(level, BatteryAction.WARN)
        sev = SEV_WARNING if level is BatteryLevel.LOW else SEV_CRITICAL
        self._say(
            sev, f"Battery {level.name.lower()}: {battery.remaining_pct:.0f} % remaining, {action.value}"
        )
        if not self.armed or self._landed or action is BatteryAction.WARN:
            return
        self.failsafe = Failsafe["BATTERY_" + level.name]
        if action is BatteryAction.LAND or self.mode.behaviour is Behaviour.LAND or self.tasks.landing:
            if self.mode.behaviour is not Behaviour.LAND:
                self._enter(self.flavour.mode(self.flavour.land_mode), now_s, vehicle)
        elif self.mode.behaviour is not Behaviour.RETURN:
            self._enter(self.flavour.mode(self.flavour.return_mode), now_s, vehicle)

    def _enter(self, mode: FlightMode, now_s: float, vehicle: VehicleState | None) -> None:
        """Switch to mode and set up what its behaviour flies."""
        previous = self.mode
        self.mode = mode
        if mode != previous:
            self._say(SEV_INFO, f"Mode {mode.name}")
        self.tasks.clear()
        self._stream_started = False
        self._runner = None
        self._mission_done = False
        if vehicle is None:
            return
        if mode.behaviour is Behaviour.HOLD:
            self.tasks.hold_here(vehicle)
        elif mode.behaviour is Behaviour.LAND:
            self.tasks.start_land(vehicle)
        elif mode.behaviour is Behaviour.RETURN:
            self.tasks.start_return(vehicle, self.home_ned_m)
        elif mode.behaviour is Behaviour.TAKEOFF:
            self.tasks.start_takeoff(vehicle, self.home_ned_m[2] - self.config.takeoff_alt_m, now_s)
        elif mode.behaviour is Behaviour.OFFBOARD and self.flavour.name == "ardupilot":
            self.tasks.hold_here(vehicle)  # GUIDED holds position until a target arrives
            self._offboard_sp = None

    def _behaviour_setpoint(self, now_s: float, vehicle: VehicleState) -> Setpoint:
        behaviour = self.mode.behaviour
        if self.tasks.taking_off:
            sp, done = self.tasks.takeoff_setpoint(now_s, vehicle)
            if done:
                self._say(SEV_INFO, "Takeoff complete")
                if self.flavour.name == "px4":
                    self._enter(self.flavour.mode(self.flavour.hold_mode), now_s, None)
                self.tasks.hold_at(sp.pos_ned_m, sp.yaw_rad)
            return sp
        if behaviour is Behaviour.OFFBOARD and self._offboard_sp is not None:
            return self._offboard_sp
        if behaviour is Behaviour.MISSION and not self.tasks.returning and not self.tasks.landing:
            return self._mission_setpoint(now_s, vehicle)
        if self._landed and behaviour is not Behaviour.OFFBOARD:
            return self.tasks.ground_idle()
        if behaviour is Behaviour.RETURN or self.tasks.returning:
            return self.tasks.return_setpoint(vehicle, self.home_ned_m)
        if behaviour is Behaviour.LAND or self.tasks.landing:
            return self.tasks.land_setpoint(vehicle)
        return self.tasks.hold_setpoint()
