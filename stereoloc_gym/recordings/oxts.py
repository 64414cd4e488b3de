"""KITTI OXTS (GPS/INS) records: parsing and the devkit's conversion to metric poses.

An OXTS record is one line of numbers whose meaning ``oxts/dataformat.txt`` lists,
one ``name: description`` line per field (``lat, lon, alt, roll, pitch, yaw, vn, ve,
vf, vl, vu, ax, ay, az, af, al, au, wx, wy, wz, wf, wl, wu, pos_accuracy,
vel_accuracy, navstat, numsats, posmode, velmode, orimode``). The official file
names the z acceleration ``ay`` a second time ("acceleration in z"); that known
misprint is read as ``az``, any other repeated name is an error.

Poses follow the KITTI devkit (``convertOxtsToPose``): Mercator scale
``s = cos(lat0)`` from the first fix, ``er = 6378137`` m,
``tx = s * er * lon * pi / 180``, ``ty = s * er * ln(tan((90 + lat) * pi / 360))``,
``tz = alt``, rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (yaw 0 = east, counter-clockwise),
then translated so the first fix is the origin. The result is a local east-north-up
frame (x east, y north, z up) whose axes are those of the OXTS unit: x forward, y
left, z up, the project's vehicle frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.recordings.kitti_files import read_text
from stereoloc_gym.recordings.types import RecordingError

#: Earth radius of the KITTI devkit's Mercator projection, metres.
EARTH_RADIUS_M = 6378137.0

#: Fields the readers need from every record.
REQUIRED_FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw", "vf", "wz", "pos_accuracy")


def read_oxts_dataformat(path: str | Path) -> tuple[str, ...]:
    """Field names of an OXTS ``dataformat.txt``, in record order.

    Raises:
        RecordingError: the file is missing, a line has no ``name:``, a name repeats
            (other than the devkit's ``ay``/``az`` misprint), or a required field
            (:data:`REQUIRED_FIELDS`) is absent; the message names the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: OXTS dataformat file not found")
    names: list[str] = []
    for lineno, line in enumerate(read_text(path, "OXTS dataformat file").splitlines(), start=1):
        if not line.strip():
            continue
        name, sep, desc = line.partition(":")
        name = name.strip()
        if not sep or not name or " " in name:
            raise RecordingError(f"{path}, line {lineno}: expected 'name: description'")
        if name in names:
            if name == "ay" and "in z" in desc and "az" not in names:
                name = "az"
            else:
                raise RecordingError(f"{path}, line {lineno}: field {name!r} repeats")
        names.append(name)
    missing = [f for f in REQUIRED_FIELDS if f not in names]
    if missing:
        raise RecordingError(f"{path}: required OXTS fields missing: {', '.join(missing)}")
    return tuple(names)


def read_oxts_record(path: str | Path, fields: tuple[str, ...]) -> NDArray[np.float64]:
    """One OXTS record (``oxts/data/NNNNNNNNNN.txt``, a single line).

    Args:
        path: the record file.
        fields: the names from :func:`read_oxts_dataformat`.

    Returns:
        ``(len(fields),) float64`` values (NaN where the log says ``nan``).

    Raises:
        RecordingError: the file is missing or empty, has more than one line, a value
            is not a number, or the value count differs from the field count (a
            truncated line); the message names the file, the line and the counts.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: OXTS record not found")
    lines = [ln for ln in read_text(path, "OXTS record").splitlines() if ln.strip()]
    if len(lines) != 1:
        raise RecordingError(f"{path}: expected one line of OXTS values, found {len(lines)}")
    try:
        vals = np.array([float(v) for v in lines[0].split()], dtype=np.float64)
    except ValueError as exc:
        raise RecordingError(f"{path}, line 1: not numeric ({exc})") from None
    if vals.size != len(fields):
        raise RecordingError(
            f"{path}, line 1: {vals.size} values, but dataformat.txt lists {len(fields)} "
            "fields (truncated record?)"
        )
    return vals


def oxts_to_poses(
    lat_deg: NDArray[np.float64],
    lon_deg: NDArray[np.float64],
    alt_m: NDArray[np.float64],
    rpy_rad: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Metric poses of OXTS fixes, the KITTI devkit's way (see the module docs).

    Args:
        lat_deg, lon_deg, alt_m: ``(T,)`` geodetic fixes; the first one is the origin.
        rpy_rad: ``(T, 3)`` roll, pitch, yaw of the unit.

    Returns:
        ``(T, 4, 4) float64`` ``world_T_imu``, world = local east-north-up metres with
        the first fix at the origin (the axes are not rotated).
    """
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    alt = np.asarray(alt_m, dtype=np.float64)
    rpy = np.asarray(rpy_rad, dtype=np.float64)
    scale = np.cos(np.radians(lat[0]))
    tx = scale * EARTH_RADIUS_M * np.radians(lon)
    ty = scale * EARTH_RADIUS_M * np.log(np.tan(np.radians(90.0 + lat) / 2.0))
    xyz = np.stack([tx - tx[0], ty - ty[0], alt - alt[0]], axis=1)
    return np.asarray(xyzrpy_to_matrix(np.concatenate([xyz, rpy], axis=1)).reshape(-1, 4, 4))
