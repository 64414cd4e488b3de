"""Deprecated alias of :mod:`stereoloc_gym.recordings`.

``stereoloc_gym.logs`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.recordings import *  # noqa: F401, F403

warnings.warn(
    "stereoloc_gym.logs moved to stereoloc_gym.recordings",
    DeprecationWarning,
    stacklevel=2,
)
