"""Square tiles of a map's primitives, and the window of tiles near the vehicle.

The fast backends keep only the part of the map near the vehicle in their hot path.
:class:`TileIndex` sorts a map's primitives (triangles or points) once into square
tiles of ``tile_m`` metres by the xy centre of each primitive, and records per tile
the xy bounding box of its primitives. :class:`TileWindow` holds the active set: the
primitives of every tile whose bounding box comes within ``reach_m`` of a *cover
square* around the vehicle (the tile it is in, grown by half a tile on each side).
The active set changes only when a batch of camera positions leaves the cover
square, i.e. when the vehicle crosses into another tile; the map itself is never
re-read or re-indexed.

**Exactness.** A primitive that any ray or projection from an origin ``o`` can
reach lies within ``reach_m`` of ``o`` (the caller's range bound). If ``o`` is
inside the cover square, that primitive's tile box intersects the square grown by
``reach_m``, so the tile is active: the active set answers every query of the batch
exactly as the whole map would.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError


class TileIndex:
    """Primitives sorted into square xy tiles (built once per map).

    Args:
        lo_xy: ``(K, 2) float64`` per-primitive xy minimum, metres (world frame).
        hi_xy: ``(K, 2) float64`` per-primitive xy maximum, metres.
        tile_m: tile edge, metres (> 0).

    Attributes:
        order: ``(K,) int64`` primitive indices sorted by tile.
        box_lo, box_hi: ``(T, 2) float64`` xy bounding box of each non-empty tile.
        start, stop: ``(T,) int64`` slice of ``order`` holding each tile's primitives.
    """

    def __init__(self, lo_xy: NDArray[np.float64], hi_xy: NDArray[np.float64], tile_m: float):
        if not (math.isfinite(tile_m) and tile_m > 0):
            raise InvalidValueError(f"tile_m must be a positive number of metres, got {tile_m!r}")
        lo = np.asarray(lo_xy, dtype=np.float64)
        hi = np.asarray(hi_xy, dtype=np.float64)
        if lo.ndim != 2 or lo.shape[1] != 2 or lo.shape != hi.shape:
            raise InvalidValueError(
                f"tile bounds must be two (K, 2) arrays, got {lo.shape}, {hi.shape}"
            )
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            bad = int(np.flatnonzero(~(np.isfinite(lo).all(1) & np.isfinite(hi).all(1)))[0])
            raise InvalidValueError(f"map primitive {bad} has non-finite coordinates")
        self.tile_m = float(tile_m)
        key = np.floor((lo + hi) / (2.0 * self.tile_m)).astype(np.int64)
        if len(key):
            key -= key.min(axis=0)
        flat = key[:, 0] * (int(key[:, 1].max(initial=0)) + 1) + key[:, 1]
        self.order = np.argsort(flat, kind="stable")
        uniq, self.start = np.unique(flat[self.order], return_index=True)
        self.stop = np.append(self.start[1:], len(flat)).astype(np.int64)
        self.start = self.start.astype(np.int64)
        self.box_lo = np.minimum.reduceat(lo[self.order], self.start) if len(uniq) else lo[:0]
        self.box_hi = np.maximum.reduceat(hi[self.order], self.start) if len(uniq) else hi[:0]

    @property
    def tiles(self) -> int:
        """Number of non-empty tiles."""
        return len(self.start)

    def select(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.int64]:
        """Sorted primitive indices of every tile whose box intersects ``[lo, hi]`` (xy, m)."""
        hit = np.flatnonzero(((self.box_lo <= hi) & (self.box_hi >= lo)).all(axis=1))
        if len(hit) == 0:
            return np.zeros(0, np.int64)
        parts = [self.order[self.start[t] : self.stop[t]] for t in hit]
        return np.sort(np.concatenate(parts))


@numba.njit(cache=True)
def _inside(
    xy: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> bool:  # pragma: no cover - compiled
    """Whether every ``(N, 2)`` point lies in the box ``[lo, hi]``."""
    for i in range(xy.shape[0]):
        for k in range(2):
            if not (lo[k] <= xy[i, k] <= hi[k]):
                return False
    return True


class TileWindow:
    """The active primitives near a moving vehicle; changes only on tile crossings.

    Args:
        index: the map's tiles.
        reach_m: the farthest any query reaches from its origin, metres.

    Attributes:
        items: ``(A,) int64`` sorted indices of the active primitives.
        rebuilds: how many times the active set was recomputed.
    """

    def __init__(self, index: TileIndex, reach_m: float) -> None:
        self.index = index
        self.reach_m = float(reach_m)
        self.items = np.zeros(0, np.int64)
        self.rebuilds = 0
        self._lo: NDArray[np.float64] | None = None
        self._hi: NDArray[np.float64] | None = None

    def update(self, origins_xy: NDArray[np.float64]) -> bool:
        """Make the active set serve every origin of a batch.

        Args:
            origins_xy: ``(N, 2)`` xy of the query origins (camera centres), metres.

        Returns:
            True if the active set was recomputed.
        """
        xy = np.asarray(origins_xy, dtype=np.float64).reshape(-1, 2)
        if len(xy) == 0:
            return False
        if self._lo is not None and _inside(xy, self._lo, self._hi):
            return False
        lo_b, hi_b = xy.min(axis=0), xy.max(axis=0)
        t = self.index.tile_m
        anchor = np.floor(xy.mean(axis=0) / t) * t
        lo = np.minimum(anchor - 0.5 * t, lo_b)
        hi = np.maximum(anchor + 1.5 * t, hi_b)
        self.items = self.index.select(lo - self.reach_m, hi + self.reach_m)
        self._lo, self._hi = lo, hi
        self.rebuilds += 1
        return True
