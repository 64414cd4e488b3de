"""The road under the car from the map: a local plane, and a pose seated on it.

Pure functions for :mod:`stereoloc_gym.trackers.citymodel_laser`'s ``attitude="road"``:
:func:`fit_road_plane` fits ``z = z0 + gx * dx + gy * dy`` to map surface points around
the vehicle (robustly: a second fit without the points more than ``reject_m`` off the
first, so a kerb or a parked car at the edge does not tilt the road), and
:func:`seat_on_road` puts a pose on that plane: its height ``ride_height_m`` above the
road (world vertical, as the route generator places the antenna), its z axis along
the road's normal, its heading kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RoadPlane:
    """A local road plane ``z = z0_m + gx * (x - cx) + gy * (y - cy)`` (world frame).

    Attributes:
        centre_xy: ``(2,)`` the point the plane is centred on, metres.
        z0_m: road height at ``centre_xy``, metres.
        gradient: ``(2,)`` ``[gx, gy]`` slopes (dz/dx, dz/dy).
        inliers: points the final fit used.
        rms_m: root mean square residual of the final fit, metres.
    """

    centre_xy: FloatArray
    z0_m: float
    gradient: FloatArray
    inliers: int
    rms_m: float

    @property
    def normal(self) -> FloatArray:
        """``(3,)`` unit upward normal."""
        n = np.array([-self.gradient[0], -self.gradient[1], 1.0])
        return n / np.linalg.norm(n)


def fit_road_plane(
    points_m: FloatArray,
    centre_xy: FloatArray,
    *,
    radius_m: float = 3.0,
    reject_m: float = 0.05,
    min_points: int = 10,
    max_grade: float = 0.3,
) -> RoadPlane | None:
    """Fit the road plane to surface points around ``centre_xy``.

    Args:
        points_m: ``(N, 3)`` world points on the map's surfaces (road hits), metres.
        centre_xy: ``(2,)`` where the plane is centred (the vehicle), metres.
        radius_m: points farther horizontally are not used, metres.
        reject_m: points more than this off the first fit are left out of the second.
        min_points: fewest points for a fit.
        max_grade: steepest road accepted (rise over run, 0.3 = 30 %, 16.7 deg): a
            steeper fit is not a road but a wall or a step between two road levels
            (Delft's model has 1.2 m steps at its canal bridges, whose vertical faces a
            downward laser hits; they fit gradients of hundreds).

    Returns:
        The :class:`RoadPlane`, or ``None`` with fewer than ``min_points`` points (no
        road in the map there), points that span no plane or a plane steeper than
        ``max_grade``.

    Raises:
        InvalidValueError: malformed points or parameters.
    """
    p = np.asarray(points_m, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise InvalidValueError(f"fit_road_plane: points_m must be finite (N, 3), got {p.shape}")
    c = np.asarray(centre_xy, dtype=np.float64).reshape(-1)
    if c.shape != (2,) or not np.isfinite(c).all():
        raise InvalidValueError(f"fit_road_plane: centre_xy must be a finite (2,), got {c.shape}")
    if not (radius_m > 0 and reject_m > 0 and int(min_points) >= 3 and max_grade > 0):
        raise InvalidValueError(
            f"fit_road_plane: radius_m, reject_m and max_grade must be > 0 and min_points "
            f">= 3, got {radius_m!r}, {reject_m!r}, {max_grade!r}, {min_points!r}"
        )
    d = p[:, :2] - c
    near = np.hypot(d[:, 0], d[:, 1]) <= radius_m
    d, z = d[near], p[near, 2]
    if len(z) < min_points:
        return None
    A = np.column_stack([np.ones(len(z)), d])
    use = np.ones(len(z), dtype=bool)
    coef = np.zeros(3)
    for _ in range(2):
        if use.sum() < min_points or np.linalg.matrix_rank(A[use]) < 3:
            return None
        coef, *_ = np.linalg.lstsq(A[use], z[use], rcond=None)
        use = np.abs(A @ coef - z) <= reject_m
    resid = (A @ coef - z)[use]
    if len(resid) < min_points or math.hypot(coef[1], coef[2]) > max_grade:
        return None
    return RoadPlane(
        centre_xy=c.copy(),
        z0_m=float(coef[0]),
        gradient=np.array(coef[1:], dtype=np.float64),
        inliers=int(use.sum()),
        rms_m=float(np.sqrt(np.mean(resid**2))),
    )


def seat_on_road(
    world_T_vehicle: FloatArray, plane: RoadPlane, ride_height_m: float, *, roll: bool = True
) -> FloatArray:
    """The pose on the road: height above it, z along its normal, heading kept.

    Args:
        world_T_vehicle: ``(4, 4)`` the pose to seat (its x, y and heading are kept).
        plane: the road under it.
        ride_height_m: height of the vehicle frame's origin above the road (world
            vertical), metres.
        roll: follow the road's crossfall too; ``False``: only its slope along the
            heading (pitch), the pose level sideways.

    Returns:
        ``(4, 4)`` the seated pose (a new array).
    """
    T = np.asarray(world_T_vehicle, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidValueError(f"seat_on_road: a finite (4, 4) pose, got {T.shape}")
    if not math.isfinite(ride_height_m):
        raise InvalidValueError(
            f"seat_on_road: ride_height_m must be finite, got {ride_height_m!r}"
        )
    n = plane.normal
    if not roll:
        # keep only the slope along the heading: the normal of the line of steepest
        # climb along x, level across it
        hx = T[:2, 0] / max(float(np.linalg.norm(T[:2, 0])), 1e-12)
        g = float(plane.gradient @ hx)
        n = np.array([-g * hx[0], -g * hx[1], 1.0]) / math.sqrt(1.0 + g * g)
    heading = T[:3, 0] - np.dot(T[:3, 0], n) * n
    if np.linalg.norm(heading) < 1e-9:
        raise InvalidValueError("seat_on_road: the pose's x axis is normal to the road")
    x = heading / np.linalg.norm(heading)
    y = np.cross(n, x)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x, y, n])
    dx, dy = T[:2, 3] - plane.centre_xy
    out[:3, 3] = [
        T[0, 3],
        T[1, 3],
        plane.z0_m + plane.gradient[0] * dx + plane.gradient[1] * dy + ride_height_m,
    ]
    return out


__all__ = ["RoadPlane", "fit_road_plane", "seat_on_road"]
