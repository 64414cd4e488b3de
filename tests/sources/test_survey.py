"""Point-cloud maps from the simulated mobile-mapping survey."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from stereoloc_gym.config.schema import CityConfig, MapConfig, RigConfig
from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.core.rig import ANTENNA_HEIGHT_M, StereoRig
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import MapRenderer
from stereoloc_gym.sources.survey import (
    depth_sample_offset_px,
    survey_point_map,
    survey_rig,
    survey_stops,
)
from stereoloc_gym.world.city import generate_city
from stereoloc_gym.world.types import Label, World

CFG = MapConfig(kind="points", points_per_m2=10.0, noise_m=0.02, survey_step_m=5.0)


@pytest.fixture(scope="module")
def small():
    return generate_city(CityConfig(blocks_x=2, blocks_y=2), 0)


@pytest.fixture(scope="module")
def points(small):
    return survey_point_map(small, CFG, np.random.default_rng(0))


def _closest(mesh: trimesh.Trimesh, pts: np.ndarray, pad: float = 0.5):
    """Distance to the mesh surface and the nearest face of each point (no rtree)."""
    tris = mesh.vertices[mesh.faces]
    lo, hi = tris.min(axis=1) - pad, tris.max(axis=1) + pad
    dist = np.full(len(pts), np.inf)
    face = np.full(len(pts), -1)
    for i, q in enumerate(pts):
        cand = np.flatnonzero(np.all((lo <= q) & (hi >= q), axis=1))
        if len(cand) == 0:
            continue
        cp = trimesh.triangles.closest_point(tris[cand], np.repeat(q[None], len(cand), 0))
        d = np.linalg.norm(cp - q, axis=1)
        k = int(np.argmin(d))
        dist[i], face[i] = d[k], cand[k]
    return dist, face


@pytest.fixture(scope="module")
def nearest(small, points):
    sub = points[np.random.default_rng(1).choice(len(points), 500, replace=False)]
    dist, face = _closest(small.static_mesh(), sub.astype(np.float64))
    return sub, dist, face


def _part_of_face(world: World) -> np.ndarray:
    return np.repeat(np.arange(len(world.parts)), [len(p.mesh.faces) for p in world.parts])


def test_sample_offset_is_measured():
    du, dv = depth_sample_offset_px(survey_rig(40.0))
    assert abs(du) <= 0.5 and abs(dv) <= 0.5


def test_stops_cover_every_street(small):
    stops = survey_stops(small, 5.0, 2.3)
    assert len(stops) == len(small.streets.edges)
    for s in stops:
        assert np.linalg.norm(np.diff(s[:, :2], axis=0), axis=1).max() <= 5.0 + 1e-9
        np.testing.assert_allclose(s[:, 2], 2.3)


def test_points_lie_on_the_mesh(points, nearest):
    assert points.dtype == np.float32 and points.shape[1] == 3
    _, dist, _ = nearest
    # the distance to the surface is at most the noise vector's length (chi, 3 dof)
    assert np.median(dist) < 2 * CFG.noise_m
    assert dist.max() < 5 * CFG.noise_m + 0.005


def test_only_what_a_street_survey_sees(small, points, nearest):
    _, _, face = nearest
    part = np.array([p.name for p in small.parts])[_part_of_face(small)[face]]
    assert np.mean(part == "roofs") < 0.01
    # within range of the sensor
    st = small.streets
    a, b = st.nodes_xy[st.edges[:, 0]], st.nodes_xy[st.edges[:, 1]]
    xy = points[::20, :2].astype(np.float64)
    ab = b - a
    ap = xy[:, None] - a[None]
    u = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    d = np.linalg.norm(ap - u[..., None] * ab, axis=-1).min(axis=1)
    assert d.max() <= CFG.max_range_m + 0.5
    # far fewer points than sampling every face of the mesh at the same density
    assert len(points) < 0.5 * small.static_mesh().area * CFG.points_per_m2


def test_facade_density_near_target(small, points, nearest):
    sub, _, face = nearest
    mesh = small.static_mesh()
    label = np.array([p.label for p in small.parts])[_part_of_face(small)[face]]
    n = mesh.face_normals[face]
    on_facade = (label == Label.BUILDING) & (np.abs(n[:, 2]) < 0.1) & (sub[:, 2] > 1.0)
    assert on_facade.sum() > 50
    tree = cKDTree(points)
    r = 1.0
    dens = []
    for q, nq in zip(sub[on_facade], n[on_facade], strict=True):
        nb = points[tree.query_ball_point(q, r)]
        in_plane = np.abs((nb - q) @ nq) < 0.1
        dens.append(in_plane.sum() / (np.pi * r**2))
    assert 0.6 * CFG.points_per_m2 < np.median(dens) < 1.4 * CFG.points_per_m2


def test_deterministic_noise_from_the_rng():
    tiny = generate_city(CityConfig(blocks_x=1, blocks_y=1, block_size_m=40.0), 0)
    cfg = MapConfig(kind="points", points_per_m2=4.0, survey_step_m=5.0)
    a = survey_point_map(tiny, cfg, np.random.default_rng(3))
    b = survey_point_map(tiny, cfg, np.random.default_rng(3))
    c = survey_point_map(tiny, cfg, np.random.default_rng(4))
    assert len(a) > 1000 and np.array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)
    assert np.abs(a - c).max() < 10 * cfg.noise_m  # same surface points, other noise


def test_point_map_renders_like_the_mesh(small, points):
    rig = StereoRig.from_config(RigConfig())
    fb = rig.fx * rig.baseline_m
    mesh_r = MapRenderer(MapModel(kind="mesh", parts=small.parts), rig, factor=4)
    pts_r = MapRenderer(MapModel(kind="points", points_m=points), rig, factor=4)
    try:
        for x, y, yaw in ((30.0, -1.8, 0.0), (102.2, 40.0, np.pi / 2)):
            T = xyzrpy_to_matrix([x, y, ANTENNA_HEIGHT_M, 0, 0, yaw]) @ rig.vehicle_T_camera
            dm, dp = mesh_r.depth(T[None])[0], pts_r.depth(T[None])[0]
            both = (dm > 0) & (dp > 0)
            assert both.sum() > 0.85 * (dm > 0).sum()
            rel = np.abs(dm - dp)[both] / dm[both]
            assert np.median(rel) < 0.06
            disp = np.abs(fb / dm[both] - fb / dp[both])  # full-resolution pixels
            assert np.mean(disp < 2.0) > 0.75
    finally:
        mesh_r.close()
        pts_r.close()


def test_needs_a_street_graph():
    w = World(parts=(), streets=None, name="mesh x.obj")
    with pytest.raises(ValueError, match="street graph"):
        survey_point_map(w, CFG, np.random.default_rng(0))
