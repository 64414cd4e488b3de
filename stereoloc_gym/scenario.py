"""Deprecated alias of :mod:`stereoloc_gym.config.scenario`.

``stereoloc_gym.scenario`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.config.schema import *  # noqa: F401, F403

warnings.warn(
    "stereoloc_gym.scenario moved to stereoloc_gym.config.scenario",
    DeprecationWarning,
    stacklevel=2,
)
