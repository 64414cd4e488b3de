"""The fast virtual-depth backend: Embree ray casting at the sampled cost cells only.

The reference backend (:class:`stereoloc_gym.render.MapRenderer`) rasterises the
whole cost grid for every candidate and the cost then reads a thousand or so cells
of it. :class:`RayCaster` casts exactly one ray per sampled cell and candidate,
through the same pixel centre of the same scaled camera, against the same mesh,
and returns the same z-depth (a ray ``o + t d`` with the camera-frame direction
``d_c = ((u - cx) / fx, (v - cy) / fy, 1)`` hits at z-depth ``t``). Embree's BVH is
built once per map: per-frame cost grows with the log of the map size, not with it.

Embree releases the GIL while it traces, so a batch is split over a small pool of
threads (``threads``, default: the CPU count, at most 4); each ray's result does
not depend on the split, so results are identical for any thread count.

Only mesh maps: a point map is drawn by the reference as screen-size splats, which
a ray caster cannot reproduce; asking for it raises rather than falling back.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.render import MapModel
from stereoloc_gym.rig import StereoRig


class FastBackendError(ValueError):
    """The fast backend cannot serve this map or is not installed."""


class RayCaster:
    """Virtual z-depth at given cells of a scaled rig, by Embree ray casting.

    Args:
        map_model: a mesh map.
        small_rig: the rig of the cost grid (``rig.scaled(downsample)``).
        threads: threads tracing a batch (default: CPU count, at most 4).
    """

    def __init__(
        self, map_model: MapModel, small_rig: StereoRig, threads: int | None = None
    ) -> None:
        if map_model.kind != "mesh":
            raise FastBackendError(
                f"the fast backend casts rays against meshes; this map is {map_model.kind!r} "
                "(use backend='pyrender' for point maps)"
            )
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError as exc:  # pragma: no cover - embreex is a dependency
            raise FastBackendError("the fast backend needs embreex (pip install embreex)") from exc
        geoms = [p.mesh for p in map_model.parts] or [map_model.mesh]
        tris = np.concatenate(
            [np.asarray(g.vertices, np.float64)[np.asarray(g.faces)] for g in geoms]
        )
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(self._scene, tris.astype(np.float32))
        self.triangles = len(tris)
        self.rig = small_rig
        self.threads = max(1, min(4, os.cpu_count() or 1) if threads is None else threads)
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def _trace(self, origins: NDArray[np.float32], dirs: NDArray[np.float32]) -> NDArray:
        if self._pool is None or len(origins) < 4096:
            return np.asarray(self._scene.run(origins, dirs, query="DISTANCE"))
        bounds = np.linspace(0, len(origins), self.threads + 1).astype(int)
        parts = self._pool.map(
            lambda ab: np.asarray(
                self._scene.run(origins[ab[0] : ab[1]], dirs[ab[0] : ab[1]], query="DISTANCE")
            ),
            zip(bounds[:-1], bounds[1:], strict=True),
        )
        return np.concatenate(list(parts))

    def cell_rays(self, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        """``(M, 3)`` camera-frame ray directions with unit z through cell centres."""
        r = self.rig
        c = np.asarray(cells, dtype=np.float64)
        return np.stack([(c[:, 1] - r.cx) / r.fx, (c[:, 0] - r.cy) / r.fy, np.ones(len(c))], axis=1)

    def depth_at_cells(
        self, world_T_camera: NDArray[np.float64], cells: NDArray[np.int64]
    ) -> NDArray[np.float32]:
        """Virtual z-depth at ``cells`` for a batch of OpenCV camera poses.

        Args:
            world_T_camera: ``(N, 4, 4)`` camera poses.
            cells: ``(M, 2)`` ``(row, col)`` cells of the cost grid.

        Returns:
            ``(N, M) float32`` z-depth in metres, 0 where the ray hits nothing.
        """
        poses = np.asarray(world_T_camera, dtype=np.float64).reshape(-1, 4, 4)
        d_cam = self.cell_rays(cells)
        n, m = len(poses), len(d_cam)
        if n == 0 or m == 0:
            return np.zeros((n, m), np.float32)
        # (n, 3, 3) @ (3, m) -> (n, 3, m): BLAS, ~10x faster than an einsum
        dirs = (poses[:, :3, :3] @ d_cam.T).transpose(0, 2, 1)
        dirs = dirs.reshape(-1, 3)
        origins = np.repeat(poses[:, :3, 3], m, axis=0)
        t = self._scene.run(origins.astype(np.float32), dirs.astype(np.float32), query="DISTANCE")
        t = np.asarray(t, dtype=np.float32).reshape(n, m)
        return np.where(np.isfinite(t) & (t < 1e30), t, 0.0).astype(np.float32)
