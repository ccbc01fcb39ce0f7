"""The mission state machine: states, outcomes, legal transitions, each logged with its reason (pure).

The nominal flight::

    CONNECTING -> PREFLIGHT -> ARMING -> TAKING_OFF -> STARTING_OFFBOARD -> TRANSIT -> SEARCHING
        -> RETURNING -> LANDING -> DISARMING -> DONE

with the detours the daemon takes: OFFBOARD_LOST when the vehicle leaves our control mode
(an autopilot failsafe or a pilot; back to STARTING_OFFBOARD when it merely holds, else the
daemon stands back until it has landed: outcome TAKEN_OVER), LINK_LOST from any airborne state (and back to
STARTING_OFFBOARD / RETURNING / LANDING after re-assessment), LANDING straight from any
airborne state (battery critical, operator), DONE from anywhere (with an outcome). A resumed
mission whose vehicle is already flying goes PREFLIGHT -> STARTING_OFFBOARD.

Time is passed in (vehicle seconds); nothing here reads a clock.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass


class MissionState(enum.Enum):
    CONNECTING = "connecting"
    PREFLIGHT = "preflight"
    ARMING = "arming"
    TAKING_OFF = "taking_off"
    STARTING_OFFBOARD = "starting_offboard"
    TRANSIT = "transit"
    SEARCHING = "searching"
    RETURNING = "returning"
    LANDING = "landing"
    DISARMING = "disarming"
    LINK_LOST = "link_lost"
    OFFBOARD_LOST = "offboard_lost"
    DONE = "done"


class MissionOutcome(enum.Enum):
    """How a mission ended."""

    COMPLETED = "completed"  # search limits reached, returned, landed
    RETURNED_ON_RESERVE = "returned_on_reserve"  # no primitive fitted the budget: returned, landed
    ABORTED_BATTERY_CRITICAL = "aborted_battery_critical"  # landed where it was
    ABORTED_BY_OPERATOR = "aborted_by_operator"  # SIGINT/SIGTERM: returned and landed (or forced)
    LINK_LOST = "link_lost"  # the link did not come back, or the vehicle was down
    TAKEN_OVER = "taken_over"  # the pilot or the autopilot's own return / land took control: we stood back
    PREFLIGHT_FAILED = "preflight_failed"  # never took off
    FAILED = "failed"  # a command was refused / an internal error

    @property
    def landed_normally(self) -> bool:
        return self in (
            MissionOutcome.COMPLETED,
            MissionOutcome.RETURNED_ON_RESERVE,
            MissionOutcome.ABORTED_BY_OPERATOR,
        )


S = MissionState
_AIRBORNE = frozenset({S.TAKING_OFF, S.STARTING_OFFBOARD, S.TRANSIT, S.SEARCHING, S.RETURNING})
ALLOWED: dict[MissionState, frozenset[MissionState]] = {
    S.CONNECTING: frozenset({S.PREFLIGHT}),
    S.PREFLIGHT: frozenset({S.ARMING, S.STARTING_OFFBOARD, S.LANDING}),
    S.ARMING: frozenset({S.TAKING_OFF, S.DISARMING}),
    S.TAKING_OFF: frozenset({S.STARTING_OFFBOARD, S.LANDING, S.LINK_LOST}),
    S.STARTING_OFFBOARD: frozenset({S.TRANSIT, S.RETURNING, S.LANDING, S.LINK_LOST}),
    S.TRANSIT: frozenset({S.SEARCHING, S.RETURNING, S.LANDING, S.LINK_LOST, S.OFFBOARD_LOST}),
    S.SEARCHING: frozenset({S.RETURNING, S.LANDING, S.LINK_LOST, S.OFFBOARD_LOST}),
    S.RETURNING: frozenset({S.LANDING, S.LINK_LOST, S.OFFBOARD_LOST}),
    S.LANDING: frozenset({S.DISARMING, S.LINK_LOST}),
    S.DISARMING: frozenset({S.LINK_LOST}),
    S.LINK_LOST: frozenset({S.STARTING_OFFBOARD, S.RETURNING, S.LANDING, S.DISARMING}),
    S.OFFBOARD_LOST: frozenset({S.STARTING_OFFBOARD, S.LANDING, S.DISARMING, S.LINK_LOST}),
    S.DONE: frozenset(),
}


class IllegalTransitionError(RuntimeError):
    """A transition the state machine does not allow (a daemon bug); names both states."""


@dataclass(frozen=True)
class Transition:
    """One transition: vehicle time (s), from, to, and why."""

    t_vehicle_s: float
    source: MissionState
    target: MissionState
    reason: str

    def as_dict(self) -> dict[str, object]:
        return {
            "t_vehicle_s": self.t_vehicle_s,
            "from": self.source.value,
            "to": self.target.value,
            "reason": self.reason,
        }


class MissionStateMachine:
    """Current state, the transition history and the outcome (see the module docstring).

    Args:
        on_transition: called with every Transition (the daemon logs it).
    """

    def __init__(self, on_transition: Callable[[Transition], None] | None = None) -> None:
        self.state = MissionState.CONNECTING
        self.outcome: MissionOutcome | None = None
        self.outcome_reason = ""
        self.transitions: list[Transition] = []
        self._listener = on_transition

    @property
    def airborne(self) -> bool:
        """In a state where the vehicle may be flying under our control."""
        return self.state in _AIRBORNE

    def visited(self, state: MissionState) -> bool:
        return any(t.target is state for t in self.transitions)

    def to(self, target: MissionState, reason: str, t_vehicle_s: float) -> Transition:
        """Move to target; IllegalTransitionError if the machine does not allow it (nothing changes)."""
        if self.state is MissionState.DONE:
            raise IllegalTransitionError(f"mission is done ({self.outcome}); cannot go to {target.value}")
        if target is MissionState.DONE:
            raise IllegalTransitionError("use finish(outcome, reason, t) to end the mission")
        if target not in ALLOWED[self.state]:
            raise IllegalTransitionError(
                f"{self.state.value} -> {target.value} is not a legal transition ({reason})"
            )
        return self._record(target, reason, t_vehicle_s)

    def finish(self, outcome: MissionOutcome, reason: str, t_vehicle_s: float) -> Transition:
        """End the mission with an outcome (from any state, once)."""
        if self.state is MissionState.DONE:
            raise IllegalTransitionError(f"mission already finished with {self.outcome}")
        self.outcome = outcome
        self.outcome_reason = reason
        return self._record(MissionState.DONE, f"{outcome.value}: {reason}", t_vehicle_s)

    def _record(self, target: MissionState, reason: str, t_vehicle_s: float) -> Transition:
        tr = Transition(float(t_vehicle_s), self.state, target, reason)
        self.state = target
        self.transitions.append(tr)
        if self._listener is not None:
            self._listener(tr)
        return tr


class Reassessment(enum.Enum):
    """What to do after the link comes back (or at a resumed start)."""

    RESUME = "resume"  # flying, energy left: restart the stream, offboard, continue the search
    RETURN = "return"  # flying, no energy for more search: return home
    LAND = "land"  # flying, battery critical: land where it is
    ON_GROUND = "on_ground"  # the vehicle is on the ground


def reassess(
    in_air: bool | None, armed: bool, battery_critical: bool, search_energy_left: bool, search_done: bool
) -> Reassessment:
    """The decision after a link loss (pure): see Reassessment."""
    if not armed or in_air is False:
        return Reassessment.ON_GROUND
    if battery_critical:
        return Reassessment.LAND
    if search_done or not search_energy_left:
        return Reassessment.RETURN
    return Reassessment.RESUME


def preflight_problems(
    *,
    autopilot_known: bool,
    battery_pct: float | None,
    critical_pct: float,
    landed_state_known: bool,
    home_set: bool,
) -> list[str]:
    """Reasons not to take off (empty: go)."""
    problems = []
    if not autopilot_known:
        problems.append("no autopilot heartbeat")
    if battery_pct is None:
        problems.append("battery charge unknown (no BATTERY_STATUS / SYS_STATUS)")
    elif battery_pct <= critical_pct:
        problems.append(f"battery at {battery_pct:.0f} % is at or below the critical {critical_pct:.0f} %")
    if not landed_state_known:
        problems.append("landed state unknown (no EXTENDED_SYS_STATE)")
    if not home_set:
        problems.append("home position not set (HOME_POSITION)")
    return problems


class ModeKind(enum.Enum):
    """What the vehicle's flight mode says about who flies it."""

    OURS = "ours"  # PX4 OFFBOARD / ArduPilot GUIDED: our setpoints
    HOLD = "hold"  # holding position (an offboard-loss failsafe): we may take it back
    RETURN_OR_LAND = "return_or_land"  # the autopilot brings it down by itself: stand back
    PILOT = "pilot"  # any other mode: a pilot or ground station flies it: stand back


UNDER_OUR_CONTROL = frozenset({MissionState.TRANSIT, MissionState.SEARCHING, MissionState.RETURNING})
_HOLD_MODES = frozenset({"AUTO.LOITER", "BRAKE"})
_DOWN_MODES = frozenset({"AUTO.RTL", "AUTO.LAND", "AUTO.PRECLAND", "RTL", "LAND", "SMART_RTL", "AUTO_RTL"})


def classify_mode(mode_name: str) -> ModeKind:
    """ModeKind of a mode name as the link reports it (e.g. "OFFBOARD", "AUTO.LOITER", "BRAKE")."""
    if mode_name in ("OFFBOARD", "GUIDED"):
        return ModeKind.OURS
    if mode_name in _HOLD_MODES:
        return ModeKind.HOLD
    if mode_name in _DOWN_MODES:
        return ModeKind.RETURN_OR_LAND
    return ModeKind.PILOT
