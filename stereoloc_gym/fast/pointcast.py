"""The fast virtual-depth backend for point maps: a z-buffer of point splats at the cells.

The reference (:class:`stereoloc_gym.render.renderer.MapRenderer`) draws a point map as
OpenGL points of ``point_size_px`` pixels on the cost grid and reads the depth
buffer. :class:`PointCaster` computes the same z-buffer, but only at the cost's
sampled cells, for every candidate of a batch (numba, one thread per candidate):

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
those bounds.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.fast.common import FastBackendError, check_cells, default_threads
from stereoloc_gym.fast.tiles import TileIndex, TileWindow
from stereoloc_gym.maps.model import MapModel


@numba.njit(parallel=True, cache=True, fastmath=False)
def _view_cull(
    pts: NDArray[np.float32],
    ref_T: NDArray[np.float64],
    normals: NDArray[np.float64],
    radius_m: float,
    angle_rad: float,
    reach_xy_m: float,
) -> NDArray[np.bool_]:  # pragma: no cover - compiled
    """``(P,) bool``: points some camera near ``ref_T`` (world_T_camera) may draw."""
    n = pts.shape[0]
    keep = np.zeros(n, np.bool_)
    ox, oy, oz = ref_T[0, 3], ref_T[1, 3], ref_T[2, 3]
    reach2 = reach_xy_m * reach_xy_m
    for i in numba.prange(n):
        dx = pts[i, 0] - ox
        dy = pts[i, 1] - oy
        dz = pts[i, 2] - oz
        if dx * dx + dy * dy > reach2:
            continue
        rho = math.sqrt(dx * dx + dy * dy + dz * dz)
        if rho <= radius_m * 1.0001 + 1e-3:
            keep[i] = True
            continue
        delta = angle_rad + math.asin(radius_m / rho)
        if delta >= 0.5 * math.pi:
            keep[i] = True
            continue
        lim = -math.sin(delta) * rho
        # camera-frame coordinates: R^T (p - o)
        cx = ref_T[0, 0] * dx + ref_T[1, 0] * dy + ref_T[2, 0] * dz
        cy = ref_T[0, 1] * dx + ref_T[1, 1] * dy + ref_T[2, 1] * dz
        cz = ref_T[0, 2] * dx + ref_T[1, 2] * dy + ref_T[2, 2] * dz
        ok = True
        for k in range(normals.shape[0]):
            if normals[k, 0] * cx + normals[k, 1] * cy + normals[k, 2] * cz < lim:
                ok = False
                break
        keep[i] = ok
    return keep


@numba.njit(parallel=True, cache=True, fastmath=False)
def _splat(
    pts: NDArray[np.float32],
    camera_T_world: NDArray[np.float64],
    block_start: NDArray[np.int32],
    block_cells: NDArray[np.int32],
    cells: NDArray[np.int64],
    m: int,
    w_keys: int,
    side: int,
    intr: NDArray[np.float64],
) -> NDArray[np.float32]:  # pragma: no cover - compiled
    """``(N, m) float32`` nearest splat z per sampled cell (0: none), one thread per pose.

    A splat's covered cells lie in the ``side x side`` block whose top-left cell is
    ``(floor(v - s/2) + 1, ceil(u - s/2))``; ``block_start``/``block_cells`` list the
    sampled cells of every such block (keys offset by ``side``), and each is checked
    against the exact coverage rule. ``intr``: fx, fy, cx, cy, half splat size, znear,
    zfar, cull radius (xy), centre window u_lo, u_hi, v_lo, v_hi.
    """
    n = camera_T_world.shape[0]
    fx, fy, cx, cy, half = intr[0], intr[1], intr[2], intr[3], intr[4]
    znear, zfar, r2 = intr[5], intr[6], intr[7] * intr[7]
    u_lo, u_hi, v_lo, v_hi = intr[8], intr[9], intr[10], intr[11]
    out = np.zeros((n, m), np.float32)
    for c in numba.prange(n):
        T = camera_T_world[c]
        # world xy of the camera centre: -R^T t
        wx = -(T[0, 0] * T[0, 3] + T[1, 0] * T[1, 3] + T[2, 0] * T[2, 3])
        wy = -(T[0, 1] * T[0, 3] + T[1, 1] * T[1, 3] + T[2, 1] * T[2, 3])
        zbuf = np.full(m, np.inf)
        for i in range(pts.shape[0]):
            px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
            z = T[2, 0] * px + T[2, 1] * py + T[2, 2] * pz + T[2, 3]
            if z <= znear or z > zfar:
                continue
            inv = 1.0 / z
            u = fx * (T[0, 0] * px + T[0, 1] * py + T[0, 2] * pz + T[0, 3]) * inv + cx
            if u < u_lo or u > u_hi:
                continue
            v = fy * (T[1, 0] * px + T[1, 1] * py + T[1, 2] * pz + T[1, 3]) * inv + cy
            if v < v_lo or v > v_hi:
                continue
            ex, ey = px - wx, py - wy
            if ex * ex + ey * ey > r2:
                continue
            key = (math.floor(v - half) + 1 + side) * w_keys + math.ceil(u - half) + side
            for j in range(block_start[key], block_start[key + 1]):
                k = block_cells[j]
                if z < zbuf[k]:
                    row, col = cells[k, 0], cells[k, 1]
                    if u - half <= col and col < u + half and v - half < row and row <= v + half:
                        zbuf[k] = z
        for k in range(m):
            if zbuf[k] < np.inf:
                out[c, k] = np.float32(zbuf[k])
    return out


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


def _rotation_angles(R0: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N,)`` angles (rad) of ``R0^T R_i`` for ``(N, 3, 3)`` rotations ``R``."""
    tr = np.einsum("ij,nij->n", R0, R)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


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

    Attributes:
        points: points in the map.
        active_points: points in the active buffer.
        culled_points: points that passed the current view cull.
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
        self._culled = pts[:0]
        self._cells: NDArray[np.int64] | None = None
        self._side = int(math.ceil(self.point_size_px))
        self._blocks: tuple[NDArray[np.int32], NDArray[np.int32], int] | None = None

    @property
    def culled_points(self) -> int:
        """Points that passed the current view cull."""
        return len(self._culled)

    def _blocks_of(
        self, cells: NDArray[np.int64]
    ) -> tuple[NDArray[np.int32], NDArray[np.int32], int]:
        """Splat blocks of the sampled cells, cached for the frame's cells."""
        if self._cells is None or not np.array_equal(cells, self._cells):
            check_cells(self.rig, cells)
            self._blocks = splat_blocks(cells, (self.rig.height, self.rig.width), self._side)
            self._cells = cells.copy()  # by value: a caller's array edited in place is seen
        assert self._blocks is not None
        return self._blocks

    def _update_view(self, poses: NDArray[np.float64], tiles_changed: bool) -> None:
        """Recompute the view cull unless every pose is within its bounds."""
        if self._view is not None and not tiles_changed:
            ref, rad, ang = self._view
            d = np.linalg.norm(poses[:, :3, 3] - ref[:3, 3], axis=1).max()
            a = _rotation_angles(ref[:3, :3], poses[:, :3, :3]).max()
            if d <= rad and a <= ang:
                return
        ref = poses[0].copy()
        ref[:3, 3] = poses[:, :3, 3].mean(axis=0)
        d = float(np.linalg.norm(poses[:, :3, 3] - ref[:3, 3], axis=1).max())
        a = float(_rotation_angles(ref[:3, :3], poses[:, :3, :3]).max())
        rad = max(self.view_radius_m, 1.5 * d)
        ang = max(self.view_angle_rad, 1.5 * a)
        keep = _view_cull(self._active, ref, self._normals, rad, ang, self.cull_radius_m + rad)
        self._culled = np.ascontiguousarray(self._active[keep])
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
        poses = np.asarray(world_T_camera, dtype=np.float64).reshape(-1, 4, 4)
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
        R = poses[:, :3, :3]
        inv = np.zeros_like(poses)
        inv[:, :3, :3] = R.transpose(0, 2, 1)
        inv[:, :3, 3] = -np.einsum("nji,nj->ni", R, poses[:, :3, 3])
        inv[:, 3, 3] = 1.0
        numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
        start, members, w_keys = self._blocks_of(cells)
        return _splat(self._culled, inv, start, members, cells, m, w_keys, self._side, self._intr)
