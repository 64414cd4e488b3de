"""The renderer: OpenCV pixel convention, depth, determinism, culled vs full map."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.schema import RigConfig
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import MapRenderer, WorldRenderer, check_backend
from stereoloc_gym.sources.scene import build_map, build_world
from stereoloc_gym.world.types import Label, MeshPart


def _scene():
    rig = StereoRig.from_config(RigConfig())
    world_T_cam = rig.vehicle_T_camera.copy()
    world_T_cam[:3, 3] = 0.0
    p = np.array([10.0, 1.0, -0.5])
    box = trimesh.creation.box([0.2, 0.2, 0.2])
    box.apply_translation(p)
    wall = trimesh.creation.box([0.1, 50, 50])
    wall.apply_translation([30, 0, 0])
    parts = [MeshPart("b", Label.PEDESTRIAN, box), MeshPart("w", Label.BUILDING, wall)]
    return rig, world_T_cam, p, parts


def test_point_lands_on_its_opencv_pixel_with_its_depth():
    rig, world_T_cam, p, parts = _scene()
    r = WorldRenderer(parts, [], rig)
    try:
        view = r.render(world_T_cam, labels=True)
    finally:
        r.close()
    pc = np.linalg.inv(world_T_cam) @ np.r_[p, 1.0]
    u = rig.fx * pc[0] / pc[2] + rig.cx
    v = rig.fy * pc[1] / pc[2] + rig.cy
    ys, xs = np.nonzero(view.labels == Label.PEDESTRIAN)
    assert abs(xs.mean() - u) < 0.5 and abs(ys.mean() - v) < 0.5
    assert view.depth_m[int(round(v)), int(round(u))] == pytest.approx(pc[2] - 0.1, abs=1e-3)
    assert (view.labels == Label.BUILDING).any()


def test_map_depth_matches_world_depth_on_static_scene():
    rig, world_T_cam, _, parts = _scene()
    wr = WorldRenderer(parts, [], rig, multisample=False)
    mr = MapRenderer(MapModel("mesh", parts=tuple(parts)), rig, factor=1)
    try:
        a = wr.render(world_T_cam, color=False).depth_m
        b = mr.depth(world_T_cam[None])[0]
    finally:
        wr.close()
        mr.close()
    assert np.allclose(a, b, atol=1e-3)


def test_single_sample_depth_is_exact_at_pixel_centres():
    """A flat ground 1.595 m below the camera: z = fy * h / (v - cy) at every row."""
    rig = StereoRig.from_config(RigConfig())
    T = rig.vehicle_T_camera.copy()
    T[:3, 3] = 0.0
    ground = trimesh.creation.box([200, 200, 0.01])
    ground.apply_translation([0, 0, -1.6])
    model = MapModel("mesh", parts=(MeshPart("g", Label.ROAD, ground),))
    for factor in (1, 4):
        mr = MapRenderer(model, rig, factor=factor)
        try:
            d = mr.depth(T[None])[0]
        finally:
            mr.close()
        r = mr.small_rig
        rows = np.arange(r.height - 10, r.height)
        z = d[rows, r.width // 2]
        assert np.allclose(z, r.fy * 1.595 / (rows - r.cy), rtol=2e-4)


def test_local_submap_equals_full_map_within_range():
    """Culling to 1.5 x max depth changes no pixel whose map surface is in stereo range."""
    s = load_scenario("urban_grid")
    world = build_world(s.world)
    model = build_map(s.world, s.map)
    rig = StereoRig.from_config(s.rig)
    culled = MapRenderer(model, rig, factor=4)
    full = MapRenderer(model, rig, factor=4, cull_radius_m=1e5)
    try:
        nodes = world.streets.nodes_xy
        poses = []
        for i in range(3):
            T = np.eye(4)
            T[:2, 3] = nodes[i] + [3.0, -2.0]
            T[2, 3] = 1.6
            poses.append(T @ rig.vehicle_T_camera)
        a = culled.depth(np.stack(poses))
        b = full.depth(np.stack(poses))
    finally:
        culled.close()
        full.close()
    in_range = (b > 0) & (b < rig.max_depth_m)
    assert in_range.mean() > 0.3
    # identical surfaces; the merged submap's vertex order may move depth by float eps
    diff = np.abs(a[in_range] - b[in_range])
    assert np.quantile(diff, 0.999) < 1e-3, np.quantile(diff, [0.99, 0.999, 1.0])


def test_renders_are_bit_for_bit_repeatable():
    rig, world_T_cam, _, parts = _scene()
    r = WorldRenderer(parts, [], rig)
    try:
        a = r.render(world_T_cam)
        b = r.render(world_T_cam)
    finally:
        r.close()
    assert np.array_equal(a.color, b.color) and np.array_equal(a.depth_m, b.depth_m)


def test_unknown_backend_is_refused_by_name():
    with pytest.raises(ValueError, match="'optix'.*pyrender"):
        check_backend("optix")


def test_map_renderer_names_its_gl_renderer_and_refuses_once_closed():
    rig, _, _, parts = _scene()
    r = MapRenderer(MapModel(kind="mesh", parts=parts), rig, factor=4)
    name = r.gl_renderer()
    assert isinstance(name, str) and len(name) > 3  # "llvmpipe (LLVM ...)" on Mesa
    r.close()
    with pytest.raises(RuntimeError, match="closed"):
        r.gl_renderer()
