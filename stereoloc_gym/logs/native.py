"""Deprecated alias of :mod:`stereoloc_gym.recordings.native`.

``stereoloc_gym.logs.native`` was the module's path in 0.1; this alias goes in 0.2.
"""

import warnings

from stereoloc_gym.recordings.native import *  # noqa: F401, F403
from stereoloc_gym.recordings.native import (  # noqa: F401  (0.1 names outside __all__)
    GNSS_COLUMNS,
    ODOMETRY_COLUMNS,
    POSE_COLUMNS,
    frame_name,
)

warnings.warn(
    "stereoloc_gym.logs.native moved to stereoloc_gym.recordings.native",
    DeprecationWarning,
    stacklevel=2,
)
