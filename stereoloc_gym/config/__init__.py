"""Scenario schema, loading, overrides, paths and validation: the front door for settings.

Imports nothing that touches OpenGL; ``load_scenario`` is the one way a scenario file
becomes a :class:`Scenario`.
"""

from stereoloc_gym.config.loading import load_scenario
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
    RigConfig,
    RouteConfig,
    Scenario,
    ScenarioError,
    StereoConfig,
    TrackerConfig,
    WorldConfig,
)

__all__ = [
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
    "scenario_names",
]
