"""KITTI readers in one place: the odometry layout (:mod:`.kitti_odometry`), the raw
layout (:mod:`.kitti_raw`, OXTS records in :mod:`.oxts`) and the shared file parsers
(:mod:`.kitti_files`)."""

from stereoloc_gym.recordings.frames import read_velodyne_bin
from stereoloc_gym.recordings.kitti_files import (
    read_kitti_gps,
    read_kitti_poses,
    read_kitti_timestamps,
)
from stereoloc_gym.recordings.kitti_odometry import (
    NOMINAL_VEHICLE_T_CAM0,
    kitti_sequence_antenna_track,
    read_kitti_odometry,
)
from stereoloc_gym.recordings.kitti_raw import read_kitti_raw, sensor_timestamps
from stereoloc_gym.recordings.oxts import oxts_to_poses

__all__ = [
    "NOMINAL_VEHICLE_T_CAM0",
    "kitti_sequence_antenna_track",
    "oxts_to_poses",
    "read_kitti_gps",
    "read_kitti_odometry",
    "read_kitti_poses",
    "read_kitti_raw",
    "read_kitti_timestamps",
    "read_velodyne_bin",
    "sensor_timestamps",
]
