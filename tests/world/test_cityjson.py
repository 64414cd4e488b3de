"""CityJSON reading: the shipped Delft model's facts, versions, geometry types, holes,
levels of detail, and the errors and warnings on bad or unsupported input."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from stereoloc_gym.world.cityjson import CityJSONError, load_cityjson, parse_epsg
from stereoloc_gym.world.types import Label

DELFT = Path(__file__).parents[2] / "scenarios" / "data" / "cityjson" / "delft.city.json"

#: unit cube corners; faces as outward-oriented (counter-clockwise seen from outside) rings
CUBE_V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
CUBE_FACES = [
    [0, 3, 2, 1],
    [4, 5, 6, 7],
    [0, 1, 5, 4],
    [1, 2, 6, 5],
    [2, 3, 7, 6],
    [3, 0, 4, 7],
]


@pytest.fixture(scope="module")
def delft():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the file has a few zero-area triangles
        return load_cityjson(DELFT)


def _write(tmp_path: Path, objects: dict, vertices: list, version: str = "2.0", **extra) -> Path:
    doc = {"type": "CityJSON", "version": version, "CityObjects": objects, "vertices": vertices}
    if version != "1.0" or "transform" in extra:
        doc["transform"] = extra.pop("transform", {"scale": [1, 1, 1], "translate": [0, 0, 0]})
    doc["metadata"] = extra.pop("metadata", {"referenceSystem": _ref(version)})
    doc.update(extra)
    path = tmp_path / "model.city.json"
    path.write_text(json.dumps(doc))
    return path


def _ref(version: str, code: int = 7415) -> str:
    if version == "1.0":
        return f"urn:ogc:def:crs:EPSG::{code}"
    return f"https://www.opengis.net/def/crs/EPSG/0/{code}"


def _solid_cube(lod: str = "1") -> dict:
    return {"type": "Solid", "lod": lod, "boundaries": [[[f] for f in CUBE_FACES]]}


def _area(tris: np.ndarray) -> float:
    return float(
        0.5
        * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum()
    )


# ---------------------------------------------------------------- the shipped Delft model


def test_delft_object_counts_match_the_file(delft):
    raw = json.loads(DELFT.read_text())
    in_file = {
        t: sum(o["type"] == t for o in raw["CityObjects"].values())
        for t in ("Building", "Road", "PlantCover", "LandUse")
    }
    assert in_file == {"Building": 160, "Road": 143, "PlantCover": 126, "LandUse": 81}
    assert {t: delft.count(t) for t in in_file} == in_file
    assert delft.count("Bridge") == 3 and delft.count("WaterBody") == 3


def test_delft_frame_crs_and_extent(delft):
    assert delft.epsg == 7415 and delft.version == "2.0"
    lo, hi = delft.bounds()
    size = hi - lo
    assert 515 < size[0] < 530 and 320 < size[1] < 335  # "520 m x 330 m"
    # the origin is the extent's centre rounded to the metre; heights stay NAP
    np.testing.assert_allclose(0.5 * (lo[:2] + hi[:2]), 0.0, atol=0.5)
    assert delft.origin_crs[2] == 0.0 and np.all(delft.origin_crs == np.round(delft.origin_crs))
    assert 84000 < delft.origin_crs[0] < 86000 and 447000 < delft.origin_crs[1] < 448000
    assert -1.0 < lo[2] < 0.0 and 10.0 < hi[2] < 20.0


def test_delft_triangles_are_finite_with_area(delft):
    tris = np.concatenate([o.triangles for o in delft.objects])
    assert len(tris) > 30000 and np.all(np.isfinite(tris))
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    assert area.min() > 0


def test_delft_buildings_are_plausible_lod1_blocks(delft):
    """Each block spans its attributes: base at ``min-height-surface``, roof at
    ``measuredHeight`` (NAP metres); heights 0.7-8.3 m, median 2.9 m."""
    attrs = {k: o["attributes"] for k, o in json.loads(DELFT.read_text())["CityObjects"].items()}
    heights = []
    for o in delft.objects:
        if o.object_type == "Building":
            z = o.triangles[..., 2]
            a = attrs[o.object_id]
            assert o.label == Label.BUILDING and o.lod == "1"
            assert z.max() == pytest.approx(a["measuredHeight"], abs=1e-6)
            assert z.min() == pytest.approx(a["min-height-surface"], abs=1e-6)
            heights.append(z.max() - z.min())
    heights = np.array(heights)
    assert len(heights) == 160
    assert heights.min() > 0.5 and heights.max() < 30.0
    assert 2.0 < np.median(heights) < 10.0


def test_delft_labels():
    assert {o.label for o in load_cityjson_quiet(DELFT).objects} == {
        Label.BUILDING,
        Label.ROAD,
        Label.VEGETATION,
        Label.TERRAIN,
        Label.WATER,
        Label.STRUCTURE,
    }


def load_cityjson_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_cityjson(path, **kw)


# ------------------------------------------------------ versions, transform, CRS, origin


@pytest.mark.parametrize("version", ["1.0", "1.1", "2.0"])
def test_versions_read_the_same_cube(tmp_path, version):
    if version == "1.0":  # plain coordinates, no transform
        path = _write(
            tmp_path,
            {"c": {"type": "Building", "geometry": [_solid_cube()]}},
            [[x + 1000.0, y + 2000.0, z] for x, y, z in CUBE_V],
            version,
        )
    else:  # integer millimetres with scale and translate
        path = _write(
            tmp_path,
            {"c": {"type": "Building", "geometry": [_solid_cube()]}},
            [[x * 1000, y * 1000, z * 1000] for x, y, z in CUBE_V],
            version,
            transform={"scale": [0.001] * 3, "translate": [1000.0, 2000.0, 0.0]},
        )
    m = load_cityjson(path, origin=(1000.0, 2000.0, 0.0))
    assert m.version == version and m.epsg == 7415
    tris = m.objects[0].triangles
    assert tris.min() == 0.0 and tris.max() == 1.0
    mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3))
    mesh.merge_vertices()
    assert mesh.is_watertight and mesh.volume == pytest.approx(1.0)  # outward: positive


def test_centre_origin_is_rounded_and_keeps_heights(tmp_path):
    verts = [[x + 100.4, y + 200.6, z + 5.0] for x, y, z in CUBE_V]
    m = load_cityjson(
        _write(tmp_path, {"c": {"type": "Building", "geometry": [_solid_cube()]}}, verts, "1.0")
    )
    np.testing.assert_array_equal(m.origin_crs, [101.0, 201.0, 0.0])
    assert m.objects[0].triangles[..., 2].min() == 5.0


def test_parse_epsg_forms():
    assert parse_epsg("https://www.opengis.net/def/crs/EPSG/0/28992") == 28992
    assert parse_epsg("urn:ogc:def:crs:EPSG::7415") == 7415
    with pytest.raises(ValueError, match="EPSG"):
        parse_epsg("local")


@pytest.mark.parametrize("code", [4326, 4979])
def test_geographic_crs_is_reprojected_to_a_local_metric_frame(tmp_path, code):
    """Lon/lat vertices (degrees) land in a local transverse Mercator about the model:
    distances are the geodesic ones, heights stay, the origin is kept."""
    from pyproj import Geod

    lon0, lat0 = 8.54, 47.37
    ring = [[lon0, lat0], [lon0 + 1e-3, lat0], [lon0 + 1e-3, lat0 + 1e-3], [lon0, lat0 + 1e-3]]
    verts = [[x, y, z] for z in (417.0, 437.0) for x, y in ring]
    path = _write(
        tmp_path,
        {"c": {"type": "Building", "geometry": [_solid_cube()]}},
        [[round(x * 1e8), round(y * 1e8), round(z * 1e3)] for x, y, z in verts],
        transform={"scale": [1e-8, 1e-8, 1e-3], "translate": [0, 0, 0]},
        metadata={"referenceSystem": _ref("2.0", code)},
    )
    m = load_cityjson(path)
    assert m.geographic and m.epsg == code
    v = np.unique(m.objects[0].triangles.reshape(-1, 3), axis=0)
    geod = Geod(ellps="WGS84")
    _, _, east = geod.inv(lon0, lat0, lon0 + 1e-3, lat0)
    _, _, north = geod.inv(lon0, lat0, lon0, lat0 + 1e-3)
    lo, hi = v.min(axis=0), v.max(axis=0)
    np.testing.assert_allclose(hi - lo, [east, north, 20.0], atol=0.01)  # 75.5 m x 111.2 m
    np.testing.assert_allclose(0.5 * (lo + hi)[:2], 0.0, atol=0.01)  # centred on the origin
    assert lo[2] == pytest.approx(417.0)
    meta = m.frame_metadata()
    assert meta["crs"] == f"EPSG:{code}"
    assert meta["origin_lon_deg"] == pytest.approx(lon0 + 5e-4)
    assert meta["origin_lat_deg"] == pytest.approx(lat0 + 5e-4)
    assert meta["local_projection"].startswith("+proj=tmerc +lat_0=47.370500000 +lon_0=8.540500000")


def test_geographic_coordinates_out_of_range_name_the_field(tmp_path):
    path = _write(
        tmp_path,
        {"c": {"type": "Building", "geometry": [_solid_cube()]}},
        [[x * 200, y, z] for x, y, z in CUBE_V],
        metadata={"referenceSystem": _ref("2.0", 4326)},
    )
    with pytest.raises(CityJSONError, match=r"field 'transform.scale' gives coordinates outside"):
        load_cityjson(path)


def test_absurd_transform_scale_is_refused_naming_file_and_field(tmp_path):
    """A scale of 1e6 (instead of 1e-3) used to size a 4.77 EiB road raster."""
    path = _write(
        tmp_path,
        {"c": {"type": "Building", "geometry": [_solid_cube()]}},
        [[x * 1000, y * 1000, z * 1000] for x, y, z in CUBE_V],
        transform={"scale": [1e6, 1e6, 1e6], "translate": [0, 0, 0]},
    )
    with pytest.raises(
        CityJSONError,
        match=r"model\.city\.json: field 'transform.scale' = \[1000000.0, 1000000.0, 1000000.0\] "
        r"makes a model 1e\+06 km x 1e\+06 km wide",
    ):
        load_cityjson(path)
    doc = json.loads(path.read_text())
    doc["transform"]["scale"] = [0.001, 0, 0.001]
    path.write_text(json.dumps(doc))
    with pytest.raises(CityJSONError, match=r"'transform.scale' must be 3 positive numbers"):
        load_cityjson(path)


def test_a_model_without_buildings_warns_naming_its_file(tmp_path):
    road = {"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 2, 3]]]}
    path = _write(tmp_path, {"r": {"type": "Road", "geometry": [road]}}, CUBE_V[:4])
    with pytest.warns(
        UserWarning, match=r"model\.city\.json: the model has no buildings; .*Road alone"
    ):
        m = load_cityjson(path)
    assert m.count("Road") == 1


def test_missing_transform_in_2_0_and_bad_version(tmp_path):
    path = _write(tmp_path, {"c": {"type": "Building", "geometry": [_solid_cube()]}}, CUBE_V)
    doc = json.loads(path.read_text())
    del doc["transform"]
    path.write_text(json.dumps(doc))
    with pytest.raises(CityJSONError, match="'transform' is required"):
        load_cityjson(path)
    doc["version"] = "3.0"
    path.write_text(json.dumps(doc))
    with pytest.raises(CityJSONError, match="'version' is '3.0'"):
        load_cityjson(path)


# ------------------------------------------------------------ geometry types and holes


@pytest.mark.filterwarnings("ignore:.*the model has no buildings")
def test_square_with_hole_area_is_outer_minus_hole(tmp_path):
    verts = [
        [0, 0, 0],
        [10, 0, 0],
        [10, 10, 0],
        [0, 10, 0],  # outer 10 x 10
        [2, 2, 0],
        [2, 6, 0],
        [5, 6, 0],
        [5, 2, 0],
    ]  # hole 3 x 4, clockwise
    geom = {"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 2, 3], [4, 5, 6, 7]]]}
    m = load_cityjson(
        _write(tmp_path, {"r": {"type": "Road", "geometry": [geom]}}, verts), origin=(0, 0, 0)
    )
    tris = m.objects[0].triangles
    assert _area(tris) == pytest.approx(100.0 - 12.0)
    centroids = tris.mean(axis=1)
    inside_hole = (
        (centroids[:, 0] > 2)
        & (centroids[:, 0] < 5)
        & (centroids[:, 1] > 2)
        & (centroids[:, 1] < 6)
    )
    assert not inside_hole.any()
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert np.all(n[:, 2] > 0)  # the outer ring's (upward) orientation


def test_tilted_surface_with_hole(tmp_path):
    """A hole in a wall (vertical plane): projection onto the best-fit plane."""
    verts = [[0, 0, 0], [4, 4, 0], [4, 4, 3], [0, 0, 3], [1, 1, 1], [1, 1, 2], [2, 2, 2], [2, 2, 1]]
    geom = {"type": "CompositeSurface", "lod": "2", "boundaries": [[[0, 1, 2, 3], [4, 5, 6, 7]]]}
    m = load_cityjson(
        _write(tmp_path, {"w": {"type": "Building", "geometry": [geom]}}, verts), origin=(0, 0, 0)
    )
    side = np.hypot(4, 4)
    assert _area(m.objects[0].triangles) == pytest.approx(side * 3 - np.hypot(1, 1) * 1)


@pytest.mark.parametrize("gtype", ["MultiSolid", "CompositeSolid"])
def test_solid_collections(tmp_path, gtype):
    verts = CUBE_V + [[x + 2, y, z] for x, y, z in CUBE_V]
    shell = [[f] for f in CUBE_FACES]
    shell2 = [[[i + 8 for i in f]] for f in CUBE_FACES]
    geom = {"type": gtype, "lod": "1", "boundaries": [[shell], [shell2]]}
    m = load_cityjson(
        _write(tmp_path, {"b": {"type": "Building", "geometry": [geom]}}, verts), origin=(0, 0, 0)
    )
    tris = m.objects[0].triangles
    assert len(tris) == 24 and _area(tris) == pytest.approx(12.0)


def test_highest_lod_by_default_or_the_one_asked(tmp_path):
    low = _solid_cube("1")
    high = {"type": "Solid", "lod": "2.2", "boundaries": [[[f] for f in CUBE_FACES[:5]]]}
    path = _write(
        tmp_path,
        {
            "b": {"type": "Building", "geometry": [low, high]},
            "r": {"type": "Road", "geometry": [low]},
        },
        CUBE_V,
    )
    m = load_cityjson(path)
    assert {o.object_id: o.lod for o in m.objects} == {"b": "2.2", "r": "1"}
    assert len(m.objects[0].triangles) == 10
    assert [o.lod for o in load_cityjson(path, lod="1").objects] == ["1", "1"]
    m2 = load_cityjson(path, lod="2")  # the road has no LoD 2: left out
    assert [(o.object_id, o.lod) for o in m2.objects] == [("b", "2.2")]
    with pytest.raises(CityJSONError, match="no city object with usable surfaces at LoD 3"):
        load_cityjson(path, lod="3")


# ------------------------------------------------------------- warnings and errors


def test_unknown_geometry_and_object_types_are_skipped_with_a_warning(tmp_path):
    objs = {
        "b": {"type": "Building", "geometry": [_solid_cube()]},
        "inst": {
            "type": "Building",
            "geometry": [
                {
                    "type": "GeometryInstance",
                    "template": 0,
                    "boundaries": [0],
                    "transformationMatrix": [],
                }
            ],
        },
        "ext": {"type": "+NoiseBarrier", "geometry": [_solid_cube()]},
    }
    path = _write(tmp_path, objs, CUBE_V)
    with pytest.warns(UserWarning) as rec:
        m = load_cityjson(path)
    msgs = [str(w.message) for w in rec]
    assert any(str(path) in s and "'inst'" in s and "GeometryInstance" in s for s in msgs)
    assert any(str(path) in s and "'ext'" in s and "+NoiseBarrier" in s for s in msgs)
    assert [o.object_id for o in m.objects] == ["b"]


def test_nothing_usable_is_an_error(tmp_path):
    path = _write(tmp_path, {"ext": {"type": "+Foo", "geometry": [_solid_cube()]}}, CUBE_V)
    with pytest.warns(UserWarning, match="Foo"), pytest.raises(CityJSONError, match="no city"):
        load_cityjson(path)


def test_index_out_of_range_names_file_and_object(tmp_path):
    geom = {"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 99]]]}
    path = _write(tmp_path, {"road-7": {"type": "Road", "geometry": [geom]}}, CUBE_V)
    with pytest.raises(CityJSONError, match=r"model\.city\.json: object 'road-7'.*index 99"):
        load_cityjson(path)


@pytest.mark.parametrize(
    "gtype, boundaries",
    [
        ("Solid", [[0, 1, 2]]),  # a MultiSurface-deep array given as a Solid
        ("MultiSurface", [[[[0, 1, 2]]]]),  # one level too deep
        ("MultiSurface", [[0, 1, 2]]),  # one level too shallow
        ("MultiSurface", [[["a", 1, 2]]]),  # not indices
    ],
)
def test_wrong_nesting_names_file_and_object(tmp_path, gtype, boundaries):
    geom = {"type": gtype, "lod": "1", "boundaries": boundaries}
    path = _write(tmp_path, {"obj-3": {"type": "Building", "geometry": [geom]}}, CUBE_V)
    with pytest.raises(CityJSONError, match=r"model\.city\.json: object 'obj-3'.*malformed"):
        load_cityjson(path)


@pytest.mark.filterwarnings("ignore:.*the model has no buildings")
def test_degenerate_ring_warns_naming_the_object(tmp_path):
    verts = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 0, 0]]
    geom = {"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 2]], [[0, 1, 3]]]}
    path = _write(tmp_path, {"lu-1": {"type": "LandUse", "geometry": [geom]}}, verts)
    with pytest.warns(UserWarning, match=r"object 'lu-1': 1 degenerate surface"):
        m = load_cityjson(path)
    assert len(m.objects[0].triangles) == 1


def test_not_cityjson(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"type": "FeatureCollection"}')
    with pytest.raises(CityJSONError, match=r"x\.json: not a CityJSON file"):
        load_cityjson(p)
    p.write_text("{")
    with pytest.raises(CityJSONError, match=r"x\.json: not valid JSON"):
        load_cityjson(p)
    with pytest.raises(FileNotFoundError, match="nope.json"):
        load_cityjson(tmp_path / "nope.json")


def test_load_errors_are_stereoloc_errors(tmp_path):
    """Every way a CityJSON file can fail to load is one of ours (one line in the CLI)."""
    from stereoloc_gym.errors import MissingFileError, StereoLocError

    with pytest.raises(MissingFileError, match="nope.json") as err:
        load_cityjson(tmp_path / "nope.json")
    assert isinstance(err.value, FileNotFoundError)  # still what it was
    p = tmp_path / "m.city.json"
    p.write_text(json.dumps({"type": "CityJSON", "version": "2.0", "metadata": "EPSG:7415",
                             "transform": {"scale": [1, 1, 1], "translate": [0, 0, 0]},
                             "CityObjects": {}, "vertices": [[0, 0, 0]]}))  # fmt: skip
    with pytest.raises(CityJSONError, match=r"m\.city\.json: field 'metadata' must be an object"):
        load_cityjson(p)
    p.write_bytes(b"\xff\xfe not text")
    with pytest.raises(CityJSONError, match=r"m\.city\.json: not valid JSON"):
        load_cityjson(p)
    assert issubclass(CityJSONError, StereoLocError) and issubclass(CityJSONError, ValueError)


def test_a_model_without_roads_needs_waypoints_naming_its_file(tmp_path):
    from stereoloc_gym.config.schema import RouteConfig
    from stereoloc_gym.world.city_model import city_world
    from stereoloc_gym.world.route import generate_route

    cube = {"type": "Solid", "lod": "1", "boundaries": [[[f] for f in CUBE_FACES]]}
    path = _write(tmp_path, {"b-1": {"type": "Building", "geometry": [cube]}}, CUBE_V)
    world = city_world(load_cityjson(path))
    assert world.route_xy is None
    with pytest.raises(
        ValueError, match=r"route.waypoints_xy is required: .*model\.city\.json: .*no road surfaces"
    ):
        generate_route(world, RouteConfig(), 10.0, 5, np.random.default_rng(0))
    traj = generate_route(
        world,
        RouteConfig(waypoints_xy=((-5.0, 0.0), (5.0, 0.0))),
        10.0,
        5,
        np.random.default_rng(0),
    )
    np.testing.assert_allclose(traj.world_T_vehicle[:, 2, 3], 1.7)  # on the cube's base, z = 0
