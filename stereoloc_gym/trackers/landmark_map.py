"""City GPS's landmark map and its file (``.npz``, versioned).

The file is a NumPy ``.npz`` archive with a ``format`` of :data:`MAP_FORMAT` and a
``version`` of :data:`MAP_VERSION`; its arrays are the fields of :class:`LandmarkMap`
(``build_info`` as a JSON string). :func:`save_map` writes a temporary file beside the
target and renames it, so a failed save leaves an existing map as it was;
:func:`load_map` checks every array's type, shape and range and raises an error naming
the file and the field at fault.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError, MissingFileError

FloatArray = NDArray[np.float64]

#: ``format`` entry of a landmark-map file.
MAP_FORMAT = "stereoloc-landmark-map"
#: ``version`` entry written (and the only one read).
MAP_VERSION = 1


class MapFileError(InvalidValueError):
    """A landmark-map file that cannot be read (names the file and the field)."""


@dataclass(frozen=True)
class LandmarkMap:
    """Poses of the mapping drive, landmarks, and their observations' descriptors.

    Attributes:
        world_T_vehicle: ``(N, 4, 4)`` adjusted mapping poses.
        points: ``(M, 3)`` landmarks, world metres.
        error_px: ``(M,)`` each landmark's mean back-projection error, pixels.
        obs_frame: ``(K,)`` mapping frame of each observation.
        obs_landmark: ``(K,)`` landmark of each observation.
        obs_uvd: ``(K, 3)`` observed ``(u, v, disparity)``, pixels.
        obs_descriptors: ``(K, D)`` the observation's descriptor.
        descriptor: descriptor kind (``"patch"`` or ``"orb"``).
        intrinsics: ``(7,)`` ``[width, height, fx, fy, cx, cy, baseline_m]`` of the rig.
        vehicle_T_camera: ``(4, 4)`` the camera mount of the mapping drive.
        build_info: how the map was built (seconds, counts), JSON-friendly.
    """

    world_T_vehicle: FloatArray
    points: FloatArray
    error_px: FloatArray
    obs_frame: NDArray[np.int64]
    obs_landmark: NDArray[np.int64]
    obs_uvd: FloatArray
    obs_descriptors: NDArray[np.generic]
    descriptor: str
    intrinsics: FloatArray
    vehicle_T_camera: FloatArray
    build_info: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def rig_intrinsics(rig: StereoRig) -> FloatArray:
        """``(7,)`` the :attr:`intrinsics` of a rig."""
        return np.array(
            [rig.width, rig.height, rig.fx, rig.fy, rig.cx, rig.cy, rig.baseline_m], np.float64
        )

    def check_rig(self, rig: StereoRig, where: str) -> None:
        """Raise unless the map was built with ``rig``'s intrinsics.

        Args:
            rig: the episode's rig.
            where: what to name in the error (the map file).
        """
        if not np.allclose(self.intrinsics, self.rig_intrinsics(rig), rtol=1e-9, atol=1e-9):
            raise InvalidValueError(
                f"{where}: landmark map built for intrinsics {self.intrinsics.tolist()}, "
                f"the episode's rig has {self.rig_intrinsics(rig).tolist()}"
            )


_FIELDS = (
    "world_T_vehicle", "points", "error_px", "obs_frame", "obs_landmark", "obs_uvd",
    "obs_descriptors", "intrinsics", "vehicle_T_camera",
)  # fmt: skip


def save_map(m: LandmarkMap, path: str | Path) -> Path:
    """Write ``m`` to ``path`` (``.npz``; replaced atomically).

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(getattr(m, k)) for k in _FIELDS}
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # the mode open() would give, not mkstemp's 0600
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(
                fh, format=np.array(MAP_FORMAT), version=np.array(MAP_VERSION),
                descriptor=np.array(m.descriptor), build_info=np.array(json.dumps(m.build_info)),
                **arrays,
            )  # fmt: skip
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _need(z: Any, key: str, path: Path) -> NDArray[Any]:
    if key not in z.files:
        raise MapFileError(f"{path}: landmark map has no {key!r} array")
    return z[key]


