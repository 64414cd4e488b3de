"""Geodetic coordinates of a log: the checked origin and the local ENU frame around it.

A log's world frame is local metric ENU (x east, y north, z up). When a log records
where that frame lies on the Earth (``geodetic_origin = [lat_deg, lon_deg, alt_m]``,
WGS-84, ellipsoidal height) GNSS fixes can be given as latitude, longitude and
altitude and are turned into the world frame with ``pymap3d.geodetic2enu``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.recordings.types import RecordingError

#: Plausible ellipsoidal heights, metres: below the Dead Sea shore (-430 m, with the
#: geoid's +-110 m) to above Everest (8849 m).
ALTITUDE_RANGE_M = (-1000.0, 10000.0)

__all__ = ["ALTITUDE_RANGE_M", "check_geodetic", "check_geodetic_origin", "geodetic_to_local"]


def check_geodetic(lat_deg: float, lon_deg: float, alt_m: float, where: str) -> None:
    """Check one geodetic position.

    Args:
        lat_deg, lon_deg: WGS-84 latitude and longitude, degrees.
        alt_m: ellipsoidal height, metres.
        where: the file and field or line, for the message.

    Raises:
        RecordingError: naming ``where``, on a non-finite value, a latitude outside
            [-90, 90], a longitude outside [-180, 180] or an altitude outside
            :data:`ALTITUDE_RANGE_M`.
    """
    for name, v in (("latitude", lat_deg), ("longitude", lon_deg), ("altitude", alt_m)):
        if not math.isfinite(v):
            raise RecordingError(f"{where}: {name} {v!r} is not finite")
    if not -90.0 <= lat_deg <= 90.0:
        raise RecordingError(f"{where}: latitude {lat_deg!r} deg is outside [-90, 90]")
    if not -180.0 <= lon_deg <= 180.0:
        raise RecordingError(f"{where}: longitude {lon_deg!r} deg is outside [-180, 180]")
    lo, hi = ALTITUDE_RANGE_M
    if not lo <= alt_m <= hi:
        raise RecordingError(
            f"{where}: altitude {alt_m!r} m is not plausible (expected {lo:g} to {hi:g} m, "
            "WGS-84 ellipsoidal height)"
        )


def check_geodetic_origin(value: Any, where: str) -> tuple[float, float, float]:
    """A manifest's ``geodetic_origin``, checked.

    Args:
        value: the parsed JSON value, expected ``[lat_deg, lon_deg, alt_m]``.
        where: the file and field, for the message (``".../manifest.json:
            geodetic_origin"``).

    Returns:
        ``(lat_deg, lon_deg, alt_m)``.

    Raises:
        RecordingError: naming ``where``: not three numbers, or an implausible value
            (:func:`check_geodetic`).
    """
    ok = isinstance(value, list | tuple) and len(value) == 3
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not ok:
        raise RecordingError(f"{where}: expected [lat_deg, lon_deg, alt_m], got {value!r}")
    lat, lon, alt = (float(v) for v in value)
    check_geodetic(lat, lon, alt, where)
    return lat, lon, alt


def geodetic_to_local(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: tuple[float, float, float]
) -> NDArray[np.float64]:
    """WGS-84 positions in the local ENU frame at ``origin`` (``pymap3d.geodetic2enu``).

    Args:
        lat_deg, lon_deg: ``(N,)`` degrees.
        alt_m: ``(N,)`` ellipsoidal heights, metres.
        origin: ``(lat_deg, lon_deg, alt_m)`` of the frame's origin.

    Returns:
        ``(N, 3) float64`` east, north, up, metres.
    """
    import pymap3d

    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, dtype=np.float64),
        np.asarray(lon_deg, dtype=np.float64),
        np.asarray(alt_m, dtype=np.float64),
        *origin,
    )
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1).reshape(-1, 3)


def local_to_geodetic(xyz_m: ArrayLike, origin: tuple[float, float, float]) -> NDArray[np.float64]:
    """The inverse of :func:`geodetic_to_local`: ``(N, 3)`` ENU metres to ``(N, 3)``
    ``lat_deg, lon_deg, alt_m`` (``pymap3d.enu2geodetic``)."""
    import pymap3d

    p = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    lat, lon, alt = pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], *origin)
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=-1).reshape(-1, 3)
