"""Procedural city: determinism, labels, curbs, budgets, textures, openness, mesh I/O."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

from stereoloc_gym.config.schema import CityConfig, MapConfig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.sources.survey import survey_point_map
from stereoloc_gym.world import textures as tex
from stereoloc_gym.world.city import SIDEWALK_HEIGHT_M, generate_city
from stereoloc_gym.world.mesh_io import load_mesh_world
from stereoloc_gym.world.types import Label

SMALL = CityConfig(blocks_x=2, blocks_y=2, block_size_m=60.0, tunnel_length_m=80.0)


@pytest.fixture(scope="module")
def city():
    return generate_city(CityConfig(), 0)


@pytest.fixture(scope="module")
def small():
    return generate_city(SMALL, 3)


def test_deterministic_and_seed_dependent(small):
    again = generate_city(SMALL, 3)
    other = generate_city(SMALL, 4)
    assert [p.name for p in small.parts] == [p.name for p in again.parts]
    for a, b in zip(small.parts, again.parts, strict=True):
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
        assert np.array_equal(a.mesh.faces, b.mesh.faces)
    va = np.concatenate([p.mesh.vertices for p in small.parts if p.label == Label.BUILDING])
    vb = np.concatenate([p.mesh.vertices for p in other.parts if p.label == Label.BUILDING])
    assert va.shape != vb.shape or not np.array_equal(va, vb)


def test_all_static_labels_present(city, small):
    labels = {p.label for p in city.parts}
    expected = {
        Label.ROAD,
        Label.SIDEWALK,
        Label.BUILDING,
        Label.POLE,
        Label.TREE,
        Label.PARKED_CAR,
    }
    assert expected <= labels
    assert Label.STRUCTURE not in labels
    assert Label.STRUCTURE in {p.label for p in small.parts}
    assert not any(lbl.dynamic for lbl in labels)


def test_triangle_budget_and_few_parts(city):
    n = sum(len(p.mesh.faces) for p in city.parts)
    assert 20_000 < n < 300_000
    assert len(city.parts) <= 20


def test_curbs_are_vertical_faces_at_sidewalk_edge(city):
    side = next(p.mesh for p in city.parts if p.label == Label.SIDEWALK)
    n = side.face_normals
    tri = side.vertices[side.faces]
    vertical = np.abs(n[:, 2]) < 1e-6
    assert vertical.sum() >= 4 * 12
    z = tri[vertical][..., 2]
    assert np.allclose(z.min(axis=1), 0.0) and np.allclose(z.max(axis=1), SIDEWALK_HEIGHT_M)
    # a curb face lies on a street's kerb line: |offset from a centreline| == width / 2
    half = city.streets.width_m / 2
    pitch = CityConfig().block_size_m + CityConfig().street_width_m
    c = tri[vertical].mean(axis=1)
    off_x = np.abs(((c[:, 0] + pitch / 2) % pitch) - pitch / 2)
    off_y = np.abs(((c[:, 1] + pitch / 2) % pitch) - pitch / 2)
    on_kerb = np.isclose(off_x, half) | np.isclose(off_y, half)
    assert on_kerb.mean() > 0.8  # the rest: the outer edge of the outer band


def test_buildings_textured_with_repeating_uvs(city):
    bld = [p.mesh for p in city.parts if p.name.startswith("buildings_")]
    assert len(bld) >= 2
    for m in bld:
        assert m.visual.kind == "texture"
        assert m.visual.uv.shape == (len(m.vertices), 2)
        assert np.ptp(m.visual.uv[:, 0]) > 5.0  # metres / tile: repeats many times
    # facades have relief: more than one front-line distance along a street
    heights = np.concatenate([m.vertices[:, 2] for m in bld])
    lo, hi = CityConfig().building_height_m
    assert heights.max() <= hi + 1e-9 and heights.max() > lo


def test_streets_and_zones(city, small):
    st = city.streets
    assert st.nodes_xy.shape == (5 * 4, 2) and st.edges.shape[1] == 2
    assert st.width_m == CityConfig().street_width_m
    assert city.bounds_xy.shape == (2, 2)
    assert "tunnel" in small.zones and small.zones["tunnel"].shape[1] == 2
    assert not city.zones


def test_sky_openness(city, small):
    pts = city.streets.nodes_xy
    o = city.sky_openness(pts)
    assert o.shape == (len(pts),) and np.all((o >= 0) & (o <= 1))
    # a mid-block street point is more enclosed than an outside corner of the city
    inner = city.sky_openness(np.array([[52.0 + 104.0, 104.0]]))
    outer = city.sky_openness(city.bounds_xy[:1] + 2.0)
    assert inner[0] < outer[0]
    poly = small.zones["tunnel"]
    assert small.sky_openness(poly.mean(axis=0, keepdims=True))[0] == 0.0


@pytest.mark.parametrize(
    "make",
    [
        tex.brick_facade,
        tex.plaster_facade,
        tex.asphalt,
        tex.sidewalk,
        tex.concrete,
        tex.foliage,
        tex.bark,
        tex.car_paint_atlas,
    ],
)
def test_textures_have_local_detail(make):
    img = make(np.random.default_rng(0))
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert np.mean(tex.local_std(img) > 4.0) > 0.95
    assert np.array_equal(img, make(np.random.default_rng(0)))


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_mesh_round_trip(tmp_path: Path, suffix: str):
    box = trimesh.creation.box(extents=[4.0, 6.0, 3.0])
    box.apply_translation([10.0, 20.0, 1.5])
    f = tmp_path / f"world{suffix}"
    box.export(f)
    w = load_mesh_world(f)
    assert w.streets is None
    np.testing.assert_allclose(w.bounds_xy, [[8.0, 17.0], [12.0, 23.0]], atol=1e-5)
    m = w.static_mesh()
    assert len(m.faces) == 12
    np.testing.assert_allclose(m.bounds, box.bounds, atol=1e-5)


def test_mesh_errors_name_the_file(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="missing.obj"):
        load_mesh_world(tmp_path / "missing.obj")
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty.obj"):
        load_mesh_world(empty)
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a glb file at all")
    with pytest.raises(ValueError, match="bad.glb"):
        load_mesh_world(bad)
    other = tmp_path / "world.xyz"
    other.write_text("1 2 3")
    with pytest.raises(ValueError, match="world.xyz"):
        load_mesh_world(other)


def test_point_map(small):
    cfg = MapConfig(kind="points", points_per_m2=2.0, noise_m=0.02, max_range_m=20.0)
    p = survey_point_map(small, cfg, np.random.default_rng(0))
    q = survey_point_map(small, cfg, np.random.default_rng(0))
    assert p.dtype == np.float32 and p.shape[1] == 3 and len(p) > 1000
    assert np.array_equal(p, q)
    st = small.streets
    a, b = st.nodes_xy[st.edges[:, 0]], st.nodes_xy[st.edges[:, 1]]
    xy = p[::50, :2].astype(np.float64)
    ab = b - a
    ap = xy[:, None] - a[None]
    u = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    d = np.linalg.norm(ap - u[..., None] * ab, axis=-1).min(axis=1)
    assert d.max() <= cfg.max_range_m + 1.0
    # the density on visible surfaces is checked in test_survey.py: a street survey
    # sees far less than the whole mesh area (roofs, hidden faces)
    assert len(p) < 2.0 * small.static_mesh().area


def test_texture_contrast_scales_variation_and_keeps_geometry(small):
    img = tex.brick_facade(np.random.default_rng(0))
    assert tex.with_contrast(img, 1.0) is img
    flat = tex.with_contrast(img, 0.25)
    ratio = flat.astype(float).std(axis=(0, 1)) / img.astype(float).std(axis=(0, 1))
    assert np.allclose(ratio, 0.25, atol=0.01), ratio
    assert np.allclose(flat.mean(axis=(0, 1)), img.mean(axis=(0, 1)), atol=0.5)
    for bad in (0.0, 1.5):
        with pytest.raises(InvalidValueError, match="texture contrast"):
            tex.with_contrast(img, bad)
    poor = generate_city(dataclasses.replace(SMALL, texture_contrast=0.15), 3)
    assert [p.name for p in poor.parts] == [p.name for p in small.parts]
    for a, b in zip(small.parts, poor.parts, strict=True):
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
        if isinstance(a.mesh.visual, trimesh.visual.TextureVisuals):
            ia = np.asarray(a.mesh.visual.material.image.convert("RGB"), float)
            ib = np.asarray(b.mesh.visual.material.image.convert("RGB"), float)
            r = ib.std(axis=(0, 1)) / ia.std(axis=(0, 1))  # per channel, about its mean
            assert np.allclose(r, 0.15, atol=0.02), (a.name, r)
            ls_a = np.median(tex.local_std(ia.astype(np.uint8)))
            ls_b = np.median(tex.local_std(ib.astype(np.uint8)))
            assert ls_b < 0.3 * ls_a, (a.name, ls_a, ls_b)  # the local detail too
