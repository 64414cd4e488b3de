"""Shared pieces of the tracker tests: the default rig and a synthetic street."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.config.schema import RigConfig
from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.core.rig import StereoRig


@pytest.fixture(scope="session")
def rig() -> StereoRig:
    """The ``default`` preset (640 x 192, fx 358 px, 0.54 m baseline)."""
    return StereoRig.from_config(RigConfig())


def _street(rng: np.random.Generator, n_poses: int = 15, n_points: int = 400):
    """Poses along a gently curving street and landmarks on its two facades.

    Returns:
        ``(world_T_vehicle (N, 4, 4), points (M, 3))``.
    """
    xyzrpy = np.zeros((n_poses, 6))
    xyzrpy[:, 0] = np.arange(n_poses) * 1.0
    xyzrpy[:, 5] = np.linspace(0.0, 0.05, n_poses)
    xyzrpy[:, 2] = 1.7
    T = xyzrpy_to_matrix(xyzrpy)
    x = rng.uniform(5.0, n_poses + 25.0, n_points)
    side = rng.choice([-1.0, 1.0], n_points)
    y = side * 7.0 + rng.normal(0.0, 0.2, n_points)
    z = rng.uniform(0.5, 10.0, n_points)
    return T, np.column_stack([x, y, z])


@pytest.fixture(scope="session")
def street():
    """``street(rng, n_poses=15, n_points=400) -> (world_T_vehicle, points)``: poses
    along a gently curving street and landmarks on its two facades."""
    return _street
