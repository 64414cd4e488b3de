"""The world made of a city model: textured parts, road heights, and the route derived
from the road surfaces (on the shipped Delft model and on small hand-made roads)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from stereoloc_gym.config.schema import RouteConfig
from stereoloc_gym.world import city_model as cm
from stereoloc_gym.world.cityjson import load_cityjson
from stereoloc_gym.world.route import generate_route, route_length_m
from stereoloc_gym.world.types import Label

DELFT = Path(__file__).parents[2] / "scenarios" / "data" / "cityjson" / "delft.city.json"


@pytest.fixture(scope="module")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_cityjson(DELFT)


@pytest.fixture(scope="module")
def world(model):
    return cm.city_world(model, seed=0)


def _road_clearance(model) -> tuple[np.ndarray, np.ndarray]:
    """Distance to the edge of the drivable surfaces (roads, bridge decks), 0.25 m raster."""
    drive = np.concatenate(
        [o.triangles for o in model.objects if o.object_type in cm.DRIVABLE_TYPES]
    )
    lo = np.floor(drive[..., :2].reshape(-1, 2).min(axis=0)) - 5
    shape = tuple(np.ceil((drive[..., :2].reshape(-1, 2).max(axis=0) + 5 - lo) / 0.25).astype(int))
    h = cm.rasterise_heights(drive, lo, 0.25, shape[::-1])
    mask = ndimage.binary_closing(~np.isnan(h), structure=np.ones((3, 3)))
    return ndimage.distance_transform_edt(mask) * 0.25, lo


def test_parts_are_textured_and_labelled(world, model):
    names = {p.name: p.label for p in world.parts}
    assert names == {
        "buildings_brick": Label.BUILDING,
        "buildings_plaster": Label.BUILDING,
        "roofs": Label.BUILDING,
        "road": Label.ROAD,
        "vegetation": Label.VEGETATION,
        "terrain": Label.TERRAIN,
        "water": Label.WATER,
        "structures": Label.STRUCTURE,
    }
    for p in world.parts:
        assert p.mesh.visual.kind == "texture" and p.mesh.visual.uv.shape == (
            len(p.mesh.vertices),
            2,
        )
        img = np.asarray(p.mesh.visual.material.image)
        assert img.std() > 5  # texture for the block matcher, not a flat colour
    n_tris = sum(len(o.triangles) for o in model.objects)
    assert sum(len(p.mesh.faces) for p in world.parts) == n_tris
    walls = [p for p in world.parts if p.name.startswith("buildings_")]
    for p in walls:  # walls are vertical, roofs are not
        assert np.all(np.abs(p.mesh.face_normals[:, 2]) < 0.5)
    assert world.metadata["epsg"] == 7415
    assert world.metadata["origin_crs"] == tuple(model.origin_crs)


def test_same_seed_same_textures(model, world):
    again = cm.city_world(model, seed=0)
    other = cm.city_world(model, seed=1)
    a = np.asarray(world.parts[3].mesh.visual.material.image)
    assert np.array_equal(a, np.asarray(again.parts[3].mesh.visual.material.image))
    assert not np.array_equal(a, np.asarray(other.parts[3].mesh.visual.material.image))


def test_derived_route_stays_on_the_road_surfaces(world, model):
    """Measured: 1007 path points, 474 m driven, >= 1.58 m from the road's edge."""
    clear, lo = _road_clearance(model)
    traj = generate_route(
        world,
        RouteConfig(cruise_speed_mps=8.0, turn_speed_mps=7.0),
        10.0,
        1000,
        np.random.default_rng(0),
    )
    xy = traj.world_T_vehicle[:, :2, 3]
    ij = ((xy - lo) / 0.25).astype(int)
    c = clear[ij[:, 1], ij[:, 0]]
    assert c.min() > 1.2  # the whole car (1.8 m wide) stays on the road surfaces
    assert route_length_m(traj) > 450
    assert world.metadata["route_min_clearance_m"] > 1.2
    assert traj.speed_mps[-1] == 0.0  # stops at the end of the path
    # heights follow the road (NAP, about 0 m) with the antenna 1.7 m above
    zg = world.ground_z(xy)
    assert np.all((zg > -1.0) & (zg < 2.5))
    dz = traj.world_T_vehicle[:, 2, 3] - 1.7 - zg
    # steps between adjacent surfaces are smoothed (1-sigma 3 m); the two dips of the
    # road surfaces at canal bridges (0.4 and 1.2 m deep, 1.5 and 5 m long) are bridged,
    # so there alone the car runs above the raw heights; it never sinks below them
    assert np.quantile(np.abs(dz), 0.95) < 0.05 and dz.min() > -0.3
    above = np.flatnonzero(dz > 0.3)
    assert 0 < len(above) < 0.03 * len(dz)
    assert np.count_nonzero(np.diff(above) > 1) + 1 == 2  # two runs: the two bridges
    pitch = np.arcsin(-traj.world_T_vehicle[:, 2, 0])
    assert np.abs(np.diff(pitch)).max() < np.radians(1.5)  # the box of delft.toml


