"""Gymnasium registration of the environment ids (done on ``import stereoloc_gym``)."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = {
    "StereoLoc-v0": "stereoloc_gym.envs.stereoloc:StereoLocEnv",
    "StereoLocTrack-v0": "stereoloc_gym.envs.track:StereoLocTrackEnv",
}


def register_envs() -> None:
    """Register every id once; importing the package twice is harmless."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point)
