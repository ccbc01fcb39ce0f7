"""The energy-budget monitor: predicted and measured spend, the return-home reserve (pure).

Spend is counted from arming. *Predicted* spend is the sum of what was flown under the power
model (each primitive's ``EdgeTable.energy_j``, each straight line's ``line_energy_j``);
*measured* spend is the battery's consumed energy (BATTERY_STATUS, via the link's
``VehicleState.battery_consumed_j``) minus its value at arming. Primitives are charged when
they are committed, before they are flown; the measurement then lags them. The monitor
always uses the larger of the predicted spend and the measured spend plus the predicted
energy of what is committed and not finished (``spent_j``), so a vehicle that draws more than
the model says is brought home earlier, never later.

The return home is a brake primitive to hover (unless the node already is the hover vertex 0),
a straight line to home at ``return_speed_m_s`` and the landing there (:func:`landing_energy_j`:
settling over home, the autopilot's descent at its two speeds from the mission altitude, the
motors on the ground until the disarm), all priced with ``wind_margin_m_s`` more airspeed in the
drag term and times ``return_margin``. The reserve is what must be left *on the ground*, after
the landing: what a pilot reads as "reserve".
:meth:`EnergyMonitor.extra_energy_j` gives, for every action at a node, the energy that must
remain after flying it -- the return from its end node plus the reserve -- which is what
``companion.core.search.valid_actions`` takes as ``extra_energy_j``: a primitive is only chosen
if the vehicle can still return home with the reserve afterwards.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from companion.core.energy import PowerModel
from companion.core.frames import GridSpec
from companion.core.search import EdgeTable
from companion.mission.config.mission_config import EnergyConfig
from companion.mission.core.trajectory import line_energy_j

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def power_model(config: EnergyConfig) -> PowerModel:
    p = config.power
    return PowerModel(p.hover_w, p.accel_w_per_m_s2, p.drag_w_per_m3_s3)


class EnergyMonitor:
    """Budget bookkeeping and return-home energy (see the module docstring).

    Args:
        config: budget, reserve, return flight and power model.
        table: the primitive library's edge table (energies from the same power model).
        grid: the search area (brake primitives that leave it are not used for the return).
        home_ne_m: (north, east) of home, m.
        altitude_m: the flight altitude above home the landing descends from, m.
    """

    def __init__(
        self,
        config: EnergyConfig,
        table: EdgeTable,
        grid: GridSpec,
        home_ne_m: npt.ArrayLike = (0.0, 0.0),
        altitude_m: float = 0.0,
    ) -> None:
        self.config = config
        self.power = power_model(config)
        self.altitude_m = float(altitude_m)
        self.landing_j = config.return_margin * landing_energy_j(self.altitude_m, config, self.power)
        self.table = table
        self.grid = grid
        self.home_ne_m = np.asarray(home_ne_m, dtype=np.float64).reshape(2)
        self.predicted_j = 0.0
        self.measured_j = 0.0
        self._baseline_j: float | None = None
        self.carried_j = 0.0
        self.min_margin_j = math.inf
        self.now_s = -math.inf
        self._pending: list[tuple[float, float]] = []  # (end vehicle s, predicted J) not flown yet

    # ------------------------------------------------------------------ bookkeeping
    def start(self, consumed_j: float, carried_j: float = 0.0) -> None:
        """Arming: the battery's consumed energy now (J) is the zero of measured spend;
        carried_j is spend already made before (a resumed mission's checkpoint)."""
        self._baseline_j = float(consumed_j)
        self.carried_j = float(carried_j)
        self.predicted_j = 0.0
        self.measured_j = 0.0
        self._pending.clear()

    @property
    def started(self) -> bool:
        return self._baseline_j is not None

    @property
    def baseline_j(self) -> float:
        """The battery's consumed energy at arming (J; nan before start)."""
        return math.nan if self._baseline_j is None else self._baseline_j

    def observe_battery(self, consumed_j: float, t_s: float) -> None:
        """The battery's consumed energy since its boot (J), read at vehicle time t_s."""
        self._advance(t_s)
        if self._baseline_j is None or not math.isfinite(consumed_j):
            return
        if consumed_j < self._baseline_j:  # the autopilot restarted its count: re-anchor
            self._baseline_j = consumed_j - self.measured_j
        self.measured_j = max(self.measured_j, consumed_j - self._baseline_j)

    def charge(self, energy_j: float, end_s: float) -> None:
        """Add predicted spend of a primitive or line about to be flown (J), ending at vehicle time end_s."""
        self.predicted_j += float(energy_j)
        self._pending.append((float(end_s), float(energy_j)))

    def _advance(self, t_s: float) -> None:
        if math.isfinite(t_s):
            self.now_s = max(self.now_s, float(t_s))
        self._pending = [p for p in self._pending if p[0] > self.now_s]

    @property
    def committed_j(self) -> float:
        """Predicted energy of what is scheduled and not finished yet (J), counted in full."""
        return sum(e for _, e in self._pending)

    def sync(self) -> None:
        """Raise the prediction to the measurement (after phases the model does not cover: takeoff)."""
        self.predicted_j = max(self.predicted_j, self.measured_j)

    @property
    def spent_j(self) -> float:
        """Spend since the mission started (J), plus carried: the larger of the predicted spend and the
        measured spend plus what is scheduled and not finished yet (so a vehicle that draws more than
        the model says is brought home earlier)."""
        return self.carried_j + max(self.predicted_j, self.measured_j + self.committed_j)

    @property
    def left_j(self) -> float:
        """Budget minus spend (J)."""
        return self.config.budget_j - self.spent_j

    # ------------------------------------------------------------------ return home
    def line_home_j(self, ne_m: npt.ArrayLike) -> FloatArray:
        """Energy (...) of the straight return from positions (..., 2) to home with the wind allowance and
        the margin (the landing not included)."""
        d = np.linalg.norm(np.asarray(ne_m, dtype=np.float64) - self.home_ne_m, axis=-1)
        c = self.config
        v, w = c.return_speed_m_s, c.wind_margin_m_s
        duration_s = np.where(d > 0, d / v + v / c.return_accel_m_s2, 0.0)
        wind_j = self.power.drag_w_per_m3_s3 * ((v + w) ** 3 - v**3) * duration_s
        return c.return_margin * (line_energy_j(d, v, c.return_accel_m_s2, self.power) + wind_j)

    def return_from(self, vertices: npt.ArrayLike, ne_m: npt.ArrayLike) -> tuple[FloatArray, IntArray]:
        """Cheapest return from nodes (vertices (N,), positions (N, 2)), landing included: energy (N,) J
        and the brake edge (N,) it starts with (-1: the node is the hover vertex, no brake needed)."""
        v = np.asarray(vertices, dtype=np.int64).reshape(-1)
        pos = np.asarray(ne_m, dtype=np.float64).reshape(-1, 2)
        t = self.table
        brakes = t.brake_table[v]  # (N, B)
        safe = np.maximum(brakes, 0)
        ends = pos[:, None, :] + t.displacement_m[safe]
        box = pos[:, None, None, :] + t.bbox_m[safe]  # (N, B, 2 corners, 2)
        inside = np.all(self.grid.contains_ne(box), axis=-1)
        cost = t.energy_j[safe] * self.config.return_margin + self.line_home_j(ends)
        usable = (brakes >= 0) & inside
        usable = np.where(usable.any(axis=1, keepdims=True), usable, brakes >= 0)
        cost = np.where(usable, cost, np.inf)
        best = np.argmin(cost, axis=1)
        energy = cost[np.arange(v.size), best]
        edge = brakes[np.arange(v.size), best]
        hover = v == 0
        energy = np.where(hover, self.line_home_j(pos), energy) + self.landing_j
        edge = np.where(hover, -1, edge)
        return np.asarray(energy, dtype=np.float64), np.asarray(edge, dtype=np.int64)

    def extra_energy_j(self, vertex: int, ne_m: npt.ArrayLike) -> FloatArray:
        """(A,) energy that must remain after each action at the node: return from its end + reserve
        (inf where the action does not exist)."""
        t = self.table
        edges = t.action_table[int(vertex)]
        safe = np.maximum(edges, 0)
        ends = np.asarray(ne_m, dtype=np.float64).reshape(1, 2) + t.displacement_m[safe]
        ret, _ = self.return_from(np.asarray(t.lattice.edge_to, dtype=np.int64)[safe], ends)
        return np.where(edges >= 0, ret + self.config.reserve_j, np.inf)

    def note_commit(self, edge_energy_j: float, extra_j: float) -> float:
        """Record the margin of a committed action: budget left after it minus what must remain (J)."""
        margin = self.left_j - edge_energy_j - extra_j
        self.min_margin_j = min(self.min_margin_j, margin)
        return margin

    def reserve_ok_at_home(self) -> bool:
        """Whether the budget left now covers the landing and the reserve (back over home)."""
        return self.left_j >= self.config.reserve_j + self.landing_j

    def reserve_ok_on_ground(self) -> bool:
        """Whether the budget left now covers the reserve (checked after the landing)."""
        return self.left_j >= self.config.reserve_j

    def battery_critical(self, remaining_pct: float | None) -> bool:
        """Battery charge at or below the critical threshold (unknown charge is not critical)."""
        return remaining_pct is not None and remaining_pct <= self.config.battery_critical_pct

    def summary(self) -> dict[str, float]:
        c = self.config
        return {
            "budget_j": c.budget_j,
            "reserve_j": c.reserve_j,
            "spent_j": self.spent_j,
            "predicted_j": self.carried_j + self.predicted_j,
            "measured_j": self.carried_j + self.measured_j,
            "left_j": self.left_j,
            "landing_j": self.landing_j,
            "min_margin_j": self.min_margin_j if math.isfinite(self.min_margin_j) else math.nan,
        }


def landing_energy_j(altitude_m: float, config: EnergyConfig, power: PowerModel) -> float:
    """Energy of landing from altitude_m above home (J, before the margin): ``land_hover_s`` of hover
    (settling over home, motors on the ground until the disarm), then the descent at
    ``land_fast_speed_m_s`` down to ``land_slow_alt_m`` and ``land_speed_m_s`` below it; the drag at
    the airspeed of the descent speed and ``wind_margin_m_s`` combined."""
    h = max(float(altitude_m), 0.0)
    slow_m = min(h, config.land_slow_alt_m)
    legs = (
        (0.0, config.land_hover_s),
        (config.land_fast_speed_m_s, (h - slow_m) / config.land_fast_speed_m_s),
        (config.land_speed_m_s, slow_m / config.land_speed_m_s),
    )
    w2 = config.wind_margin_m_s**2
    return float(sum(
        (power.hover_w + power.drag_w_per_m3_s3 * (v * v + w2) ** 1.5) * t_s for v, t_s in legs
    ))


def climb_energy_j(altitude_m: float, config: EnergyConfig, power: PowerModel) -> float:
    """Energy of the takeoff climb to altitude_m (J): hover power over the climb at the autopilot's usual
    climb speed (taken as land_fast_speed_m_s: PX4's MPC_TKO_SPEED and MPC_Z_V_AUTO_DN are both 1.5 m/s)."""
    return power.hover_w * max(float(altitude_m), 0.0) / config.land_fast_speed_m_s


def resumed_spend_j(spent_j: float, battery_baseline_j: float, carried_j: float,
                    consumed_now_j: float) -> float:
    """Spend to carry into a resumed mission (J).

    The battery's consumed-energy counter is the source of truth across a crash: it kept counting
    while no daemon ran (the primitives flown after the checkpoint, the hover while the daemon
    restarted), so the carry is what the checkpointed run carried in plus what the battery drew
    since that run armed -- counted once, whatever the checkpoint's own estimate was. The
    checkpoint's spend_j (which also counts the predicted energy of primitives committed and never
    flown) is used only when the counter cannot be trusted: unknown, or below its value at arming
    (the autopilot restarted its count)."""
    since = consumed_now_j - battery_baseline_j
    if math.isfinite(since) and since >= 0:
        return carried_j + since
    return spent_j
