"""Deprecated alias of :mod:`stereoloc_gym.sources.recorded`.

``stereoloc_gym.logs.replay`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.sources.recorded import *  # noqa: F401, F403

warnings.warn(
    "stereoloc_gym.logs.replay moved to stereoloc_gym.sources.recorded",
    DeprecationWarning,
    stacklevel=2,
)
