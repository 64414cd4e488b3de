"""Ground heights and sky openness of city models in tiles made on demand, and the
synthesized ground plane."""

from __future__ import annotations

import numpy as np

from stereoloc_gym.world import city_ground as cg
from stereoloc_gym.world.city import _openness_fn
from stereoloc_gym.world.city_model import ROAD_CELL_M, rasterise_heights


def _sloped_road(length_m: float) -> np.ndarray:
    """A 10 m wide road along x rising 1 m per 100 m, as two triangles."""
    a, b = [0.0, -5.0, 0.0], [length_m, -5.0, length_m / 100]
    c, d = [length_m, 5.0, length_m / 100], [0.0, 5.0, 0.0]
    return np.array([[a, b, c], [a, c, d]])


def test_tiles_give_the_heights_of_one_whole_raster():
    """Across three tiles, on and off the road, the tiled lookup equals the one raster
    of the whole road (off-road cells: the nearest road cell, within the tile's pad)."""
    tris = _sloped_road(700.0)
    origin = np.array([0.0, -5.0])
    made = []

    def counting(*args):
        made.append(args[0].shape)
        return rasterise_heights(*args)

    ground = cg.tiled_ground(cg.TriangleIndex(tris), origin, ROAD_CELL_M, -99.0, counting, 256.0)
    rng = np.random.default_rng(0)
    q = np.column_stack([rng.uniform(0, 700, 400), rng.uniform(-5, 25, 400)])
    shape = (int(40 / ROAD_CELL_M), int(700 / ROAD_CELL_M))
    whole = rasterise_heights(tris, origin, ROAD_CELL_M, shape)
    ij = ((q - origin) / ROAD_CELL_M).astype(int)
    expect = whole[np.minimum(ij[:, 1], 9 / ROAD_CELL_M).astype(int), ij[:, 0]]
    np.testing.assert_allclose(ground(q), expect, atol=1e-4)  # float32 tiles
    np.testing.assert_allclose(ground(q), q[:, 0] / 100, atol=0.01)
    assert len(made) == 3  # tiles 0, 1, 2 along x (256 m each); made once, then kept
    ground(q)
    assert len(made) == 3


def test_a_tile_without_ground_is_at_the_fallback_height():
    ground = cg.tiled_ground(
        cg.TriangleIndex(_sloped_road(100.0)),
        np.zeros(2),
        ROAD_CELL_M,
        417.0,
        rasterise_heights,
        256.0,
    )
    z = ground(np.array([[50.0, 0.0], [50.0, 5000.0]]))
    assert abs(z[0] - 0.5025) < 1e-6 and z[1] == 417.0  # the cell centre at x = 50.25


def test_tiled_openness_matches_the_whole_grid_and_ignores_the_altitude():
    """Buildings count with their height above their base: the same street 417 m up
    is as open as at 0 m, and a tile sees the buildings of its neighbours."""
    rng = np.random.default_rng(1)
    lo = np.column_stack([rng.uniform(0, 500, 100), rng.uniform(0, 200, 100), np.zeros(100)])
    hi = lo + np.column_stack([np.full(100, 15.0), np.full(100, 15.0), rng.uniform(5, 30, 100)])
    q = np.column_stack([rng.uniform(20, 490, 200), rng.uniform(20, 230, 200)])
    bounds = np.array([[0.0, 0.0], [512.0, 256.0]])
    reach = cg.OPENNESS_REACH_M
    whole = _openness_fn(lo, hi, bounds, {}, max_dist_m=reach, pad_m=reach)(q)
    tiled = cg.tiled_openness(lo, hi, np.zeros(2), 256.0)(q)
    np.testing.assert_allclose(tiled, whole, atol=1e-9)
    up = np.array([0.0, 0.0, 417.0])
    np.testing.assert_allclose(cg.tiled_openness(lo + up, hi + up, np.zeros(2), 256.0)(q), whole)
    assert 0.05 < whole.mean() < 0.95


def test_ground_plane_is_flat_textured_and_covers_the_rectangle():
    lo, hi = np.array([-120.0, -30.0]), np.array([130.0, 40.0])
    m = cg.ground_plane(lo, hi, 417.0, np.random.default_rng(0))
    np.testing.assert_allclose(m.bounds, [[-120, -30, 417], [130, 40, 417]])
    assert abs(m.area - 250.0 * 70.0) < 1e-6
    assert np.all(m.face_normals[:, 2] > 0.999)  # faces up
    assert m.visual.kind == "texture" and np.asarray(m.visual.material.image).std() > 5
