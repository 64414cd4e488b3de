"""Scenario schema, loading, overrides, paths and validation: the front door for settings.

Imports nothing that touches OpenGL; ``load_scenario`` is the one way a scenario file
becomes a :class:`Scenario`.
"""

from stereoloc_gym.config.loading import check_overrides, load_scenario
from stereoloc_gym.config.paths import scenario_names
from stereoloc_gym.config.schema import (
    CityConfig,
    ClutterConfig,
    CostConfig,
    GnssConfig,
    LogConfig,
    MapConfig,
    OdometryConfig,
    OutageConfig,
    Range,
    RigConfig,
    RouteConfig,
    Scenario,
    ScenarioError,
    StereoConfig,
    TrackerConfig,
    WorldConfig,
    num,
)
from stereoloc_gym.config.validation import check_ranges, check_tracker_config

__all__ = [
    "CityConfig",
    "ClutterConfig",
    "CostConfig",
    "GnssConfig",
    "LogConfig",
    "MapConfig",
    "OdometryConfig",
    "OutageConfig",
    "Range",
    "RigConfig",
    "RouteConfig",
    "Scenario",
    "ScenarioError",
    "StereoConfig",
    "TrackerConfig",
    "WorldConfig",
    "check_overrides",
    "check_ranges",
    "check_tracker_config",
    "load_scenario",
    "num",
    "scenario_names",
]
