"""The depth tracker: Kalman bootstrap, bootstrap policy, frame task, tracker.

The episode runner drives the registered env, so it lives one layer up, in
:mod:`stereoloc_gym.envs.episode`.
"""

import importlib
import warnings
from typing import Any

from stereoloc_gym.tracking.kalman import PoseKalman
from stereoloc_gym.tracking.policy import (
    MODES,
    BootstrapError,
    BootstrapPolicy,
    Mode,
    PolicyDecision,
)
from stereoloc_gym.tracking.task import (
    constant_velocity_prediction,
    make_frame_task,
    odometry_delta,
    offset_task,
    search_limits,
)
from stereoloc_gym.tracking.tracker import FloatArray, Tracker, TrackStep, check_tracker_config

__all__ = [
    "FloatArray",
    "Mode",
    "BootstrapError",
    "BootstrapPolicy",
    "MODES",
    "PolicyDecision",
    "PoseKalman",
    "TrackStep",
    "Tracker",
    "check_tracker_config",
    "constant_velocity_prediction",
    "make_frame_task",
    "odometry_delta",
    "offset_task",
    "search_limits",
]


_MOVED = {"run_episode", "EpisodeResult", "StepRecord", "summarize_records"}


def __getattr__(name: str) -> Any:
    """``stereoloc_gym.tracking.run_episode`` and its result types, deprecated: they
    live in :mod:`stereoloc_gym.envs.episode` (removed from here in 0.2)."""
    if name in _MOVED:
        warnings.warn(
            f"stereoloc_gym.tracking.{name} moved to stereoloc_gym.envs.episode.{name}",
            DeprecationWarning,
            stacklevel=2,
        )
        # resolved at call time by name: tracking sits below envs in the layers
        value = getattr(importlib.import_module("stereoloc_gym.envs.episode"), name)
        globals()[name] = value  # warn once: ``from ... import`` looks the name up twice
        return value
    raise AttributeError(f"module 'stereoloc_gym.tracking' has no attribute {name!r}")
