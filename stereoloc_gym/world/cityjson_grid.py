"""Synthetic grid-city CityJSON documents: models of any size, height and CRS.

:func:`grid_city_document` lays out a square city of blocks separated by straight
streets (one street through the centre along each axis), with LoD1 buildings
(``Solid`` boxes of random footprints and heights) along the block edges and,
optionally, ``Road`` surfaces (one rectangle per street). The document is a CityJSON
2.0 file's content, with integer vertices and a ``transform``: in a projected CRS
(metres, e.g. EPSG:2056, Swiss LV95, with its ground at any height), or in a
geographic one (EPSG:4326 / 4979: vertex x is the longitude, y the latitude, degrees),
placed about a given point by the inverse of a local transverse Mercator.

It is what the tests use to exercise high, roadless and geographic models, and what
``scripts/city_memory.py`` uses to measure a 10 km x 10 km model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError

F64 = NDArray[np.float64]

#: Box faces as outward-oriented rings of the corner indices (bottom 0-3, top 4-7).
_BOX_FACES = (
    (0, 3, 2, 1),
    (4, 5, 6, 7),
    (0, 1, 5, 4),
    (1, 2, 6, 5),
    (2, 3, 7, 6),
    (3, 0, 4, 7),
)


@dataclass(frozen=True)
class GridCity:
    """The layout of a grid city (all lengths metres).

    Attributes:
        extent_m: side of the square city, centred on ``(0, 0)``.
        block_m: side of a block between streets.
        street_m: width between the building rows of two blocks (the road surface's
            width when there are roads).
        setback_m: distance of the buildings from the block's edge.
        depth_m: depth of the buildings (from the block edge inwards).
        width_m: ``(min, max)`` of the buildings' widths along the street.
        gap_m: ``(min, max)`` gap between neighbouring buildings.
        height_m: ``(min, max)`` of the buildings' heights.
        ground_z_m: height of the ground (and of the road surfaces).
        roads: whether the streets have ``Road`` surfaces.
    """

    extent_m: float = 400.0
    block_m: float = 60.0
    street_m: float = 14.0
    setback_m: float = 1.0
    depth_m: float = 12.0
    width_m: tuple[float, float] = (8.0, 20.0)
    gap_m: tuple[float, float] = (1.0, 6.0)
    height_m: tuple[float, float] = (6.0, 24.0)
    ground_z_m: float = 0.0
    roads: bool = True

    @property
    def pitch_m(self) -> float:
        """Distance between neighbouring street centrelines."""
        return self.block_m + self.street_m


def _street_centres(g: GridCity) -> F64:
    n = int(np.floor(g.extent_m / 2 / g.pitch_m))
    return np.arange(-n, n + 1) * g.pitch_m


def _row(lo: float, hi: float, g: GridCity, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Intervals of buildings along ``[lo, hi]``."""
    out, x = [], lo + float(rng.uniform(*g.gap_m))
    while True:
        w = float(rng.uniform(*g.width_m))
        if x + w > hi:
            return out
        out.append((x, x + w))
        x += w + float(rng.uniform(*g.gap_m))


def building_boxes(g: GridCity, rng: np.random.Generator) -> F64:
    """``(B, 2, 3)`` ``[lo, hi]`` corners of the grid city's buildings, metres.

    Each block gets a row of buildings along each of its four edges (the corners are
    left to the rows along x); heights and widths are drawn from ``rng``.
    """
    c = _street_centres(g)
    half = g.street_m / 2
    boxes = []
    for bx0 in c[:-1]:
        for by0 in c[:-1]:
            x0, x1 = bx0 + half + g.setback_m, bx0 + g.pitch_m - half - g.setback_m
            y0, y1 = by0 + half + g.setback_m, by0 + g.pitch_m - half - g.setback_m
            d = g.depth_m
            for a, b in _row(x0, x1, g, rng):  # rows along x: south and north edges
                boxes.append([[a, y0, 0.0], [b, y0 + d, 0.0]])
                boxes.append([[a, y1 - d, 0.0], [b, y1, 0.0]])
            for a, b in _row(y0 + d, y1 - d, g, rng):  # rows along y: west and east
                boxes.append([[x0, a, 0.0], [x0 + d, b, 0.0]])
                boxes.append([[x1 - d, a, 0.0], [x1, b, 0.0]])
    out = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3)
    out[:, 0, 2] = g.ground_z_m
    out[:, 1, 2] = g.ground_z_m + rng.uniform(*g.height_m, size=len(out))
    return out


