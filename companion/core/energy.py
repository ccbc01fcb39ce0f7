"""The point-mass power model shared by the SITL battery and the companion's energy monitor.

Electrical power of a multirotor as a function of its kinematic state:

    P(v, a) = hover_w + accel_w_per_m_s2 * |a| + drag_w_per_m3_s3 * |v|^3

``hover_w`` is the power to hover; the acceleration term is the extra thrust to accelerate
(thrust grows about linearly with |a| near hover); the cubic term is parasitic drag power.
The same formula with the same defaults serves the planner's energy prediction, the budget
monitor and the simulated battery, so a mission's predicted and measured energy agree when
the vehicle tracks its setpoints.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pydantic.dataclasses

from companion.configs import CONFIG, NonNegative


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class PowerModel:
    """Power draw in watts (each coefficient finite and >= 0); see the module docstring for the formula."""

    hover_w: NonNegative = 200.0
    accel_w_per_m_s2: NonNegative = 20.0
    drag_w_per_m3_s3: NonNegative = 0.5

    def power_w(self, vel_m_s: npt.ArrayLike, acc_m_s2: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Power (...) for velocities and accelerations (..., dims) in m/s and m/s^2."""
        v = np.linalg.norm(np.asarray(vel_m_s, dtype=np.float64), axis=-1)
        a = np.linalg.norm(np.asarray(acc_m_s2, dtype=np.float64), axis=-1)
        return self.hover_w + self.accel_w_per_m_s2 * a + self.drag_w_per_m3_s3 * v**3

    def energy_j(
        self, vel_m_s: npt.ArrayLike, acc_m_s2: npt.ArrayLike, dt_s: float
    ) -> npt.NDArray[np.float64]:
        """Energy (...) of trajectories sampled every dt_s: vel/acc (..., n_samples, dims).

        Trapezoidal integration over the samples (the first and last sample are the ends).
        """
        p = self.power_w(vel_m_s, acc_m_s2)
        return np.asarray(np.trapezoid(p, dx=dt_s, axis=-1), dtype=np.float64)
