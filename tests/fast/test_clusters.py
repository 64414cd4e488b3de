"""The compiled point clusters against a plain NumPy build of the same tree."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.fast.clusters import Clusters, build_clusters

ARGS = (0.5, np.radians(4.0), 3.0, 64)


def _voxels(rel, d, min_m, angle_rad):
    level = np.floor(np.log2(np.maximum(1.0, angle_rad * d / min_m))).astype(np.int64)
    edge = (min_m * 2.0**level)[:, None]
    raw = np.floor(rel / edge).astype(np.int64)
    dist = np.sqrt((((raw + 0.5) * edge) ** 2).sum(axis=1))
    return np.concatenate([level[:, None], raw], axis=1), dist


def _runs(keys):
    return np.flatnonzero(np.concatenate([[True], (keys[1:] != keys[:-1]).any(axis=1)]))


def _boxes(pts, start):
    lo = np.minimum.reduceat(pts, start[:-1], axis=0).astype(np.float64)
    hi = np.maximum.reduceat(pts, start[:-1], axis=0).astype(np.float64)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def reference_clusters(pts, origin, min_m, angle_rad, group_factor, max_points) -> Clusters:
    """The tree by sorting on every voxel coordinate (``np.lexsort``)."""
    rel = pts.astype(np.float64) - np.asarray(origin, np.float64)
    d = np.sqrt((rel**2).sum(axis=1))
    fine, fine_d = _voxels(rel, d, min_m, angle_rad)
    coarse, coarse_d = _voxels(rel, d, min_m * group_factor, angle_rad * group_factor)
    order = np.lexsort((*fine.T[::-1], fine_d, *coarse.T[::-1], coarse_d))
    keys = np.concatenate([coarse[order], fine[order]], axis=1)
    runs = _runs(keys)
    counts = np.diff(np.append(runs, len(keys)))
    pieces = np.maximum(1, -(-counts // max_points))
    within = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    c_start = np.append(np.repeat(runs, pieces) + within * max_points, len(keys))
    g_start = np.append(_runs(keys[:, :4]), len(keys))
    out = np.ascontiguousarray(pts[order])
    c_ctr, c_ext = _boxes(out, c_start)
    g_ctr, g_ext = _boxes(out, g_start)
    n_c, n_g = len(c_start) - 1, len(g_start) - 1
    g_of = np.searchsorted(g_start, c_start[:-1], side="right") - 1
    per_g = np.bincount(g_of, minlength=n_g)
    g_node = np.cumsum(per_g + 1) - (per_g + 1)
    c_node = g_node[g_of] + 1 + (np.arange(n_c) - np.repeat(np.cumsum(per_g) - per_g, per_g))
    k = n_c + n_g
    ctr, ext = np.zeros((k, 3)), np.zeros((k, 3))
    skip, first, stop = (np.zeros(k, np.int64) for _ in range(3))
    ctr[g_node], ext[g_node], skip[g_node] = g_ctr, g_ext, g_node + per_g + 1
    ctr[c_node], ext[c_node], skip[c_node] = c_ctr, c_ext, c_node + 1
    first[c_node], stop[c_node] = c_start[:-1], c_start[1:]
    return Clusters(out, ctr, ext, skip, first, stop, n_c)


def _assert_same(a: Clusters, b: Clusters) -> None:
    assert a.clusters == b.clusters and a.groups == b.groups
    for name, x, y in zip(("points", "ctr", "ext", "skip", "first", "stop"),
                          a.arrays(), b.arrays(), strict=True):  # fmt: skip
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name


def _city_points(n: int, seed: int) -> np.ndarray:
    """Points on a box city's walls and ground (float32, metres)."""
    boxes = [trimesh.creation.box((12, 9, 6 + 3 * i)) for i in range(9)]
    for i, b in enumerate(boxes):
        b.apply_translation((25.0 * (i % 3) - 25, 25.0 * (i // 3) - 25, 0))
    ground = trimesh.creation.box((120, 120, 0.2))
    mesh = trimesh.util.concatenate([*boxes, ground])
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return pts.astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_clusters_equal_the_reference(seed):
    pts = _city_points(20_000, seed)
    origin = np.array([3.0, -4.0, 1.6]) + seed
    _assert_same(build_clusters(pts, origin, *ARGS), reference_clusters(pts, origin, *ARGS))


def test_voxels_at_equal_distances_and_split_runs_equal_the_reference():
    """Voxels mirrored about the origin lie at the same distance (ties broken by their
    key), duplicated points fill voxels beyond ``max_points`` (split into runs)."""
    rng = np.random.default_rng(5)
    base = rng.uniform(-30, 30, (300, 3))
    pts = np.concatenate([base, -base, base * [1, -1, 1], np.repeat(base[:3], 150, axis=0)])
    pts = pts.astype(np.float32)
    got = build_clusters(pts, np.zeros(3), 0.5, np.radians(4.0), 3.0, 16)
    _assert_same(got, reference_clusters(pts, np.zeros(3), 0.5, np.radians(4.0), 3.0, 16))
    assert (got.stop - got.first).max() == 16


def test_clusters_keep_every_point_and_box_it():
    pts = _city_points(5_000, 3)
    c = build_clusters(pts, np.array([0.0, 0.0, 1.5]), *ARGS)
    assert sorted(map(tuple, c.points)) == sorted(map(tuple, pts))
    leaf = c.skip == np.arange(len(c.skip)) + 1
    leaf &= c.stop > c.first
    assert leaf.sum() == c.clusters
    for k in np.flatnonzero(leaf):
        p = c.points[c.first[k] : c.stop[k]].astype(np.float64)
        assert np.all(np.abs(p - c.ctr[k]) <= c.ext[k] + 1e-12)


def test_clusters_of_no_points_and_far_points():
    empty = build_clusters(np.zeros((0, 3), np.float32), np.zeros(3), *ARGS)
    assert empty.clusters == 0 and len(empty.skip) == 0
    far = np.array([[1e6, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32)
    with pytest.raises(InvalidValueError, match="reference camera"):
        build_clusters(far, np.zeros(3), 1e-3, 1e-9, 3.0, 64)