def test_rasterise_heights_of_one_sloped_triangle():
    tri = np.array([[[0.0, 0.0, 0.0], [4.0, 0.0, 4.0], [0.0, 4.0, 0.0]]])
    h = cm.rasterise_heights(tri, np.array([0.0, 0.0]), 1.0, (4, 4))
    covered = ~np.isnan(h)
    assert covered.sum() == 10  # centres (i + 0.5, j + 0.5) with x + y <= 4 (edge included)
    jj, ii = np.nonzero(covered)
    np.testing.assert_allclose(h[jj, ii], ii + 0.5)  # z = x


def test_road_centre_path_on_an_l_shaped_road():
    """A 10 m wide L: the path runs down the middle of both legs, end to end (it ends
    in a corner of each dead end, where the clearance still is 2 m)."""
    mask = np.zeros((200, 200), bool)  # 0.5 m cells, 100 m x 100 m
    mask[0:20, 0:200] = True  # leg along x, y in [0, 10)
    mask[0:200, 180:200] = True  # leg along y, x in [90, 100)
    xy, clearance = cm.road_centre_path(mask, np.zeros(2), 0.5, 2.0)
    assert clearance >= 2.0 - 1e-9
    ends = {tuple(np.round(xy[0])), tuple(np.round(xy[-1]))}
    along_x = [p for p in xy if 10 < p[0] < 70]  # the dead ends' last metres aside
    along_y = [p for p in xy if 30 < p[1] < 90]
    np.testing.assert_allclose([p[1] for p in along_x], 5.0, atol=0.6)
    np.testing.assert_allclose([p[0] for p in along_y], 95.0, atol=0.6)
    assert any(e[0] < 10 for e in ends) and any(e[1] > 90 for e in ends)


def test_no_road_wide_enough_is_an_error():
    mask = np.zeros((50, 50), bool)
    mask[10:14, :] = True  # 2 m wide
    with pytest.raises(ValueError, match="no road surface is 2.0 m from its edge"):
        cm.road_centre_path(mask, np.zeros(2), 0.5, 2.0)


def test_a_roadless_model_stands_on_its_terrain(tmp_path):
    """No road surfaces but a LandUse surface 417 m up: that is the ground (no plane
    is synthesized), and the route must come from waypoints."""
    import json

    cube = [[x, y, z] for z in (417.0, 427.0) for x, y in ((0, 0), (10, 0), (10, 10), (0, 10))]
    land = [[-50.0, -50.0, 416.0], [60.0, -50.0, 416.0], [60.0, 60.0, 418.0], [-50.0, 60.0, 418.0]]
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    doc = {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.001] * 3, "translate": [0, 0, 0]},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/2056"},
        "CityObjects": {
            "b": {"type": "Building", "geometry": [
                {"type": "Solid", "lod": "1", "boundaries": [[[f] for f in faces]]}]},
            "t": {"type": "LandUse", "geometry": [
                {"type": "MultiSurface", "lod": "1", "boundaries": [[[8, 9, 10, 11]]]}]},
        },
        "vertices": [[round(c * 1000) for c in v] for v in cube + land],
    }  # fmt: skip
    path = tmp_path / "terrain.city.json"
    path.write_text(json.dumps(doc))
    world = cm.city_world(load_cityjson(path, origin=(0.0, 0.0, 0.0)))
    assert world.metadata["ground"] == "terrain surfaces (no road surfaces)"
    assert "ground" not in {p.name for p in world.parts} and world.route_xy is None
    z = world.ground_z(np.array([[-40.0, -40.0], [5.0, 5.0], [50.0, 50.0]]))
    np.testing.assert_allclose(
        z, [416.0 + 2 * 10.25 / 110, 417.0, 416.0 + 2 * 100.25 / 110], atol=0.02
    )
    traj = generate_route(
        world,
        RouteConfig(waypoints_xy=((-40.0, -20.0), (50.0, -20.0))),
        10.0,
        20,
        np.random.default_rng(0),
    )
    zt = traj.world_T_vehicle[:, 2, 3] - 1.7
    np.testing.assert_allclose(zt, 416.0 + 2 * 30 / 110, atol=0.05)  # y = -20 on the slope
