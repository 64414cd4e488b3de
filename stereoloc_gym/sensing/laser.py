"""A horizontal 2D laser scanner: its configuration and one scan.

The scanner sits on the vehicle at ``vehicle_T_laser`` (x forward, y left, z up, like
the vehicle frame) and sweeps its x-y plane from ``-fov/2`` (right) to ``+fov/2``
(left) in steps of ``step_deg``; each beam returns the range to the first surface, or
0 where nothing lies within ``max_range_m``. The simulation (ray casting the world at
the true pose) and its virtual counterpart in the map are in
:mod:`stereoloc_gym.sensing.laser_sim`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError


def _default_mount() -> NDArray[np.float64]:
    T = np.eye(4)
    # the front bumper, 1.5 m ahead of the antenna and 1.1 m below it (the antenna is
    # 1.7 m above the road, so the scanner sweeps 0.6 m above it)
    T[:3, 3] = [1.5, 0.0, -1.1]
    return T


@dataclass(frozen=True)
class LaserConfig:
    """A horizontal 2D scanner (the city-model paper's 180 deg, 0.5 deg steps).

    Attributes:
        fov_deg: field of view, degrees, centred on the laser's x axis.
        step_deg: angle between beams, degrees.
        max_range_m: farthest return, metres (beams beyond it return 0).
        sigma_m: 1-sigma range noise of the simulated scanner, metres.
        vehicle_T_laser: ``(4, 4)`` mount of the scanner on the vehicle.
    """

    fov_deg: float = 180.0
    step_deg: float = 0.5
    max_range_m: float = 40.0
    sigma_m: float = 0.02
    vehicle_T_laser: NDArray[np.float64] = field(default_factory=_default_mount)

    def __post_init__(self) -> None:
        for key in ("fov_deg", "step_deg", "max_range_m"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise InvalidValueError(f"laser.{key} must be a positive number, got {v!r}")
        if not self.fov_deg <= 360.0:
            raise InvalidValueError(f"laser.fov_deg must be <= 360, got {self.fov_deg!r}")
        if not (math.isfinite(self.sigma_m) and self.sigma_m >= 0):
            raise InvalidValueError(f"laser.sigma_m must be >= 0, got {self.sigma_m!r}")
        T = np.asarray(self.vehicle_T_laser, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidValueError(f"laser.vehicle_T_laser must be a finite (4, 4), got {T.shape}")

    @property
    def angles_rad(self) -> NDArray[np.float64]:
        """``(K,) float64`` beam angles in the laser frame, right to left (radians)."""
        n = int(round(self.fov_deg / self.step_deg)) + 1
        half = math.radians(self.fov_deg) / 2.0
        return np.linspace(-half, half, n)


@dataclass(frozen=True)
class LaserScan:
    """One horizontal scan.

    Attributes:
        angles_rad: ``(K,) float64`` beam angles in the laser frame (0 = forward,
            positive to the left), radians.
        ranges_m: ``(K,) float64`` range of each beam, metres; 0 where it returned
            nothing within ``max_range_m``.
        max_range_m: the scanner's farthest return, metres.
    """

    angles_rad: NDArray[np.float64]
    ranges_m: NDArray[np.float64]
    max_range_m: float

    @property
    def valid(self) -> NDArray[np.bool_]:
        """``(K,) bool`` beams with a return."""
        return self.ranges_m > 0

    def points_xy(self) -> NDArray[np.float64]:
        """``(M, 2) float64`` the returns in the laser's x-y plane, metres."""
        ok = self.valid
        r, a = self.ranges_m[ok], self.angles_rad[ok]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


__all__ = ["LaserConfig", "LaserScan"]
