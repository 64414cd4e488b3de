"""Synthetic drives for the evaluation tests: smooth planar routes with a seeded
Generator's noise, as ``(N, 4, 4)`` ``world_T_vehicle`` poses."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make_drive(
    rng: np.random.Generator, n: int, step_m: float = 1.0, turn_sd_rad: float = 0.02
) -> np.ndarray:
    """A wandering planar drive, ``step_m`` per frame, with a little pitch and roll."""
    yaw = np.cumsum(rng.normal(0.0, turn_sd_rad, n))
    xy = np.cumsum(step_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    rpy = np.stack([rng.normal(0, 0.01, n), rng.normal(0, 0.01, n), yaw], axis=1)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:, :2, 3] = xy
    T[:, 2, 3] = np.cumsum(rng.normal(0.0, 0.01, n))
    return T


def add_noise(
    rng: np.random.Generator, T: np.ndarray, pos_sd_m: float, rot_sd_rad: float
) -> np.ndarray:
    """``T`` with independent position and rotation noise per pose (a new array)."""
    out = T.copy()
    out[:, :3, 3] += rng.normal(0.0, pos_sd_m, (len(T), 3))
    dR = Rotation.from_rotvec(rng.normal(0.0, rot_sd_rad, (len(T), 3))).as_matrix()
    out[:, :3, :3] = dR @ T[:, :3, :3]
    return out


def yaw_drift(T: np.ndarray, rate_rad: float) -> np.ndarray:
    """``T`` re-integrated with a heading error growing ``rate_rad`` per frame: the
    positions follow the drifted heading (a gyro bias), a new array."""
    n = len(T)
    steps = np.diff(T[:, :3, 3], axis=0)
    bias = Rotation.from_euler("z", rate_rad * np.arange(n)[:, None]).as_matrix()
    out = T.copy()
    out[:, :3, :3] = bias @ T[:, :3, :3]
    drifted = np.einsum("nij,nj->ni", bias[1:], steps)
    out[1:, :3, 3] = T[0, :3, 3] + np.cumsum(drifted, axis=0)
    return out
