"""A MAVSDK ground station (system 255) beside the daemon during a search, through a MAVLink router.

As on a vehicle with mavlink-router: the SITL stub has one link, to a router (``UdpRouter``)
that fans every vehicle frame out to the daemon and to a MAVSDK 4.x ground station and every
client frame to the vehicle and the other client. The ground station connects mid-search,
follows the telemetry, downloads the mission and fence lists (the daemon's uploaded fence) and
heartbeats all along (PX4 and ArduPilot flavours); then it only watches, commands RTL, or a hold:

* watching changes nothing: the mission ends normally (exit 0), one link event (connected), the
  ground station's frames counted as ``foreign`` and never followed;
* RTL is the autopilot's own return: the daemon stands back (outcome ``taken_over``, exit 1), the
  vehicle lands at home, no setpoint is sent after the switch is seen; a land likewise, where it is;
* a hold (PX4 AUTO.LOITER, ArduPilot BRAKE) is what an offboard-loss failsafe does, and the README's
  rule is that a hold is taken back: the daemon retakes the vehicle and finishes the mission (exit 0).
"""

from __future__ import annotations

import asyncio
import json
import socket
import threading
from collections.abc import Awaitable, Callable, Iterator
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest

from companion.mission.outputs.mission_log import read_log
from tests.companion.mission.sitl_fixtures import DAEMON_WALL_TIMEOUT_S, MissionRig, StatusWatcher
from tests.conftest import free_port

pytest.importorskip("mavsdk")
pytestmark = [pytest.mark.integration, pytest.mark.slow]

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER: MAVSDK's ground-station component
FENCE_VERTEX_INCLUSION = 5001  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
RTL_MODE = {"px4": "AUTO.RTL", "ardupilot": "RTL"}  # what MAVSDK's return_to_launch() switches to
LAND_MODE = {"px4": "AUTO.LAND", "ardupilot": "LAND"}  # ... its land()
HOLD_MODE = {"px4": "AUTO.LOITER", "ardupilot": "BRAKE"}  # ... and its hold() (the stub's Copter)
T = TypeVar("T")


class GroundStation:
    """MAVSDK 4.x configured as a ground station (sysid 255) on its own asyncio loop in a thread."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name="mavsdk-gcs", daemon=True)
        self._thread.start()
        self.mavsdk: Any = None
        self.system: Any = None
        self.modes: list[str] = []
        self._watch: Future[None] | None = None

    def call(self, make: Callable[[], Awaitable[T]], timeout_s: float = 30.0) -> T:
        async def run() -> T:
            return await make()

        return asyncio.run_coroutine_threadsafe(run(), self.loop).result(timeout_s)

    def connect(self) -> None:
        async def go() -> None:
            from mavsdk.asyncio import Configuration, Mavsdk

            config = Configuration.create_manual(GCS_SYSTEM_ID, GCS_COMPONENT_ID, True)
            self.mavsdk = Mavsdk(config)
            await self.mavsdk.__aenter__()
            await self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
            self.system = await self.mavsdk.first_autopilot(timeout_s=20.0)
            assert self.system is not None, "MAVSDK found no autopilot through the router"

        self.call(go)
        self._watch = asyncio.run_coroutine_threadsafe(self._follow_modes(), self.loop)

    async def _follow_modes(self) -> None:
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        async for mode in TelemetryAsync(self.system).subscribe_flight_mode():
            name = str(getattr(mode, "name", mode))
            if not self.modes or self.modes[-1] != name:
                self.modes.append(name)

    def positions(self, n: int) -> list[Any]:
        async def go() -> list[Any]:
            from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

            got: list[Any] = []
            async for pos in TelemetryAsync(self.system).subscribe_position():
                got.append(pos)
                if len(got) >= n:
                    return got
            return got

        return self.call(go)

    def lists(self) -> tuple[list[Any], list[Any]]:
        """(mission items, fence items) downloaded from the vehicle."""

        async def go() -> tuple[list[Any], list[Any]]:
            from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

            raw = MissionRawAsync(self.system)
            return list(await raw.download_mission()), list(await raw.download_geofence())

        return self.call(go)

    def action(self, name: str) -> None:
        async def go() -> None:
            from mavsdk.asyncio.plugins.action import ActionAsync

            await getattr(ActionAsync(self.system), name)()

        self.call(go)

    def close(self) -> None:
        if self._watch is not None:
            self._watch.cancel()

        async def go() -> None:
            if self.mavsdk is not None:
                await self.mavsdk.__aexit__(None, None, None)

        try:
            self.call(go, 15.0)
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(5)
            self.loop.close()


@pytest.fixture(params=["px4", "ardupilot"])
def rig(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[MissionRig]:
    gcs_port = free_port(socket.SOCK_DGRAM)
    # budget: enough search after the ground station's downloads for a hold to be taken back and searched on
    sitl = {"autopilot": request.param}
    with MissionRig(tmp_path, gcs_port=gcs_port, budget_j=24_000.0, sitl=sitl) as r:
        yield r


def _fly_with_gcs(rig: MissionRig, act: str | None) -> tuple[Any, str, dict[str, Any], GroundStation]:
    """Search; connect the ground station; check telemetry and lists; then act (an Action method)."""
    assert rig.router is not None
    gcs_port = next(p for p in rig.router.clients if p != rig.mav_port)
    watcher = StatusWatcher(rig.zenoh_port)
    gcs = GroundStation(gcs_port)
    try:
        proc = rig.start_daemon()
        watcher.wait_for(lambda s: s.state == "searching" and s.decisions >= 2, 120, "searching")
        gcs.connect()
        positions = gcs.positions(3)
        assert all(abs(p.relative_altitude_m - 10.0) < 3.0 for p in positions), positions
        mission_items, fence_items = gcs.lists()
        # the daemon flies offboard: no autopilot mission (ArduPilot always serves home as item 0)
        home_only = [(0, 16)] if rig.config.autopilot == "ardupilot" else []
        assert [(m.seq, m.command) for m in mission_items] == home_only
        assert any(f.command == FENCE_VERTEX_INCLUSION for f in fence_items), fence_items
        assert len(fence_items) == len(rig.server.sim.protocol.mission.lists[1])  # MAV_MISSION_TYPE_FENCE
        watcher.wait_for(lambda s: s.state == "searching", 60, "still searching after the downloads")
        if act is not None:
            gcs.action(act)
        stdout, _ = proc.communicate(timeout=DAEMON_WALL_TIMEOUT_S)
    finally:
        watcher.close()
        gcs.close()
    report = json.loads((rig.log_dir / "report.json").read_text())
    return proc, stdout, report, gcs


def _link_untroubled(rig: MissionRig, report: dict[str, Any]) -> None:
    events = read_log(rig.log_dir / "mission.jsonl")
    assert [e["link_event"] for e in events if e["event"] == "link"] == ["connected"]
    link = report["link"]
    assert link["foreign"] > 0  # the ground station's heartbeats reached the daemon, counted, not followed
    assert link["vehicle_reboots"] == 0 and link["foreign_address"] == 0
    assert report["mission"]["autopilot"] == rig.config.autopilot
    senders = _tlog_senders(rig.log_dir / "flight.tlog")
    # the ground station spoke as system 255 and the daemon heard it (logged, counted as foreign)
    assert {"HEARTBEAT", "MISSION_REQUEST_LIST"} <= senders[(GCS_SYSTEM_ID, GCS_COMPONENT_ID)]
    assert set(senders) == {(1, 1), (GCS_SYSTEM_ID, GCS_COMPONENT_ID), (245, 191)}, set(senders)
    print(f"link counters {link}; router {rig.router.counts if rig.router else None}")


def _tlog_senders(path: Path) -> dict[tuple[int, int], set[str]]:
    """The message types in the daemon's tlog by (system, component) of the sender."""
    from pymavlink import mavutil

    tlog = mavutil.mavlink_connection(str(path))
    senders: dict[tuple[int, int], set[str]] = {}
    while (m := tlog.recv_match()) is not None:
        senders.setdefault((m.get_srcSystem(), m.get_srcComponent()), set()).add(m.get_type())
    tlog.close()
    return senders


