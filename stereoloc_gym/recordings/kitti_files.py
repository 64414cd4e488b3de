"""Parsers of the KITTI text files shared by the odometry and raw readers.

Calibration files (``key: v0 v1 ...`` lines), pose files (12 floats per line, a
row-major ``3x4`` ``[R | t]``), ``times.txt`` (seconds, one per line) and raw-data
``timestamps.txt`` (``YYYY-MM-DD HH:MM:SS.fffffffff``), and the GPS fixes of
``kitti_gps/KittiGps_converted.txt`` (``Time,X,Y,Z`` rows). Every error is a
:class:`~stereoloc_gym.recordings.types.RecordingError` naming the file and the line
or key at fault. All functions are pure (they only read files).
"""

from __future__ import annotations

import calendar
import re
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.recordings.types import RecordingError

#: Largest ``|R^T R - I|`` entry accepted for a logged rotation (KITTI prints 7 digits).
ROTATION_TOL = 1e-3

_TIMESTAMP = re.compile(r"^(\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2})(?:\.(\d{1,9}))?$")


def read_text(path: Path, what: str) -> str:
    """The text of a small KITTI file, or an error naming it.

    Args:
        path: the file.
        what: what it should be (``"calibration file"``), for the message.

    Raises:
        RecordingError: the file cannot be read or is not text (UTF-8), naming the file
            and the byte at fault.
    """
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise RecordingError(
            f"{path}: not a text {what} (byte {exc.start} is 0x{exc.object[exc.start]:02x}, "
            "not UTF-8 text)"
        ) from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None


def check_intrinsics(P: NDArray[np.float64], key: str, path: str | Path) -> None:
    """Refuse a projection matrix whose focal lengths are not positive.

    Args:
        P: ``(3, 4)`` projection matrix of a rectified camera.
        key: its entry in the calibration file (``"P0"``), for the message.
        path: the file, for the message.

    Raises:
        RecordingError: ``fx = P[0, 0]`` or ``fy = P[1, 1]`` is not > 0, or the
            bottom row is not ``[0, 0, 1, *]``; the message names the file and the key.
    """
    for name, v in (("fx", P[0, 0]), ("fy", P[1, 1])):
        if not v > 0:
            raise RecordingError(
                f"{path}: {key!r}: focal length {name} = {float(v)!r} px, must be > 0"
            )
    if not np.allclose(P[2, :3], (0.0, 0.0, 1.0)):
        raise RecordingError(
            f"{path}: {key!r}: bottom row {P[2].tolist()} is not [0, 0, 1, t] (not a "
            "rectified camera's projection)"
        )


def read_calib_file(path: str | Path) -> dict[str, str]:
    """Read a KITTI ``key: values`` calibration file.

    Args:
        path: the file (``calib.txt``, ``calib_cam_to_cam.txt``, ...).

    Returns:
        ``{key: the text after the colon, stripped}``, in file order.

    Raises:
        RecordingError: the file is missing, a non-empty line has no ``key:``, or a
            key repeats; the message names the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: calibration file not found")
    out: dict[str, str] = {}
    for lineno, line in enumerate(read_text(path, "calibration file").splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not key or " " in key:
            raise RecordingError(f"{path}, line {lineno}: expected 'KEY: values', got {line!r}")
        if key in out:
            raise RecordingError(f"{path}, line {lineno}: key {key!r} repeats")
        out[key] = value.strip()
    return out


def calib_matrix(
    calib: dict[str, str], key: str, shape: tuple[int, ...], path: str | Path
) -> NDArray[np.float64]:
    """One numeric entry of a parsed calibration file, reshaped (row-major).

    Args:
        calib: the output of :func:`read_calib_file`.
        key: the entry, e.g. ``"P0"`` or ``"R_rect_00"``.
        shape: the expected shape, e.g. ``(3, 4)``.
        path: the file it came from (for messages).

    Returns:
        ``shape`` float64 array.

    Raises:
        RecordingError: the key is missing, a value is not a finite number, or the
            count does not match ``shape``; the message names the file and the key.
    """
    if key not in calib:
        have = ", ".join(calib) or "none"
        raise RecordingError(f"{path}: no {key!r} entry (keys present: {have})")
    try:
        values = np.array([float(v) for v in calib[key].split()], dtype=np.float64)
    except ValueError as exc:
        raise RecordingError(f"{path}: {key!r} is not numeric ({exc})") from None
    n = int(np.prod(shape))
    if values.size != n:
        raise RecordingError(f"{path}: {key!r} has {values.size} values, expected {n}")
    if not np.all(np.isfinite(values)):
        raise RecordingError(f"{path}: {key!r} has non-finite values")
    return values.reshape(shape)


def rigid_from_rt(rotation: NDArray[np.float64], translation: NDArray[np.float64]) -> NDArray:
    """``(4, 4)`` pose from a ``(3, 3)`` rotation and a ``(3,)`` translation."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def rigidity_error(rotation: NDArray[np.float64]) -> float:
    """How far a ``(3, 3)`` matrix is from a rotation: ``max |R^T R - I|``, or inf if
    its determinant is not positive."""
    if not np.all(np.isfinite(rotation)) or np.linalg.det(rotation) <= 0.0:
        return float("inf")
    return float(np.abs(rotation.T @ rotation - np.eye(3)).max())


