"""The mission state machine: the nominal flight, illegal transitions, outcomes and re-assessment."""

from __future__ import annotations

import pytest

from companion.mission.core.state_machine import (
    IllegalTransitionError,
    MissionOutcome,
    MissionState,
    MissionStateMachine,
    ModeKind,
    Reassessment,
    Transition,
    classify_mode,
    preflight_problems,
    reassess,
)

S = MissionState
NOMINAL = [
    S.PREFLIGHT,
    S.ARMING,
    S.TAKING_OFF,
    S.STARTING_OFFBOARD,
    S.TRANSIT,
    S.SEARCHING,
    S.RETURNING,
    S.LANDING,
    S.DISARMING,
]


def test_nominal_flight_logs_every_transition_with_its_reason() -> None:
    seen: list[Transition] = []
    sm = MissionStateMachine(seen.append)
    for k, state in enumerate(NOMINAL):
        sm.to(state, f"reason {k}", float(k))
    sm.finish(MissionOutcome.COMPLETED, "search limits reached", 99.0)
    assert sm.state is S.DONE and sm.outcome is MissionOutcome.COMPLETED
    assert [t.target for t in seen] == [*NOMINAL, S.DONE]
    assert seen[3].as_dict() == {
        "t_vehicle_s": 3.0,
        "from": "taking_off",
        "to": "starting_offboard",
        "reason": "reason 3",
    }
    assert seen[-1].reason.startswith("completed")
    assert sm.visited(S.SEARCHING) and MissionOutcome.COMPLETED.landed_normally


def test_illegal_transitions_raise_and_change_nothing() -> None:
    sm = MissionStateMachine()
    with pytest.raises(IllegalTransitionError, match="connecting -> searching"):
        sm.to(S.SEARCHING, "skip ahead", 0.0)
    assert sm.state is S.CONNECTING and sm.transitions == []
    with pytest.raises(IllegalTransitionError, match="finish"):
        sm.to(S.DONE, "no", 0.0)
    sm.finish(MissionOutcome.PREFLIGHT_FAILED, "battery unknown", 1.0)
    with pytest.raises(IllegalTransitionError, match="done"):
        sm.to(S.PREFLIGHT, "again", 2.0)
    with pytest.raises(IllegalTransitionError, match="already finished"):
        sm.finish(MissionOutcome.COMPLETED, "again", 2.0)


def test_link_loss_detour_and_resume() -> None:
    sm = MissionStateMachine()
    for state in NOMINAL[:6]:
        sm.to(state, "", 0.0)
    assert sm.airborne
    sm.to(S.LINK_LOST, "heartbeat timeout", 1.0)
    assert not sm.airborne
    sm.to(S.STARTING_OFFBOARD, "link back: resume", 2.0)
    sm.to(S.TRANSIT, "", 3.0)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        ((False, False, False, True, False), Reassessment.ON_GROUND),
        ((None, False, False, True, False), Reassessment.ON_GROUND),
        ((True, True, True, True, False), Reassessment.LAND),
        ((True, True, False, False, False), Reassessment.RETURN),
        ((True, True, False, True, True), Reassessment.RETURN),
        ((True, True, False, True, False), Reassessment.RESUME),
    ],
)
def test_reassessment(args: tuple[bool | None, bool, bool, bool, bool], expected: Reassessment) -> None:
    assert reassess(*args) is expected


def test_preflight_problems_are_readable() -> None:
    assert (
        preflight_problems(
            autopilot_known=True, battery_pct=90.0, critical_pct=10.0, landed_state_known=True, home_set=True
        )
        == []
    )
    problems = preflight_problems(
        autopilot_known=False, battery_pct=8.0, critical_pct=10.0, landed_state_known=False, home_set=False
    )
    text = "; ".join(problems)
    assert "heartbeat" in text and "8 %" in text and "EXTENDED_SYS_STATE" in text and "HOME_POSITION" in text
    assert (
        "unknown"
        in preflight_problems(
            autopilot_known=True, battery_pct=None, critical_pct=10.0, landed_state_known=True, home_set=True
        )[0]
    )


@pytest.mark.parametrize(
    ("mode", "kind"),
    [
        ("OFFBOARD", ModeKind.OURS),
        ("GUIDED", ModeKind.OURS),
        ("AUTO.LOITER", ModeKind.HOLD),
        ("BRAKE", ModeKind.HOLD),
        ("AUTO.RTL", ModeKind.RETURN_OR_LAND),
        ("AUTO.LAND", ModeKind.RETURN_OR_LAND),
        ("SMART_RTL", ModeKind.RETURN_OR_LAND),
        ("POSCTL", ModeKind.PILOT),
        ("LOITER", ModeKind.PILOT),
        ("", ModeKind.PILOT),
    ],
)
def test_mode_kinds(mode: str, kind: ModeKind) -> None:
    assert classify_mode(mode) is kind


def test_offboard_lost_detour() -> None:
    sm = MissionStateMachine()
    for state in NOMINAL[:6]:
        sm.to(state, "", 0.0)
    sm.to(S.OFFBOARD_LOST, "vehicle switched to AUTO.LOITER", 1.0)
    sm.to(S.STARTING_OFFBOARD, "retaking control", 2.0)
    with pytest.raises(IllegalTransitionError):
        sm.to(S.OFFBOARD_LOST, "not flying our setpoints yet", 3.0)
    sm.to(S.TRANSIT, "", 3.0)
    sm.to(S.OFFBOARD_LOST, "vehicle switched to AUTO.RTL", 4.0)
    sm.to(S.DISARMING, "landed by the autopilot", 5.0)
    sm.finish(MissionOutcome.TAKEN_OVER, "the autopilot took control", 6.0)
    assert not MissionOutcome.TAKEN_OVER.landed_normally
