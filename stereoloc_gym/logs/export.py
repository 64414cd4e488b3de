"""Deprecated alias of :mod:`stereoloc_gym.envs.export`.

``stereoloc_gym.logs.export`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.envs.export import export_episode  # noqa: F401

warnings.warn(
    "stereoloc_gym.logs.export moved to stereoloc_gym.envs.export",
    DeprecationWarning,
    stacklevel=2,
)
