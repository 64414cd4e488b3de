"""Point clusters of the point backend: a two-level tree of boxes, front to back.

:func:`build_clusters` groups the points some camera near a view can draw (after the
view cull of :mod:`stereoloc_gym.fast.splat`) into small voxel *clusters* and those
into *groups*, both ordered front to back from the view's reference camera, so that
:func:`~stereoloc_gym.fast.splat.splat_clusters` can skip whole boxes that cannot
change a z-buffer. It runs whenever a batch of candidates leaves the cached view
(every few frames while tracking), so it is compiled: one parallel pass for the voxel
keys, numpy's sort of each level's keys, two counting sorts for the order, one pass for
the boxes. The order does not change
any z-buffer (the skips are exact bounds); it only decides how many boxes are
skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError

#: Bits of each voxel index in a packed voxel key (offset by half the range).
_BITS = 20
#: Largest voxel level in a packed key (3 bits).
_MAX_LEVEL = 7


@dataclass(frozen=True)
class Clusters:
    """Points in a tree of boxes for :func:`~stereoloc_gym.fast.splat.splat_clusters`.

    The nodes are listed depth first: a group of clusters, then its clusters. A node
    that cannot change the z-buffer is skipped with everything below it.

    Attributes:
        points: ``(P, 3) float32`` the points, reordered so that a cluster's points
            are one run.
        ctr, ext: ``(K, 3) float64`` centre and half-extent of each node's box (the
            exact extremes of the points below it).
        skip: ``(K,) int64`` the node after the node's subtree.
        first, stop: ``(K,) int64`` the node's own points ``points[first:stop]``
            (none for a group).
        clusters: the number of leaf nodes.
    """

    points: NDArray[np.float32]
    ctr: NDArray[np.float64]
    ext: NDArray[np.float64]
    skip: NDArray[np.int64]
    first: NDArray[np.int64]
    stop: NDArray[np.int64]
    clusters: int

    @property
    def groups(self) -> int:
        """Number of inner nodes."""
        return len(self.skip) - self.clusters

    def arrays(self) -> tuple[NDArray[Any], ...]:
        """The arrays in :func:`~stereoloc_gym.fast.splat.splat_clusters`'s order."""
        return self.points, self.ctr, self.ext, self.skip, self.first, self.stop


@numba.njit(cache=True)
def _voxel_key(
    rx: float, ry: float, rz: float, d: float, min_m: float, angle_rad: float, half: int
) -> tuple[int, float, bool]:  # pragma: no cover - compiled
    """One point's packed voxel key, its voxel centre's distance and whether it fit."""
    level = math.floor(math.log2(max(1.0, angle_rad * d / min_m)))
    edge = min_m * 2.0**level
    i = math.floor(rx / edge)
    j = math.floor(ry / edge)
    k = math.floor(rz / edge)
    cx, cy, cz = (i + 0.5) * edge, (j + 0.5) * edge, (k + 0.5) * edge
    dist = math.sqrt(cx * cx + cy * cy + cz * cz)
    oi, oj, ok_ = i + half, j + half, k + half
    if level > _MAX_LEVEL or min(oi, oj, ok_) < 0 or max(oi, oj, ok_) >= 2 * half:
        return 0, dist, False
    return (((level << _BITS | oi) << _BITS | oj) << _BITS) | ok_, dist, True


@numba.njit(parallel=True, cache=True)
def _voxel_keys(
    pts: NDArray[np.float32],
    origin: NDArray[np.float64],
    min_m: float,
    angle_rad: float,
    factor: float,
) -> tuple[
    NDArray[np.int64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], bool
]:  # pragma: no cover - compiled
    """Packed voxel key (level, i, j, k) and the distance of the voxel's centre from
    ``origin`` of each point, for voxel edges ``min_m * 2**level`` of about
    ``angle_rad * d`` (clusters) and for ``factor`` times both (groups); and whether
    every index fit the key."""
    n = pts.shape[0]
    key = np.empty(n, np.int64)
    dist = np.empty(n, np.float64)
    g_key = np.empty(n, np.int64)
    g_dist = np.empty(n, np.float64)
    bad = np.zeros(n, np.bool_)
    half = 1 << (_BITS - 1)
    for p in numba.prange(n):
        rx = np.float64(pts[p, 0]) - origin[0]
        ry = np.float64(pts[p, 1]) - origin[1]
        rz = np.float64(pts[p, 2]) - origin[2]
        d = math.sqrt(rx * rx + ry * ry + rz * rz)
        key[p], dist[p], ok_f = _voxel_key(rx, ry, rz, d, min_m, angle_rad, half)
        g_key[p], g_dist[p], ok_g = _voxel_key(
            rx, ry, rz, d, min_m * factor, angle_rad * factor, half
        )
        bad[p] = not (ok_f and ok_g)
    return key, dist, g_key, g_dist, not bad.any()


