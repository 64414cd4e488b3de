"""Scoring trajectories: trajectory files (TUM, KITTI), absolute and relative pose
errors, KITTI drift, and the evaluation behind ``stereoloc eval``.

Imports only :mod:`stereoloc_gym.core` and :mod:`stereoloc_gym.errors`.
"""

from stereoloc_gym.evaluation.evaluate import TrajectoryEvaluation, evaluate_trajectories
from stereoloc_gym.evaluation.relative import (
    DriftResult,
    RelativeErrors,
    kitti_drift,
    relative_pose_errors,
)
from stereoloc_gym.evaluation.trajectory_io import (
    TrajectoryFileError,
    TumTrajectory,
    read_kitti,
    read_tum,
    write_kitti,
    write_tum,
)

__all__ = [
    "DriftResult",
    "RelativeErrors",
    "TrajectoryEvaluation",
    "TrajectoryFileError",
    "TumTrajectory",
    "evaluate_trajectories",
    "kitti_drift",
    "read_kitti",
    "read_tum",
    "relative_pose_errors",
    "write_kitti",
    "write_tum",
]
