"""Recorded drives: readers of KITTI and of the project's own log format, and the
episode source that replays them (see :mod:`stereoloc_gym.recordings.recording`). The GNSS
noise fit to real fixes is :mod:`stereoloc_gym.recordings.gnss_fit` (not imported here, so
that ``python -m stereoloc_gym.recordings.gnss_fit`` runs it cleanly)."""

from stereoloc_gym.recordings.frames import load_depth, load_image, read_velodyne_bin
from stereoloc_gym.recordings.kitti import (
    NOMINAL_VEHICLE_T_CAM0,
    oxts_to_poses,
    read_kitti_odometry,
    read_kitti_poses,
    read_kitti_raw,
    read_kitti_timestamps,
    sensor_timestamps,
)
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import FrameFiles, RecordedGnss, RecordingError

__all__ = [
    "NOMINAL_VEHICLE_T_CAM0",
    "FrameFiles",
    "RecordedGnss",
    "Recording",
    "RecordingError",
    "load_depth",
    "load_image",
    "oxts_to_poses",
    "read_kitti_odometry",
    "read_kitti_poses",
    "read_kitti_raw",
    "read_kitti_timestamps",
    "read_velodyne_bin",
    "sensor_timestamps",
]
