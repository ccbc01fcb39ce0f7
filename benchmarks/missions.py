"""Randomised missions in lockstep: the energy left at touchdown and the reserve violations.

``python -m benchmarks.missions [--missions 1000] [--seed 0] [--planners ...] [--json out.json]``

Each mission is drawn at random: the search area (size, and where home is: the start point),
the altitude, the energy budget and reserve, the wind (steady, up to ``--max-wind``, and
Ornstein-Uhlenbeck gusts), the battery's capacity off the nominal one by up to +/-10 %, and the
planner (the cheap baselines by default; any registry name, the learned ones included, with
``--planners``). It is flown in a fast lockstep simulation with no sockets and no real time,
made of the real parts:

* the vehicle: the SITL stub's point-mass dynamics and tracking controller
  (``sitl_stub.dynamics.step``, wind and gusts), its battery (``sitl_stub.battery``, drained
  by the shared power model) and the autopilot's own takeoff and landing setpoints
  (``sitl_stub.pilot_tasks``); the battery is read as the daemon reads it: BATTERY_STATUS at
  ``BATTERY_HZ`` with the energy in hJ;
* the companion: the daemon's :class:`~companion.mission.core.energy_monitor.EnergyMonitor` and
  :class:`~companion.mission.core.search_loop.SearchSession` (the same valid-action rule with the
  return + landing + reserve, commits planned ``planning_lead_s`` ahead on the reading of that
  moment), the :class:`~companion.mission.flight.streamer.SetpointStreamer` and its segments, and the
  flight's sequence: arm, take off, ``monitor.sync()``, transit, search until no primitive is
  valid, brake, line home, settle, land, disarm.

The belief is updated once per primitive (a footprint of no-target readings with the sensor's
error rates), so the planners spread over the area as they would.

Reported: the distribution of the energy left at touchdown (budget minus the battery's own count
of the energy drawn since arming: min, p1, p5, p50), the same as the monitor saw it, the pack's
energy left, and the count of reserve violations (energy left at touchdown below the reserve, or
a mission that did not land at home), over the missions flown: a mission that ``companion run``
refuses before takeoff (``feasibility_problems``: the budget cannot cover the takeoff, the transit
there and back, one primitive, the landing and the reserve) is counted as refused, not flown.
The goal is 0 violations.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.belief import BeliefMap
from companion.core.energy import PowerModel
from companion.core.frames import GridSpec
from companion.mission.config.mission_config import mission_from_mapping
from companion.mission.core.assets import (
    MissionAssets,
    feasibility_problems,
    load_assets,
    make_planner,
    start_node_ne_m,
)
from companion.mission.core.energy_monitor import EnergyMonitor
from companion.mission.core.search_loop import SearchSession, StaleDecisionError
from companion.mission.core.trajectory import EdgeSegment, HoldSegment, LineSegment, State3, line_energy_j
from companion.mission.flight.streamer import Geofence, SetpointStreamer
from sitl_stub import battery as battery_mod
from sitl_stub import dynamics
from sitl_stub.autopilot_types import AutopilotConfig
from sitl_stub.battery import BatteryConfig
from sitl_stub.dynamics import DynamicsConfig, Setpoint, VehicleState, WindConfig
from sitl_stub.pilot_tasks import TaskTargets

CHEAP_PLANNERS = ("greedy", "coverage", "prioritised_coverage", "lawnmower", "random")
DT_S = 0.1  # lockstep step: one physics step per setpoint (the stub steps 0.004 s; --dt compares finer ones)
BATTERY_HZ = 2.0  # BATTERY_STATUS rate the daemon asks for
HOME_TOLERANCE_M, SETTLED_SPEED_M_S, SETTLE_LIMIT_S = 2.0, 0.5, 30.0  # the flight's _settle_home
TOUCHDOWN_READING_S = 1.0  # the flight reads the battery this long after the disarm
NOMINAL_PACK_WH = 40.0  # the pack the budgets are drawn against (its real capacity is off by +/-10 %)
MAX_FLIGHT_S = 3600.0
ALTITUDES_M = (15.0, 20.0, 25.0, 30.0, 35.0, 40.0)  # a few: the planners cache their patterns per footprint


class BatteryCriticalError(Exception):
    """The pack reached the mission's battery_critical_pct in flight."""


