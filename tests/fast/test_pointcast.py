"""The point-map fast backend (numba splats at the sampled cells) against pyrender."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import trimesh
from scipy.stats import spearmanr

from stereoloc_gym.config.schema import CostConfig
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.fast.common import FastBackendError
from stereoloc_gym.fast.pointcast import PointCaster, balanced_tasks
from stereoloc_gym.fast.select import fast_backend_for
from stereoloc_gym.fast.splat import camera_from_world, splat_clusters
from stereoloc_gym.localization.cost import ObservedGrid, depth_cost
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import MapRenderer


@pytest.fixture(scope="module")
def world():
    """A point map sampled (seeded) from the urban_grid city, its reference renderer,
    the true track and a stride-sampled set of cost cells."""
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=30)
    env.reset(seed=3)
    u = env.unwrapped
    mesh = trimesh.util.concatenate([p.mesh for p in u.source.map_model.parts])
    pts, _ = trimesh.sample.sample_surface(mesh, 400_000, seed=11)
    pmap = MapModel(kind="points", points_m=pts.astype(np.float32))
    ref = MapRenderer(pmap, u.rig, factor=u.scenario.cost.downsample)
    cells = _stride_cells(ref.small_rig)
    yield u, pmap, ref, u.source.true_trajectory(), cells
    ref.close()
    env.close()


def _stride_cells(small_rig, n=1024):
    """``n`` cells of the grid at a fixed raster stride, as the cost samples them."""
    grid = np.argwhere(np.ones((small_rig.height, small_rig.width), bool))
    return grid[np.floor(np.arange(n) * len(grid) / n).astype(int)]


def _candidates(T, n, seed, sigma_m=0.5):
    rng = np.random.default_rng(seed)
    d = np.concatenate([rng.normal(0, sigma_m, (n, 3)), rng.normal(0, 0.02, (n, 3))], axis=1)
    return perturb(T, d)


def test_point_depth_equals_reference_splats(world):
    """Within 1 cm or 0.5 % for >= 99 % of cells over 60 poses along the track."""
    u, pmap, ref, truth, cells = world
    fast = fast_backend_for(ref, threads=1)
    assert isinstance(fast, PointCaster)
    agree, total, hit = 0, 0, 0
    for k in (4, 14, 24):
        cams = _candidates(truth[k], 20, k) @ u.rig.vehicle_T_camera
        a = ref.depth_at_cells(cams, cells)
        b = fast.depth_at_cells(cams, cells)
        ok = np.abs(a - b) <= np.maximum(0.01, 0.005 * a)
        agree, total, hit = agree + int(ok.sum()), total + ok.size, hit + int((a > 0).sum())
    assert hit / total > 0.5  # the splats do cover the view
    assert agree / total >= 0.99, agree / total


def test_point_cost_ranks_candidates_like_reference(world):
    """Spearman >= 0.99 over 200 candidates, with the reference view at the truth as
    the observation."""
    u, pmap, ref, truth, cells = world
    T = truth[10]
    cam = T @ u.rig.vehicle_T_camera
    z = ref.depth_at_cells(cam[None], cells)[0]
    use = z > 1.0
    fb = u.rig.fx * u.rig.baseline_m
    obs = ObservedGrid(
        disparity_px=np.zeros((1, 1), np.float32),
        used=np.ones((1, 1), bool),
        cells=cells[use],
        cell_disparity_px=(fb / z[use]).astype(np.float32),
    )
    cams = _candidates(T, 200, 2, sigma_m=0.3) @ u.rig.vehicle_T_camera
    fast = PointCaster(pmap, ref.small_rig)
    cfg = CostConfig()
    kw = dict(fx=u.rig.fx, baseline_m=u.rig.baseline_m, max_depth_m=u.rig.max_depth_m, cfg=cfg)
    a = depth_cost(obs, ref.depth_at_cells(cams, obs.cells), map_kind="points", **kw)
    b = depth_cost(obs, fast.depth_at_cells(cams, obs.cells), map_kind="points", **kw)
    assert np.ptp(a) > 0.3  # the candidates do differ
    assert spearmanr(a, b).statistic >= 0.99


def test_tiles_and_view_cull_change_nothing_near_tile_borders(world):
    """5 m tiles and the cached view cull give exactly the buffer-of-every-point result."""
    u, pmap, ref, truth, cells = world
    whole = PointCaster(pmap, ref.small_rig, tile_m=None, view_radius_m=1e4, view_angle_deg=180)
    tiled = PointCaster(pmap, ref.small_rig, tile_m=5.0)
    rng = np.random.default_rng(9)
    for k in range(0, len(truth), 6):
        T = truth[k].copy()
        T[:2, 3] = np.round(T[:2, 3] / 5.0) * 5.0 + rng.normal(0, 0.05, 2)
        for j in range(2):
            cams = _candidates(T, 6, 10 * k + j, sigma_m=0.3) @ u.rig.vehicle_T_camera
            culls = tiled.culls
            a, b = whole.depth_at_cells(cams, cells), tiled.depth_at_cells(cams, cells)
            assert np.array_equal(a, b), (k, j)
            if j == 1:  # the second batch nearby reuses the cached view cull
                assert tiled.culls == culls
    assert tiled.rebuilds >= 3
    assert tiled.active_points < whole.active_points
    assert tiled.culled_points < tiled.active_points


def test_thread_count_does_not_change_point_depth(world):
    u, pmap, ref, truth, cells = world
    cams = _candidates(truth[20], 12, 4) @ u.rig.vehicle_T_camera
    one = PointCaster(pmap, ref.small_rig, threads=1).depth_at_cells(cams, cells)
    two = PointCaster(pmap, ref.small_rig, threads=2).depth_at_cells(cams, cells)
    assert np.array_equal(one, two)


def test_odd_batches_split_into_strips_change_no_cell(world):
    """MPML's batches of 5 on 2 or 3 threads: the poses left over are split into screen
    strips, and every cell equals the one-thread result, bit for bit."""
    u, pmap, ref, truth, cells = world
    for k in (6, 21):
        cams = _candidates(truth[k], 5, 70 + k) @ u.rig.vehicle_T_camera
        one = PointCaster(pmap, ref.small_rig, threads=1).depth_at_cells(cams, cells)
        assert (one > 0).mean() > 0.5
        for threads in (2, 3):
            got = PointCaster(pmap, ref.small_rig, threads=threads).depth_at_cells(cams, cells)
            assert np.array_equal(got, one), (k, threads)


def test_balanced_tasks_partition_every_pose():
    """Each thread's equal chunk holds n // T whole poses and one strip of each pose
    left over; the strips of a pose tile its columns."""
    for n, threads in [(5, 2), (7, 3), (4, 2), (1, 2), (2, 4), (3, 1)]:
        tasks = balanced_tasks(n, threads, 160)
        assert sorted(set(tasks[:, 0].tolist())) == list(range(n))
        for p in range(n):
            mine = tasks[tasks[:, 0] == p]
            cols = np.concatenate([np.arange(lo, hi) for _, lo, hi in mine])
            assert np.array_equal(np.sort(cols), np.arange(160)), (n, threads, p)
        if threads > 1 and n % threads:
            chunks = tasks.reshape(threads, -1, 3)
            width = (chunks[:, :, 2] - chunks[:, :, 1]).sum(axis=1)
            assert np.ptp(width) <= n % threads, (n, threads, width)  # equal work, +- rounding
        else:
            assert len(tasks) == n and (tasks[:, 1] == 0).all() and (tasks[:, 2] == 160).all()


def test_any_strips_give_the_whole_pose(world):
    """Uneven strips (three, of 7, 90 and 63 columns) computed by the kernel equal the
    whole pose's cells."""
    u, pmap, ref, truth, cells = world
    fast = PointCaster(pmap, ref.small_rig, threads=1)
    cams = np.ascontiguousarray(_candidates(truth[12], 2, 5) @ u.rig.vehicle_T_camera)
    whole = fast.depth_at_cells(cams, cells)
    start, members, w_keys = fast._blocks_of(cells)
    tasks = np.array([(0, 0, 7), (1, 0, 160), (0, 7, 97), (0, 97, 160)], np.int64)
    got, work = splat_clusters(
        *fast._clusters.arrays(), cams, start, members, cells, *fast._cell_index,
        ref.small_rig.width, w_keys, fast._side, fast._intr, fast.min_test, tasks,
    )  # fmt: skip
    assert np.array_equal(got, whole)
    assert work.shape == (4, 2) and work[1, 0] > work[0, 0]  # the 7-column strip draws less


