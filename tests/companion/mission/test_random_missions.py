"""The randomised-mission benchmark in small: 20 lockstep missions (stub dynamics and battery, the daemon's
energy monitor and return logic) keep the reserve on the ground -- and a return that does not price the
landing does not, so the check can fail."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks.missions import (
    CHEAP_PLANNERS,
    AssetCache,
    LockstepFlight,
    ScalarPower,
    draw_missions,
    fly_mission,
    summarise,
)
from companion.core.energy import PowerModel


@pytest.fixture(scope="module")
def cache() -> AssetCache:
    return AssetCache()


@pytest.mark.slow
def test_twenty_random_missions_keep_the_reserve_on_the_ground(cache: AssetCache) -> None:
    specs = draw_missions(20, seed=21, planners=CHEAP_PLANNERS, cell_m=cache.cell_m)
    results = [fly_mission(s, cache) for s in specs]
    summary = summarise(results)
    assert summary["violations"] == 0, summary["violations_detail"]
    flown = [r for r in results if r.flown]
    assert len(flown) >= 15 and all(r.outcome == "returned" and r.decisions > 0 for r in flown)
    assert summary["left_over_reserve_j"]["min"] >= 0
    assert set(summary["planners"]) == set(CHEAP_PLANNERS) and summary["flown"] == len(flown)
    # the randomisation covers what it says: wind, gusts, capacity off by up to 10 %, homes off the area
    assert max(float(np.hypot(*s.wind_ned_m_s[:2])) for s in specs) > 3.0
    assert any(abs(s.capacity_wh / 40.0 - 1.0) > 0.05 for s in specs)
    assert any(s.origin_ne_m[0] > 0 or s.origin_ne_m[1] > 0 for s in specs)


def test_without_the_landing_priced_the_reserve_is_not_held_on_the_ground(cache: AssetCache) -> None:
    spec = dataclasses.replace(
        draw_missions(1, seed=3, planners=["lawnmower"], cell_m=cache.cell_m)[0],
        altitude_m=40.0, budget_j=25_000.0, reserve_j=4_000.0, wind_ned_m_s=(0.0, 0.0, 0.0),
        gust_sigma_m_s=0.0,
    )
    assets = cache.assets_for(spec)
    # the old return: no landing, no wind allowance, no margin (the reserve only over home)
    old = dataclasses.replace(assets.config.energy, return_margin=1.0, wind_margin_m_s=0.0)
    old_assets = dataclasses.replace(assets, config=dataclasses.replace(assets.config, energy=old))
    old_flight = LockstepFlight(spec, old_assets, cache.planner("lawnmower", old_assets, spec.seed))
    old_flight.monitor.landing_j = 0.0
    before = old_flight.fly()
    after = fly_mission(spec, cache)
    assert before.violation and before.left_at_touchdown_j < spec.reserve_j  # what the demo did
    assert not after.violation and after.left_at_touchdown_j >= spec.reserve_j


def test_scalar_power_is_the_shared_power_model() -> None:
    model = PowerModel()
    scalar = ScalarPower(model.hover_w, model.accel_w_per_m_s2, model.drag_w_per_m3_s3)
    rng = np.random.default_rng(0)
    for v, a in zip(rng.normal(0, 5, (20, 3)), rng.normal(0, 3, (20, 3)), strict=True):
        assert scalar.power_w(tuple(v), tuple(a)) == pytest.approx(float(model.power_w(v, a)), rel=1e-12)


def test_a_pack_smaller_than_the_budget_lands_on_battery_critical_and_counts_as_a_violation(
    cache: AssetCache,
) -> None:
    spec = dataclasses.replace(
        draw_missions(1, seed=4, planners=["random"], cell_m=cache.cell_m)[0],
        budget_j=30_000.0, reserve_j=3_000.0, capacity_wh=5.0,  # 18 kJ: the budget is not in the pack
        rows=30, cols=30, origin_ne_m=(-5.0, -5.0), altitude_m=20.0,
    )
    result = fly_mission(spec, cache)
    assert result.outcome == "battery_critical" and result.violation
    assert result.pack_left_j <= 0.1 * 5.0 * 3600.0 + 200.0  # it landed at the critical 10 %, not later


def test_a_mission_whose_budget_cannot_cover_the_landing_is_refused_not_flown(cache: AssetCache) -> None:
    # mission 840 of the seed-0 run: 24.6 kJ, home 80 m from a 13 x 16-cell area, 40 m up, 6.1 kJ reserve:
    # flown, it had no primitive left after the transit and touched down 58 J under the reserve
    spec = dataclasses.replace(
        draw_missions(1, seed=0, planners=["greedy"], cell_m=cache.cell_m)[0],
        rows=13, cols=16, origin_ne_m=(36.45, -76.59), altitude_m=40.0, budget_j=24_585.0, reserve_j=6_136.0,
    )
    result = fly_mission(spec, cache)
    assert result.outcome == "refused" and not result.flown and not result.violation