@numba.njit(cache=True)
def _ranks(
    key: NDArray[np.int64], dist: NDArray[np.float64], by_key: NDArray[np.int64]
) -> tuple[NDArray[np.int64], int]:  # pragma: no cover - compiled
    """Rank of each point's voxel in the order (distance of its centre, key), and the
    number of voxels; ``by_key``: the points in ascending ``key`` (ties in any order)."""
    n = key.shape[0]
    uniq = np.empty(n, np.int64)  # voxel of each point, in key order of the voxels
    u_dist = np.empty(n, np.float64)
    m = -1
    for q in range(n):
        p = by_key[q]
        if m < 0 or key[p] != key[by_key[q - 1]]:
            m += 1
            u_dist[m] = dist[p]
        uniq[p] = m
    m += 1
    # voxels are in ascending key; a stable sort by distance gives (distance, key)
    order = np.argsort(u_dist[:m], kind="mergesort")
    rank = np.empty(m, np.int64)
    for r in range(m):
        rank[order[r]] = r
    out = np.empty(n, np.int64)
    for p in range(n):
        out[p] = rank[uniq[p]]
    return out, m


@numba.njit(cache=True)
def _order(
    g_rank: NDArray[np.int64], n_g: int, c_rank: NDArray[np.int64], n_c: int
) -> NDArray[np.int64]:  # pragma: no cover - compiled
    """The points sorted by (group, cluster), stably: two counting sorts (cluster, then
    group), the order of ``np.argsort(g_rank * n_c + c_rank, kind="stable")``."""
    n = g_rank.shape[0]
    by_c = np.empty(n, np.int64)
    start = np.zeros(max(n_g, n_c) + 1, np.int64)
    for p in range(n):
        start[c_rank[p] + 1] += 1
    for r in range(n_c):
        start[r + 1] += start[r]
    for p in range(n):
        by_c[start[c_rank[p]]] = p
        start[c_rank[p]] += 1
    out = np.empty(n, np.int64)
    start[:] = 0
    for p in range(n):
        start[g_rank[p] + 1] += 1
    for r in range(n_g):
        start[r + 1] += start[r]
    for q in range(n):
        p = by_c[q]
        out[start[g_rank[p]]] = p
        start[g_rank[p]] += 1
    return out


