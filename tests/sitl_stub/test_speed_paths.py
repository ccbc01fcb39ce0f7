"""The fast paths of the physics step give exactly what the general code gives (issue #23)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.energy import PowerModel
from sitl_stub import battery as bat
from sitl_stub.geofence import point_in_polygon
from sitl_stub.streams import TelemetryStreams, message_id


def test_scalar_flying_power_is_bit_identical_to_the_shared_power_model() -> None:
    model = PowerModel(hover_w=180.0, accel_w_per_m_s2=15.0, drag_w_per_m3_s3=0.4)
    rng = np.random.default_rng(7)
    for v, a in zip(rng.normal(0, 8, (2000, 3)), rng.normal(0, 4, (2000, 3)), strict=True):
        vel, acc = (float(v[0]), float(v[1]), float(v[2])), (float(a[0]), float(a[1]), float(a[2]))
        expected = float(model.power_w(vel, acc))
        assert bat.power_of(vel, acc, model, motors_on=True, on_ground=False) == expected


def _due_reference(interval_s: dict[str, float], next_s: dict[str, float], t_s: float) -> list[str]:
    """The plain walk over every stream (what due() did before its cache)."""
    out = []
    for name, interval in interval_s.items():
        if interval > 0 and t_s >= next_s[name]:
            out.append(name)
            nxt = next_s[name] + interval
            next_s[name] = nxt if nxt > t_s else t_s + interval
    return out


def test_due_streams_match_the_plain_walk_while_rates_change() -> None:
    streams = TelemetryStreams()
    intervals = dict(streams.interval_s)
    next_s = dict.fromkeys(intervals, 0.0)
    names = list(intervals)
    for step in range(1, 7000):
        t = step * 0.004
        if step % 700 == 0:  # a client changes a rate mid-flight: SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM
            name = names[(step // 700) % len(names)]
            if step % 2100 == 0:
                streams.set_group_rate_hz(name, 7.0)
            else:
                assert streams.set_interval_us(message_id(name), -1 if step % 1400 == 0 else 13_000) == ""
            intervals[name] = streams.interval_s[name]
        assert streams.due(t) == _due_reference(intervals, next_s, t), t


def test_intervals_change_only_through_the_methods_that_keep_the_cache() -> None:
    streams = TelemetryStreams()
    with pytest.raises(TypeError):
        streams.interval_s["HEARTBEAT"] = 0.5  # type: ignore[index]


def test_point_in_polygon_keeps_the_even_odd_rule_and_edges_inside() -> None:
    square = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
    assert point_in_polygon((5.0, 5.0), square)
    assert not point_in_polygon((15.0, 5.0), square)
    assert point_in_polygon((10.0, 5.0), square)  # on an edge
    assert point_in_polygon((0.0, 0.0), square)  # on a vertex
    assert not point_in_polygon((5.0, 5.0), ())
    notch = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (5.0, 2.0), (0.0, 10.0))  # concave
    assert not point_in_polygon((5.0, 8.0), notch)
    assert point_in_polygon((2.0, 2.0), notch)
    angles = [2 * math.pi * i / 64 for i in range(64)]
    circle = tuple((100 * math.cos(a), 100 * math.sin(a)) for a in angles)
    assert point_in_polygon((0.0, 0.0), circle)
    assert not point_in_polygon((0.0, 100.1), circle)
