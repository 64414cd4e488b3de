"""A recorded drive, whatever its on-disk format: the one type every log reader returns.

Readers (:mod:`stereoloc_gym.logs.kitti`, :mod:`stereoloc_gym.logs.native`) parse
their layout, check it, and return a :class:`Recording`; the replay source turns a
recording into the env's episode source. Images, depth maps and lidar scans stay on
disk until a frame asks for them, so a long drive costs only its metadata in memory.

Frames and conventions (see DESIGN.md):

* world frame: local metric, x and y horizontal, z up, metres; a reader documents
  where it puts the origin (and keeps the geodetic origin when the log has one);
* vehicle frame: x forward, y left, z up, origin at the GNSS antenna (for KITTI, the
  OXTS unit);
* camera frame: OpenCV, the left rectified camera is the stereo frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import FrameIndexError
from stereoloc_gym.recordings.types import FrameFiles, RecordedGnss, RecordingError

_WHAT = {
    "left": "left image",
    "right": "right image",
    "depth": "depth map",
    "lidar": "lidar scan",
    "disparity": "disparity map",
}


@dataclass(frozen=True)
class Recording:
    """One recorded drive.

    Attributes:
        name: a short name (``"kitti_odometry_06"``).
        root: the directory it was read from.
        format: ``"kitti_odometry"``, ``"kitti_raw"`` or ``"native"``.
        rig: the rectified stereo rig, with the log's ``vehicle_T_camera``.
        t_s: ``(T,) float64`` timestamps, seconds from the first frame, increasing.
        world_T_vehicle: ``(T, 4, 4) float64`` ground-truth poses.
        frames: ``T`` :class:`FrameFiles`.
        gnss: the logged GNSS-INS readings, or ``None`` (then the replay simulates
            them from the ground truth with the scenario's receiver model).
        odometry: ``(T, 2) float64`` logged speed (m/s) and yaw rate (rad/s), or
            ``None`` (then simulated from the ground truth).
        vehicle_T_lidar: ``(4, 4)`` pose of the lidar in the vehicle frame, when the
            log has scans.
        geodetic_origin: ``(lat_deg, lon_deg, alt_m)`` of the world origin, when known.
        notes: what the reader assumed or derived (shown in scenario descriptions).
        start_time_ns: absolute time of ``t_s = 0``, nanoseconds since the Unix epoch
            (UTC), when the log has absolute timestamps.
        bounds_xy: ``(2, 2) float64`` ``[[xmin, ymin], [xmax, ymax]]`` of the world
            the drive was recorded in, when the log states it (the env's pose box);
            ``None``: taken from the trajectory and the map.
        rate_hz: the nominal frame rate the log states, Hz (``None``: the replay
            takes the scenario's ``rate_hz``, checked against ``t_s``).
    """

    name: str
    root: Path
    format: str
    rig: StereoRig
    t_s: NDArray[np.float64]
    world_T_vehicle: NDArray[np.float64]
    frames: tuple[FrameFiles, ...]
    gnss: RecordedGnss | None = None
    odometry: NDArray[np.float64] | None = None
    vehicle_T_lidar: NDArray[np.float64] | None = None
    geodetic_origin: tuple[float, float, float] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    start_time_ns: int | None = None
    bounds_xy: NDArray[np.float64] | None = None
    rate_hz: float | None = None

    def __len__(self) -> int:
        return len(self.frames)

    def _file(self, k: int, kind: str) -> tuple[Path, FrameFiles]:
        if not 0 <= k < len(self.frames):
            raise FrameIndexError(f"{self.name}: frame index {k} out of range 0..{len(self) - 1}")
        f = self.frames[k]
        path = getattr(f, kind)
        if path is None:
            raise RecordingError(
                f"{self.name} ({self.root}): frame {f.frame_id} has no {_WHAT[kind]} in this log"
            )
        return path, f

    def left_image(self, k: int) -> NDArray[np.uint8]:
        """``(H, W, 3) uint8`` left image of frame ``k`` (grayscale replicated to RGB).

        Raises:
            RecordingError: the log has no left image for the frame, or the file is
                missing, unreadable or not of the rig's size.
        """
        from stereoloc_gym.recordings.frames import load_image

        path, f = self._file(k, "left")
        return load_image(path, (self.rig.height, self.rig.width), f.frame_id)

    def right_image(self, k: int) -> NDArray[np.uint8]:
        """``(H, W, 3) uint8`` right image of frame ``k``; see :meth:`left_image`."""
        from stereoloc_gym.recordings.frames import load_image

        path, f = self._file(k, "right")
        return load_image(path, (self.rig.height, self.rig.width), f.frame_id)

    def depth_m(self, k: int) -> NDArray[np.float32]:
        """``(H, W) float32`` logged stereo depth of frame ``k``, metres, 0 = invalid.

        Raises:
            RecordingError: the log has no depth for the frame, or the file is bad.
        """
        from stereoloc_gym.recordings.frames import load_depth

        path, f = self._file(k, "depth")
        return load_depth(path, (self.rig.height, self.rig.width), f.frame_id)

    def lidar_points(self, k: int) -> NDArray[np.float32]:
        """``(N, 4) float32`` scan of frame ``k``: x, y, z (lidar frame, m), reflectance.

        Raises:
            RecordingError: the log has no scan for the frame, or the file is bad.
        """
        from stereoloc_gym.recordings.frames import read_velodyne_bin

        path, f = self._file(k, "lidar")
        return read_velodyne_bin(path, f.frame_id)
