"""Dynamic clutter: determinism, proximity to the ego, no collision with it."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.config.schema import CityConfig, ClutterConfig, RouteConfig
from stereoloc_gym.world.city import generate_city
from stereoloc_gym.world.clutter import HIDDEN_Z_M, MIN_GAP_M, generate_clutter
from stereoloc_gym.world.route import generate_route
from stereoloc_gym.world.types import Label

CFG = ClutterConfig(moving_cars=8, pedestrians=10, max_distance_m=60.0)


@pytest.fixture(scope="module")
def scene():
    world = generate_city(CityConfig(), 0)
    trajs = [
        generate_route(world, RouteConfig(), 10.0, 600, np.random.default_rng(s)) for s in range(3)
    ]
    clutter = [
        generate_clutter(world, tr, CFG, np.random.default_rng(10 + i))
        for i, tr in enumerate(trajs)
    ]
    return world, trajs, clutter


def _corners(T: np.ndarray, length: float, width: float) -> np.ndarray:
    """(N, 4, 2) footprint corners of boxes at poses T."""
    c = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    R = T[:, :2, :2]
    return np.einsum("nij,kj->nki", R, c) + T[:, None, :2, 3]


def _overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test for (N, 4, 2) convex quads."""
    out = np.ones(len(a), bool)
    for poly in (a, b):
        for k in range(4):
            e = poly[:, (k + 1) % 4] - poly[:, k]
            ax = np.stack([-e[:, 1], e[:, 0]], -1)
            pa = np.einsum("nki,ni->nk", a, ax)
            pb = np.einsum("nki,ni->nk", b, ax)
            sep = (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
            out &= ~sep
    return out


def test_counts_labels_shapes(scene):
    _, trajs, clutter = scene
    for tr, actors in zip(trajs, clutter, strict=True):
        labels = [a.label for a in actors]
        assert labels.count(Label.MOVING_CAR) == CFG.moving_cars
        assert labels.count(Label.PEDESTRIAN) == CFG.pedestrians
        for a in actors:
            assert a.world_T_actor.shape == (len(tr), 4, 4)
            assert a.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
            assert len(a.mesh.faces) > 0


def test_deterministic(scene):
    world, trajs, clutter = scene
    again = generate_clutter(world, trajs[0], CFG, np.random.default_rng(10))
    other = generate_clutter(world, trajs[0], CFG, np.random.default_rng(99))
    for a, b in zip(clutter[0], again, strict=True):
        assert np.array_equal(a.world_T_actor, b.world_T_actor)
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert not all(
        np.array_equal(a.world_T_actor, b.world_T_actor)
        for a, b in zip(clutter[0], other, strict=True)
    )


def test_near_the_ego_most_of_the_time(scene):
    _, trajs, clutter = scene
    for tr, actors in zip(trajs, clutter, strict=True):
        ego = tr.world_T_vehicle[:, :2, 3]
        for a in actors:
            visible = a.world_T_actor[:, 2, 3] > HIDDEN_Z_M / 2
            d = np.linalg.norm(a.world_T_actor[:, :2, 3] - ego, axis=1)
            assert np.mean(visible & (d <= CFG.max_distance_m + 1.0)) > 0.8


def test_some_cars_ahead_in_the_ego_lane(scene):
    _, trajs, clutter = scene
    tr, actors = trajs[0], clutter[0]
    ego = tr.world_T_vehicle
    ahead = 0
    for a in actors:
        if a.label != Label.MOVING_CAR:
            continue
        rel = np.einsum("nji,nj->ni", ego[:, :3, :3], a.world_T_actor[:, :3, 3] - ego[:, :3, 3])
        in_lane_ahead = (rel[:, 0] > MIN_GAP_M - 0.5) & (np.abs(rel[:, 1]) < 1.0)
        ahead += int(in_lane_ahead.mean() > 0.5)
    assert ahead >= 2


def test_no_collision_with_ego(scene):
    _, trajs, clutter = scene
    for tr, actors in zip(trajs, clutter, strict=True):
        ego = _corners(tr.world_T_vehicle, 4.6, 1.9)
        for a in actors:
            vis = a.world_T_actor[:, 2, 3] > HIDDEN_Z_M / 2
            ext = a.mesh.extents
            box = _corners(a.world_T_actor, ext[0] + 0.3, ext[1] + 0.3)
            assert not np.any(_overlap(ego, box) & vis), a.label
