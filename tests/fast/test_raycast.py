"""The fast backend (Embree ray casting) against the pyrender reference."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import spearmanr

from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.fast.common import FastBackendError
from stereoloc_gym.fast.raycast import RayCaster, cell_rays, longest_ray
from stereoloc_gym.localization.cost import VIRTUAL_RANGE_FACTOR
from stereoloc_gym.maps.model import MapModel


@pytest.fixture(scope="module")
def frame():
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=30, divergence_m=1e6
    )
    env.reset(seed=4)
    u = env.unwrapped
    truth = u.source.true_trajectory()
    problems = []
    for k in range(30):
        if k % 10 == 5:
            problems.append((u.problem(), truth[k]))
        env.step(u.encode_pose(truth[k]))
    yield u, problems
    env.close()


def _candidates(T, n, seed):
    rng = np.random.default_rng(seed)
    d = np.concatenate([rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.02, (n, 3))], axis=1)
    return perturb(T, d)


def _in_range(depth_m, range_m):
    """Reference depth as the cost sees it: beyond the cost's range a surface is sky."""
    return np.where(depth_m <= range_m, depth_m, 0.0)


def test_fast_depth_equals_reference_at_sampled_cells(frame):
    """Within 1 cm or 0.5 % of the depth for >= 99 % of sampled cells over many poses."""
    u, problems = frame
    range_m = VIRTUAL_RANGE_FACTOR * u.rig.max_depth_m
    agree, total = 0, 0
    for p, T in problems:
        C = _candidates(T, 40, 1)
        a = _in_range(p.virtual_depth_at_cells(C, "pyrender"), range_m)
        b = p.virtual_depth_at_cells(C, "fast")
        ok = np.abs(a - b) <= np.maximum(0.01, 0.005 * a)
        agree += int(ok.sum())
        total += ok.size
    assert agree / total >= 0.99, agree / total


def test_fast_cost_ranks_candidates_like_reference(frame):
    _, problems = frame
    p, T = problems[0]
    C = _candidates(T, 200, 2)
    ref = p.variant(backend="pyrender").cost(C)
    fast = p.variant(backend="fast").cost(C)
    assert spearmanr(ref, fast).statistic >= 0.99
    assert np.abs(ref - fast).max() < 0.02  # pixels of disparity residual


def test_ray_caster_refuses_point_maps_and_names_the_kind(frame):
    u, _ = frame
    pts = MapModel(kind="points", points_m=np.zeros((10, 3), np.float32))
    with pytest.raises(FastBackendError, match="'points'"):
        RayCaster(pts, u.map_renderer.small_rig)


def test_ray_caster_names_a_non_finite_triangle(frame):
    u, _ = frame
    mesh = u.source.map_model.parts[0].mesh.copy()
    mesh.vertices[mesh.faces[3, 1]] = np.nan
    bad = MapModel(kind="mesh", mesh=mesh)
    with pytest.raises(FastBackendError, match="triangle 3 "):
        RayCaster(bad, u.map_renderer.small_rig)


def test_cell_rays_have_unit_z_through_cell_centres(frame):
    u, _ = frame
    rig = u.map_renderer.small_rig
    cells = np.array([[0, 0], [rig.height - 1, rig.width - 1], [7, 11]])
    d = cell_rays(rig, cells)
    np.testing.assert_allclose(d[:, 2], 1.0)
    np.testing.assert_allclose(d[:, 0] * rig.fx + rig.cx, cells[:, 1])
    np.testing.assert_allclose(d[:, 1] * rig.fy + rig.cy, cells[:, 0])
    assert np.linalg.norm(d, axis=1).max() <= longest_ray(rig) + 1e-12


def test_tiled_scene_equals_whole_map_near_tile_borders(frame):
    """The tiled active submap answers exactly like a scene of the whole map, for
    candidate batches straddling tile corners (5 m tiles: many crossings)."""
    u, problems = frame
    p, T = problems[0]
    whole = RayCaster(u.source.map_model, u.map_renderer.small_rig, tile_m=None, threads=1)
    tiled = RayCaster(u.source.map_model, u.map_renderer.small_rig, tile_m=5.0, threads=1)
    assert tiled.active_triangles < whole.triangles
    truth = u.source.true_trajectory()
    rng = np.random.default_rng(7)
    crossings = 0
    for k in range(0, len(truth), 3):
        T = truth[k].copy()
        # move the batch centre onto the nearest tile corner, so candidates straddle it
        T[:2, 3] = np.round(T[:2, 3] / 5.0) * 5.0 + rng.normal(0, 0.05, 2)
        cams = _candidates(T, 8, k) @ u.rig.vehicle_T_camera
        before = tiled.rebuilds
        a = whole.depth_at_cells(cams, p.cells)
        b = tiled.depth_at_cells(cams, p.cells)
        crossings += tiled.rebuilds - before
        assert np.array_equal(a, b), k
        assert (a > 0).mean() > 0.5  # the rays do hit the city
    assert crossings >= 3
    assert whole.rebuilds == 1


