"""A textured, drivable :class:`~stereoloc_gym.world.types.World` from a city model.

:func:`city_world` turns a :class:`~stereoloc_gym.world.cityjson.CityModel` into the
world the cameras see and the trackers' mesh map is made of:

- parts per class, textured with the project's procedural textures
  (:mod:`stereoloc_gym.world.textures`) and metric UVs from world coordinates
  (:func:`stereoloc_gym.world.city.planar_uv`), so that stereo matching finds texture
  on every surface: building walls (brick or plaster facade, per building), roofs
  (concrete), roads (asphalt), low vegetation (foliage), terrain (paving), water and
  other structures (concrete);
- ``ground_z``: the height of the road surfaces (Road, TransportSquare, Railway and
  Bridge objects), rasterised on a ``ROAD_CELL_M`` grid tile by tile where asked for;
  off the roads it is the height of the nearest road cell. Models without roads stand
  on their terrain surfaces, or on a synthesized ground plane (see :func:`city_world`);
- ``route_xy``: a drivable path along the road surfaces (:func:`road_centre_path`),
  kept clear of anything standing on them (the footprint of any other object taller
  than ``RAISED_M``, e.g. the LoD1 block of a tree in the road); ``None`` (with
  ``metadata["route_unavailable"]``) where there is none: give ``route.waypoints_xy``;
- ``sky_openness`` from the buildings' bounding boxes, like the procedural city;
- ``metadata``: the frame (``crs``, origin easting/northing/height or latitude/
  longitude/height, the local projection of geographic models), ``origin_crs``,
  ``epsg``, ``source``, the ground's kind and height and the route's facts.
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from stereoloc_gym.world import textures as tex
from stereoloc_gym.world.city import planar_uv
from stereoloc_gym.world.city_ground import (
    TriangleIndex,
    ground_plane,
    tiled_ground,
    tiled_openness,
)
from stereoloc_gym.world.cityjson import CityJSONError, CityModel
from stereoloc_gym.world.types import Label, MeshPart, World

F64 = NDArray[np.float64]

#: Edge of the road raster cells, metres.
ROAD_CELL_M = 0.5
#: Smallest distance from the derived route to the edge of the road surfaces, metres.
MIN_CLEARANCE_M = 2.0
#: Gaussian smoothing (1-sigma, along the path) of the derived route, metres.
PATH_SMOOTH_SIGMA_M = 3.0
#: Object types whose horizontal surfaces are drivable.
DRIVABLE_TYPES = frozenset({"Road", "TransportSquare", "Railway", "Bridge"})
#: Objects (other than roads) taller than this are obstacles to the route, metres.
RAISED_M = 0.5
#: Faces steeper than this (angle of the normal from vertical) count as walls.
WALL_MIN_TILT_DEG = 60.0
#: Largest side of the road raster a route is derived on, metres (4 M cells).
ROUTE_WINDOW_M = 1000.0
#: Margin of the synthesized ground plane around a model without ground surfaces, metres.
PLANE_MARGIN_M = 200.0


def _normals(tris: F64) -> F64:
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _textured(tris: F64, tile_m: float, image: tex.Image) -> trimesh.Trimesh:
    uv = planar_uv(tris, _normals(tris), tile_m).reshape(-1, 2)
    v = tris.reshape(-1, 3)
    f = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
    vis = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(image))
    return trimesh.Trimesh(v, f, visual=vis, process=False)


def rasterise_heights(tris: F64, origin_xy: F64, cell_m: float, shape: tuple[int, int]) -> F64:
    """Heights of triangles sampled at the centres of a grid (the highest where they overlap).

    Args:
        tris: ``(F, 3, 3) float64`` triangles, metres (vertical ones cover no cell).
        origin_xy: ``(2,)`` world xy of the grid's corner (cell ``[0, 0]``'s lower left).
        cell_m: cell edge, metres.
        shape: ``(rows, cols)``; row ``j`` is ``y``, column ``i`` is ``x``.

    Returns:
        ``(rows, cols) float64`` heights, NaN where no triangle covers the cell centre.
    """
    out = np.full(shape, np.nan)
    for t in tris:
        lo = np.floor((t[:, :2].min(axis=0) - origin_xy) / cell_m - 0.5).astype(int)
        hi = np.ceil((t[:, :2].max(axis=0) - origin_xy) / cell_m - 0.5).astype(int)
        i0, j0 = max(lo[0], 0), max(lo[1], 0)
        i1, j1 = min(hi[0], shape[1] - 1), min(hi[1], shape[0] - 1)
        if i1 < i0 or j1 < j0:
            continue
        gx = origin_xy[0] + (np.arange(i0, i1 + 1) + 0.5) * cell_m
        gy = origin_xy[1] + (np.arange(j0, j1 + 1) + 0.5) * cell_m
        px, py = np.meshgrid(gx, gy)
        a, b, c = t
        det = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(det) < 1e-12:
            continue
        w0 = ((b[1] - c[1]) * (px - c[0]) + (c[0] - b[0]) * (py - c[1])) / det
        w1 = ((c[1] - a[1]) * (px - c[0]) + (a[0] - c[0]) * (py - c[1])) / det
        w2 = 1.0 - w0 - w1
        inside = (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
        z = w0 * a[2] + w1 * b[2] + w2 * c[2]
        sl = out[j0 : j1 + 1, i0 : i1 + 1]
        sl[inside] = np.fmax(sl[inside], z[inside])
    return out


def road_centre_path(
    road_mask: NDArray[np.bool_], origin_xy: F64, cell_m: float, min_clearance_m: float
) -> tuple[F64, float]:
    """The longest drivable path along the middle of the road surfaces.

    The road cells at least ``min_clearance_m`` from the road's edge form a grid graph
    (8-neighbours); a step costs its length times ``(c_max / c)**2``, ``c`` the
    clearance of the cell it enters, so cheapest paths keep to the middle of the
    carriageway. Of the largest connected piece, the path joins the two ends of a
    double sweep (the cell farthest, by that cost, from the widest cell, and the cell
    farthest from it). That cell path is resampled every ``cell_m`` and smoothed with a
    Gaussian of ``PATH_SMOOTH_SIGMA_M`` along its length (rounding the grid's
    staircase and the corners).

    Args:
        road_mask: ``(rows, cols) bool`` road cells (row = y, column = x).
        origin_xy: ``(2,)`` world xy of the grid corner, metres.
        cell_m: cell edge, metres.
        min_clearance_m: smallest distance to the road edge along the path, metres.

    Returns:
        ``(K, 2) float64`` path points every ``cell_m`` (world xy, metres) and its
        smallest clearance (distance to the road edge at its cells), metres.

    Raises:
        CityJSONError: no road cell has that clearance (a ``ValueError``).
    """
    # the grid's border is an edge of the road too
    clear = ndimage.distance_transform_edt(np.pad(road_mask, 1))[1:-1, 1:-1] * cell_m
    ok = clear >= min_clearance_m
    lab, n = ndimage.label(ok, structure=np.ones((3, 3)))
    if n == 0:
        raise CityJSONError(f"no road surface is {min_clearance_m} m from its edge: no route")
    sizes = ndimage.sum(ok, lab, index=np.arange(1, n + 1))
    comp = lab == 1 + int(np.argmax(sizes))
    jj, ii = np.nonzero(comp)
    index = -np.ones(comp.shape, dtype=np.int64)
    index[jj, ii] = np.arange(len(jj))
    c = clear[jj, ii]
    rows, cols, w = [], [], []
    for dj, di in ((0, 1), (1, 0), (1, 1), (1, -1)):
        j2, i2 = jj + dj, ii + di
        inb = (j2 < comp.shape[0]) & (i2 >= 0) & (i2 < comp.shape[1])
        a = np.flatnonzero(inb)
        b = index[j2[inb], i2[inb]]
        good = b >= 0
        a, b = a[good], b[good]
        step = cell_m * np.hypot(dj, di)
        cmax = float(c.max())
        rows += [a, b]
        cols += [b, a]
        w += [step * (cmax / c[b]) ** 2, step * (cmax / c[a]) ** 2]
    g = coo_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(len(jj),) * 2
    ).tocsr()
    d0 = dijkstra(g, indices=int(np.argmax(c)))
    start = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
    d1, pred = dijkstra(g, indices=start, return_predecessors=True)
    end = int(np.argmax(np.where(np.isfinite(d1), d1, -1)))
    path = [end]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    path = np.array(path[::-1])
    xy = origin_xy + (np.stack([ii[path], jj[path]], axis=1) + 0.5) * cell_m
    # resample evenly, smooth out the grid's staircase and corner kinks
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    su = np.arange(0.0, s[-1], cell_m)
    xy = np.stack([np.interp(su, s, xy[:, 0]), np.interp(su, s, xy[:, 1])], axis=1)
    xy = ndimage.gaussian_filter1d(xy, PATH_SMOOTH_SIGMA_M / cell_m, axis=0, mode="nearest")
    k = np.clip(((xy - origin_xy) / cell_m).astype(int), 0, np.array(clear.shape[::-1]) - 1)
    return xy, float(clear[k[:, 1], k[:, 0]].min())


def _ground_estimate(model: CityModel) -> float:
    """The model's ground height: the median of its buildings' lowest points (of all
    objects' lowest points when it has no buildings), metres."""
    objs = [o for o in model.objects if o.label == Label.BUILDING] or list(model.objects)
    return float(np.median([o.triangles[..., 2].min() for o in objs]))


def _route_window(bounds: F64) -> tuple[F64, tuple[int, int]]:
    """Corner and ``(rows, cols)`` of the road raster the route is derived on: the
    model's extent, or ``ROUTE_WINDOW_M`` square about its centre where it is wider."""
    centre = 0.5 * (bounds[0] + bounds[1])
    lo = np.floor(np.maximum(bounds[0], centre - ROUTE_WINDOW_M / 2))
    hi = np.minimum(bounds[1], centre + ROUTE_WINDOW_M / 2)
    shape = tuple(np.ceil((hi - lo) / ROAD_CELL_M).astype(int)[::-1] + 1)
    return lo, (int(shape[0]), int(shape[1]))


def _derive_route(
    drive: TriangleIndex, raised: TriangleIndex, bounds: F64, source: str
) -> tuple[F64, float, F64]:
    """The route along the road surfaces within the route window (see :func:`city_world`)."""
    origin_xy, shape = _route_window(bounds)
    top = origin_xy + np.array(shape[::-1]) * ROAD_CELL_M
    heights = rasterise_heights(drive.over(origin_xy, top), origin_xy, ROAD_CELL_M, shape)
    # one-cell cracks between adjacent road triangles are not edges of the road, but
    # whatever stands on it is (e.g. a tree's LoD1 block in a tree pit)
    mask = ndimage.binary_closing(~np.isnan(heights), structure=np.ones((3, 3)))
    del heights
    standing = raised.over(origin_xy, top)
    if len(standing):
        mask &= np.isnan(rasterise_heights(standing, origin_xy, ROAD_CELL_M, shape))
    try:
        route, clearance = road_centre_path(mask, origin_xy, ROAD_CELL_M, MIN_CLEARANCE_M)
    except CityJSONError as exc:
        raise CityJSONError(f"{source}: {exc}") from None
    return route, clearance, np.array([origin_xy, top])


def city_world(model: CityModel, seed: int = 0) -> World:
    """The textured, drivable world of a city model.

    The ground (``world.ground_z``) is the road surfaces; without any, the terrain
    surfaces (``LandUse``, ``TINRelief``); without either, a synthesized flat, asphalt
    textured ground plane (part ``ground``) at the model's ground height (the median
    of its buildings' lowest points) covering the model and ``PLANE_MARGIN_M`` around
    it. ``metadata["ground"]`` says which. Ground heights and sky openness are made
    tile by tile where a route asks for them (:mod:`stereoloc_gym.world.city_ground`),
    so memory does not grow with the model's extent.

    The derived route (``world.route_xy``) follows the road surfaces within the model
    or, where the model is wider than ``ROUTE_WINDOW_M``, within a window of that size
    about its centre (``metadata["route_window_xy"]``). Where no route can be derived
    (no road surfaces, or none wide enough), ``route_xy`` is ``None`` and
    ``metadata["route_unavailable"]`` says why: such a world needs
    ``route.waypoints_xy``.

    Args:
        model: the model (local frame, metres).
        seed: seed of the texture generator (and of the per-building facade choice).

    Returns:
        The :class:`World` (parts named ``buildings_brick``, ``buildings_plaster``,
        ``roofs``, ``road``, ``vegetation``, ``terrain``, ``water``, ``structures``,
        ``ground`` where present; no street graph; ``ground_z``, ``route_xy``,
        ``metadata``: the frame's CRS and origin (:meth:`CityModel.frame_metadata`),
        ``origin_crs``, ``epsg``, ``source``, ``ground``, ``ground_z_m`` and the route's
        facts).
    """
    rng = np.random.default_rng([seed, 0x636A73])
    groups: dict[str, list[F64]] = {}
    box_lo, box_hi, drive, raised, terrain = [], [], [], [], []
    for obj in model.objects:
        t = obj.triangles
        if obj.object_type not in DRIVABLE_TYPES and np.ptp(t[..., 2]) > RAISED_M:
            raised.append(t)  # a block standing on the ground: its footprint is no road
        if obj.label == Label.BUILDING:
            box_lo.append(t.reshape(-1, 3).min(axis=0))
            box_hi.append(t.reshape(-1, 3).max(axis=0))
            wall = np.abs(_normals(t)[:, 2]) < np.cos(np.radians(WALL_MIN_TILT_DEG))
            kind = "buildings_brick" if rng.random() < 0.5 else "buildings_plaster"
            groups.setdefault(kind, []).append(t[wall])
            groups.setdefault("roofs", []).append(t[~wall])
            continue
        if obj.object_type in DRIVABLE_TYPES:
            drive.append(t)
        if obj.label == Label.TERRAIN:
            terrain.append(t)
        name = {
            Label.ROAD: "road",
            Label.VEGETATION: "vegetation",
            Label.TREE: "vegetation",
            Label.TERRAIN: "terrain",
            Label.WATER: "water",
        }.get(obj.label, "structures")
        groups.setdefault(name, []).append(t)
    spec = {  # name: (label, tile metres, texture)
        "buildings_brick": (Label.BUILDING, tex.FACADE_TILE_M, tex.brick_facade),
        "buildings_plaster": (Label.BUILDING, tex.FACADE_TILE_M, tex.plaster_facade),
        "roofs": (Label.BUILDING, tex.CONCRETE_TILE_M, lambda r: tex.concrete(r, lights=False)),
        "road": (Label.ROAD, tex.ASPHALT_TILE_M, tex.asphalt),
        "vegetation": (Label.VEGETATION, tex.FOLIAGE_TILE_M, tex.foliage),
        "terrain": (Label.TERRAIN, tex.SIDEWALK_TILE_M, tex.sidewalk),
        "water": (Label.WATER, tex.CONCRETE_TILE_M, lambda r: tex.concrete(r, lights=False)),
        "structures": (Label.STRUCTURE, tex.CONCRETE_TILE_M, tex.concrete),
    }
    parts = []
    for name, (label, tile, make) in spec.items():
        tris = np.concatenate(groups.get(name, [np.zeros((0, 3, 3))]))
        if len(tris):
            img = make(np.random.default_rng(rng.integers(2**63)))
            parts.append(MeshPart(name, label, _textured(tris, tile, img)))
    lo3, hi3 = model.bounds()
    bounds = np.array([lo3[:2], hi3[:2]], dtype=np.float64)
    z_est = _ground_estimate(model)
    meta: dict[str, object] = {
        **model.frame_metadata(),
        "origin_crs": tuple(float(v) for v in model.origin_crs),
        "epsg": model.epsg,
        "source": model.source,
    }
    if drive or terrain:
        meta["ground"] = "road surfaces" if drive else "terrain surfaces (no road surfaces)"
        ground = TriangleIndex(np.concatenate(drive or terrain))
        ground_z = tiled_ground(ground, np.floor(bounds[0]), ROAD_CELL_M, z_est, rasterise_heights)
    else:
        meta["ground"] = (
            f"synthesized plane at z = {z_est:.2f} m (the model has no road or terrain surfaces)"
        )
        plane_rng = np.random.default_rng(rng.integers(2**63))
        plane = ground_plane(
            bounds[0] - PLANE_MARGIN_M, bounds[1] + PLANE_MARGIN_M, z_est, plane_rng
        )
        parts.append(MeshPart("ground", Label.TERRAIN, plane))

        def ground_z(xy: F64) -> F64:
            return np.full(len(np.atleast_2d(xy)), z_est)

    meta["ground_z_m"] = z_est
    route = None
    if not drive:
        meta["route_unavailable"] = (
            f"{model.source}: the city model has no road surfaces (Road, TransportSquare, "
            "Railway, Bridge) to derive a route from"
        )
    else:
        try:
            route, clearance, window = _derive_route(
                TriangleIndex(np.concatenate(drive)),
                TriangleIndex(np.concatenate(raised) if raised else np.zeros((0, 3, 3))),
                bounds,
                model.source,
            )
            meta["route_min_clearance_m"] = clearance
            meta["route_window_xy"] = window.tolist()
        except CityJSONError as exc:
            meta["route_unavailable"] = str(exc)
    if box_lo:
        openness = tiled_openness(np.array(box_lo), np.array(box_hi), bounds[0])
    else:
        openness = World.__dataclass_fields__["sky_openness"].default
    return World(
        parts=tuple(parts),
        streets=None,
        bounds_xy=bounds,
        sky_openness=openness,
        name=f"cityjson {model.source}",
        ground_z=ground_z,
        route_xy=route,
        metadata=meta,
    )
