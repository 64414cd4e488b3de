"""The stereo rig: intrinsics, baseline, resolution and the fixed ``vehicle_T_camera``."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.errors import StereoLocError

#: ``format`` value of calibration files (written by ``stereoloc calibrate``).
CALIBRATION_FORMAT = "stereoloc-calibration"
#: Key of the estimated ``[x, y, z, roll, pitch, yaw]`` (m, deg) in a calibration file.
CALIBRATION_KEY = "vehicle_T_camera_xyzrpy"
#: Key of the same estimate as the optical ``4x4`` ``vehicle_T_camera`` (optional).
CALIBRATION_MATRIX_KEY = "vehicle_T_camera"
#: Largest departure from rigidity (``R^T R - I``, entries) a file's matrix may have.
CALIBRATION_RIGID_TOL = 1e-6
#: Largest disagreement between a file's matrix and its vector: rotation entries and
#: translation metres.
CALIBRATION_AGREE_TOL = 1e-6

#: Height of the vehicle origin (the GNSS antenna) above the ground, metres.
ANTENNA_HEIGHT_M = 1.7

#: ``vehicle-aligned (x fwd, y left, z up) -> OpenCV optical (x right, y down, z fwd)``.
ALIGNED_T_OPTICAL = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

_PRESETS = {
    "default": dict(width=640, height=192, fx=358.0, fy=358.0, cx=319.5, cy=95.5, baseline_m=0.54),
    "kitti": dict(width=1242, height=375, fx=721.5, fy=721.5, cx=609.6, cy=172.9, baseline_m=0.54),
}


class RigSettings(Protocol):
    """What :meth:`StereoRig.from_config` reads from a scenario's rig settings.

    :class:`stereoloc_gym.config.RigConfig` has these fields (see it for their
    meaning); the structural type keeps core free of the config layer above it.
    """

    @property
    def preset(self) -> str:
        """Intrinsics and resolution preset: ``"default"`` or ``"kitti"``."""
        ...

    @property
    def width(self) -> int:
        """Image width, pixels; 0 keeps the preset's."""
        ...

    @property
    def height(self) -> int:
        """Image height, pixels; 0 keeps the preset's."""
        ...

    @property
    def fx(self) -> float:
        """Focal length along x, pixels; 0 keeps the preset's."""
        ...

    @property
    def fy(self) -> float:
        """Focal length along y, pixels; 0 keeps the preset's."""
        ...

    @property
    def cx(self) -> float:
        """Principal point x, pixels; 0 keeps the preset's."""
        ...

    @property
    def cy(self) -> float:
        """Principal point y, pixels; 0 keeps the preset's."""
        ...

    @property
    def baseline_m(self) -> float:
        """Stereo baseline, metres; 0 keeps the preset's."""
        ...

    @property
    def vehicle_T_camera(self) -> tuple[float, float, float, float, float, float]:
        """``[x, y, z, roll, pitch, yaw]`` (m, deg) of the left camera's vehicle-aligned
        frame in the vehicle frame."""
        ...

    @property
    def max_depth_m(self) -> float:
        """Depth beyond which measurements are invalid, metres."""
        ...


@dataclass(frozen=True)
class StereoRig:
    """A rectified stereo pair; the left camera is the stereo frame.

    Attributes:
        width, height: image size, pixels.
        fx, fy, cx, cy: pinhole intrinsics of both cameras, pixels.
        baseline_m: right camera offset along the left camera's +x axis, metres.
        vehicle_T_camera: ``(4, 4)`` pose of the left camera's OpenCV optical frame
            in the vehicle frame.
        max_depth_m: depth beyond which measurements are treated as invalid.
        camera_height_m: height of the left camera above the ground when the vehicle
            stands level, metres (the prior of the ground fit in pruning).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    vehicle_T_camera: NDArray[np.float64]
    max_depth_m: float = 80.0
    camera_height_m: float = 1.6

    @classmethod
    def from_config(cls, cfg: RigSettings) -> StereoRig:
        """Fill a rig from its preset and the explicit (non-zero) values of ``cfg``
        (a :class:`stereoloc_gym.config.RigConfig`)."""
        vals = dict(_PRESETS[cfg.preset])
        for key in vals:
            v = getattr(cfg, key)
            if v:
                vals[key] = v
        return cls(
            vehicle_T_camera=aligned_xyzrpy_deg_to_camera(cfg.vehicle_T_camera),
            max_depth_m=cfg.max_depth_m,
            camera_height_m=ANTENNA_HEIGHT_M + cfg.vehicle_T_camera[2],
            **vals,
        )

    @property
    def K(self) -> NDArray[np.float64]:
        """``(3, 3)`` camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def left_T_right(self) -> NDArray[np.float64]:
        """``(4, 4)`` pose of the right camera in the left camera frame."""
        T = np.eye(4)
        T[0, 3] = self.baseline_m
        return T

    def scaled(self, factor: int) -> StereoRig:
        """The same rig at ``1/factor`` resolution (pixel-centre-consistent intrinsics)."""
        if factor == 1:
            return self
        w, h = self.width // factor, self.height // factor
        return StereoRig(
            width=w,
            height=h,
            fx=self.fx / factor,
            fy=self.fy / factor,
            cx=(self.cx + 0.5) / factor - 0.5,
            cy=(self.cy + 0.5) / factor - 0.5,
            baseline_m=self.baseline_m,
            vehicle_T_camera=self.vehicle_T_camera,
            max_depth_m=self.max_depth_m,
            camera_height_m=self.camera_height_m,
        )


