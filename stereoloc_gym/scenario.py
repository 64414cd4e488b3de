"""Deprecated alias of :mod:`stereoloc_gym.config` (the schema, loading, paths and
validation of 0.1's ``stereoloc_gym.scenario``).

``stereoloc_gym.scenario`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.config.loading import load_scenario  # noqa: F401
from stereoloc_gym.config.paths import (  # noqa: F401
    read_toml,
    resolve_calibration_path,
    resolve_log_path,
    resolve_log_poses_file,
    resolve_mesh_path,
    resolve_relative,
    resolve_scenario_path,
    resolve_shipped_toml,
    resolve_world_path,
    scenario_names,
    shipped_names,
)
from stereoloc_gym.config.schema import *  # noqa: F401, F403
from stereoloc_gym.config.validation import validate  # noqa: F401

warnings.warn(
    "stereoloc_gym.scenario moved to stereoloc_gym.config",
    DeprecationWarning,
    stacklevel=2,
)
