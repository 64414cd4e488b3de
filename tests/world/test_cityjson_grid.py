"""The grid-city CityJSON generator: its documents read back as the layout drawn, in
a projected and in a geographic CRS."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereoloc_gym.world.cityjson import load_cityjson
from stereoloc_gym.world.cityjson_grid import GridCity, building_boxes, grid_city_document


def _load(tmp_path, doc):
    path = tmp_path / "grid.city.json"
    path.write_text(json.dumps(doc))
    return load_cityjson(path)


def test_projected_document_reads_back_as_the_layout(tmp_path):
    g = GridCity(extent_m=300.0, ground_z_m=417.0)
    boxes = building_boxes(g, np.random.default_rng(1))
    m = _load(tmp_path, grid_city_document(g, np.random.default_rng(1)))
    assert m.count("Building") == len(boxes) > 20
    assert m.count("Road") == 2 * 5  # centrelines at -148, -74, 0, 74, 148 m
    lo, hi = m.bounds()
    np.testing.assert_allclose(lo, [-155.0, -155.0, 417.0], atol=1e-3)  # the outer road's edge
    assert hi[2] == pytest.approx(boxes[:, 1, 2].max(), abs=1e-3)
    np.testing.assert_array_equal(m.origin_crs, [2_600_000.0, 1_200_000.0, 0.0])
    b0 = m.objects[0].triangles.reshape(-1, 3)
    np.testing.assert_allclose([b0.min(0), b0.max(0)], boxes[0], atol=1e-3)


def test_geographic_document_reads_back_to_the_same_metres(tmp_path):
    """Lon/lat from the inverse transverse Mercator, back through the reader's own
    projection about the model's centre: the same layout to the centimetre."""
    g = GridCity(extent_m=300.0, roads=False)
    metric = _load(tmp_path, grid_city_document(g, np.random.default_rng(2)))
    geo = _load(
        tmp_path, grid_city_document(g, np.random.default_rng(2), epsg=4979, origin=(4.37, 52.0))
    )
    assert geo.geographic and geo.epsg == 4979
    for a, b in zip(metric.objects, geo.objects, strict=True):
        va, vb = a.triangles.reshape(-1, 3), b.triangles.reshape(-1, 3)
        np.testing.assert_allclose([vb.min(0), vb.max(0)], [va.min(0), va.max(0)], atol=0.01)
