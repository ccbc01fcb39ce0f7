"""Flying an uploaded mission (PX4 AUTO.MISSION, ArduPilot AUTO): its steps and their progress (pure).

:func:`steps_from_items` turns stored mission items into :class:`MissionStep` targets in local
NED (frames GLOBAL / GLOBAL_INT: altitude AMSL; GLOBAL_RELATIVE_ALT(_INT) and the terrain
frames: above home; latitude = longitude = 0 keeps the current horizontal position).
:class:`MissionRunner` flies them one at a time and reports each navigation item reached
(what the protocol sends as MISSION_ITEM_REACHED) and the current item (MISSION_CURRENT).

Navigation commands flown: NAV_WAYPOINT (16: param1 hold time s, param2 acceptance radius
m), NAV_LOITER_UNLIM (17), NAV_LOITER_TIME (19: param1 s), NAV_RETURN_TO_LAUNCH (20),
NAV_LAND (21), NAV_TAKEOFF (22). Every other command is passed over (DO_* commands have no
effect in the stub). On ArduPilot item 0 is home and is never flown.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

from companion.core.frames import geodetic_to_ned
from sitl_stub.dynamics import NAN, Setpoint, Vec3, VehicleState
from sitl_stub.mission import GLOBAL_FRAMES, MissionItem

RELATIVE_FRAMES = frozenset({3, 6, 10, 11})  # GLOBAL_RELATIVE_ALT(_INT), GLOBAL_TERRAIN_ALT(_INT)
DEFAULT_ACCEPT_RADIUS_M = 2.0  # PX4's NAV_ACC_RAD
ALT_ACCEPT_M = 1.0


class StepKind(enum.Enum):
    WAYPOINT = "waypoint"
    LOITER = "loiter"  # hold at the target for ever
    RETURN = "return"
    LAND = "land"
    TAKEOFF = "takeoff"
    SKIP = "skip"


_KINDS = {
    16: StepKind.WAYPOINT,
    17: StepKind.LOITER,
    19: StepKind.WAYPOINT,
    20: StepKind.RETURN,
    21: StepKind.LAND,
    22: StepKind.TAKEOFF,
}


@dataclass(frozen=True)
class MissionStep:
    """One mission item as the flight controller flies it.

    Attributes:
        seq: the item's index. kind: what is flown.
        target_ned_m: position to reach (NaN components: keep the vehicle's).
        hold_s: time to hold at the target before the next item, s.
        accept_radius_m: horizontal distance that counts as reached, m.
    """

    seq: int
    kind: StepKind
    target_ned_m: Vec3
    hold_s: float = 0.0
    accept_radius_m: float = DEFAULT_ACCEPT_RADIUS_M


def steps_from_items(
    items: Sequence[MissionItem], origin: tuple[float, float, float], home_ned_m: Vec3, skip_first: bool
) -> tuple[MissionStep, ...]:
    """The steps of a stored mission (skip_first: ArduPilot's item 0 is home)."""
    out = []
    for it in items:
        kind = _KINDS.get(it.command, StepKind.SKIP)
        if skip_first and it.seq == 0:
            kind = StepKind.SKIP
        n = e = d = NAN
        if it.frame in GLOBAL_FRAMES and (it.x != 0 or it.y != 0):
            n, e, _ = geodetic_to_ned(it.lat_deg, it.lon_deg, origin[2], *origin)
        if kind is not StepKind.RETURN and it.frame in GLOBAL_FRAMES and math.isfinite(it.z):
            d = home_ned_m[2] - it.z if it.frame in RELATIVE_FRAMES else origin[2] - it.z
        if kind is StepKind.LAND:
            d = NAN
        hold = it.param1 if it.command in (16, 19) and math.isfinite(it.param1) and it.param1 > 0 else 0.0
        radius = it.param2 if it.command == 16 and math.isfinite(it.param2) and it.param2 > 0 else 0.0
        out.append(MissionStep(it.seq, kind, (n, e, d), hold, radius or DEFAULT_ACCEPT_RADIUS_M))
    return tuple(out)


class MissionRunner:
    """Progress through the steps: the setpoint to fly now and the items reached."""

    def __init__(self, steps: tuple[MissionStep, ...], start_index: int, cruise_m_s: float) -> None:
        self.steps = steps
        self.index = max(0, min(start_index, len(steps)))
        self.cruise_m_s = cruise_m_s
        self.reached: list[int] = []  # seqs reached since the caller last emptied it
        self._target: Vec3 | None = None
        self._arrived_s: float | None = None
        self._yaw = NAN

    @property
    def finished(self) -> bool:
        return self.index >= len(self.steps)

    @property
    def current(self) -> MissionStep | None:
        return None if self.finished else self.steps[self.index]

    def _advance(self) -> None:
        self.index += 1
        self._target, self._arrived_s = None, None

    def _resolve(self, step: MissionStep, vehicle: VehicleState) -> Vec3:
        if self._target is None:
            p = vehicle.pos_ned_m
            t = step.target_ned_m
            self._target = (
                p[0] if math.isnan(t[0]) else t[0],
                p[1] if math.isnan(t[1]) else t[1],
                p[2] if math.isnan(t[2]) else t[2],
            )
            self._yaw = vehicle.yaw_rad
        return self._target

    def setpoint(self, now_s: float, vehicle: VehicleState) -> tuple[Setpoint | None, StepKind | None]:
        """What to fly now: a setpoint, or (None, RETURN / LAND) when the step is the autopilot's task.

        (None, None) once the mission is finished.
        """
        while not self.finished:
            step = self.steps[self.index]
            if step.kind is StepKind.SKIP:
                self._advance()
                continue
            if step.kind in (StepKind.RETURN, StepKind.LAND):
                return None, step.kind
            target = self._resolve(step, vehicle)
            p = vehicle.pos_ned_m
            horizontal = math.hypot(p[0] - target[0], p[1] - target[1])
            close = abs(p[2] - target[2]) < ALT_ACCEPT_M and (
                step.kind is StepKind.TAKEOFF or horizontal < step.accept_radius_m
            )
            if close and self._arrived_s is None:
                self._arrived_s = now_s
                self.reached.append(step.seq)
            if (
                self._arrived_s is not None
                and step.kind is not StepKind.LOITER
                and now_s - self._arrived_s >= step.hold_s
            ):
                self._advance()
                continue
            return Setpoint(pos_ned_m=target, yaw_rad=self._yaw, max_speed_h_m_s=self.cruise_m_s), None
        return None, None

    def finish_task(self) -> None:
        """The RETURN / LAND step was handed to the autopilot: count it reached, move on."""
        step = self.current
        if step is not None:
            self.reached.append(step.seq)
            self._advance()
