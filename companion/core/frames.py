"""Every frame and grid convention of the project, in one module.

Frames
------
* Local NED (north, east, down) in metres, origin at the vehicle's home position. Everything
  that touches MAVLink is NED. Altitude above home is ``-down``.
* Motion primitive lattices are expressed in the same axes: lattice axis 0 = north,
  axis 1 = east, axis 2 (3-D lattices only) = down.
* Geodetic (WGS-84 lat/lon in degrees, altitude in metres AMSL) only for GLOBAL_POSITION_INT /
  HOME_POSITION, via a local flat-earth approximation around home (good to centimetres over
  the few kilometres a search covers).

Grid
----
A search area is a rectangle of ``shape = (rows, cols)`` square cells of ``cell_m`` metres.
Row index ``i`` grows to the north, column index ``j`` grows to the east; cell ``(i, j)``
covers north in ``[origin_n + i*cell_m, origin_n + (i+1)*cell_m)`` and east likewise.
Arrays over the grid are indexed ``[i, j]`` (``[row_north, col_east]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

EARTH_RADIUS_M = 6_378_137.0
_FAR_CELL = float(2**62)  # cell index of positions beyond int64 (exactly representable in float64)
_PLAIN_M = 1e12  # positions and origins up to this (m), cells >= 1 um: cell indices fit int64 as they are

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class GridSpec:
    """A rectangular grid of square cells in local NED.

    Attributes:
        shape: (rows along north, cols along east).
        cell_m: edge length of one cell in metres (> 0).
        origin_ne_m: (north, east) of the south-west corner of cell (0, 0), metres.
    """

    shape: tuple[int, int]
    cell_m: float = 1.0
    origin_ne_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        rows, cols = self.shape
        if int(rows) != rows or int(cols) != cols or rows <= 0 or cols <= 0:
            raise ValueError(f"GridSpec.shape must be two positive integers, got {self.shape!r}")
        if not (math.isfinite(self.cell_m) and self.cell_m > 0):
            raise ValueError(f"GridSpec.cell_m must be a positive finite number, got {self.cell_m!r}")
        if not all(math.isfinite(v) for v in self.origin_ne_m) or len(self.origin_ne_m) != 2:
            raise ValueError(f"GridSpec.origin_ne_m must be two finite numbers, got {self.origin_ne_m!r}")

    @property
    def size_m(self) -> tuple[float, float]:
        """(north extent, east extent) in metres."""
        return (self.shape[0] * self.cell_m, self.shape[1] * self.cell_m)

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def cell_of(self, ne_m: npt.ArrayLike) -> IntArray:
        """Cell indices (..., 2) of positions (..., 2) given as (north, east) metres.

        Positions too far away for int64 (huge, infinite) map to +-2**62 and NaN to -2**62:
        cells far outside any grid, without a warning."""
        p = np.asarray(ne_m, dtype=np.float64)
        origin = np.asarray(self.origin_ne_m, dtype=np.float64)
        if self._plain_grid() and _plain_positions(p):
            return np.floor((p - origin) / self.cell_m).astype(np.int64)  # |quotient| < 2**62
        with np.errstate(over="ignore", invalid="ignore"):
            q = np.floor((p - origin) / self.cell_m)
        q = np.nan_to_num(q, nan=-_FAR_CELL, posinf=_FAR_CELL, neginf=-_FAR_CELL)
        return np.clip(q, -_FAR_CELL, _FAR_CELL).astype(np.int64)

    def _plain_grid(self) -> bool:
        on, oe = self.origin_ne_m
        return self.cell_m >= 1e-6 and abs(on) <= _PLAIN_M and abs(oe) <= _PLAIN_M

    def center_of(self, cells: npt.ArrayLike) -> FloatArray:
        """(north, east) metres (..., 2) of the centres of cells (..., 2)."""
        c = np.asarray(cells, dtype=np.float64)
        origin = np.asarray(self.origin_ne_m, dtype=np.float64)
        return origin + (c + 0.5) * self.cell_m

    def contains_cells(self, cells: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Boolean mask (...) of which cells (..., 2) lie inside the grid."""
        c = np.asarray(cells)
        return (c[..., 0] >= 0) & (c[..., 0] < self.shape[0]) & (c[..., 1] >= 0) & (
            c[..., 1] < self.shape[1]
        )

    def contains_ne(self, ne_m: npt.ArrayLike, margin_m: float = 0.0) -> npt.NDArray[np.bool_]:
        """Boolean mask (...) of which positions (..., 2) lie inside the area grown by margin_m."""
        p = np.asarray(ne_m, dtype=np.float64)
        lo = np.asarray(self.origin_ne_m) - margin_m
        hi = np.asarray(self.origin_ne_m) + np.asarray(self.size_m) + margin_m
        return np.all((p >= lo) & (p <= hi), axis=-1)


def _plain_positions(p: FloatArray) -> bool:
    """Whether every value of p is within +-_PLAIN_M (NaN is not); cheap for a single point."""
    if p.size <= 8:
        return all(-_PLAIN_M <= v <= _PLAIN_M for v in p.ravel().tolist())
    return bool(float(p.min()) >= -_PLAIN_M and float(p.max()) <= _PLAIN_M)


def ned_to_geodetic(
    north_m: float, east_m: float, down_m: float, home_lat_deg: float, home_lon_deg: float,
    home_alt_m: float,
) -> tuple[float, float, float]:
    """Local NED offset from home -> (lat_deg, lon_deg, alt_m AMSL), flat-earth approximation."""
    lat = home_lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon, home_alt_m - down_m


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, home_lat_deg: float, home_lon_deg: float,
    home_alt_m: float,
) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) -> local NED offset from home, inverse of ned_to_geodetic."""
    north = math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))
    return north, east, home_alt_m - alt_m