def test_camera_from_world_is_the_numpy_inverse_bit_for_bit():
    """The kernel's inversion equals R^T, -R^T t summed as j = 0, 1, 2 in numpy's
    elementwise arithmetic, on 2,000 random rigid poses far from the origin. (The
    leaderboards were computed with ``-np.einsum("nji,nj->ni", R, t)``, which on the
    pinned numpy sums in the same order: equal on 20,000 batches of 1-250 poses.)"""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    poses = np.tile(np.eye(4), (2000, 1, 1))
    poses[:, :3, :3] = Rotation.random(2000, random_state=5).as_matrix()
    poses[:, :3, 3] = rng.normal(0, 500, (2000, 3))
    R = poses[:, :3, :3]
    want = np.zeros_like(poses)
    want[:, :3, :3] = R.transpose(0, 2, 1)
    t = poses[:, :3, 3]
    want[:, :3, 3] = -(R[:, 0, :] * t[:, 0:1] + R[:, 1, :] * t[:, 1:2] + R[:, 2, :] * t[:, 2:3])
    want[:, 3, 3] = 1.0
    got = np.array([camera_from_world(p) for p in poses])
    assert np.array_equal(got, want)


def test_the_view_leads_along_the_travel(world):
    """A batch driving 1 m per step along the track: the view cull's reference leads the
    travel, so it is recomputed about every 5 m (not every 3 m of view_radius_m), and
    every z-buffer equals that of a caster that never caches its view."""
    u, pmap, ref, truth, cells = world
    whole = PointCaster(pmap, ref.small_rig, tile_m=None, view_radius_m=1e4, view_angle_deg=180)
    fast = PointCaster(pmap, ref.small_rig, view_radius_m=3.0)
    start = truth[2].copy()
    heading = start[:3, 0]
    for step in range(20):
        T = start.copy()
        T[:3, 3] += heading * step
        cams = _candidates(T, 5, step, sigma_m=0.05) @ u.rig.vehicle_T_camera
        assert np.array_equal(fast.depth_at_cells(cams, cells), whole.depth_at_cells(cams, cells))
    # without the lead: a cull each time the batch is 3 m from the last centre (7 culls)
    assert fast.culls <= 5, fast.culls