def load_map(path: str | Path) -> LandmarkMap:
    """Read a landmark map written by :func:`save_map`.

    Raises:
        MissingFileError: no such file.
        MapFileError: not a landmark-map file, another version, or an array of the
            wrong type, shape or range (the message names the file and the field).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"{path}: no such landmark-map file")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise MapFileError(f"{path}: not a landmark-map .npz file ({exc})") from None
    if not hasattr(z, "files"):
        raise MapFileError(f"{path}: not a landmark-map .npz archive (a single array)")
    try:
        with z:
            fmt = str(_need(z, "format", path))
            if fmt != MAP_FORMAT:
                raise MapFileError(f"{path}: format {fmt!r}, expected {MAP_FORMAT!r}")
            ver = int(_need(z, "version", path))
            if ver != MAP_VERSION:
                raise MapFileError(
                    f"{path}: landmark-map version {ver}, this release reads {MAP_VERSION}"
                )
            a = {k: _need(z, k, path) for k in _FIELDS}
            descriptor = str(_need(z, "descriptor", path))
            info = json.loads(str(_need(z, "build_info", path)))
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        if isinstance(exc, MapFileError):
            raise
        why = f"{type(exc).__name__}: {exc}"
        raise MapFileError(f"{path}: unreadable landmark map ({why})") from None
    return _validated(a, descriptor, info, path)


def _validated(a: dict[str, NDArray[Any]], descriptor: str, info: Any, path: Path) -> LandmarkMap:
    def bad(key: str, why: str) -> MapFileError:
        return MapFileError(f"{path}: field {key!r} {why}")

    for key in ("world_T_vehicle", "points", "error_px", "obs_uvd", "intrinsics",
                "vehicle_T_camera"):  # fmt: skip
        if a[key].dtype.kind != "f" or not np.isfinite(a[key]).all():
            raise bad(key, f"must be finite floats (dtype {a[key].dtype})")
    for key in ("obs_frame", "obs_landmark"):
        if a[key].dtype.kind not in "iu":
            raise bad(key, f"must be integers (dtype {a[key].dtype})")
    n, m, k = len(a["world_T_vehicle"]), len(a["points"]), len(a["obs_frame"])
    shapes = {
        "world_T_vehicle": (n, 4, 4), "points": (m, 3), "error_px": (m,), "obs_frame": (k,),
        "obs_landmark": (k,), "obs_uvd": (k, 3), "intrinsics": (7,), "vehicle_T_camera": (4, 4),
    }  # fmt: skip
    for key, shape in shapes.items():
        if a[key].shape != shape:
            raise bad(key, f"has shape {a[key].shape}, expected {shape}")
    if a["obs_descriptors"].ndim != 2 or len(a["obs_descriptors"]) != k:
        raise bad("obs_descriptors", f"has shape {a['obs_descriptors'].shape}, expected ({k}, D)")
    if k and (a["obs_frame"].min() < 0 or a["obs_frame"].max() >= n):
        raise bad("obs_frame", f"indexes frames outside 0..{n - 1}")
    if k and (a["obs_landmark"].min() < 0 or a["obs_landmark"].max() >= m):
        raise bad("obs_landmark", f"indexes landmarks outside 0..{m - 1}")
    if descriptor not in ("patch", "orb"):
        raise MapFileError(f"{path}: unknown descriptor {descriptor!r}")
    if not isinstance(info, dict):
        raise bad("build_info", "must be a JSON object")
    return LandmarkMap(
        a["world_T_vehicle"].astype(np.float64), a["points"].astype(np.float64),
        a["error_px"].astype(np.float64), a["obs_frame"].astype(np.int64),
        a["obs_landmark"].astype(np.int64), a["obs_uvd"].astype(np.float64),
        a["obs_descriptors"], descriptor, a["intrinsics"].astype(np.float64),
        a["vehicle_T_camera"].astype(np.float64), info,
    )  # fmt: skip


__all__ = ["MAP_FORMAT", "MAP_VERSION", "LandmarkMap", "MapFileError", "load_map", "save_map"]
