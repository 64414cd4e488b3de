"""Compiled kernels of the point backend: view cull, point clusters, clustered splats.

:class:`~stereoloc_gym.fast.pointcast.PointCaster` keeps, per cached view, the points
some camera near the batch can draw (:func:`view_cull`), grouped into small spatial
*clusters* ordered front to back from the view's reference camera
(:func:`~stereoloc_gym.fast.clusters.build_clusters`). :func:`splat_clusters` then
computes each candidate's z-buffer at the sampled cells cluster by cluster, and skips
a cluster whole when it cannot change that z-buffer:

* its box lies beyond the far plane, or its projection (the box's corners bound it,
  as perspective maps the convex box onto the convex hull of their images) misses
  the viewport's centre window;
* **occlusion**: every sampled cell its splats could cover (the projected box grown
  by half a splat, and a margin far above float rounding) already holds a z no
  farther than the box's nearest z. A point only replaces a cell's z when strictly
  nearer, so none of the cluster's points could change any cell.

Both tests are bounds, so the z-buffer is exactly that of splatting every point; the
order of the clusters only decides how many are skipped. Boxes that reach the near
plane are splatted point by point.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

#: Margin of the projected box, pixels (float rounding is ~1e-12 px).
_UV_EPS = 1e-6
#: Relative margin of the box's nearest z.
_Z_EPS = 1e-9


@numba.njit(parallel=True, cache=True, fastmath=False)
def view_cull(
    pts: NDArray[np.float32],
    ref_T: NDArray[np.float64],
    normals: NDArray[np.float64],
    radius_m: float,
    angle_rad: float,
    reach_xy_m: float,
) -> NDArray[np.bool_]:  # pragma: no cover - compiled
    """``(P,) bool``: points some camera near ``ref_T`` (world_T_camera) may draw.

    A camera within ``radius_m`` of ``ref_T``'s centre and ``angle_rad`` of its
    orientation sees a point only inside the frustum planes ``normals`` (camera frame,
    unit, pointing inwards) widened by ``angle_rad + asin(radius_m / rho)`` at distance
    ``rho``, and within ``reach_xy_m`` (xy) of the reference centre.
    """
    n = pts.shape[0]
    keep = np.zeros(n, np.bool_)
    ox, oy, oz = ref_T[0, 3], ref_T[1, 3], ref_T[2, 3]
    reach2 = reach_xy_m * reach_xy_m
    # sin(angle + asin(r / rho)) * rho = sin(angle) sqrt(rho^2 - r^2) + cos(angle) r, and
    # the widening reaches 90 degrees where r >= rho cos(angle): no trigonometry per point
    sa, ca = math.sin(angle_rad), math.cos(angle_rad)
    r2 = radius_m * radius_m
    slack = 1e-9 * (1.0 + radius_m)
    for i in numba.prange(n):
        dx = pts[i, 0] - ox
        dy = pts[i, 1] - oy
        dz = pts[i, 2] - oz
        if dx * dx + dy * dy > reach2:
            continue
        rho2 = dx * dx + dy * dy + dz * dz
        rho = math.sqrt(rho2)
        if rho <= radius_m * 1.0001 + 1e-3 or ca <= 0.0 or radius_m >= rho * ca - slack:
            keep[i] = True
            continue
        lim = -(sa * math.sqrt(rho2 - r2) + ca * radius_m) - slack * rho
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


@numba.njit(cache=True, fastmath=False)
def camera_from_world(world_T_camera: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(4, 4)`` camera_T_world of a rigid ``world_T_camera``: ``R^T`` and ``-R^T t``,
    each sum in the order ``j = 0, 1, 2`` (that of ``-np.einsum("ji,j->i", R, t)``)."""
    out = np.zeros((4, 4))
    for i in range(3):
        for j in range(3):
            out[i, j] = world_T_camera[j, i]
        out[i, 3] = -(
            world_T_camera[0, i] * world_T_camera[0, 3]
            + world_T_camera[1, i] * world_T_camera[1, 3]
            + world_T_camera[2, i] * world_T_camera[2, 3]
        )
    out[3, 3] = 1.0
    return out


