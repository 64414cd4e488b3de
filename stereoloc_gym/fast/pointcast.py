"""The fast virtual-depth backend for point maps: a z-buffer of point splats at the cells.

The reference (:class:`stereoloc_gym.render.renderer.MapRenderer`) draws a point map as
OpenGL points of ``point_size_px`` pixels on the cost grid and reads the depth
buffer. :class:`PointCaster` computes the same z-buffer, but only at the cost's
sampled cells, for every candidate of a batch (numba; the threads share the candidates
evenly, a candidate left over split into screen strips, :func:`balanced_tasks`):

* a point at camera-frame ``(x, y, z)`` projects to ``u = fx x / z + cx``,
  ``v = fy y / z + cy`` (OpenCV, pixel centres at integers);
* it is drawn only if ``znear_m < z <= zfar_m`` (pyrender's camera clips it
  otherwise) and its xy distance from the camera is at most ``cull_radius_m``
  (the reference's local submap);
* its splat is the square of side ``point_size_px`` centred on ``(u, v)``: it
  covers column ``i`` when ``u - s/2 <= i < u + s/2`` and row ``j`` when
  ``v - s/2 < j <= v + s/2`` (OpenGL's point rasterisation, with the window's y
  axis pointing up); every covered cell keeps the nearest ``z``;
* ``clip_centre``: a point whose centre projects outside the viewport
  (``u`` outside ``[-1/2, w - 1/2]``, likewise ``v``) is dropped entirely, as the
  OpenGL specification clips points by their centre.

A cell that no splat covers is 0 (a hole in the survey).

**Bounded hot path.** The points are sorted into tiles once
(:mod:`stereoloc_gym.fast.tiles`); only the tiles within ``cull_radius_m`` of the
vehicle's tile are in the active buffer, rebuilt on tile crossings. Within it a
*view cull* keeps the points that any camera within ``view_radius_m`` and
``view_angle_deg`` of a reference camera can draw (the frustum's side planes
widened by the largest change of viewing direction; a bound, so the result is
exactly that of the whole buffer); it is recomputed only when a batch leaves
those bounds, and the new reference camera leads the travel since the last cull (as
far as the batch stays inside the bounds), so that the next batches leave it later.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.fast.clusters import build_clusters
from stereoloc_gym.fast.common import FastBackendError, check_cells, default_threads
from stereoloc_gym.fast.splat import splat_clusters, view_cull
from stereoloc_gym.fast.tiles import TileIndex, TileWindow
from stereoloc_gym.maps.model import MapModel


def splat_blocks(
    cells: NDArray[np.int64], grid_hw: tuple[int, int], side: int
) -> tuple[NDArray[np.int32], NDArray[np.int32], int]:
    """CSR lists of the sampled cells in every ``side x side`` block of the grid.

    Args:
        cells: ``(M, 2)`` ``(row, col)`` sampled cells.
        grid_hw: ``(h, w)`` of the grid.
        side: block edge in cells.

    Returns:
        ``(start, members, w_keys)``: the cells of the block with top-left ``(r0, c0)``
        are ``members[start[key]:start[key + 1]]`` with ``key = (r0 + side) * w_keys +
        c0 + side``, for ``-side <= r0 < h + side`` and ``-side <= c0 < w + side``.
    """
    h, w = grid_hw
    hk, wk = h + 3 * side, w + 3 * side
    keys, members = [], []
    for dr in range(side):
        for dc in range(side):
            # cell (row, col) is in the blocks with top-left (row - dr, col - dc)
            key = (cells[:, 0] - dr + side) * wk + (cells[:, 1] - dc + side)
            keys.append(key)
            members.append(np.arange(len(cells)))
    keys_a, mem_a = np.concatenate(keys), np.concatenate(members)
    order = np.argsort(keys_a, kind="stable")
    counts = np.bincount(keys_a, minlength=hk * wk)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    return start, mem_a[order].astype(np.int32), wk


def balanced_tasks(n_poses: int, threads: int, width: int) -> NDArray[np.int64]:
    """Tasks ``(pose, col_lo, col_hi)`` for :func:`splat_clusters` that balance the threads.

    numba deals a parallel loop's iterations to its threads in equal contiguous chunks,
    one pose each would leave ``n_poses % threads`` poses to some threads only (MPML's
    batches of 5 on 2 threads: 3 + 2). Each thread gets ``n_poses // threads`` whole
    poses and one screen strip of each remaining pose (the strips of a pose split its
    columns evenly).

    Returns:
        ``(K, 3) int64`` the tasks, in the chunk order of the threads.
    """
    q, r = divmod(n_poses, threads)
    if threads <= 1 or r == 0:
        return np.array([(p, 0, width) for p in range(n_poses)], dtype=np.int64).reshape(-1, 3)
    edges = np.linspace(0, width, threads + 1).round().astype(np.int64)
    rows = []
    for t in range(threads):
        rows += [(p, 0, width) for p in range(t * q, (t + 1) * q)]
        rows += [(threads * q + i, edges[t], edges[t + 1]) for i in range(r)]
    return np.array(rows, dtype=np.int64)


@numba.njit(cache=True)
def _spread(
    poses: NDArray[np.float64], ref: NDArray[np.float64]
) -> tuple[float, float]:  # pragma: no cover - compiled
    """Largest distance (m) of the ``(N, 4, 4)`` poses' centres from ``ref``'s and largest
    rotation angle (rad) of ``R_ref^T R`` (from its trace)."""
    d2, a = 0.0, 0.0
    for p in range(poses.shape[0]):
        dx = poses[p, 0, 3] - ref[0, 3]
        dy = poses[p, 1, 3] - ref[1, 3]
        dz = poses[p, 2, 3] - ref[2, 3]
        d2 = max(d2, dx * dx + dy * dy + dz * dz)
        tr = 0.0
        for i in range(3):
            for j in range(3):
                tr += ref[i, j] * poses[p, i, j]
        a = max(a, math.acos(min(1.0, max(-1.0, 0.5 * (tr - 1.0)))))
    return math.sqrt(d2), a


@numba.njit(cache=True)
def _rows(pts: NDArray[np.float32], keep: NDArray[np.bool_]) -> NDArray[np.float32]:
    """``pts[keep]`` (``(P, 3)`` rows where ``keep``, in order), in one compiled pass."""
    out = np.empty((np.count_nonzero(keep), 3), np.float32)
    q = 0
    for p in range(pts.shape[0]):
        if keep[p]:
            out[q, 0], out[q, 1], out[q, 2] = pts[p, 0], pts[p, 1], pts[p, 2]
            q += 1
    return out


class PointCaster:
    """Virtual z-depth of a point map at given cells, by splatting (see module doc).

    Args:
        map_model: a point map.
        small_rig: the rig of the cost grid.
        point_size_px: splat side, cost-grid pixels (the reference's ``point_size_px``).
        cull_radius_m: xy radius around the camera of the points drawn (the
            reference's local submap radius; default ``1.5 * max_depth_m``).
        znear_m, zfar_m: the reference camera's clip planes (default 0.2 m and
            ``4 * max_depth_m``).
        clip_centre: drop points whose centre projects outside the viewport.
        threads: numba threads (default: :func:`~stereoloc_gym.fast.common.default_threads`).
        tile_m: tile edge of the active buffer, metres; ``None``: every point.
        view_radius_m, view_angle_deg: bounds of the cached view cull.
        cluster_m: smallest voxel edge of the point clusters, metres.
        cluster_deg: voxel edge of the clusters over their distance from the view's
            reference camera, as an angle (degrees; see
            :func:`~stereoloc_gym.fast.clusters.build_clusters`).
        group_factor: edge of the clusters' groups over that of the clusters.
        cluster_points: most points of a cluster.
        min_test: clusters of fewer points are splatted without the occlusion test.

    Attributes:
        points: points in the map.
        active_points: points in the active buffer.
        culled_points: points that passed the current view cull.
        clusters: clusters of the culled points.
        splatted_points: points splatted per pose in the last call (mean; the rest
            were skipped with their clusters; a pose split into screen strips counts
            the points of every strip).
        tested_clusters: clusters tested per pose in the last call (mean; the rest
            were skipped with their groups).
        rebuilds: tile-window rebuilds; ``culls``: view culls computed.
    """

    def __init__(
        self,
        map_model: MapModel,
        small_rig: StereoRig,
        point_size_px: float = 3.0,
        cull_radius_m: float | None = None,
        znear_m: float = 0.2,
        zfar_m: float | None = None,
        clip_centre: bool = True,
        threads: int | None = None,
        tile_m: float | None = 100.0,
        view_radius_m: float = 3.0,
        view_angle_deg: float = 5.0,
        cluster_m: float = 0.5,
        cluster_deg: float = 4.0,
        group_factor: float = 3.0,
        cluster_points: int = 64,
        min_test: int = 4,
    ) -> None:
        if map_model.kind != "points":
            raise FastBackendError(
                f"the point caster needs a point map; this map is {map_model.kind!r} "
                "(mesh maps use stereoloc_gym.fast.raycast.RayCaster)"
            )
        if map_model.points_m is None or len(map_model.points_m) == 0:
            raise FastBackendError("point map has no points (MapModel.points_m is empty)")
        pts = np.ascontiguousarray(np.asarray(map_model.points_m, dtype=np.float32))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise FastBackendError(f"MapModel.points_m must be (P, 3), got {pts.shape}")
        if not np.isfinite(pts).all():
            bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
            raise FastBackendError(f"point map point {bad} has non-finite coordinates")
        if not point_size_px > 0:
            raise InvalidValueError(f"point_size_px must be > 0, got {point_size_px!r}")
        if not (math.isfinite(cluster_m) and cluster_m > 0):
            raise InvalidValueError(f"cluster_m must be a positive length, got {cluster_m!r}")
        if not cluster_points >= 1:
            raise InvalidValueError(f"cluster_points must be >= 1, got {cluster_points!r}")
        r = small_rig
        self.rig = r
        self._pts = pts
        self.points = len(pts)
        self.point_size_px = float(point_size_px)
        self.cull_radius_m = float(1.5 * r.max_depth_m if cull_radius_m is None else cull_radius_m)
        self.znear_m = float(znear_m)
        self.zfar_m = float(4.0 * r.max_depth_m if zfar_m is None else zfar_m)
        self.threads = default_threads(threads)
        self.view_radius_m = float(view_radius_m)
        self.view_angle_rad = math.radians(view_angle_deg)
        self.cluster_m = float(cluster_m)
        self.cluster_rad = math.radians(cluster_deg)
        self.group_factor = float(group_factor)
        self.min_test = int(min_test)
        self.cluster_points = int(cluster_points)
        half = 0.5 * self.point_size_px
        if clip_centre:
            win = (-0.5, r.width - 0.5, -0.5, r.height - 0.5)
        else:
            win = (-half, r.width - 1 + half, -half, r.height - 1 + half)
        self._intr = np.array(
            [r.fx, r.fy, r.cx, r.cy, half, self.znear_m, self.zfar_m, self.cull_radius_m, *win],
            dtype=np.float64,
        )
        # side planes of the frustum of projected centres the splat accepts, camera frame
        u0, u1 = (win[0] - r.cx) / r.fx, (win[1] - r.cx) / r.fx
        v0, v1 = (win[2] - r.cy) / r.fy, (win[3] - r.cy) / r.fy
        nrm = np.array([[1, 0, -u0], [-1, 0, u1], [0, 1, -v0], [0, -1, v1]], dtype=np.float64)
        self._normals = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        self._window: TileWindow | None = None
        if tile_m is not None:
            xy = pts[:, :2].astype(np.float64)
            self._window = TileWindow(TileIndex(xy, xy, tile_m), self.cull_radius_m)
            self._active = pts[:0]
        else:
            self._active = pts
        self.active_points = len(self._active)
        self.rebuilds = 0
        self.culls = 0
        self._view: tuple[NDArray[np.float64], float, float] | None = None
        self._tasks: dict[tuple[int, int], NDArray[np.int64]] = {}
        self._last_centre: NDArray[np.float64] | None = None
        self._culled = pts[:0]
        self._clusters = build_clusters(pts[:0], np.zeros(3), 1.0, 0.1, 4.0, 1)
        self.splatted_points = 0.0
        self.tested_clusters = 0.0
        self._cells: NDArray[np.int64] | None = None
        self._side = int(math.ceil(self.point_size_px))
        self._blocks: tuple[NDArray[np.int32], NDArray[np.int32], int] | None = None
        self._cell_index: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None = (
            None
        )

    @property
    def culled_points(self) -> int:
        """Points that passed the current view cull."""
        return len(self._culled)

    @property
    def groups(self) -> int:
        """Groups of the clusters."""
        return self._clusters.groups

    @property
    def clusters(self) -> int:
        """Clusters of the culled points."""
        return self._clusters.clusters

    def _blocks_of(
        self, cells: NDArray[np.int64]
    ) -> tuple[NDArray[np.int32], NDArray[np.int32], int]:
        """Splat blocks of the sampled cells, cached for the frame's cells."""
        if self._cells is None or not np.array_equal(cells, self._cells):
            check_cells(self.rig, cells)
            self._blocks = splat_blocks(cells, (self.rig.height, self.rig.width), self._side)
            keys = cells[:, 0] * self.rig.width + cells[:, 1]
            order = np.argsort(keys, kind="stable")
            first = np.searchsorted(keys[order], np.arange(self.rig.height * self.rig.width))
            self._cell_index = (keys[order], order.astype(np.int64), first.astype(np.int64))
            self._cells = cells.copy()  # by value: a caller's array edited in place is seen
        assert self._blocks is not None
        return self._blocks

    def _update_view(self, poses: NDArray[np.float64], tiles_changed: bool) -> None:
        """Recompute the view cull unless every pose is within its bounds."""
        if self._view is not None and not tiles_changed:
            ref, rad, ang = self._view
            d, a = _spread(poses, ref)
            if d <= rad and a <= ang:
                return
        ref = poses[0].copy()
        centre = poses[:, :3, 3].mean(axis=0)
        ref[:3, 3] = centre
        # lead the view along the travel since the last cull, as far as the batch stays
        # within view_radius_m / 1.5: the next batches leave it later (any reference
        # holding every pose is exact; this only makes culls rarer)
        d, a = _spread(poses, ref)
        if self._last_centre is not None:
            step = centre - self._last_centre
            norm = float(np.linalg.norm(step))
            lead = self.view_radius_m / 1.5 - d
            if norm > 1e-6 and lead > 0:
                ref[:3, 3] = centre + step * (lead / norm)
                d, a = _spread(poses, ref)  # the rotation is the same; d from the new centre
        self._last_centre = centre
        rad = max(self.view_radius_m, 1.5 * d)
        ang = max(self.view_angle_rad, 1.5 * a)
        keep = view_cull(self._active, ref, self._normals, rad, ang, self.cull_radius_m + rad)
        self._clusters = build_clusters(
            _rows(self._active, keep), ref[:3, 3], self.cluster_m, self.cluster_rad,
            self.group_factor, self.cluster_points,
        )  # fmt: skip
        self._culled = self._clusters.points
        self._view = (ref, rad, ang)
        self.culls += 1

    def depth_at_cells(
        self, world_T_camera: NDArray[np.float64], cells: NDArray[np.int64]
    ) -> NDArray[np.float32]:
        """Virtual z-depth of the point map at ``cells`` for a batch of camera poses.

        Args:
            world_T_camera: ``(N, 4, 4)`` OpenCV camera poses (not modified).
            cells: ``(M, 2)`` ``(row, col)`` cells of the cost grid.

        Returns:
            ``(N, M) float32`` z-depth of the nearest splat in metres, 0 where none.
        """
        poses = np.ascontiguousarray(world_T_camera, dtype=np.float64).reshape(-1, 4, 4)
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        n, m = len(poses), len(cells)
        if n == 0 or m == 0:
            return np.zeros((n, m), np.float32)
        changed = False
        if self._window is not None and self._window.update(poses[:, :2, 3]):
            self._active = np.ascontiguousarray(self._pts[self._window.items])
            self.active_points = len(self._active)
            self.rebuilds += 1
            changed = True
        self._update_view(poses, changed)
        threads = min(self.threads, numba.config.NUMBA_NUM_THREADS)
        numba.set_num_threads(threads)
        start, members, w_keys = self._blocks_of(cells)
        assert self._cell_index is not None
        tasks = self._tasks.get((n, threads))
        if tasks is None:
            tasks = self._tasks[n, threads] = balanced_tasks(n, threads, self.rig.width)
        out, work = splat_clusters(
            *self._clusters.arrays(), poses, start, members, cells, *self._cell_index,
            self.rig.width, w_keys, self._side, self._intr, self.min_test, tasks,
        )  # fmt: skip
        self.splatted_points = int(work[:, 0].sum()) / n
        self.tested_clusters = int(work[:, 1].sum()) / n
        return out
