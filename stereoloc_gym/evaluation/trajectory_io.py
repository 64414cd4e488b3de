"""The one I/O module for trajectory files: TUM and KITTI poses, and KITTI time stamps.

Nothing else in the package reads or writes these formats. Every pose is
``world_T_vehicle`` (the vehicle frame in the map frame, as
:mod:`stereoloc_gym.envs.stereoloc` defines it), metres.

**TUM** (``*.tum``): an optional ``#`` comment line, then one line per pose
``timestamp tx ty tz qx qy qz qw`` (seconds, metres, unit quaternion; written with
``qw >= 0``), space separated: the format ``evo`` and the TUM RGB-D tools read.

**KITTI poses** (``*.kitti.txt``): one line per pose, the 12 numbers of the top 3x4
block of the 4x4 pose, row-major (``r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz``),
space separated, no timestamps and no comments: the format of the KITTI odometry
benchmark's ``poses/XX.txt`` and of ``evo_traj kitti``.

**KITTI times** (``times.txt``): one time stamp in seconds a line, line ``k`` for pose
``k``.

Writers are atomic: each file is written to a temporary file beside it, fsynced and
renamed over the target, so a reader never sees half a file. Readers raise
:class:`TrajectoryFileError` naming the file and the 1-based line of the first bad one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stereoloc_gym.errors import InvalidValueError, MissingFileError, StereoLocError

__all__ = [
    "KITTI_SUFFIX",
    "TUM_HEADER",
    "TrajectoryFileError",
    "TumTrajectory",
    "format_kitti",
    "format_times",
    "format_tum",
    "read_kitti",
    "read_times",
    "read_tum",
    "write_kitti",
    "write_times",
    "write_tum",
]

TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"
KITTI_SUFFIX = ".kitti.txt"

#: how far a read quaternion's norm, or a read rotation block from orthonormal
#: (max |R^T R - I|), may be before the line is refused (a column-order mistake).
_UNIT_TOL = 1e-3

ArrayLike1D = Any  # a 1-D sequence of floats


class TrajectoryFileError(StereoLocError, ValueError):
    """A TUM, KITTI poses or times file is malformed; the message names file and line."""


# --------------------------------------------------------------------------- helpers


def _poses_array(poses: NDArray[np.float64], what: str) -> NDArray[np.float64]:
    P = np.asarray(poses, dtype=np.float64)
    if P.size == 0:
        return np.zeros((0, 4, 4))
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise InvalidValueError(f"{what} poses must have shape (T, 4, 4), got {P.shape}")
    bad = np.flatnonzero(~np.isfinite(P).all(axis=(1, 2)))
    if bad.size:
        raise InvalidValueError(f"{what} pose {bad[0]} is not finite")
    return P


def _times_array(t_s: ArrayLike1D, n: int, what: str) -> NDArray[np.float64]:
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    if len(t) != n:
        raise InvalidValueError(f"{what}: {len(t)} timestamps for {n} poses")
    if not np.isfinite(t).all():
        raise InvalidValueError(f"{what}: timestamps must be finite")
    return t


def _write_atomic(path: str | Path, text: str) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w", encoding="ascii") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, p)
    return p


def _numeric_lines(path: str | Path, what: str) -> list[tuple[int, str, list[float] | None]]:
    """``(line number, text, numbers or None)`` of each non-blank, non-``#`` line."""
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"{what} file {str(p)!r} does not exist")
    out: list[tuple[int, str, list[float] | None]] = []
    with open(p, encoding="ascii", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            try:
                vals: list[float] | None = [float(v) for v in s.replace(",", " ").split()]
            except ValueError:
                vals = None
            if vals is not None and not all(np.isfinite(vals)):
                vals = None
            out.append((lineno, s, vals))
    return out


# --------------------------------------------------------------------------- TUM


def _rot_to_quat_xyzw(R: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.atleast_2d(Rotation.from_matrix(R).as_quat())  # (N, 4) x y z w
    q[q[:, 3] < 0] *= -1.0
    return q


def format_tum(t_s: ArrayLike1D, poses: NDArray[np.float64]) -> str:
    """TUM text of ``(T,)`` timestamps (s) and ``(T, 4, 4)`` poses, with a ``#`` header.

    Raises:
        InvalidValueError: counts differ, or a timestamp or pose is not finite.
    """
    P = _poses_array(poses, "TUM")
    t = _times_array(t_s, len(P), "TUM")
    lines = [TUM_HEADER]
    if len(P):
        q = _rot_to_quat_xyzw(P[:, :3, :3])
        for k in range(len(P)):
            x, y, z = P[k, :3, 3]
            qx, qy, qz, qw = q[k]
            lines.append(f"{t[k]:.6f} {x:.6f} {y:.6f} {z:.6f} {qx:.9f} {qy:.9f} {qz:.9f} {qw:.9f}")
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, t_s: ArrayLike1D, poses: NDArray[np.float64]) -> Path:
    """Write a TUM trajectory atomically (temporary file, fsync, rename); returns the path."""
    return _write_atomic(path, format_tum(t_s, poses))


@dataclass(frozen=True)
class TumTrajectory:
    """A TUM trajectory: ``t_s`` ``(T,)`` s, ``xyz`` ``(T, 3)`` m, ``quat_xyzw`` ``(T, 4)``."""

    t_s: NDArray[np.float64]
    xyz: NDArray[np.float64]
    quat_xyzw: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t_s)

    def poses(self) -> NDArray[np.float64]:
        """``(T, 4, 4)`` homogeneous ``world_T_vehicle`` poses."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        if len(self):
            T[:, :3, :3] = Rotation.from_quat(self.quat_xyzw).as_matrix()
            T[:, :3, 3] = self.xyz
        return T


def read_tum(path: str | Path) -> TumTrajectory:
    """Read a TUM file (``#`` comments and blank lines skipped, 8 numbers a line).

    Raises:
        MissingFileError: no such file.
        TrajectoryFileError: a line without 8 finite numbers, or a quaternion whose norm
            is not 1 (within 1e-3), naming the file and line.
    """
    rows: list[list[float]] = []
    for lineno, s, vals in _numeric_lines(path, "TUM"):
        if vals is None or len(vals) != 8:
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', "
                f"got {s[:80]!r}"
            )
        qn = float(np.linalg.norm(vals[4:8]))
        if abs(qn - 1.0) > _UNIT_TOL:
            raise TrajectoryFileError(
                f"{path}:{lineno}: quaternion 'qx qy qz qw' has norm {qn:.6g}, expected 1 "
                "(TUM columns are timestamp tx ty tz qx qy qz qw)"
            )
        rows.append(vals)
    a = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return TumTrajectory(t_s=a[:, 0].copy(), xyz=a[:, 1:4].copy(), quat_xyzw=a[:, 4:8].copy())


# --------------------------------------------------------------------------- KITTI


def format_kitti(poses: NDArray[np.float64]) -> str:
    """KITTI poses text of ``(T, 4, 4)`` poses: 12 numbers a line, the top 3x4, row-major.

    Raises:
        InvalidValueError: a pose is not finite or the array is not ``(T, 4, 4)``.
    """
    P = _poses_array(poses, "KITTI")
    rows = P[:, :3, :].reshape(-1, 12)
    return "".join(" ".join(f"{v:.12e}" for v in row) + "\n" for row in rows)


def write_kitti(path: str | Path, poses: NDArray[np.float64]) -> Path:
    """Write KITTI poses atomically (temporary file, fsync, rename); returns the path."""
    return _write_atomic(path, format_kitti(poses))


def read_kitti(path: str | Path) -> NDArray[np.float64]:
    """Read a KITTI poses file: ``(T, 4, 4)`` poses, bottom row ``[0, 0, 0, 1]``.

    Blank lines are skipped; every other line must hold 12 finite numbers whose
    rotation block is orthonormal with determinant +1 (within 1e-3).

    Raises:
        MissingFileError: no such file.
        TrajectoryFileError: a bad line, naming the file and line.
    """
    mats: list[NDArray[np.float64]] = []
    for lineno, s, vals in _numeric_lines(path, "KITTI poses"):
        if vals is None or len(vals) != 12:
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected 12 numbers (the top 3x4 of a pose, row-major), "
                f"got {s[:80]!r}"
            )
        M = np.eye(4)
        M[:3, :] = np.reshape(vals, (3, 4))
        R = M[:3, :3]
        ortho = float(np.abs(R.T @ R - np.eye(3)).max())
        if ortho > _UNIT_TOL or np.linalg.det(R) <= 0.0:
            raise TrajectoryFileError(
                f"{path}:{lineno}: the rotation block is not a rotation "
                f"(max |R^T R - I| = {ortho:.3g}, det R = {np.linalg.det(R):.3g})"
            )
        mats.append(M)
    return np.array(mats, dtype=np.float64).reshape(-1, 4, 4)


def format_times(t_s: ArrayLike1D) -> str:
    """KITTI ``times.txt`` text: one time stamp (s) a line."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    t = _times_array(t, len(t), "times")
    return "".join(f"{v:.6f}\n" for v in t)


def write_times(path: str | Path, t_s: ArrayLike1D) -> Path:
    """Write a KITTI ``times.txt`` atomically; returns the path."""
    return _write_atomic(path, format_times(t_s))


def read_times(path: str | Path) -> NDArray[np.float64]:
    """Read a KITTI ``times.txt``: ``(T,)`` seconds.

    Raises:
        MissingFileError: no such file.
        TrajectoryFileError: a line that is not one finite number, naming file and line.
    """
    out: list[float] = []
    for lineno, s, vals in _numeric_lines(path, "times"):
        if vals is None or len(vals) != 1:
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected one time stamp in seconds, got {s[:80]!r}"
            )
        out.append(vals[0])
    return np.array(out, dtype=np.float64)