@numba.njit(parallel=True, cache=True, fastmath=False)
def splat_clusters(
    pts: NDArray[np.float32],
    ctr: NDArray[np.float64],
    ext: NDArray[np.float64],
    skip: NDArray[np.int64],
    first: NDArray[np.int64],
    stop: NDArray[np.int64],
    world_T_camera: NDArray[np.float64],
    block_start: NDArray[np.int32],
    block_cells: NDArray[np.int32],
    cells: NDArray[np.int64],
    cell_keys: NDArray[np.int64],
    cell_order: NDArray[np.int64],
    cell_first: NDArray[np.int64],
    grid_w: int,
    w_keys: int,
    side: int,
    intr: NDArray[np.float64],
    min_test: int,
    tasks: NDArray[np.int64],
) -> tuple[NDArray[np.float32], NDArray[np.int64]]:  # pragma: no cover - compiled
    """Nearest splat z per sampled cell, one task per pose or screen strip (see module doc).

    ``world_T_camera``: ``(N, 4, 4)`` the candidates' OpenCV camera poses (inverted
    here by :func:`camera_from_world`). Leaves of fewer than ``min_test`` points are
    splatted without the occlusion test. The tree of boxes (``ctr``, ``ext``, ``skip``,
    ``first``, ``stop``) is that of
    :class:`~stereoloc_gym.fast.clusters.Clusters`. A splat's covered cells lie in the
    ``side x side`` block whose top-left cell is ``(floor(v - s/2) + 1, ceil(u - s/2))``;
    ``block_start``/``block_cells`` list the sampled cells of every such block (keys
    offset by ``side``), and each is checked against the exact coverage rule.
    ``cell_keys``: the sampled cells' ``row * grid_w + col``, sorted; ``cell_order``:
    their indices in ``cells``; ``cell_first[row * grid_w + col]``: the first position
    in ``cell_keys`` at or after that cell. ``intr``: fx, fy, cx, cy, half splat size,
    znear, zfar, cull radius (xy), centre window u_lo, u_hi, v_lo, v_hi.
    ``tasks``: ``(K, 3)`` rows ``(pose, col_lo, col_hi)``, each computing the pose's
    cells in columns ``col_lo <= col < col_hi``; the tasks of a pose must partition its
    columns. A cell's z is the nearest over the same splats whichever task computes it,
    so the split changes no value; it only balances the threads (numba deals the tasks
    to them in equal contiguous chunks).

    Returns:
        ``(N, M) float32`` z (0: no splat) and ``(K, 2) int64`` the points splatted and
        the boxes tested per task.
    """
    n_tasks = tasks.shape[0]
    m = cells.shape[0]
    w = grid_w
    h = cell_first.shape[0] // grid_w
    n_nodes = skip.shape[0]
    fx, fy, cx, cy, half = intr[0], intr[1], intr[2], intr[3], intr[4]
    znear, zfar, r2 = intr[5], intr[6], intr[7] * intr[7]
    u_lo, u_hi, v_lo, v_hi = intr[8], intr[9], intr[10], intr[11]
    out = np.zeros((world_T_camera.shape[0], m), np.float32)
    work = np.zeros((n_tasks, 2), np.int64)
    for task in numba.prange(n_tasks):
        c, col_lo, col_hi = tasks[task, 0], tasks[task, 1], tasks[task, 2]
        T = camera_from_world(world_T_camera[c])
        t00, t01, t02, t03 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
        t10, t11, t12, t13 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
        t20, t21, t22, t23 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
        a00, a01, a02 = abs(t00), abs(t01), abs(t02)
        a10, a11, a12 = abs(t10), abs(t11), abs(t12)
        a20, a21, a22 = abs(t20), abs(t21), abs(t22)
        # world xy of the camera centre: -R^T t
        wx = -(t00 * t03 + t10 * t13 + t20 * t23)
        wy = -(t01 * t03 + t11 * t13 + t21 * t23)
        zbuf = np.full(m, np.inf)
        done, tested = 0, 0
        node = 0
        while node < n_nodes:
            # a leaf of few points is splatted untested (cheaper than the test)
            few = stop[node] - first[node] < min_test and skip[node] == node + 1
            tested += not few
            # camera-frame box around the node's box: centre +- |R| half-extent
            bx, by, bz = ctr[node, 0], ctr[node, 1], ctr[node, 2]
            ex, ey, ez = ext[node, 0], ext[node, 1], ext[node, 2]
            zc = t20 * bx + t21 * by + t22 * bz + t23
            zr = a20 * ex + a21 * ey + a22 * ez
            zmin, zmax = zc - zr, zc + zr
            if zmax <= znear or zmin > zfar:
                node = skip[node]
                continue
            if zmin > znear and not few:  # wholly in front: x/z, y/z extreme at its corners
                xc = t00 * bx + t01 * by + t02 * bz + t03
                xr = a00 * ex + a01 * ey + a02 * ez
                yc = t10 * bx + t11 * by + t12 * bz + t13
                yr = a10 * ex + a11 * ey + a12 * ez
                ia, ib = 1.0 / zmin, 1.0 / zmax
                xa, xb, ya, yb = xc - xr, xc + xr, yc - yr, yc + yr
                umin = max(fx * min(xa * ia, xa * ib) + cx - _UV_EPS, u_lo)
                umax = min(fx * max(xb * ia, xb * ib) + cx + _UV_EPS, u_hi)
                vmin = max(fy * min(ya * ia, ya * ib) + cy - _UV_EPS, v_lo)
                vmax = min(fy * max(yb * ia, yb * ib) + cy + _UV_EPS, v_hi)
                if umax < umin or vmax < vmin:  # every centre outside the viewport
                    node = skip[node]
                    continue
                c0 = max(col_lo, math.floor(umin - half))
                c1 = min(col_hi - 1, math.ceil(umax + half))
                if c1 < c0:  # no splat of the box reaches the task's columns
                    node = skip[node]
                    continue
                r0 = max(0, math.floor(vmin - half))
                r1 = min(h - 1, math.ceil(vmax + half))
                zt = zmin - _Z_EPS * (1.0 + abs(zmin))
                visible = False
                for row in range(r0, r1 + 1):
                    j = cell_first[row * w + c0]
                    last = row * w + c1
                    while j < m and cell_keys[j] <= last:
                        if zbuf[cell_order[j]] > zt:
                            visible = True
                            break
                        j += 1
                    if visible:
                        break
                if not visible:
                    node = skip[node]
                    continue
            done += stop[node] - first[node]
            for i in range(first[node], stop[node]):
                px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
                z = t20 * px + t21 * py + t22 * pz + t23
                if z <= znear or z > zfar:
                    continue
                inv = 1.0 / z
                u = fx * (t00 * px + t01 * py + t02 * pz + t03) * inv + cx
                if u < u_lo or u > u_hi:
                    continue
                v = fy * (t10 * px + t11 * py + t12 * pz + t13) * inv + cy
                if v < v_lo or v > v_hi:
                    continue
                if u + half <= col_lo or u - half >= col_hi:  # covers no column of the task
                    continue
                dx, dy = px - wx, py - wy
                if dx * dx + dy * dy > r2:
                    continue
                key = (math.floor(v - half) + 1 + side) * w_keys + math.ceil(u - half) + side
                for j in range(block_start[key], block_start[key + 1]):
                    k = block_cells[j]
                    if z < zbuf[k]:
                        row, col = cells[k, 0], cells[k, 1]
                        if (
                            u - half <= col
                            and col < u + half
                            and v - half < row
                            and row <= v + half
                        ):
                            zbuf[k] = z
            node += 1
        work[task, 0] = done
        work[task, 1] = tested
        for k in range(m):  # cells outside the task's columns are never read: not written
            if zbuf[k] < np.inf and col_lo <= cells[k, 1] and cells[k, 1] < col_hi:
                out[c, k] = np.float32(zbuf[k])
    return out, work