def test_a_watching_ground_station_changes_nothing(rig: MissionRig) -> None:
    proc, out, report, _ = _fly_with_gcs(rig, None)
    assert proc.returncode == 0, out[-3000:]
    assert report["outcome"] in ("returned_on_reserve", "completed"), report["reason"]
    assert [t["to"] for t in report["transitions"]][-3:] == ["landing", "disarming", "done"]
    for said in ("autopilot changed", "clock went back", "switched to", "taken_over", "retaking"):
        assert said not in out, said
    _link_untroubled(rig, report)
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1 and status.failsafe == "none"


def _stood_back(rig: MissionRig, act: str, mode: str, gcs_mode: str) -> np.ndarray:
    """Fly, let the ground station act, check the daemon stood back; the vehicle's final N, E (m)."""
    proc, out, report, gcs = _fly_with_gcs(rig, act)
    assert proc.returncode == 1, out[-3000:]  # not the daemon's own landing
    assert report["outcome"] == "taken_over", report["reason"]
    assert f"({mode})" in report["reason"] and "landed the vehicle" in report["reason"], report["reason"]
    targets = [t["to"] for t in report["transitions"]]
    i = targets.index("offboard_lost")
    assert targets[i - 1] == "searching" and targets[i + 1 :] == ["disarming", "done"], targets
    assert gcs_mode in gcs.modes, gcs.modes
    _link_untroubled(rig, report)
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1
    events = read_log(rig.log_dir / "mission.jsonl")
    lost_t = next(e["t_vehicle_s"] for e in events if e["event"] == "offboard_lost")
    arrivals = np.asarray(rig.setpoint_arrivals_s)
    assert not np.any(arrivals > lost_t + 0.5)  # never took the vehicle back
    return np.asarray(status.vehicle.pos_ned_m[:2])


def test_rtl_from_the_ground_station_is_left_alone(rig: MissionRig) -> None:
    landed_ne = _stood_back(rig, "return_to_launch", RTL_MODE[rig.config.autopilot], "RETURN_TO_LAUNCH")
    assert np.hypot(*landed_ne) < 2.0  # landed at home


def test_land_from_the_ground_station_is_left_alone(rig: MissionRig) -> None:
    _stood_back(rig, "land", LAND_MODE[rig.config.autopilot], "LAND")


def test_a_hold_from_the_ground_station_is_taken_back(rig: MissionRig) -> None:
    proc, out, report, gcs = _fly_with_gcs(rig, "hold")
    assert proc.returncode == 0, out[-3000:]
    assert report["outcome"] in ("returned_on_reserve", "completed"), report["reason"]
    targets = [t["to"] for t in report["transitions"]]
    i = targets.index("offboard_lost")
    assert targets[i - 1] == "searching"
    assert targets[i + 1 : i + 4] == ["starting_offboard", "transit", "searching"], targets
    retake = report["transitions"][i + 1]["reason"]
    assert f"retaking control from {HOLD_MODE[rig.config.autopilot]}" in retake, retake
    assert targets[-3:] == ["landing", "disarming", "done"]
    assert "HOLD" in gcs.modes, gcs.modes
    _link_untroubled(rig, report)
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1