@dataclass(frozen=True)
class MissionSpec:
    """One randomised mission (units in the names)."""

    index: int
    planner: str
    rows: int
    cols: int
    origin_ne_m: tuple[float, float]
    altitude_m: float
    budget_j: float
    reserve_j: float
    wind_ned_m_s: tuple[float, float, float]
    gust_sigma_m_s: float
    capacity_wh: float
    seed: int


@dataclass(frozen=True)
class MissionResult:
    """What one mission did: outcome, decisions, and the energies at touchdown (J)."""

    spec: MissionSpec
    outcome: str
    decisions: int
    left_at_touchdown_j: float  # budget - the battery's own count since arming
    monitor_left_j: float  # budget - the monitor's spend, as the daemon reported it
    pack_left_j: float  # the pack's energy left
    landed_home_m: float  # distance from home at touchdown
    flight_s: float

    @property
    def flown(self) -> bool:
        return self.outcome != "refused"

    @property
    def violation(self) -> bool:
        return self.flown and (
            self.outcome != "returned"
            or self.left_at_touchdown_j < self.spec.reserve_j
            or self.landed_home_m > HOME_TOLERANCE_M
        )


def draw_missions(n: int, seed: int, planners: Sequence[str], cell_m: float,
                  max_wind_m_s: float = 8.0) -> list[MissionSpec]:
    """n random missions (see the module docstring), reproducible from seed."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        rows, cols = (int(x) for x in rng.integers(8, 31, size=2))
        size = np.array([rows, cols]) * cell_m
        # home anywhere from inside the area to 40 m outside it: the start point
        home = rng.uniform(-40.0, size + 40.0)
        origin = (float(-home[0]), float(-home[1]))
        altitude = float(rng.choice(ALTITUDES_M))
        budget = float(rng.uniform(0.15, 0.6) * NOMINAL_PACK_WH * 3600.0)
        reserve = float(rng.uniform(0.05, 0.25) * budget)
        speed, heading = rng.uniform(0.0, max_wind_m_s), rng.uniform(-math.pi, math.pi)
        wind = (float(speed * math.cos(heading)), float(speed * math.sin(heading)), 0.0)
        out.append(MissionSpec(
            k, str(planners[k % len(planners)]), rows, cols, origin, altitude, budget, reserve, wind,
            float(rng.uniform(0.0, 1.5)), float(NOMINAL_PACK_WH * rng.uniform(0.9, 1.1)),
            int(rng.integers(2**31)),
        ))
    return out


class AssetCache:
    """The lattice and edge table loaded once; per mission only the area, prior and energy differ."""

    def __init__(self, lattice: str = "agile") -> None:
        base = mission_from_mapping(
            {"area": {"origin_ne_m": [0.0, 0.0], "size_cells": [10, 10], "cell_m": 10.0 / 3.0},
             "altitude_m": 30.0, "prior": {"uniform": 0.3}, "lattice": lattice, "log_dir": "/tmp/unused"},
            base_dir=Path.cwd(),
        )
        self.base = load_assets(base)
        self.cell_m = float(self.base.grid.cell_m)
        self._planners: dict[str, Any] = {}

    def assets_for(self, spec: MissionSpec) -> MissionAssets:
        b = self.base
        energy = dataclasses.replace(b.config.energy, budget_j=spec.budget_j, reserve_j=spec.reserve_j)
        area = dataclasses.replace(
            b.config.area, origin_ne_m=spec.origin_ne_m, size_cells=(spec.rows, spec.cols)
        )
        config = dataclasses.replace(b.config, area=area, altitude_m=spec.altitude_m, energy=energy)
        grid = GridSpec((spec.rows, spec.cols), self.cell_m, spec.origin_ne_m)
        prior = np.full(grid.shape, 0.3)
        obstacles = np.zeros(grid.shape, dtype=bool)
        return dataclasses.replace(b, config=config, grid=grid, prior=prior, obstacles=obstacles)

    def planner(self, name: str, assets: MissionAssets, seed: int) -> Any:
        """The planner, one instance per altitude (the lookahead keeps the patterns of one footprint)."""
        key = f"{name}@{assets.config.altitude_m:g}"
        if key not in self._planners:
            chosen = dataclasses.replace(assets.config.planner, name=name)
            cfg = dataclasses.replace(assets.config, planner=chosen)
            self._planners[key] = make_planner(cfg, assets)
        planner = self._planners[key]
        planner.reset(seed)
        return planner


@dataclass(frozen=True)
class ScalarPower(PowerModel):
    """The shared power model evaluated on one (north, east, down) tuple in plain floats (numpy's norm
    on three numbers costs more than the vehicle's whole physics step); the same formula."""

    def power_w(self, vel_m_s: Any, acc_m_s2: Any) -> Any:
        v, a = vel_m_s, acc_m_s2
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        return (self.hover_w + self.accel_w_per_m_s2 * math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
                + self.drag_w_per_m3_s3 * speed**3)


class SampledEdge(EdgeSegment):
    """An EdgeSegment whose states at the lockstep's times are evaluated in one vectorised call when it
    is scheduled (the same lattice evaluation the streamer would make one sample at a time)."""

    def __init__(self, lattice: Any, edge_id: int, start_ne_m: Any, down_m: float, dt_s: float) -> None:
        super().__init__(lattice, edge_id, start_ne_m, down_m)
        self._cache: dict[int, State3] = {}
        self._dt_s = dt_s

    def schedule(self, start_s: float) -> None:
        dt = self._dt_s
        first = math.ceil(start_s / dt - 1e-6)
        steps = np.arange(first, math.floor((start_s + self.duration_s) / dt + 1e-6) + 2)
        tau = np.clip(steps * dt - start_s, 0.0, self.duration_s)
        p, v, a, _ = self.lattice.evaluate(self.edge_id, tau, clip=True)
        n, e = self.start_ne_m
        for k, step in enumerate(steps.tolist()):
            self._cache[step] = State3(
                np.array([n + p[0, k, 0], e + p[0, k, 1], self.down_m]),
                np.array([v[0, k, 0], v[0, k, 1], 0.0]),
                np.array([a[0, k, 0], a[0, k, 1], 0.0]),
            )
        self._start_s = start_s

    def state_at(self, t_s: float) -> State3:
        hit = self._cache.get(round((self._start_s + t_s) / self._dt_s)) if self._cache else None
        return hit if hit is not None else super().state_at(t_s)


class LockstepFlight:
    """One mission flown in lockstep (see the module docstring)."""

    def __init__(self, spec: MissionSpec, assets: MissionAssets, planner: Any, dt_s: float = DT_S) -> None:
        self.spec = spec
        self.dt_s = float(dt_s)
        self.assets = assets
        self.cfg = assets.config
        self.planner = planner
        self.rng = np.random.default_rng(spec.seed)
        self.dyn = DynamicsConfig()
        self.autopilot = AutopilotConfig()
        self.wind = WindConfig(spec.wind_ned_m_s, spec.gust_sigma_m_s, 4.0)
        self.pack = BatteryConfig(capacity_wh=spec.capacity_wh)
        pm = self.pack.power
        self.power = ScalarPower(pm.hover_w, pm.accel_w_per_m_s2, pm.drag_w_per_m3_s3)
        self.tasks = TaskTargets(self.autopilot)
        self.vehicle: VehicleState = dynamics.at_rest()
        self.battery = battery_mod.initial_state(self.pack)
        self.gust = (0.0, 0.0, 0.0)
        self.t_s = 0.0
        self._steps = 0
        self._normals: list[list[float]] = []
        self._normals_left = 0
        self.motors = False
        self.reading_j = 0.0  # the last BATTERY_STATUS energy, J (hJ resolution)
        self._next_reading_s = 0.0
        self.belief = BeliefMap(assets.grid, assets.prior, self.cfg.search.found_threshold, assets.obstacles)
        self.monitor = EnergyMonitor(
            self.cfg.energy, assets.table, assets.grid, altitude_m=self.cfg.altitude_m
        )
        self.session = SearchSession(assets, self.belief, self.monitor)
        self.streamer = SetpointStreamer(Geofence.around(assets.grid, self.cfg.stream.geofence_margin_m))
        self.down = -self.cfg.altitude_m
        self.footprint = assets.sensor.footprint(self.cfg.altitude_m, assets.grid.cell_m)

    # ------------------------------------------------------------------ the vehicle
    def _step(self, sp: Setpoint | None) -> None:
        """One physics step of the stub's dynamics, wind + gusts and battery; the battery read at 2 Hz."""
        dt = self.dt_s
        if self.wind.gust_sigma_m_s > 0:
            if self._normals_left == 0:
                self._normals = self.rng.standard_normal((256, 3)).tolist()
                self._normals_left = 256
            self._normals_left -= 1
            n = self._normals[self._normals_left]
            self.gust = dynamics.gust_step(self.gust, self.wind, dt, (n[0], n[1], n[2]))
        m = self.wind.mean_ned_m_s
        air = (m[0] + self.gust[0], m[1] + self.gust[1], m[2] + self.gust[2])
        self.vehicle = dynamics.step(self.vehicle, sp, dt, self.dyn, air)
        self._steps += 1
        self.t_s = self._steps * dt
        power = battery_mod.power_of(
            self.vehicle.vel_ned_m_s, self.vehicle.acc_ned_m_s2, self.power, self.motors,
            self.vehicle.on_ground,
        )
        self.battery = battery_mod.step(self.battery, power, dt, self.pack)
        if self.t_s >= self._next_reading_s:
            self.reading_j = math.floor(self.battery.energy_used_j / 100.0) * 100.0
            self._next_reading_s += 1.0 / BATTERY_HZ
            self.monitor.observe_battery(self.reading_j, self.t_s)
        if self.t_s > MAX_FLIGHT_S:
            raise RuntimeError(f"mission {self.spec.index} still flying after {MAX_FLIGHT_S} s")

    def _offboard_until(self, t_end_s: float) -> None:
        while self.t_s < t_end_s:
            if self.monitor.battery_critical(self.battery.remaining_pct):
                raise BatteryCriticalError(f"battery at {self.battery.remaining_pct:.1f} %")
            sp = self.streamer.setpoint_at(self.t_s + self.dt_s)
            p, v, a = sp.pos_ned_m.tolist(), sp.vel_ned_m_s.tolist(), sp.acc_ned_m_s2.tolist()
            self._step(
                Setpoint((p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2]), yaw_rad=sp.yaw_rad)
            )

    # ------------------------------------------------------------------ the flight
    def fly(self) -> MissionResult:
        self.monitor.start(self.reading_j)
        self.motors = True
        self.tasks.start_takeoff(self.vehicle, self.down, self.t_s)
        done = False
        while not done:
            sp, done = self.tasks.takeoff_setpoint(self.t_s, self.vehicle)
            self._step(sp)
        self.monitor.sync()
        here = np.asarray(self.vehicle.pos_ned_m[:2])
        self.streamer.push(HoldSegment(here, self.down), start_s=self.t_s)
        start = start_node_ne_m(self.assets, here)
        self._push_line(here, start, start_s=self.t_s)
        self.session.set_node(0, start)
        try:
            self._search()
            self._return_home()
        except BatteryCriticalError:  # the daemon's battery-critical abort: land where the vehicle is
            return self._land("battery_critical")
        return self._land("returned")

    def _push_line(self, a: Any, b: Any, start_s: float | None = None) -> None:
        e = self.cfg.energy
        seg = LineSegment(a, b, self.down, e.return_speed_m_s, e.return_accel_m_s2)
        _, t0 = self.streamer.push(seg, start_s=start_s)
        self.monitor.charge(
            float(line_energy_j(seg.distance_m, e.return_speed_m_s, e.return_accel_m_s2, self.monitor.power)),
            t0 + seg.duration_s,
        )

    def _search(self) -> None:
        lead = self.cfg.stream.planning_lead_s
        tail_vertex = 0
        while True:
            tail = self.streamer.tail
            start = tail[1] if tail is not None else self.t_s
            end = self.streamer.end_s
            self._offboard_until(max(end - lead, min(start, end), self.t_s))
            ctx = self.session.context()
            if ctx is None:
                break
            action = int(self.planner.choose(ctx))
            try:
                d = self.session.commit(ctx, action, self.streamer.end_s)
            except (StaleDecisionError, ValueError):
                edge = self.session.brake_edge()
                if edge < 0:
                    break
                d = self.session.commit_edge(edge, self.streamer.end_s)
            seg = SampledEdge(self.assets.lattice, d.edge_id, d.start_ne_m, self.down, self.dt_s)
            _, t0 = self.streamer.push(seg)
            seg.schedule(t0)
            tail_vertex = seg.end_vertex
            self._sense(seg.end_ne_m)
        self._tail_vertex = tail_vertex

    def _sense(self, ne_m: Any) -> None:
        grid = self.assets.grid
        cells = self.footprint.offsets + grid.cell_of(np.asarray(ne_m))
        inside = grid.contains_cells(cells)
        u = self.footprint.error_rate[inside]
        self.belief.update(cells[inside], (self.rng.random(u.shape[0]) < u).astype(np.uint8), u)

    def _return_home(self) -> None:
        if self._tail_vertex != 0:
            d = self.session.commit_edge(self.session.brake_edge(), self.streamer.end_s)
            self.streamer.push(EdgeSegment(self.assets.lattice, d.edge_id, d.start_ne_m, self.down))
        tail = self.streamer.tail
        assert tail is not None
        self._push_line(tail[2].end_ne_m, self.monitor.home_ne_m)
        arrive = self.streamer.end_s
        self.streamer.push(HoldSegment(self.monitor.home_ne_m, self.down))
        self._offboard_until(arrive)
        limit = self.t_s + SETTLE_LIMIT_S
        while self.t_s < limit:
            p, v = self.vehicle.pos_ned_m, self.vehicle.vel_ned_m_s
            if math.hypot(p[0], p[1]) < HOME_TOLERANCE_M and math.hypot(v[0], v[1]) < SETTLED_SPEED_M_S:
                break
            self._offboard_until(self.t_s + self.dt_s)

    def _land(self, outcome: str) -> MissionResult:
        ap = self.autopilot
        self.tasks.start_land(self.vehicle)
        ground_s = 0.0
        while ground_s < ap.land_detect_s + ap.disarm_after_land_s:  # land detector, then the auto-disarm
            self._step(self.tasks.land_setpoint(self.vehicle))
            ground_s = ground_s + self.dt_s if self.vehicle.on_ground else 0.0
        self.motors = False
        stop = self.t_s + TOUCHDOWN_READING_S
        while self.t_s < stop:
            self._step(None)
        budget = self.cfg.energy.budget_j
        used = self.battery.energy_used_j
        p = self.vehicle.pos_ned_m
        return MissionResult(
            self.spec, outcome, self.session.decisions, budget - used, self.monitor.left_j,
            self.pack.capacity_j * self.pack.start_pct / 100.0 - used, math.hypot(p[0], p[1]), self.t_s,
        )


