"""Voxel thinning of point maps."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def voxel_keys(p: NDArray[np.float32], voxel_m: float) -> NDArray[np.int64]:
    """One int64 key per point from its voxel index (grid shifted by half a voxel)."""
    ijk = np.floor(p * np.float32(1.0 / voxel_m) + np.float32(0.5)).astype(np.int64)
    ijk += 1 << 20
    return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]


def voxel_thin(p: NDArray[np.float32], voxel_m: float) -> NDArray[np.float32]:
    """The first point of every occupied voxel, in voxel-key order."""
    if len(p) == 0:
        return p
    _, first = np.unique(voxel_keys(p, voxel_m), return_index=True)
    return p[first]
