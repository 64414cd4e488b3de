"""The Gymnasium environments, their frame view, export and the episode runner."""

from stereoloc_gym.envs.episode import (
    EpisodeResult,
    run_episode,
)
from stereoloc_gym.envs.stereoloc import (
    StereoLocEnv,
)
from stereoloc_gym.envs.track import (
    StereoLocTrackEnv,
)

__all__ = [
    "EpisodeResult",
    "StereoLocEnv",
    "StereoLocTrackEnv",
    "run_episode",
]