@numba.njit(cache=True)
def _tree(
    pts: NDArray[np.float32],
    order: NDArray[np.int64],
    g_rank: NDArray[np.int64],
    c_rank: NDArray[np.int64],
    max_points: int,
) -> tuple[NDArray[Any], ...]:  # pragma: no cover - compiled
    """The depth-first nodes of the points in ``order`` (see :class:`Clusters`)."""
    n = order.shape[0]
    out = np.empty((n, 3), np.float32)
    # a leaf starts where the (group, voxel) pair changes or a voxel's run reaches
    # max_points; a group where the group changes
    leaf = np.zeros(n + 1, np.bool_)
    grp = np.zeros(n + 1, np.bool_)
    run = 0
    for q in range(n):
        p = order[q]
        out[q] = pts[p]
        if q == 0 or g_rank[p] != g_rank[order[q - 1]]:
            grp[q] = True
            leaf[q] = True
            run = 0
        elif c_rank[p] != c_rank[order[q - 1]] or run == max_points:
            leaf[q] = True
            run = 0
        run += 1
    n_c = int(leaf[:n].sum())
    n_g = int(grp[:n].sum())
    k = n_c + n_g
    ctr = np.zeros((k, 3))
    ext = np.zeros((k, 3))
    skip = np.zeros(k, np.int64)
    first = np.zeros(k, np.int64)
    stop = np.zeros(k, np.int64)
    node = -1
    g_node = -1
    lo = np.empty(3, np.float32)
    hi = np.empty(3, np.float32)
    glo = np.empty(3, np.float32)
    ghi = np.empty(3, np.float32)
    for q in range(n + 1):
        if q == n or leaf[q]:
            if node >= 0:  # close the leaf
                stop[node] = q
                skip[node] = node + 1
                for a in range(3):
                    lf, hf = np.float64(lo[a]), np.float64(hi[a])
                    ctr[node, a] = 0.5 * (lf + hf)
                    ext[node, a] = 0.5 * (hf - lf)
            if q == n or grp[q]:
                if g_node >= 0:  # close the group
                    skip[g_node] = node + 1
                    for a in range(3):
                        lf, hf = np.float64(glo[a]), np.float64(ghi[a])
                        ctr[g_node, a] = 0.5 * (lf + hf)
                        ext[g_node, a] = 0.5 * (hf - lf)
                if q == n:
                    break
                node += 1
                g_node = node
                glo[:] = out[q]
                ghi[:] = out[q]
            node += 1
            first[node] = q
            lo[:] = out[q]
            hi[:] = out[q]
        for a in range(3):
            v = out[q, a]
            lo[a] = min(lo[a], v)
            hi[a] = max(hi[a], v)
            glo[a] = min(glo[a], v)
            ghi[a] = max(ghi[a], v)
    return out, ctr, ext, skip, first, stop, n_c


def build_clusters(
    pts: NDArray[np.float32],
    origin: NDArray[np.float64],
    min_m: float,
    angle_rad: float,
    group_factor: float,
    max_points: int,
) -> Clusters:
    """Group points into voxel clusters of about ``angle_rad`` seen from ``origin``,
    and the clusters into groups of about ``group_factor * angle_rad``.

    A point at distance ``d`` from ``origin`` goes to the voxel grid of edge
    ``min_m * 2**k``, the largest not above ``max(min_m, angle_rad * d)``, so that
    clusters subtend about the same angle at any distance. Groups and, within each,
    clusters are sorted by the distance of their voxel's centre from ``origin`` (front
    to back), voxels at the same distance by their (level, i, j, k), and the points of
    a voxel keep their order; a voxel of more than ``max_points`` points is split into
    runs of ``max_points``.

    Args:
        pts: ``(P, 3) float32`` points, metres (world frame).
        origin: ``(3,)`` the reference camera centre, metres.
        min_m: smallest voxel edge of a cluster, metres.
        angle_rad: cluster voxel edge over distance.
        group_factor: group voxel edge over cluster voxel edge.
        max_points: most points of a cluster.

    Raises:
        InvalidValueError: a point is so far from ``origin`` that its voxel index does
            not fit the packed key (more than ``2**19`` voxels away).
    """
    pts = np.ascontiguousarray(pts, dtype=np.float32)
    if len(pts) == 0:
        z3, z1 = np.zeros((0, 3), np.float64), np.zeros(0, np.int64)
        return Clusters(pts, z3, z3, z1, z1, z1, 0)
    o = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
    fine, fine_d, coarse, coarse_d, ok = _voxel_keys(
        pts, o, float(min_m), float(angle_rad), float(group_factor)
    )
    if not ok:
        raise InvalidValueError(
            f"point clusters: a point lies more than 2**{_BITS - 1} voxels of "
            f"{min_m} m from the view's reference camera at {o.tolist()}"
        )
    # numpy's argsort of the keys is several times faster than numba's
    c_rank, n_c = _ranks(fine, fine_d, np.argsort(fine))
    g_rank, n_g = _ranks(coarse, coarse_d, np.argsort(coarse))
    order = _order(g_rank, n_g, c_rank, n_c)
    out, ctr, ext, skip, first, stop, clusters = _tree(pts, order, g_rank, c_rank, int(max_points))
    return Clusters(out, ctr, ext, skip, first, stop, int(clusters))
