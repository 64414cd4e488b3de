"""Packet ray casting through Embree's own library, against embreex's one ray per call
(the binding the fast backend used before)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from stereoloc_gym.config.schema import CityConfig
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.fast import embree
from stereoloc_gym.world.city import generate_city


@pytest.fixture(scope="module")
def city():
    world = generate_city(CityConfig(blocks_x=2, blocks_y=2), 3)
    mesh = trimesh.util.concatenate([p.mesh for p in world.parts])
    return np.asarray(mesh.vertices, np.float32)[np.asarray(mesh.faces)]


def _poses(n, seed, centre):
    rng = np.random.default_rng(seed)
    d = np.concatenate([rng.normal(0, 2.0, (n, 3)), rng.normal(0, 0.3, (n, 3))], axis=1)
    return perturb(centre, d)


def _rays(m, seed):
    rng = np.random.default_rng(seed)
    rays = np.ones((3, m))
    rays[0] = rng.uniform(-0.9, 0.9, m)
    rays[1] = rng.uniform(-0.4, 0.4, m)
    return rays


def _single_rays(tris, poses, rays_t, range_m):
    """The reference: embreex, one ``rtcIntersect1`` per ray."""
    return embree.reference_z_depth(embree.reference_scene(tris), poses, rays_t, range_m)


def _street_pose(tris):
    """A camera 1.6 m above the middle of the map, looking along +x (OpenCV axes)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    T[:3, 3] = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] + 1.6]
    return T


@pytest.mark.parametrize("m", [1, 7, 8, 13, 1024])
def test_packets_equal_single_rays(city, m):
    tris = city
    poses = _poses(6, m, _street_pose(tris))
    rays_t = _rays(m, 1)
    ref = _single_rays(tris, poses, rays_t, 80.0)
    scene = embree.TriangleScene(tris)
    got = embree.trace_z_depth(scene, poses, rays_t, 80.0, embree.PacketBuffers(2), threads=2)
    assert got.shape == (6, m) and got.dtype == np.float32
    # The same rays hit; a hit's distance may differ in the last bit (a scene built by
    # another binding can pack its triangles differently).
    assert np.array_equal(got > 0, ref > 0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=0)
    if m == 1024:
        assert 0.2 < (got > 0).mean() < 1.0  # some rays hit, some see only sky


def test_thread_count_and_split_do_not_change_results(city):
    tris = city
    poses = _poses(5, 9, _street_pose(tris))
    rays_t = _rays(333, 2)
    scene = embree.TriangleScene(tris)
    runs = [
        embree.trace_z_depth(scene, poses, rays_t, 60.0, embree.PacketBuffers(k), threads=k)
        for k in (1, 2, 3, 4)
    ]
    for r in runs[1:]:
        assert np.array_equal(r, runs[0])


def test_range_ends_rays_and_hits_are_z_depth():
    """A wall at x = 10 m seen by a camera at the origin looking along +x."""
    wall = np.array(
        [
            [[10, -50, -50], [10, 50, -50], [10, 50, 50]],
            [[10, -50, -50], [10, 50, 50], [10, -50, 50]],
        ],
        np.float32,
    )
    T = _street_pose(np.array([[[0, 0, -1.6]] * 3], np.float32))
    rays_t = _rays(40, 3)
    scene = embree.TriangleScene(wall)
    z = embree.trace_z_depth(scene, T[None], rays_t, 20.0, embree.PacketBuffers(1))
    np.testing.assert_allclose(z, 10.0, rtol=1e-6)
    short = embree.trace_z_depth(scene, T[None], rays_t, 9.5, embree.PacketBuffers(1))
    assert not short.any()


def test_empty_scene_and_empty_batches_are_zero():
    scene = embree.TriangleScene(np.zeros((0, 3, 3), np.float32))
    z = embree.trace_z_depth(scene, np.eye(4)[None], _rays(9, 0), 50.0, embree.PacketBuffers(1))
    assert z.shape == (1, 9) and not z.any()
    assert embree.trace_z_depth(scene, np.zeros((0, 4, 4)), _rays(9, 0), 50.0,
                                embree.PacketBuffers(1)).shape == (0, 9)  # fmt: skip


def test_a_missing_library_is_named():
    code = "from stereoloc_gym.fast import embree; embree.device()"
    env = {**os.environ, "EMBREE_LIBRARY": "/nonexistent/libembree4.so.4"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode != 0
    assert "EmbreeError" in r.stderr and "/nonexistent/libembree4.so.4" in r.stderr
