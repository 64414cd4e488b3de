"""Deprecated alias of :mod:`stereoloc_gym.config` (schema, loading, paths, validation).

``stereoloc_gym.scenario`` was the module's path in 0.1; this alias keeps its names and
goes in 0.2.
"""

import warnings
from pathlib import Path

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.paths import (
    read_toml,
    resolve_log_path,
    resolve_log_poses_file,
    resolve_relative,
    resolve_scenario_path,
    resolve_shipped_toml,
    resolve_world_path,
    scenario_names,
    shipped_names,
)
from stereoloc_gym.config.schema import (
    CityConfig,
    ClutterConfig,
    CostConfig,
    GnssConfig,
    LogConfig,
    MapConfig,
    OdometryConfig,
    OutageConfig,
    RigConfig,
    RouteConfig,
    Scenario,
    ScenarioError,
    StereoConfig,
    TrackerConfig,
    WorldConfig,
)
from stereoloc_gym.config.validation import validate


def resolve_calibration_path(s: Scenario) -> Path:
    """Path of ``rig.calibration_file``; use ``resolve_relative(s, s.rig.calibration_file)``."""
    return resolve_relative(s, s.rig.calibration_file)


def resolve_mesh_path(s: Scenario) -> Path:
    """Path of ``world.mesh_file``; use ``resolve_relative(s, s.world.mesh_file)``."""
    return resolve_relative(s, s.world.mesh_file)


__all__ = [  # the 0.1 module's names
    "CityConfig",
    "ClutterConfig",
    "CostConfig",
    "GnssConfig",
    "LogConfig",
    "MapConfig",
    "OdometryConfig",
    "OutageConfig",
    "RigConfig",
    "RouteConfig",
    "Scenario",
    "ScenarioError",
    "StereoConfig",
    "TrackerConfig",
    "WorldConfig",
    "load_scenario",
    "read_toml",
    "resolve_calibration_path",
    "resolve_log_path",
    "resolve_log_poses_file",
    "resolve_mesh_path",
    "resolve_relative",
    "resolve_scenario_path",
    "resolve_shipped_toml",
    "resolve_world_path",
    "scenario_names",
    "shipped_names",
    "validate",
]

warnings.warn(
    "stereoloc_gym.scenario moved to stereoloc_gym.config (load_scenario, the schema "
    "classes, paths and validation)",
    DeprecationWarning,
    stacklevel=2,
)