def fly_mission(spec: MissionSpec, cache: AssetCache, dt_s: float = DT_S) -> MissionResult:
    """Fly one mission; a mission the simulation cannot finish is a result with its error as outcome, one
    that ``companion run`` refuses before takeoff (``feasibility_problems``) is not flown: "refused"."""
    assets = cache.assets_for(spec)
    if feasibility_problems(assets):
        b = spec.budget_j
        return MissionResult(spec, "refused", 0, b, b, spec.capacity_wh * 3600.0, 0.0, 0.0)
    flight = LockstepFlight(spec, assets, cache.planner(spec.planner, assets, spec.seed), dt_s)
    try:
        return flight.fly()
    except Exception as exc:  # counted as a violation, named in the summary
        used = flight.battery.energy_used_j
        return MissionResult(spec, f"error: {type(exc).__name__}: {exc}", flight.session.decisions,
                             spec.budget_j - used, flight.monitor.left_j, math.nan, math.nan, flight.t_s)


def summarise(all_results: Sequence[MissionResult]) -> dict[str, Any]:
    """Distribution of energy left at touchdown (J and as a multiple of the reserve) and violations, over
    the missions flown (the refused ones counted apart)."""
    results = [r for r in all_results if r.flown]
    if not results:
        raise ValueError(f"none of the {len(all_results)} missions was flown (all refused before takeoff)")
    left = np.array([r.left_at_touchdown_j for r in results])
    over = np.array([r.left_at_touchdown_j - r.spec.reserve_j for r in results])
    ratio = np.array([r.left_at_touchdown_j / r.spec.reserve_j for r in results])

    def dist(x: np.ndarray) -> dict[str, float]:
        return {"min": float(x.min()), "p1": float(np.percentile(x, 1)), "p5": float(np.percentile(x, 5)),
                "p50": float(np.percentile(x, 50)), "max": float(x.max())}

    violations = [r for r in results if r.violation]
    return {
        "missions": len(all_results),
        "flown": len(results),
        "refused": len(all_results) - len(results),
        "violations": len(violations),
        "violations_detail": [
            {"index": r.spec.index, "planner": r.spec.planner, "outcome": r.outcome,
             "left_j": r.left_at_touchdown_j, "reserve_j": r.spec.reserve_j} for r in violations[:20]
        ],
        "left_at_touchdown_j": dist(left),
        "left_over_reserve_j": dist(over),
        "left_over_reserve_ratio": dist(ratio),
        "monitor_minus_battery_j": dist(
            np.array([r.monitor_left_j - r.left_at_touchdown_j for r in results])
        ),
        "pack_left_j": dist(np.array([r.pack_left_j for r in results])),
        "decisions": dist(np.array([float(r.decisions) for r in results])),
        "planners": dict(Counter(r.spec.planner for r in results)),
    }