def test_point_caster_validates_its_map_and_cells(world):
    u, pmap, ref, truth, cells = world
    with pytest.raises(FastBackendError, match="'mesh'"):
        PointCaster(u.source.map_model, ref.small_rig)
    pts = pmap.points_m[:100].copy()
    pts[42, 2] = np.inf
    with pytest.raises(FastBackendError, match="point 42 "):
        PointCaster(MapModel(kind="points", points_m=pts), ref.small_rig)
    fast = PointCaster(pmap, ref.small_rig)
    bad = cells.copy()
    bad[5] = (ref.small_rig.height, 0)
    with pytest.raises(ValueError, match="cell 5 "):
        fast.depth_at_cells(truth[:1] @ u.rig.vehicle_T_camera, bad)


def test_point_cells_edited_in_place_are_seen(world):
    """The cached splat blocks follow the cells' values, not the array object."""
    u, pmap, ref, truth, cells = world
    cams = _candidates(truth[10], 2, 8) @ u.rig.vehicle_T_camera
    fast = PointCaster(pmap, ref.small_rig, threads=1)
    mine = cells.copy()
    fast.depth_at_cells(cams, mine)
    mine[:] = mine[::-1]
    got = fast.depth_at_cells(cams, mine)
    assert np.array_equal(
        got, PointCaster(pmap, ref.small_rig, threads=1).depth_at_cells(cams, mine)
    )