def test_alternating_far_apart_batches_reuse_cached_scenes(frame):
    """Two places 100+ m apart asked in turn: two builds, then the cached scenes, with
    the whole map's answers; a cache of one rebuilds at every switch."""
    u, problems = frame
    p, _ = problems[0]
    truth = u.source.true_trajectory()
    far = int(np.argmax(np.linalg.norm(truth[:, :2, 3] - truth[0, :2, 3], axis=1)))
    assert np.linalg.norm(truth[far, :2, 3] - truth[0, :2, 3]) > 20.0
    rig = u.map_renderer.small_rig
    whole = RayCaster(u.source.map_model, rig, tile_m=None, threads=1)
    cached = RayCaster(u.source.map_model, rig, tile_m=10.0, threads=1)
    single = RayCaster(u.source.map_model, rig, tile_m=10.0, threads=1, scene_cache=1)
    for i in range(6):
        cams = _candidates(truth[0 if i % 2 == 0 else far], 4, i) @ u.rig.vehicle_T_camera
        want = whole.depth_at_cells(cams, p.cells)
        assert np.array_equal(cached.depth_at_cells(cams, p.cells), want)
        assert np.array_equal(single.depth_at_cells(cams, p.cells), want)
    assert cached.rebuilds == 2
    assert single.rebuilds == 6
    with pytest.raises(ValueError, match="scene_cache"):
        RayCaster(u.source.map_model, rig, scene_cache=0)


def test_ray_caster_does_not_modify_its_inputs(frame):
    u, problems = frame
    p, T = problems[0]
    cams = _candidates(T, 3, 5) @ u.rig.vehicle_T_camera
    cells = p.cells.copy()
    c0, k0 = cams.copy(), cells.copy()
    u.ray_caster.depth_at_cells(cams, cells)
    assert np.array_equal(cams, c0) and np.array_equal(cells, k0)


def test_cells_edited_in_place_are_seen(frame):
    """The cached cell rays follow the cells' values, not the array object."""
    u, problems = frame
    p, T = problems[0]
    cams = _candidates(T, 2, 6) @ u.rig.vehicle_T_camera
    rc = RayCaster(u.source.map_model, u.map_renderer.small_rig, threads=1)
    cells = p.cells.copy()
    rc.depth_at_cells(cams, cells)
    cells[:] = cells[::-1]
    got = rc.depth_at_cells(cams, cells)
    fresh = RayCaster(u.source.map_model, u.map_renderer.small_rig, threads=1)
    assert np.array_equal(got, fresh.depth_at_cells(cams, cells))


def test_cells_outside_the_grid_are_named(frame):
    u, problems = frame
    p, T = problems[0]
    rig = u.map_renderer.small_rig
    cells = p.cells.copy()
    cells[3] = [rig.height, 0]
    with pytest.raises(ValueError, match=r"cell 3 .* outside the"):
        u.ray_caster.depth_at_cells(T[None] @ u.rig.vehicle_T_camera, cells)


def test_backend_is_selectable_per_call_and_validated():
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario="urban_grid",
        episode_frames=3,
        backend="fast",
        stereo__mode="noise_model",
    )
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert u.problem().backend == "fast"
        T = u.source.true_trajectory()[0]
        assert u.problem().cost(T[None]).shape == (1,)
    finally:
        env.close()
    with pytest.raises(ValueError, match="backend"):
        gym.make("stereoloc_gym:StereoLoc-v0", backend="vulkan")


def test_thread_count_does_not_change_results(frame):
    u, problems = frame
    p, T = problems[1]
    cams = _candidates(T, 30, 3) @ u.rig.vehicle_T_camera
    one = RayCaster(u.source.map_model, u.map_renderer.small_rig, threads=1)
    two = RayCaster(u.source.map_model, u.map_renderer.small_rig, threads=2)
    a = one.depth_at_cells(cams, p.cells)
    b = two.depth_at_cells(cams, p.cells)
    assert np.array_equal(a, b)


def _track(u, problems, backend, n_cand, seed):
    """Coarse-to-fine tracking: each frame searches the same seeded offsets (wide, then
    a quarter as wide around the best) around the own constant-velocity prediction;
    the estimate is the cost's argmin."""
    truth = u.source.true_trajectory()
    est = [truth[0], truth[1]]
    errors = []
    scale = np.array([0.3, 0.3, 0.05, 0.005, 0.005, 0.01])
    for k, p in problems:
        prev, last = est[-2], est[-1]
        best = last @ np.linalg.inv(prev) @ last
        rng = np.random.default_rng([seed, k])
        for shrink in (1.0, 0.25):
            offs = rng.normal(0.0, 1.0, (n_cand // 2, 6)) * scale * shrink
            offs[0] = 0.0
            C = perturb(best, offs)
            costs = p.variant(backend=backend).cost(C)
            best = C[int(np.argmin(costs))]
        est.append(best)
        errors.append(float(np.linalg.norm(best[:3, 3] - truth[k][:3, 3])))
    return np.array(errors), np.array(est[2:])


@pytest.mark.slow
def test_tracking_30_frames_with_either_backend_agrees_within_2cm():
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario="urban_grid",
        episode_frames=32,
        divergence_m=1e6,
        stereo__mode="noise_model",
    )
    try:
        env.reset(seed=1)
        u = env.unwrapped
        truth = u.source.true_trajectory()
        problems = []
        for k in range(32):
            if k >= 2:
                problems.append((k, u.problem()))
            env.step(u.encode_pose(truth[k]))
        ref, _ = _track(u, problems, "pyrender", 100, 5)
        fast, _ = _track(u, problems, "fast", 100, 5)
    finally:
        env.close()
    assert len(ref) == 30
    print(f"mean translation error: pyrender {ref.mean():.4f} m, fast {fast.mean():.4f} m")
    assert ref.mean() < 0.5 and fast.mean() < 0.5  # both do track
    assert abs(ref.mean() - fast.mean()) <= 0.02, (ref.mean(), fast.mean())
