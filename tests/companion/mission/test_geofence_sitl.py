"""The autopilot's geofence holds the vehicle with the daemon dead: a real daemon uploads the search area
as the fence of the SITL stub before takeoff, is SIGKILLed mid-search, and a plain pymavlink client (a
rogue or confused ground station) then pushes the vehicle out of the area in offboard. The stub's fence
(the configured action: hold) must keep it inside the area grown by the margin.
"""

from __future__ import annotations

import errno
import json
import signal
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.mavlink.fence import no_fly_rectangles, plan_fence
from tests.companion.mission.mission_helpers import SMALL_GRID
from tests.companion.mission.sitl_fixtures import MissionRig, StatusWatcher

pytestmark = [pytest.mark.integration, pytest.mark.slow]
MARGIN_M = 12.0
TOLERANCE_M = 3.0  # the stop-point prediction and the hold controller's settling
PX4_OFFBOARD = 6  # PX4 custom main mode
OUR_SYSID, OUR_COMPID = 77, 190


def _listen_once_free(port: int, timeout_s: float = 10.0) -> mavutil.mavfile:
    """A ground station listening on the dead daemon's port. The daemon's sender process shares its
    socket and quits only once it reads the end of its command pipe (tens of ms, more under load):
    until then the port is still bound."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250,
                                              source_component=190)
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_fence_holds_vehicle_inside_after_sigkill(tmp_path: Path) -> None:
    mission = {
        "geofence": {"enabled": True, "margin_m": MARGIN_M, "action": "hold"},
        "mavlink": {"system_id": OUR_SYSID, "component_id": OUR_COMPID},  # not 245/191
    }
    with MissionRig(tmp_path, budget_j=60_000.0, mission=mission) as rig:
        watcher = StatusWatcher(rig.zenoh_port)
        try:
            proc = rig.start_daemon()
            watcher.wait_for(lambda s: s.state == "searching" and s.decisions >= 1, 150, "searching")
        finally:
            watcher.close()
        ap = rig.server.sim.autopilot
        assert not ap.fence.empty and ap.fence_active(), "the daemon did not give the autopilot a fence"
        events = [json.loads(line) for line in (rig.log_dir / "mission.jsonl").read_text().splitlines()]
        (fence_event,) = [e for e in events if e["event"] == "geofence" and e.get("uploaded")]
        assert fence_event["param"] == "GF_ACTION=2" and fence_event["exclusions"] == len(
            no_fly_rectangles(rig.world.no_fly))
        proc.send_signal(signal.SIGKILL)  # no shutdown at all: the autopilot is on its own
        proc.wait(30)
        # the daemon's own frames in its tlog (flushed once a second: the kill may cut the last second off,
        # so only the preflight's frames are certain to be there) carry the mission file's ids
        tlog = mavutil.mavlink_connection(str(rig.log_dir / "flight.tlog"))
        kinds, ids = set(), set()
        while (m := tlog.recv_match()) is not None:
            if m.get_srcSystem() != 1:  # the vehicle is system 1
                kinds.add(m.get_type())
                ids.add((m.get_srcSystem(), m.get_srcComponent()))
        tlog.close()
        assert {"HEARTBEAT", "COMMAND_LONG", "PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT"} <= kinds, kinds
        assert ids == {(OUR_SYSID, OUR_COMPID)}, ids

        gcs = _listen_once_free(rig.mav_port)
        try:
            assert gcs.wait_heartbeat(timeout=10) is not None
            far_north_m = 400.0
            outside = (far_north_m, 0.0, -10.0)
            ts, tc = gcs.target_system, gcs.target_component
            worst_m = 0.0
            deadline = time.monotonic() + 12.0
            commanded = False
            breaches_before = ap.fence_breaches
            while time.monotonic() < deadline:
                gcs.mav.set_position_target_local_ned_send(
                    0, ts, tc, 1, 0x0DF8, *outside, 0, 0, 0, 0, 0, 0, 0, 0
                )
                if not commanded and time.monotonic() > deadline - 10.0:
                    gcs.mav.command_long_send(ts, tc, 176, 0, 1, PX4_OFFBOARD, 0, 0, 0, 0, 0)
                    commanded = True
                n, e, _ = rig.server.sim.vehicle.pos_ned_m
                worst_m = max(worst_m, n)
                assert plan_fence(SMALL_GRID, MARGIN_M + TOLERANCE_M, (0.0, 0.0)).contains((n, e)), (n, e)
                time.sleep(0.02)
                while gcs.recv_match(blocking=False) is not None:
                    pass
        finally:
            gcs.close()
        assert ap.fence_breaches > breaches_before, "the push never reached the fence"
        north_edge_m = SMALL_GRID.origin_ne_m[0] + SMALL_GRID.size_m[0] + MARGIN_M
        print(f"geofence: pushed towards {far_north_m:.0f} m north with the daemon dead; the vehicle stopped "
              f"at {worst_m:.1f} m north (fence edge {north_edge_m:.1f} m), {ap.fence_breaches} breach(es)")