def _every_point_splat(pts, cam, caster, cells):
    """The splat rule of the module doc applied to every point (numpy, no culling),
    with the kernel's arithmetic in the kernel's order."""
    r, (fx, fy, cx, cy, half, znear, zfar, cull) = caster.rig, caster._intr[:8]
    u_lo, u_hi, v_lo, v_hi = caster._intr[8:]
    T = np.linalg.inv(cam)
    px, py, pz = (pts[:, i].astype(np.float64) for i in range(3))
    z = T[2, 0] * px + T[2, 1] * py + T[2, 2] * pz + T[2, 3]
    inv = 1.0 / np.where(z > 0, z, 1.0)
    u = fx * (T[0, 0] * px + T[0, 1] * py + T[0, 2] * pz + T[0, 3]) * inv + cx
    v = fy * (T[1, 0] * px + T[1, 1] * py + T[1, 2] * pz + T[1, 3]) * inv + cy
    wx, wy = cam[0, 3], cam[1, 3]
    ok = (z > znear) & (z <= zfar) & (u >= u_lo) & (u <= u_hi) & (v >= v_lo) & (v <= v_hi)
    ok &= (px - wx) ** 2 + (py - wy) ** 2 <= cull * cull
    z, u, v = z[ok], u[ok], v[ok]
    grid = np.full((r.height + 4, r.width + 4), np.inf)
    side = caster._side
    for dr in range(side):
        for dc in range(side):
            col = np.ceil(u - half).astype(int) + dc
            row = np.floor(v - half).astype(int) + 1 + dr
            cover = (u - half <= col) & (col < u + half) & (v - half < row) & (row <= v + half)
            np.minimum.at(grid, (row[cover] + 2, col[cover] + 2), z[cover])
    zc = grid[cells[:, 0] + 2, cells[:, 1] + 2]
    return np.where(np.isfinite(zc), zc, 0).astype(np.float32)


def test_cluster_culling_changes_no_cell(world):
    """The clusters skipped (beyond the far plane, outside the view, occluded) change
    nothing: the z-buffer equals the rule applied to every point, bit for bit."""
    u, pmap, ref, truth, cells = world
    fast = PointCaster(pmap, ref.small_rig, threads=1)
    for k in (3, 17):
        cams = _candidates(truth[k], 3, 40 + k) @ u.rig.vehicle_T_camera
        got = fast.depth_at_cells(cams, cells)
        assert fast.splatted_points < 0.5 * fast.culled_points  # clusters were skipped
        for c, cam in enumerate(cams):
            want = _every_point_splat(pmap.points_m, cam, fast, cells)
            assert (want > 0).mean() > 0.5
            assert np.array_equal(got[c], want), (k, c, int((got[c] != want).sum()))


@pytest.mark.slow  # two episodes and a survey of 3.5 million points
def test_wide_splats_pull_the_point_map_towards_the_camera():
    """The nearest splat of a footprint wins, so the wider the splats the nearer the
    virtual depth of receding surfaces: the urban_grid survey (20 points per m2) at the
    true poses, against the mesh it was surveyed from (Embree), is 2-5 % nearer at the
    default 3 px and within 1 % at 1 px (median over the covered cells)."""
    units = {}
    for kind in ("mesh", "points"):
        env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=30,
                       map__kind=kind)  # fmt: skip
        env.reset(seed=0)
        units[kind] = env
    try:
        um, up = units["mesh"].unwrapped, units["points"].unwrapped
        assert (um.source.map_model.kind, up.source.map_model.kind) == ("mesh", "points")
        ren = up.map_renderer
        cells = _stride_cells(ren.small_rig)
        cams = um.source.true_trajectory()[[0, 10, 20, 29]] @ um.rig.vehicle_T_camera
        mesh_m = fast_backend_for(um.map_renderer, threads=1).depth_at_cells(cams, cells)
        median = {}
        for size in (1.0, 2.0, 3.0):
            caster = PointCaster(ren.map, ren.small_rig, point_size_px=size,
                                 cull_radius_m=ren.cull_radius_m, threads=1)  # fmt: skip
            pts_m = caster.depth_at_cells(cams, cells)
            both = (mesh_m > 0) & (pts_m > 0)
            median[size] = float(np.median((pts_m[both] - mesh_m[both]) / mesh_m[both]))
        assert -0.05 < median[3.0] < -0.02, median
        assert median[3.0] < median[2.0] < median[1.0], median
        assert abs(median[1.0]) < 0.01, median
    finally:
        for env in units.values():
            env.close()
