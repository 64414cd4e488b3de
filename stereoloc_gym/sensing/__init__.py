"""What the car's sensors deliver: GNSS-INS, odometry, outages, stereo matching, pruning."""

from stereoloc_gym.sensing.frames import (
    GnssSample,
    SensorFrame,
)
from stereoloc_gym.sensing.pipeline import (
    ProcessedStereo,
    StereoPipeline,
)

__all__ = [
    "GnssSample",
    "ProcessedStereo",
    "SensorFrame",
    "StereoPipeline",
]
