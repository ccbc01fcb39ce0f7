"""The flight's deadline, fallback and interrupt logic without a SITL: a fake link with a virtual vehicle
clock (``sleep_vehicle`` advances it at once), planners as futures, the real core, schedule and phases.

No sockets, threads or subprocesses; the SITL tests (test_planner_too_slow, test_mission_recovery,
...) fly the same code end to end.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.mavlink.mission_items import MissionUploadError
from companion.mavlink.values import Autopilot, LinkEvent, VehicleState
from companion.mission.core.assets import MissionAssets, start_node_ne_m
from companion.mission.core.checkpoint import Checkpoint
from companion.mission.core.interrupts import (
    AIRBORNE_STOPS,
    Interrupt,
    InterruptChannel,
    TelemetryWatch,
    link_interrupt,
)
from companion.mission.core.mission_core import MissionCore
from companion.mission.core.state_machine import MissionOutcome, MissionState, ModeKind
from companion.mission.core.trajectory import HoldSegment, line_energy_j
from companion.mission.flight.controller import FlightController
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.phases.recovery import AirborneMode
from companion.mission.flight.phases.search import FALLBACK_HOLD_S, MAX_CONSECUTIVE_LATE, PLAN_GUARD_S
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer
from companion.mission.runtime.lifecycle import Lifecycle, TaskGroup
from companion.planners.base import PlanningContext
from tests.companion.mission.mission_helpers import small_assets

S = MissionState
AIRBORNE = VehicleState(armed=True, in_air=True, landed=False, mode_name="OFFBOARD",
                        battery_remaining_pct=80.0, home_set=True, position_ned_m=(0.0, 0.0, -10.0),
                        autopilot=Autopilot.PX4)


class FakeLink:
    """A vehicle link whose clock is virtual: sleep_vehicle moves it on at once; commands are recorded."""

    def __init__(self, state: VehicleState = AIRBORNE, rate: float = 1000.0) -> None:
        self.state = state
        self.autopilot: Autopilot | None = state.autopilot
        self.target_system = 1
        self.vehicle_clock_rate = rate  # wall waits (wall_for) stay in the microseconds
        self.now_s = 0.0
        self.commands: list[str] = []

    def vehicle_time_s(self) -> float:
        return self.now_s

    async def sleep_vehicle(self, dt_s: float) -> None:
        self.now_s += dt_s
        await asyncio.sleep(0)

    async def wait_vehicle(self, timeout_s: float) -> None:
        return None

    async def wait_until(self, predicate: Callable[[VehicleState], bool], timeout_s: float,
                         what: str = "condition") -> VehicleState:
        if predicate(self.state):
            return self.state
        raise TimeoutError(what)

    async def request_telemetry(self, rates_hz: Mapping[str, float]) -> None:
        self.commands.append("telemetry")

    async def request_message(self, name: str) -> None:
        self.commands.append(f"request {name}")

    async def command_long(self, command: int, *params: float, retries: int = 3, timeout_s: float = 1.0,
                           check: bool = True) -> int:
        self.commands.append(f"command {command}")
        return 0

    async def arm(self) -> None:
        self.commands.append("arm")

    async def disarm(self, force: bool = False) -> None:
        self.commands.append("disarm")
        self.state = self.state.replace(armed=False)

    async def takeoff(self, altitude_m: float) -> None:
        self.commands.append("takeoff")

    async def land(self) -> None:
        self.commands.append("land")
        self.state = self.state.replace(landed=True, in_air=False, armed=False)

    async def hold(self) -> None:
        self.commands.append("hold")

    async def start_offboard(self) -> None:
        self.commands.append("offboard")

    def send_setpoint(self, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
                      acc_ned_m_s2: Sequence[float], yaw_rad: float) -> None:
        self.commands.append("setpoint")


class Events:
    def __init__(self) -> None:
        self.log: list[tuple[str, dict[str, Any]]] = []

    def __call__(self, name: str, /, **fields: Any) -> None:
        self.log.append((name, fields))

    def named(self, name: str) -> list[dict[str, Any]]:
        return [f for n, f in self.log if n == name]


def never(planning: PlanningContext) -> asyncio.Future[int]:
    """A planner that never answers in time (its future is never set)."""
    return asyncio.get_running_loop().create_future()


def answers(pick: Callable[[PlanningContext], int]) -> Callable[[PlanningContext], asyncio.Future[int]]:
    """A planner whose answer is ready at once."""
    def ask(planning: PlanningContext) -> asyncio.Future[int]:
        fut: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        fut.set_result(pick(planning))
        return fut
    return ask


def fails(planning: PlanningContext) -> asyncio.Future[int]:
    fut: asyncio.Future[int] = asyncio.get_running_loop().create_future()
    fut.set_exception(RuntimeError("planner bug"))
    return fut


@pytest.fixture(scope="module")
def assets(tmp_path_factory: pytest.TempPathFactory) -> MissionAssets:
    return small_assets(Path(tmp_path_factory.mktemp("flight_logic")))


class Rig:
    """The real core, schedule and phases around a fake link, in a given mission state."""

    def __init__(self, assets: MissionAssets, ask: Callable[[PlanningContext], asyncio.Future[int]],
                 state: MissionState = S.TRANSIT, link: FakeLink | None = None) -> None:
        self.link = link or FakeLink()
        self.events = Events()
        self.interrupts = InterruptChannel()
        self.tasks = TaskGroup(grace_s=1.0)
        self.core = MissionCore.fresh(assets)
        self.ctx = FlightContext(self.link, self.core, assets.config, self.events, self.tasks,
                                 self.interrupts)
        self.streamer = SetpointStreamer(Geofence.around(assets.grid, 10.0))
        self.flight = FlightController(self.ctx, ask, self.streamer, GapStats())
        path = (S.PREFLIGHT, S.ARMING, S.TAKING_OFF, S.STARTING_OFFBOARD, S.TRANSIT, S.SEARCHING)
        for s in path[: path.index(state) + 1]:
            self.core.sm.to(s, "test", self.link.now_s)
        self.core.start_energy(0.0)
        here = np.zeros(2)
        self.start = start_node_ne_m(assets, here)
        self.flight.schedule.line(here, self.start, start_s=0.0)  # the transit: a finite end to plan against
        self.core.session.set_node(0, self.start)


def run(coro: Any) -> Any:
    return asyncio.run(coro)


# ------------------------------------------------------------------ deadline and fallback
def test_a_planner_past_the_deadline_gets_the_hover_fallback_and_its_late_answer_is_dropped(
    assets: MissionAssets,
) -> None:
    futures: list[asyncio.Future[int]] = []

    def slow(planning: PlanningContext) -> asyncio.Future[int]:
        futures.append(never(planning))
        return futures[-1]

    rig = Rig(assets, slow)
    deadline = rig.flight.schedule.end_s - PLAN_GUARD_S

    async def scenario() -> int | None:
        planning = rig.core.session.context()
        assert planning is not None
        action = await rig.flight.search.ask_planner(planning)
        futures[0].set_result(int(planning.valid_actions()[0]))  # the late answer arrives
        await asyncio.sleep(0)
        return action

    assert run(scenario()) is None
    assert rig.link.now_s == pytest.approx(deadline)  # waited exactly until the deadline
    assert rig.flight.stats.planner_late == 1 and rig.core.session.decisions == 0
    (fallback,) = rig.events.named("fallback")
    assert fallback["why"] == "planner missed the deadline" and fallback["brake_edge"] == -1  # at hover
    tail = rig.flight.schedule.tail
    assert tail is not None
    idx, t0, seg = tail
    assert isinstance(seg, HoldSegment) and seg.duration_s == FALLBACK_HOLD_S
    assert t0 == pytest.approx(deadline + PLAN_GUARD_S)  # starts when the transit ends: no gap
    assert rig.core.intake.segment_of(t0 + 0.01) == idx  # detections then fall in the fallback's segment
    transit_j = float(line_energy_j(float(np.linalg.norm(rig.start)), assets.config.energy.return_speed_m_s,
                                    assets.config.energy.return_accel_m_s2, rig.core.monitor.power))
    hover_j = rig.core.monitor.power.hover_w * FALLBACK_HOLD_S
    assert rig.core.monitor.predicted_j == pytest.approx(transit_j + hover_j)  # both charged, once


def test_an_answer_in_time_is_committed_and_scheduled_after_the_current_segment(
    assets: MissionAssets,
) -> None:
    rig = Rig(assets, answers(lambda p: int(p.valid_actions()[0])))
    end = rig.flight.schedule.end_s

    async def scenario() -> None:
        planning = rig.core.session.context()
        assert planning is not None
        await rig.flight.search.decide(planning)

    run(scenario())
    (decision,) = rig.events.named("decision")
    assert decision["number"] == 0 and decision["t_start_s"] == end and rig.core.session.decisions == 1
    assert rig.flight.stats.planner_late == 0 and len(rig.flight.stats.planner_wall_s) == 1
    assert not rig.events.named("fallback")


def test_the_fallback_off_hover_is_the_brake_edge_committed_as_a_decision(assets: MissionAssets) -> None:
    lattice, table = assets.lattice, assets.table

    def moving(p: PlanningContext) -> int:
        return next(int(a) for a in p.valid_actions()
                    if int(lattice.edge_to[table.action_table[p.vertex, a]]) != 0)

    asks = [answers(moving), never]
    rig = Rig(assets, lambda p: asks.pop(0)(p))

    async def scenario() -> None:
        for _ in range(2):
            planning = rig.core.session.context()
            assert planning is not None
            await rig.flight.search.decide(planning)

    run(scenario())
    (fallback,) = rig.events.named("fallback")
    assert fallback["brake_edge"] >= 0 and rig.core.session.decisions == 2  # the brake counts as one
    assert rig.flight.schedule.tail_vertex == 0 and rig.core.session.vertex == 0  # braked to hover


def test_a_planner_that_never_keeps_up_ends_the_search_after_the_guard(assets: MissionAssets) -> None:
    rig = Rig(assets, never)
    outcome, why = run(rig.flight.search.run())
    assert outcome is MissionOutcome.FAILED and f"{MAX_CONSECUTIVE_LATE} deadlines in a row" in why
    assert rig.flight.stats.planner_late == MAX_CONSECUTIVE_LATE and rig.core.session.decisions == 0
    assert len(rig.events.named("fallback")) == MAX_CONSECUTIVE_LATE
    assert rig.flight.search.stop_reason() == (outcome, why)  # a re-assessment sees it too


def test_a_failing_planner_is_given_up_after_three_errors(assets: MissionAssets) -> None:
    rig = Rig(assets, fails)
    outcome, why = run(rig.flight.search.run())
    assert outcome is MissionOutcome.FAILED and why == "planner failed 3 times: planner bug"
    assert len(rig.events.named("planner_error")) == 3 and rig.flight.stats.planner_errors == 3


def test_an_invalid_answer_flies_the_fallback(assets: MissionAssets) -> None:
    rig = Rig(assets, answers(lambda p: -1))

    async def scenario() -> None:
        planning = rig.core.session.context()
        assert planning is not None
        await rig.flight.search.decide(planning)

    run(scenario())
    (fallback,) = rig.events.named("fallback")
    assert "not a valid action" in fallback["why"] and rig.core.session.decisions == 0


def test_an_operator_stop_ends_the_search_before_the_planner_is_asked(assets: MissionAssets) -> None:
    asked: list[PlanningContext] = []
    rig = Rig(assets, lambda p: asked.append(p) or never(p))  # type: ignore[func-returns-value]
    rig.interrupts.raise_(Interrupt.OPERATOR_STOP)
    outcome, _ = run(rig.flight.search.run())
    assert outcome is MissionOutcome.ABORTED_BY_OPERATOR and not asked
    assert rig.core.sm.state is S.SEARCHING and rig.core.search_started


# ------------------------------------------------------------------ the segment schedule
def test_replacing_the_queue_withdraws_the_dropped_segments_from_the_intake(assets: MissionAssets) -> None:
    rig = Rig(assets, never)
    schedule, intake = rig.flight.schedule, rig.core.intake
    first, _ = schedule.line(rig.start, (0.0, 0.0))  # queued after the transit
    assert intake.segment_of(schedule.end_s - 0.01) == first
    idx, t0 = schedule.line((1.0, 1.0), (0.0, 0.0), start_s=1.0, replace=True)
    assert intake.segment_of(t0 + 0.01) == idx and intake.segment_of(1e6) == idx  # `first` is gone


# ------------------------------------------------------------------ interrupts
def test_the_channel_keeps_an_interrupt_raised_while_nobody_waited() -> None:
    async def scenario() -> tuple[Interrupt, Interrupt]:
        ch = InterruptChannel()
        ch.raise_(Interrupt.BATTERY_CRITICAL)
        assert not ch.raise_(Interrupt.BATTERY_CRITICAL)  # once
        first = await ch.wait_for(AIRBORNE_STOPS)
        ch.raise_(Interrupt.LINK_LOST)  # raised with the battery still raised: acted on first
        return first, await ch.wait_for(AIRBORNE_STOPS)

    assert run(scenario()) == (Interrupt.BATTERY_CRITICAL, Interrupt.LINK_LOST)


def test_a_link_loss_withdrawn_by_link_back_is_not_acted_on() -> None:
    async def scenario() -> Interrupt:
        ch = InterruptChannel()
        ch.raise_(Interrupt.LINK_LOST)
        ch.raise_(Interrupt.LINK_BACK)  # still on the queue, but withdrawn
        assert not ch.is_raised(Interrupt.LINK_LOST)
        waiter = asyncio.ensure_future(ch.wait_for(AIRBORNE_STOPS))
        await asyncio.sleep(0)
        assert not waiter.done()
        ch.raise_(Interrupt.OFFBOARD_LOST)
        return await waiter

    assert run(scenario()) is Interrupt.OFFBOARD_LOST
    assert link_interrupt(LinkEvent.LOST) is Interrupt.LINK_LOST
    assert link_interrupt(LinkEvent.RECONNECTED) is Interrupt.LINK_BACK
    assert link_interrupt(LinkEvent.CONNECTED) is None


def test_the_telemetry_watch_raises_the_battery_once_and_the_mode_after_two_passes() -> None:
    watch = TelemetryWatch()
    none: frozenset[Interrupt] = frozenset()
    assert watch.check(S.TAKING_OFF, True, True, ModeKind.PILOT, none) == [Interrupt.BATTERY_CRITICAL]
    raised = frozenset({Interrupt.BATTERY_CRITICAL})
    assert watch.check(S.TAKING_OFF, True, True, ModeKind.PILOT, raised) == []
    assert watch.check(S.PREFLIGHT, False, True, ModeKind.PILOT, none) == []  # on the ground: not critical
    assert watch.check(S.SEARCHING, True, False, ModeKind.HOLD, none) == []  # one pass out of our mode
    assert watch.check(S.SEARCHING, True, False, ModeKind.HOLD, none) == [Interrupt.OFFBOARD_LOST]
    assert watch.check(S.SEARCHING, True, False, ModeKind.HOLD, none) == []  # the third pass: once
    watch.check(S.SEARCHING, True, False, ModeKind.OURS, none)  # ours again: the count restarts
    assert watch.check(S.SEARCHING, True, False, ModeKind.PILOT, none) == []


def test_signals_stop_then_force() -> None:
    async def scenario() -> list[frozenset[Interrupt]]:
        life = Lifecycle(InterruptChannel(), grace_s=1.0)
        seen = []
        for sig in (signal.SIGTERM, signal.SIGTERM, signal.SIGINT):
            life.on_signal(sig)
            seen.append(life.interrupts.raised)
        return seen

    stop, again, force = run(scenario())
    assert stop == again == {Interrupt.OPERATOR_STOP}  # a second SIGTERM does not force
    assert force == {Interrupt.OPERATOR_STOP, Interrupt.FORCED_STOP}


def test_an_interrupt_cancels_the_airborne_task_and_names_itself(assets: MissionAssets) -> None:
    rig = Rig(assets, never)
    flown: list[str] = []

    async def airborne() -> None:
        flown.append("started")
        await asyncio.Event().wait()

    async def scenario() -> Interrupt | None:
        rig.tasks.spawn(asyncio.Event().wait(), "stream")
        sup = asyncio.ensure_future(rig.flight.supervised(airborne()))
        await asyncio.sleep(0)
        rig.interrupts.raise_(Interrupt.OPERATOR_STOP)  # not an airborne stop
        await asyncio.sleep(0)
        assert not sup.done()
        rig.interrupts.raise_(Interrupt.LINK_LOST)
        return await sup

    assert run(scenario()) is Interrupt.LINK_LOST
    assert flown == ["started"] and rig.tasks.names() == []  # airborne and stream cancelled


def test_an_airborne_task_that_ends_is_not_an_interrupt(assets: MissionAssets) -> None:
    rig = Rig(assets, never)

    async def airborne() -> None:
        await asyncio.sleep(0)

    async def scenario() -> Interrupt | None:
        rig.interrupts.raise_(Interrupt.LINK_LOST)
        rig.interrupts.raise_(Interrupt.LINK_BACK)
        return await rig.flight.supervised(airborne())

    assert run(scenario()) is None


def test_link_back_resumes_the_search_and_a_critical_battery_lands_here(assets: MissionAssets) -> None:
    for battery_pct, expected in ((80.0, AirborneMode.RESUME), (1.0, None)):
        link = FakeLink(AIRBORNE.replace(battery_remaining_pct=battery_pct))
        rig = Rig(assets, never, state=S.SEARCHING, link=link)
        rig.interrupts.raise_(Interrupt.LINK_LOST)
        rig.interrupts.raise_(Interrupt.LINK_BACK)
        assert run(rig.flight.recovery.after_link_loss()) is expected
        targets = [t.target for t in rig.core.sm.transitions]
        (reassess,) = rig.events.named("reassess")
        if expected is AirborneMode.RESUME:
            assert targets[-2:] == [S.LINK_LOST, S.STARTING_OFFBOARD] and reassess["verdict"] == "resume"
        else:
            assert rig.core.sm.outcome is MissionOutcome.ABORTED_BATTERY_CRITICAL and "land" in link.commands
            assert targets[-4:] == [S.LINK_LOST, S.LANDING, S.DISARMING, S.DONE]


def test_a_forced_stop_tells_the_vehicle_to_hold(assets: MissionAssets) -> None:
    rig = Rig(assets, never, state=S.SEARCHING)

    async def airborne_forever(mode: AirborneMode) -> None:
        await asyncio.Event().wait()

    rig.flight._airborne = airborne_forever  # type: ignore[method-assign]  # the loop's reaction only
    rig.interrupts.raise_(Interrupt.FORCED_STOP)
    run(rig.flight._airborne_loop(AirborneMode.SEARCH))
    assert rig.link.commands == ["hold"] and rig.core.sm.outcome is MissionOutcome.ABORTED_BY_OPERATOR
    assert rig.core.sm.outcome_reason == "forced stop (second SIGINT): vehicle told to hold"


# ------------------------------------------------------------------ the core
def test_a_resumed_core_has_one_belief_and_continues_the_numbering(assets: MissionAssets) -> None:
    fresh = MissionCore.fresh(assets)
    fresh.belief.update_log_odds(np.array([[2, 3]]), np.array([1.5]))
    ckpt = Checkpoint(fresh.belief.copy(), assets.lattice.identity, 1234.0, 0, np.zeros(2),
                      np.array([[2, 3]]), np.array([7.0]), 5, 40.0)
    core = MissionCore.from_checkpoint(assets, ckpt, decisions_after=2)
    assert core.belief is ckpt.belief
    assert core.session.belief is core.belief and core.intake.belief is core.belief
    assert core.session.decisions == 7 and core.intake.found_at_s == {(2, 3): 7.0}
    assert core.carried_j(consumed_now_j=0.0) == 1234.0  # no battery baseline in it: the checkpoint's spend


# ------------------------------------------------------------------ taking over a flying vehicle
class FakeFence:
    """The mission-protocol client: home known, uploads and parameter writes recorded (or refused)."""

    def __init__(self, refuse: bool = False) -> None:
        self.home: tuple[float, float, float, tuple[float, float, float]] | None = (
            47.0, 8.0, 400.0, (0.0, 0.0, 0.0))
        self.refuse = refuse
        self.calls: list[str] = []

    async def set_param(self, name: str, value: int, *, bytewise: bool, param_type: int = 6,
                        timeout_s: float = 1.0, retries: int = 3) -> None:
        self.calls.append(f"{name}={value}")

    async def upload_fence(self, items: Sequence[Any], *, item_timeout_s: float = 1.5,
                           retries: int = 5) -> None:
        if self.refuse:
            raise MissionUploadError("fence refused (MAV_MISSION_NO_SPACE)")
        self.calls.append(f"fence of {len(items)} items")


def test_a_vehicle_taken_over_in_the_air_gets_the_geofence_too(assets: MissionAssets) -> None:
    for refuse in (False, True):
        rig = Rig(assets, never, state=S.PREFLIGHT)
        fence = FakeFence(refuse)
        flight = FlightController(rig.ctx, never, rig.streamer, GapStats(), fence)
        run(flight.take_over(AIRBORNE))
        assert rig.core.sm.state is S.STARTING_OFFBOARD and rig.core.sm.outcome is None  # flown on either way
        (event,) = rig.events.named("geofence")
        if refuse:
            assert event["uploaded"] is False and "NO_SPACE" in event["error"]
        else:
            assert event["uploaded"] is True and fence.calls[0] == "GF_ACTION=2"
            assert fence.calls[1].startswith("fence of") and "command 207" in rig.link.commands  # enabled
