"""Shared fixtures: small real episodes (real pyrender rendering, real SGBM)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import stereoloc_gym  # noqa: F401  (registers the ids, sets EGL)

#: Keeps default tests short: a few frames of each scenario.
SHORT = {"episode_frames": 12}


@pytest.fixture
def make_env():
    """Factory of envs that are closed after the test."""
    envs = []

    def _make(env_id: str = "stereoloc_gym:StereoLoc-v0", **kwargs):
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()