def grid_city_document(
    g: GridCity,
    rng: np.random.Generator,
    *,
    epsg: int = 2056,
    origin: tuple[float, float] = (2_600_000.0, 1_200_000.0),
) -> dict[str, Any]:
    """A CityJSON 2.0 document of a grid city.

    Args:
        g: the layout.
        rng: source of the buildings' sizes.
        epsg: the CRS: a projected metric one (``origin`` is the city centre's easting
            and northing, metres) or a geographic one, 4326 or 4979 (``origin`` is the
            centre's longitude and latitude, degrees; x, y are placed by the inverse of
            a local transverse Mercator about it on the WGS 84 ellipsoid).
        origin: where the city's centre lies in that CRS.

    Returns:
        The document (``json.dumps`` it to write the file): buildings ``b-<i>`` and,
        with ``g.roads``, roads ``road-x-<k>`` / ``road-y-<k>``.

    Raises:
        InvalidValueError: a geographic ``epsg`` other than 4326 / 4979.
    """
    geographic = epsg in (4326, 4979)
    if not geographic and epsg in (4258, 4269, 4283, 4937):
        raise InvalidValueError(f"grid_city_document: geographic EPSG:{epsg} is not offered")
    boxes = building_boxes(g, rng)
    verts: list[F64] = []
    objects: dict[str, Any] = {}
    for i, (lo, hi) in enumerate(boxes):
        base = len(verts) * 8
        corners = np.array(
            [[x, y, z] for z in (lo[2], hi[2]) for x, y in ((lo[0], lo[1]), (hi[0], lo[1]),
             (hi[0], hi[1]), (lo[0], hi[1]))]
        )  # fmt: skip
        verts.append(corners)
        shell = [[[base + k for k in f]] for f in _BOX_FACES]
        objects[f"b-{i}"] = {
            "type": "Building",
            "geometry": [{"type": "Solid", "lod": "1", "boundaries": [shell]}],
        }
    v = np.concatenate(verts) if verts else np.zeros((0, 3))
    if g.roads:
        c = _street_centres(g)
        e, w, z = g.extent_m / 2, g.street_m / 2, g.ground_z_m
        quads = []
        for k, s in enumerate(c):
            quads.append((f"road-x-{k}", [[-e, s - w], [e, s - w], [e, s + w], [-e, s + w]]))
            quads.append((f"road-y-{k}", [[s - w, -e], [s + w, -e], [s + w, e], [s - w, e]]))
        for name, q in quads:
            base = len(v)
            v = np.concatenate([v, np.column_stack([np.asarray(q), np.full(4, z)])])
            objects[name] = {
                "type": "Road",
                "geometry": [
                    {
                        "type": "MultiSurface",
                        "lod": "1",
                        "boundaries": [[[base + k for k in range(4)]]],
                    }
                ],
            }
    if geographic:
        from pyproj import Proj

        lon0, lat0 = origin
        proj = Proj(
            f"+proj=tmerc +lat_0={lat0} +lon_0={lon0} +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m"
        )
        lon, lat = proj(v[:, 0], v[:, 1], inverse=True)
        xyz = np.column_stack([lon, lat, v[:, 2]])
        scale = [1e-8, 1e-8, 0.001]
    else:
        xyz = v + np.array([origin[0], origin[1], 0.0])
        scale = [0.001, 0.001, 0.001]
    translate = np.floor(xyz.min(axis=0))
    ints = np.rint((xyz - translate) / np.asarray(scale)).astype(np.int64)
    return {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": scale, "translate": translate.tolist()},
        "metadata": {"referenceSystem": f"https://www.opengis.net/def/crs/EPSG/0/{epsg}"},
        "CityObjects": objects,
        "vertices": ints.tolist(),
    }