def nearest_rotation(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation closest (Frobenius) to a near-orthonormal ``(3, 3)`` matrix."""
    u, _, vt = np.linalg.svd(rotation)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def read_kitti_poses(path: str | Path) -> NDArray[np.float64]:
    """Read a KITTI pose file: one row-major ``3x4`` ``[R | t]`` (12 floats) per line.

    The rotations are checked for rigidity (:data:`ROTATION_TOL`) and then snapped to
    the nearest rotation, so the returned poses are exactly rigid.

    Args:
        path: e.g. ``poses/00.txt``; each line is ``cam0_first_T_cam0`` of one frame.

    Returns:
        ``(N, 4, 4) float64`` poses.

    Raises:
        RecordingError: the file is missing or empty, or a line has not 12 numbers, a
            NaN/inf, or a non-rigid rotation; the message names the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: pose file not found")
    poses = []
    for lineno, line in enumerate(read_text(path, "pose file").splitlines(), start=1):
        if not line.strip():
            raise RecordingError(f"{path}, line {lineno}: empty line in a pose file")
        try:
            vals = np.array([float(v) for v in line.split()], dtype=np.float64)
        except ValueError as exc:
            raise RecordingError(f"{path}, line {lineno}: not numeric ({exc})") from None
        if vals.size != 12:
            raise RecordingError(f"{path}, line {lineno}: {vals.size} values, expected 12")
        if not np.all(np.isfinite(vals)):
            raise RecordingError(f"{path}, line {lineno}: non-finite value (NaN or inf)")
        m = vals.reshape(3, 4)
        err = rigidity_error(m[:, :3])
        if err > ROTATION_TOL:
            raise RecordingError(
                f"{path}, line {lineno}: the rotation is not rigid "
                f"(max |R^T R - I| = {err:.3g}, or det <= 0)"
            )
        poses.append(rigid_from_rt(nearest_rotation(m[:, :3]), m[:, 3]))
    if not poses:
        raise RecordingError(f"{path}: pose file is empty")
    return np.stack(poses)


def read_times_txt(path: str | Path) -> NDArray[np.float64]:
    """Read a KITTI odometry ``times.txt``: seconds, one per line, increasing.

    Returns:
        ``(N,) float64`` seconds as logged.

    Raises:
        RecordingError: a line is not a finite number or time does not increase;
            the message names the file and the line.
    """
    path = Path(path)
    out = []
    for lineno, line in enumerate(read_text(path, "times file").splitlines(), start=1):
        try:
            v = float(line)
        except ValueError:
            raise RecordingError(
                f"{path}, line {lineno}: not a time in seconds: {line!r}"
            ) from None
        if not np.isfinite(v) or (out and v <= out[-1]):
            raise RecordingError(f"{path}, line {lineno}: time {line.strip()} does not increase")
        out.append(v)
    if not out:
        raise RecordingError(f"{path}: no timestamps")
    return np.asarray(out, dtype=np.float64)


def read_kitti_timestamps(path: str | Path) -> NDArray[np.int64]:
    """Read a KITTI raw ``timestamps.txt`` (``YYYY-MM-DD HH:MM:SS.fffffffff`` lines).

    The clock is taken as UTC; the nanoseconds are kept exactly (no float on the way).

    Args:
        path: e.g. ``oxts/timestamps.txt``.

    Returns:
        ``(N,) int64`` nanoseconds since the Unix epoch, non-decreasing.

    Raises:
        RecordingError: the file is missing or empty, a line is malformed, or time
            goes backwards; the message names the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: timestamps file not found")
    out: list[int] = []
    for lineno, line in enumerate(read_text(path, "timestamps file").splitlines(), start=1):
        m = _TIMESTAMP.match(line.strip())
        if m is None:
            raise RecordingError(
                f"{path}, line {lineno}: expected 'YYYY-MM-DD HH:MM:SS.fffffffff', got {line!r}"
            )
        try:
            secs = calendar.timegm(time.strptime(m.group(1), "%Y-%m-%d %H:%M:%S"))
        except ValueError as exc:
            raise RecordingError(f"{path}, line {lineno}: {exc}") from None
        frac = (m.group(2) or "").ljust(9, "0")
        ns = secs * 1_000_000_000 + int(frac or "0")
        if out and ns < out[-1]:
            raise RecordingError(f"{path}, line {lineno}: time goes backwards")
        out.append(ns)
    if not out:
        raise RecordingError(f"{path}: no timestamps")
    return np.asarray(out, dtype=np.int64)


def read_kitti_gps(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read ``KittiGps_converted.txt`` (header ``Time,X,Y,Z``; seconds, metres).

    Returns:
        ``(t_s (N,), xyz_m (N, 3))``.

    Raises:
        RecordingError: the file is missing, the header differs, or a row is not four
            finite numbers; the message names the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: GPS file not found")
    lines = read_text(path, "GPS file").splitlines()
    if not lines or lines[0].replace(" ", "") != "Time,X,Y,Z":
        raise RecordingError(f"{path}, line 1: expected the header 'Time,X,Y,Z'")
    rows = []
    for lineno, line in enumerate(lines[1:], start=2):
        try:
            row = [float(v) for v in line.split(",")]
        except ValueError:
            row = []
        if len(row) != 4 or not np.all(np.isfinite(row)):
            raise RecordingError(f"{path}, line {lineno}: expected 4 finite numbers, got {line!r}")
        rows.append(row)
    if not rows:
        raise RecordingError(f"{path}: no fixes after the header")
    data = np.asarray(rows, dtype=np.float64)
    return data[:, 0], data[:, 1:]
