"""Segments and the setpoint streamer: continuity across primitives, holding, geofence, yaw, gaps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.energy import PowerModel
from companion.mission.config.mission_config import SHIPPED_LATTICES
from companion.mission.core.trajectory import EdgeSegment, HoldSegment, LineSegment, line_energy_j
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer
from primitives.lattice import Lattice
from tests.companion.mission.mission_helpers import SMALL_GRID

LATTICE = Lattice.load(SHIPPED_LATTICES / "agile.json")


def test_line_segment_profile_and_energy() -> None:
    seg = LineSegment((0.0, 0.0), (30.0, 40.0), -10.0, speed_m_s=4.0, accel_m_s2=2.0)
    assert seg.distance_m == pytest.approx(50.0)
    t = np.linspace(0.0, seg.duration_s, 2001)
    states = [seg.state_at(x) for x in t]
    pos = np.array([s.pos_ned_m for s in states])
    vel = np.array([s.vel_ned_m_s for s in states])
    acc = np.array([s.acc_ned_m_s2 for s in states])
    assert np.allclose(pos[0], [0, 0, -10]) and np.allclose(pos[-1], [30, 40, -10])
    assert np.linalg.norm(vel, axis=1).max() == pytest.approx(4.0)
    assert np.allclose(vel[0], 0) and np.allclose(vel[-1], 0)
    # velocity is the derivative of position (trapezoid rule over the samples)
    assert np.allclose(
        np.cumsum(np.diff(t)[:, None] * 0.5 * (vel[1:] + vel[:-1]), axis=0)[-1], [30, 40, 0], atol=1e-3
    )
    numeric = np.trapezoid(PowerModel().power_w(vel, acc), t)
    assert float(line_energy_j(50.0, 4.0, 2.0, PowerModel())) == pytest.approx(numeric, rel=1e-3)
    # too short to reach cruise speed: triangular profile, still rest to rest
    short = LineSegment((0.0, 0.0), (1.0, 0.0), -10.0, 4.0, 2.0)
    assert short.duration_s == pytest.approx(2 * math.sqrt(1.0 / 2.0))
    assert float(line_energy_j(0.0, 4.0, 2.0, PowerModel())) == 0.0


def test_edge_segment_follows_the_lattice_from_its_node() -> None:
    edge = int(LATTICE.edges_from(0)[3])
    seg = EdgeSegment(LATTICE, edge, (2.0, 3.0), -15.0)
    p, v, _, _ = LATTICE.evaluate(edge, np.array([0.0, seg.duration_s / 2, seg.duration_s]))
    mid = seg.state_at(seg.duration_s / 2)
    assert np.allclose(mid.pos_ned_m[:2], np.array([2.0, 3.0]) + p[0, 1]) and mid.pos_ned_m[2] == -15.0
    assert np.allclose(mid.vel_ned_m_s[:2], v[0, 1]) and mid.vel_ned_m_s[2] == 0.0
    assert np.allclose(seg.end_ne_m, np.array([2.0, 3.0]) + LATTICE.displacement_m(edge)[0])
    assert np.allclose(seg.state_at(seg.duration_s + 5).pos_ned_m[:2], seg.end_ne_m)


def _chain(n: int) -> list[int]:
    """n consecutive edges from vertex 0 (each leaves the vertex the previous one ends at)."""
    edges, v = [], 0
    for k in range(n):
        out = LATTICE.edges_from(v)
        e = int(out[(7 * k) % out.size])
        edges.append(e)
        v = int(LATTICE.edge_to[e])
    return edges


def test_back_to_back_primitives_are_continuous() -> None:
    fence = Geofence((-1e3, -1e3), (1e3, 1e3))
    s = SetpointStreamer(fence)
    pos = np.zeros(2)
    for k, e in enumerate(_chain(4)):
        s.push(EdgeSegment(LATTICE, e, pos, -10.0), start_s=100.0 if k == 0 else None)
        pos = pos + LATTICE.displacement_m(e)[0]
    assert s.pending() == 4
    t = np.arange(100.0, s.end_s, 0.02)
    sps = [s.setpoint_at(x) for x in t]
    p = np.array([sp.pos_ned_m for sp in sps])
    v = np.array([sp.vel_ned_m_s for sp in sps])
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) < 5.0 * 0.02 * 1.5  # no jumps (v_max 5 m/s)
    assert np.max(np.linalg.norm(np.diff(v, axis=0), axis=1)) < 5.0 * 0.02 * 1.5  # no velocity steps
    assert [sp.segment for sp in sps][:1] == [0] and sps[-1].segment == 3
    assert s.starved_s == 0.0 and s.clamps == 0


def test_running_dry_holds_at_rest_and_counts_the_time() -> None:
    s = SetpointStreamer(Geofence((-1e3, -1e3), (1e3, 1e3)))
    e = _chain(1)[0]
    s.push(EdgeSegment(LATTICE, e, (0.0, 0.0), -10.0), start_s=0.0)
    end = s.end_s
    s.setpoint_at(end - 0.01)
    late = s.setpoint_at(end + 0.5)
    assert late.segment == -1 and np.allclose(late.vel_ned_m_s, 0) and np.allclose(late.acc_ned_m_s2, 0)
    s.setpoint_at(end + 1.0)
    assert s.starved_s == pytest.approx(0.5)


def test_geofence_clamps_and_zeroes_outward_feed_forward() -> None:
    fence = Geofence.around(SMALL_GRID, margin_m=2.0)
    assert fence.lo_ne_m == (-7.0, -7.0) and fence.hi_ne_m == (27.0, 27.0)
    s = SetpointStreamer(fence)
    s.push(LineSegment((0.0, 0.0), (60.0, 0.0), -10.0, 4.0, 2.0), start_s=0.0)
    sps = [s.setpoint_at(t) for t in np.arange(0.0, 20.0, 0.1)]
    north = np.array([sp.pos_ned_m[0] for sp in sps])
    assert north.max() == 27.0 and s.clamps > 0
    clamped = [sp for sp in sps if sp.clamped]
    assert all(sp.vel_ned_m_s[0] == 0.0 and sp.acc_ned_m_s2[0] == 0.0 for sp in clamped)
    assert s.last_clamp is not None and fence.contains(s.last_clamp[1][:2])


def test_fence_includes_home_outside_the_area() -> None:
    fence = Geofence.around(SMALL_GRID, 0.0, home_ne_m=(-40.0, 10.0))
    assert fence.contains((-40.0, 10.0)) and fence.lo_ne_m[0] == -40.0


def test_yaw_modes() -> None:
    s = SetpointStreamer(Geofence((-1e3, -1e3), (1e3, 1e3)), yaw_mode="velocity", yaw_rad=0.3)
    s.push(HoldSegment((0.0, 0.0), -10.0, 1.0), start_s=0.0)
    s.push(LineSegment((0.0, 0.0), (0.0, 20.0), -10.0, 4.0, 2.0))
    assert s.setpoint_at(0.5).yaw_rad == 0.3  # hovering: keeps the last heading
    assert s.setpoint_at(4.0).yaw_rad == pytest.approx(math.pi / 2)  # flying east
    with pytest.raises(ValueError, match="yaw_mode"):
        SetpointStreamer(Geofence((0, 0), (1, 1)), yaw_mode="spin")


def test_schedule_errors() -> None:
    s = SetpointStreamer(Geofence((0, 0), (1, 1)))
    with pytest.raises(ValueError, match="start time"):
        s.push(HoldSegment((0, 0), -1.0))
    with pytest.raises(ValueError, match="no segment"):
        s.setpoint_at(0.0)
    s.push(HoldSegment((0, 0), -1.0), start_s=0.0)
    with pytest.raises(ValueError, match="never ends"):
        s.push(HoldSegment((0, 0), -1.0))


def test_gap_stats_per_run() -> None:
    g = GapStats()
    for t in (0.0, 0.02, 0.04, 0.2):
        g.sent_at(t)
    g.start_run()  # a new streaming run: the silence before it is not a gap
    g.sent_at(10.0)
    g.sent_at(10.02)
    out = g.summary()
    assert out["sent"] == 6 and out["max_gap_s"] == pytest.approx(0.16) and out["max_gap_at_vehicle_s"] == 0.2
    assert math.isnan(GapStats().summary()["max_gap_s"])


def test_peek_gives_what_setpoint_at_will_and_changes_nothing() -> None:
    s = SetpointStreamer(Geofence((-5.0, -50.0), (50.0, 50.0)), yaw_mode="velocity", yaw_rad=1.0)
    s.push(LineSegment((0.0, 0.0), (-20.0, 0.0), -10.0, 4.0, 2.0), start_s=0.0)  # leaves the fence (north -5)
    s.push(HoldSegment((-20.0, 0.0), -10.0))
    rev = s.revision
    times = np.arange(0.0, 12.0, 0.02)  # through the clamp and into the hold
    yaw = None
    peeked = []
    for t in times:
        sp = s.peek(float(t), yaw)
        yaw = sp.yaw_rad
        peeked.append(sp)
    assert (s.clamps, s.starved_s, s.current, s.pending()) == (0, 0.0, None, 2)  # nothing moved
    for t, p in zip(times, peeked, strict=True):
        q = s.setpoint_at(float(t))
        assert np.array_equal(p.pos_ned_m, q.pos_ned_m) and np.array_equal(p.vel_ned_m_s, q.vel_ned_m_s)
        assert (p.yaw_rad, p.clamped, p.segment) == (q.yaw_rad, q.clamped, q.segment)
    assert s.clamps > 0 and s.revision == rev
    s.push(HoldSegment((0.0, 0.0), -10.0), start_s=20.0)
    s.clear()
    assert s.revision == rev + 2
