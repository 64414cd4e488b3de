"""The episode source protocol: what the env needs from a recording or a simulator."""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.sensing.frames import SensorFrame


class EpisodeSource(Protocol):
    """What the env needs from a recording or a simulator."""

    rig: StereoRig
    map_model: MapModel
    rate_hz: float
    num_frames: int

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode; all randomness comes from ``rng``."""

    def frame(self, k: int, *, labels: bool = False) -> SensorFrame:
        """Frame ``k`` of the current episode."""

    def true_trajectory(self) -> NDArray[np.float64]:
        """``(T, 4, 4)`` ground truth of the episode (scorer and plots only)."""

    def gnss_valid(self) -> NDArray[np.bool_]:
        """``(T,) bool`` GNSS validity of every frame of the episode."""

    def close(self) -> None:
        """Release resources (renderers, files)."""
