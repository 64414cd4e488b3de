"""The fast virtual-depth backend: Embree ray casting at the sampled cost cells only.

The reference backend (:class:`stereoloc_gym.render.renderer.MapRenderer`) rasterises the
whole cost grid for every candidate and the cost then reads a thousand or so cells
of it. :class:`RayCaster` casts exactly one ray per sampled cell and candidate,
through the same pixel centre of the same scaled camera, against the same mesh,
and returns the same z-depth (a ray ``o + t d`` with the camera-frame direction
``d_c = ((u - cx) / fx, (v - cy) / fy, 1)`` hits at z-depth ``t``).

**Range.** Rays end at ``range_m`` of z-depth (default ``VIRTUAL_RANGE_FACTOR *
max_depth_m``, the range the cost uses; beyond it a surface counts as sky, see
:mod:`stereoloc_gym.localization.cost`), and a ray that hits nothing before it returns 0.

**Bounded hot path.** The map's triangles are sorted into square tiles once
(:mod:`stereoloc_gym.fast.tiles`); the Embree scene holds only the tiles within the
rays' reach (``range_m`` times the longest cell ray) of the vehicle's tile and is
rebuilt when the vehicle crosses into another tile. Per-frame cost therefore does
not grow with the size of the map, and the result is exactly that of a scene of
the whole map (``tile_m=None``).

**Tracing** (:mod:`stereoloc_gym.fast.embree`): one compiled loop builds the rays and
traces them in packets of 8 (``rtcIntersect8``), split over ``threads`` numba
threads (default: numba's thread count, at most 4) packet by packet, so results
are identical for any thread count, and equal to one ``rtcIntersect1`` per ray.

Only mesh maps; point maps have their own backend (:mod:`stereoloc_gym.fast.pointcast`).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.fast import embree
from stereoloc_gym.fast.common import FastBackendError, check_cells, default_threads
from stereoloc_gym.fast.tiles import TileIndex, TileWindow
from stereoloc_gym.localization.cost import VIRTUAL_RANGE_FACTOR
from stereoloc_gym.maps.model import MapModel

#: Batches of fewer rays are traced on the calling thread.
_MIN_RAYS_PER_SPLIT = 2048


def cell_rays(rig: StereoRig, cells: NDArray[np.int64]) -> NDArray[np.float64]:
    """Camera-frame (OpenCV) ray directions with unit z through cell centres.

    Args:
        rig: the rig of the cost grid.
        cells: ``(M, 2)`` ``(row, col)`` cells.

    Returns:
        ``(M, 3) float64`` directions ``((u - cx) / fx, (v - cy) / fy, 1)``.
    """
    c = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    return np.stack(
        [(c[:, 1] - rig.cx) / rig.fx, (c[:, 0] - rig.cy) / rig.fy, np.ones(len(c))], axis=1
    )


def longest_ray(rig: StereoRig) -> float:
    """Largest ``|d|`` of a unit-z cell ray of ``rig`` (at a corner of the grid)."""
    du = max(rig.cx, rig.width - 1 - rig.cx) / rig.fx
    dv = max(rig.cy, rig.height - 1 - rig.cy) / rig.fy
    return float(np.sqrt(1.0 + du * du + dv * dv))


def map_triangles(map_model: MapModel) -> NDArray[np.float32]:
    """``(T, 3, 3) float32`` world-frame triangles of a mesh map (its parts, else its mesh)."""
    if map_model.kind != "mesh":
        raise FastBackendError(
            f"the ray caster needs a mesh map; this map is {map_model.kind!r} "
            "(point maps use stereoloc_gym.fast.pointcast.PointCaster)"
        )
    geoms = [p.mesh for p in map_model.parts] or (
        [map_model.mesh] if map_model.mesh is not None else []
    )
    if not geoms:
        raise FastBackendError("mesh map has neither parts nor a mesh")
    tris = np.concatenate(
        [np.asarray(g.vertices, np.float64)[np.asarray(g.faces)] for g in geoms]
    ).astype(np.float32)
    if not np.isfinite(tris).all():
        bad = int(np.flatnonzero(~np.isfinite(tris).all(axis=(1, 2)))[0])
        raise FastBackendError(f"mesh map triangle {bad} has non-finite vertices")
    return tris


class RayCaster:
    """Virtual z-depth at given cells of a scaled rig, by Embree ray casting.

    Args:
        map_model: a mesh map.
        small_rig: the rig of the cost grid (``rig.scaled(downsample)``).
        threads: threads tracing a batch (default: :func:`default_threads`).
        tile_m: tile edge of the active submap, metres; ``None`` puts the whole map
            in one scene.
        range_m: z-depth at which rays end (default ``VIRTUAL_RANGE_FACTOR *
            small_rig.max_depth_m``).
        scene_cache: tiled scenes kept (least recently used dropped first), so that
            batches alternating between far-apart places do not rebuild each time.

    Attributes:
        triangles: triangles in the map.
        active_triangles: triangles in the current Embree scene.
        rebuilds: how many Embree scenes were built.
    """

    def __init__(
        self,
        map_model: MapModel,
        small_rig: StereoRig,
        threads: int | None = None,
        tile_m: float | None = 100.0,
        range_m: float | None = None,
        scene_cache: int = 4,
    ) -> None:
        if int(scene_cache) < 1:
            raise InvalidValueError(f"scene_cache must be >= 1, got {scene_cache!r}")
        try:
            embree.device()
        except embree.EmbreeError as exc:
            raise FastBackendError(f"the fast backend cannot use Embree: {exc}") from exc
        self._tris = map_triangles(map_model)
        self.triangles = len(self._tris)
        self.rig = small_rig
        self.range_m = float(
            VIRTUAL_RANGE_FACTOR * small_rig.max_depth_m if range_m is None else range_m
        )
        if not self.range_m > 0:
            raise InvalidValueError(f"range_m must be > 0, got {range_m!r}")
        self.threads = default_threads(threads)
        self._buffers = embree.PacketBuffers(self.threads)
        self._window: TileWindow | None = None
        if tile_m is not None:
            xy = self._tris[:, :, :2].astype(np.float64)
            index = TileIndex(xy.min(axis=1), xy.max(axis=1), tile_m)
            self._window = TileWindow(index, self.range_m * longest_ray(small_rig))
        self._scene: embree.TriangleScene | None = None
        self._scenes: OrderedDict[bytes, embree.TriangleScene] = OrderedDict()
        self.scene_cache = int(scene_cache)
        self.rebuilds = 0
        self._cells: NDArray[np.int64] | None = None
        self._rays_t: NDArray[np.float64] = np.zeros((3, 0))
        if self._window is None:
            self._scene = self._build(self._tris)

    @property
    def active_triangles(self) -> int:
        """Triangles in the current Embree scene (0 before the first batch when tiled)."""
        return 0 if self._scene is None else self._scene.triangles

    def _build(self, tris: NDArray[np.float32]) -> embree.TriangleScene:
        self.rebuilds += 1
        return embree.TriangleScene(tris)

    def _activate(self, items: NDArray[np.int64]) -> None:
        """Make the scene of the active triangles ``items`` current: one of the last
        ``scene_cache`` scenes if it holds the same triangles, else a new build."""
        key = hashlib.blake2b(items.tobytes(), digest_size=16).digest()
        scene = self._scenes.get(key)
        if scene is None:
            scene = self._scenes[key] = self._build(self._tris[items])
            while len(self._scenes) > self.scene_cache:
                self._scenes.popitem(last=False)[1].close()
        self._scenes.move_to_end(key)
        self._scene = scene

    def cell_rays(self, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        """``(M, 3)`` camera-frame ray directions with unit z through cell centres."""
        return cell_rays(self.rig, cells)

    def _rays_of(self, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        """``(3, M)`` cell rays, cached while the cells stay equal (compared by value, so
        a caller's array changed in place is seen)."""
        if self._cells is None or not np.array_equal(cells, self._cells):
            check_cells(self.rig, cells)
            self._rays_t = np.ascontiguousarray(self.cell_rays(cells).T)
            self._cells = cells.copy()
        return self._rays_t

    def depth_at_cells(
        self, world_T_camera: NDArray[np.float64], cells: NDArray[np.int64]
    ) -> NDArray[np.float32]:
        """Virtual z-depth at ``cells`` for a batch of OpenCV camera poses.

        Args:
            world_T_camera: ``(N, 4, 4)`` camera poses (not modified).
            cells: ``(M, 2)`` ``(row, col)`` cells of the cost grid.

        Returns:
            ``(N, M) float32`` z-depth in metres, 0 where the ray hits nothing within
            ``range_m``.
        """
        poses = np.asarray(world_T_camera, dtype=np.float64).reshape(-1, 4, 4)
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        n, m = len(poses), len(cells)
        if n == 0 or m == 0:
            return np.zeros((n, m), np.float32)
        if self._window is not None and self._window.update(poses[:, :2, 3]):
            self._activate(self._window.items)
        if self.active_triangles == 0:
            return np.zeros((n, m), np.float32)
        threads = self.threads if n * m >= _MIN_RAYS_PER_SPLIT else 1
        return embree.trace_z_depth(
            self._scene, poses, self._rays_of(cells), self.range_m, self._buffers, threads
        )