def aligned_xyzrpy_deg_to_camera(xyzrpy_deg: Any) -> NDArray[np.float64]:
    """Optical ``(4, 4)`` ``vehicle_T_camera`` of ``[x, y, z, roll, pitch, yaw]`` (m, deg)
    of the camera's vehicle-aligned frame (the rig config's convention)."""
    x, y, z, r, p, yw = (float(v) for v in xyzrpy_deg)
    aligned = xyzrpy_to_matrix([x, y, z, math.radians(r), math.radians(p), math.radians(yw)])
    return aligned @ ALIGNED_T_OPTICAL


class CalibrationFileError(StereoLocError, ValueError):
    """A calibration file is missing or malformed; the message names the file and key."""


def read_calibration_file(path: str | Path) -> tuple[float, ...]:
    """The ``[x, y, z, roll, pitch, yaw]`` (m, deg) of a calibration file.

    The file is JSON with ``"format": "stereoloc-calibration"`` and
    ``"vehicle_T_camera_xyzrpy"``: 6 finite numbers, the camera's vehicle-aligned
    frame in the vehicle frame (see :class:`~stereoloc_gym.config.schema.RigConfig`).
    It may also hold ``"vehicle_T_camera"``, the same transform as the optical ``4x4``
    matrix (``write_calibration_file`` writes both): it must then be finite, rigid
    (``R^T R = I`` within :data:`CALIBRATION_RIGID_TOL`, ``det R = +1``, last row
    ``[0, 0, 0, 1]``) and agree with the vector (:data:`CALIBRATION_AGREE_TOL`).

    Raises:
        CalibrationFileError: naming the file and the key at fault.
    """
    p = Path(path)
    if not p.is_file():
        raise CalibrationFileError(f"calibration file {str(p)!r} does not exist")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationFileError(f"{p}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise CalibrationFileError(f"{p}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") != CALIBRATION_FORMAT:
        raise CalibrationFileError(
            f"{p}: key 'format' must be {CALIBRATION_FORMAT!r}, got {data.get('format')!r}"
        )
    v = data.get(CALIBRATION_KEY)
    ok = (
        isinstance(v, list)
        and len(v) == 6
        and all(isinstance(a, int | float) and not isinstance(a, bool) for a in v)
        and all(math.isfinite(a) for a in v)
    )
    if not ok:
        raise CalibrationFileError(
            f"{p}: key {CALIBRATION_KEY!r} must be 6 finite numbers (x, y, z m; roll, "
            f"pitch, yaw deg), got {v!r}"
        )
    xyzrpy = tuple(float(a) for a in v)
    if CALIBRATION_MATRIX_KEY in data:
        _check_calibration_matrix(p, data[CALIBRATION_MATRIX_KEY], xyzrpy)
    return xyzrpy


def _check_calibration_matrix(p: Path, m: Any, xyzrpy: tuple[float, ...]) -> None:
    """A calibration file's ``vehicle_T_camera``: finite, rigid, and the vector's matrix."""
    key = CALIBRATION_MATRIX_KEY
    ok = (
        isinstance(m, list)
        and len(m) == 4
        and all(isinstance(row, list) and len(row) == 4 for row in m)
        and all(
            isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a)
            for row in m
            for a in row
        )
    )
    if not ok:
        raise CalibrationFileError(
            f"{p}: key {key!r} must be a 4x4 list of finite numbers, got {m!r}"
        )
    T = np.asarray(m, dtype=np.float64)
    R = T[:3, :3]
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise CalibrationFileError(f"{p}: key {key!r}: last row must be [0, 0, 0, 1], got {m[3]}")
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if off > CALIBRATION_RIGID_TOL or det < 0:
        raise CalibrationFileError(
            f"{p}: key {key!r} is not a rigid transform: its rotation part is "
            f"{'not orthonormal' if off > CALIBRATION_RIGID_TOL else 'a reflection'} "
            f"(max |R^T R - I| = {off:.3g}, det = {det:.6g})"
        )
    expected = aligned_xyzrpy_deg_to_camera(xyzrpy)
    dr = float(np.abs(R - expected[:3, :3]).max())
    dt = float(np.abs(T[:3, 3] - expected[:3, 3]).max())
    if dr > CALIBRATION_AGREE_TOL or dt > CALIBRATION_AGREE_TOL:
        raise CalibrationFileError(
            f"{p}: key {key!r} disagrees with key {CALIBRATION_KEY!r} "
            f"(rotation entries differ by up to {dr:.3g}, translation by up to {dt:.3g} m)"
        )
