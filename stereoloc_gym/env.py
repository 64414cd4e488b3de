"""Deprecated alias of :mod:`stereoloc_gym.envs.stereoloc`.

``stereoloc_gym.env`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.envs.stereoloc import COST_BACKENDS, StereoLocEnv  # noqa: F401

warnings.warn(
    "stereoloc_gym.env moved to stereoloc_gym.envs.stereoloc",
    DeprecationWarning,
    stacklevel=2,
)