def run(n: int, seed: int, planners: Sequence[str], max_wind_m_s: float = 8.0, dt_s: float = DT_S,
        progress: bool = False) -> tuple[list[MissionResult], float, float]:
    """Fly n missions; the results, the wall time and the CPU time of this process (s)."""
    cache = AssetCache()
    specs = draw_missions(n, seed, planners, cache.cell_m, max_wind_m_s)
    t0, c0 = time.perf_counter(), time.process_time()
    results = []
    for k, spec in enumerate(specs):
        results.append(fly_mission(spec, cache, dt_s))
        if progress and (k + 1) % 100 == 0:
            bad = sum(r.violation for r in results)
            cpu = time.process_time() - c0
            print(f"  {k + 1} missions, {cpu:.0f} s CPU, {bad} violations", file=sys.stderr)
    return results, time.perf_counter() - t0, time.process_time() - c0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.missions", description=__doc__.splitlines()[0])
    ap.add_argument("--missions", type=int, default=1000, help="missions to fly (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random missions")
    ap.add_argument("--planners", nargs="+", default=list(CHEAP_PLANNERS),
                    help=f"planners, in turn (default the cheap baselines: {' '.join(CHEAP_PLANNERS)})")
    ap.add_argument("--max-wind", type=float, default=8.0, help="largest steady wind, m/s (default 8)")
    ap.add_argument("--dt", type=float, default=DT_S, help=f"lockstep step, s (default {DT_S})")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary here")
    args = ap.parse_args(argv)
    if args.missions < 1 or not 0 < args.dt <= 0.2:
        print("--missions must be >= 1 and --dt in (0, 0.2] s", file=sys.stderr)
        return 2
    results, wall_s, cpu_s = run(args.missions, args.seed, args.planners, args.max_wind, args.dt, True)
    s = summarise(results)
    s["wall_s"] = wall_s
    s["cpu_s"] = cpu_s
    s["dt_s"] = args.dt
    s["seed"] = args.seed
    lt, ratio = s["left_at_touchdown_j"], s["left_over_reserve_ratio"]
    each_ms = wall_s / s["missions"] * 1000
    print(f"{s['missions']} randomised missions in {wall_s:.0f} s ({each_ms:.0f} ms each), "
          f"{cpu_s:.0f} s CPU, planners {s['planners']}")
    print("energy left at touchdown, J (budget - battery drawn since arming): "
          + ", ".join(f"{k} {v:.0f}" for k, v in lt.items()))
    print("  over the reserve, J: " + ", ".join(f"{k} {v:.0f}" for k, v in s["left_over_reserve_j"].items()))
    print("  as a multiple of the reserve: " + ", ".join(f"{k} {v:.2f}" for k, v in ratio.items()))
    print(f"reserve violations: {s['violations']} of {s['flown']} flown "
          f"({s['refused']} refused before takeoff by the daemon's feasibility check)")
    for v in s["violations_detail"]:
        print(f"  mission {v['index']} ({v['planner']}): {v['outcome']}, left {v['left_j']:.0f} J, "
              f"reserve {v['reserve_j']:.0f} J")
    if args.json is not None:
        args.json.write_text(json.dumps(s, indent=2))
    return 0 if s["violations"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
