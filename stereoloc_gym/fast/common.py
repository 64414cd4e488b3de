"""What the fast backends share: their error, thread count and cell check."""

from __future__ import annotations

import os

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError, StereoLocError


class FastBackendError(StereoLocError, ValueError):
    """The fast backend cannot serve this map or is not installed."""


def default_threads(threads: int | None) -> int:
    """Threads for a batch: ``threads``, else numba's thread count (the CPU count
    unless ``NUMBA_NUM_THREADS`` or ``numba.set_num_threads`` says less) capped at 4."""
    if threads is not None:
        return max(1, int(threads))
    return max(1, min(4, numba.get_num_threads(), os.cpu_count() or 1))


def check_cells(rig: StereoRig, cells: NDArray[np.int64]) -> None:
    """Refuse ``(M, 2)`` ``(row, col)`` cells outside ``rig``'s grid, naming the first."""
    h, w = rig.height, rig.width
    bad = (cells[:, 0] < 0) | (cells[:, 0] >= h) | (cells[:, 1] < 0) | (cells[:, 1] >= w)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InvalidValueError(f"cell {i} {tuple(cells[i])} is outside the {h}x{w} cost grid")
