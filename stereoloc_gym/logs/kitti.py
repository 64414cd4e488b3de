"""Deprecated alias of :mod:`stereoloc_gym.recordings.kitti`.

``stereoloc_gym.logs.kitti`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.recordings.kitti import *  # noqa: F401, F403

warnings.warn(
    "stereoloc_gym.logs.kitti moved to stereoloc_gym.recordings.kitti",
    DeprecationWarning,
    stacklevel=2,
)
