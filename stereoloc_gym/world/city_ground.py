"""The ground of a city model, and its sky openness, in tiles computed when asked for.

A city model may be many kilometres wide (a 10 km x 10 km model at 0.5 m cells is
400 M cells, 3.2 GB per float64 raster), but a route only ever visits a few hundred
metres of it. So the road-height raster (:func:`tiled_ground`) and the sky-openness
grid (:func:`tiled_openness`) are made per square tile of ``TILE_M`` when a lookup first
touches it, and kept: memory follows the area driven, not the model's extent.
:func:`ground_plane` is the textured ground laid under models that have no road or
terrain surfaces.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image
from scipy import ndimage

from stereoloc_gym.world import textures as tex
from stereoloc_gym.world.city import _openness_fn, planar_uv

F64 = NDArray[np.float64]

#: Edge of a ground / openness tile, metres.
TILE_M = 1024.0
#: Margin rasterised around a ground tile (off-road cells take the height of the nearest
#: road cell within it), metres.
GROUND_PAD_M = 64.0
#: Reach of the openness horizon scan (buildings this far outside a tile count), metres.
OPENNESS_REACH_M = 120.0
#: Edge of the squares the synthesized ground plane is made of, metres.
PLANE_CELL_M = 50.0


class TriangleIndex:
    """Triangles with their xy bounding boxes, to pick those over a rectangle.

    Args:
        tris: ``(F, 3, 3) float64`` triangles, metres.
    """

    def __init__(self, tris: F64) -> None:
        self.tris = np.asarray(tris, dtype=np.float64).reshape(-1, 3, 3)
        self.lo = self.tris[..., :2].min(axis=1)
        self.hi = self.tris[..., :2].max(axis=1)

    def over(self, lo: F64, hi: F64) -> F64:
        """``(K, 3, 3)`` the triangles whose xy bounding box meets ``[lo, hi]``."""
        keep = np.all((self.hi >= lo) & (self.lo <= hi), axis=1)
        return self.tris[keep]


def _tile_keys(q: F64, origin_xy: F64, tile_m: float) -> NDArray[np.int64]:
    return np.floor((q - origin_xy) / tile_m).astype(np.int64)


def tiled_ground(
    index: TriangleIndex,
    origin_xy: F64,
    cell_m: float,
    fallback_z: float,
    rasterise: Callable[[F64, F64, float, tuple[int, int]], F64],
    tile_m: float = TILE_M,
) -> Callable[[F64], F64]:
    """A ``(N, 2) -> (N,)`` ground-height lookup rasterised tile by tile on demand.

    A tile ``(i, j)`` covers ``origin_xy + [i, j] * tile_m`` to ``+ tile_m``; it is
    rasterised with ``GROUND_PAD_M`` around it on cells of ``cell_m`` aligned with
    ``origin_xy`` (so a model smaller than one tile is one raster, as if rasterised
    whole). Cells no triangle covers take the height of the nearest covered cell of the
    padded tile; a tile without any covered cell is at ``fallback_z``.

    Args:
        index: the ground triangles (road or terrain surfaces).
        origin_xy: ``(2,)`` corner of tile ``(0, 0)``, metres (a multiple of ``cell_m``).
        cell_m: raster cell edge, metres.
        fallback_z: height of tiles without ground triangles, metres.
        rasterise: :func:`~stereoloc_gym.world.city_model.rasterise_heights`.
        tile_m: tile edge, metres (a multiple of ``cell_m``).

    Returns:
        The lookup (heights in metres, world frame); it keeps the tiles it made
        (``float32``, ``(tile_m + 2 GROUND_PAD_M) / cell_m`` cells square each).
    """
    origin_xy = np.asarray(origin_xy, dtype=np.float64)
    n = int(round((tile_m + 2 * GROUND_PAD_M) / cell_m))
    tiles: dict[tuple[int, int], NDArray[np.float32] | None] = {}

    def tile(key: tuple[int, int]) -> NDArray[np.float32] | None:
        if key not in tiles:
            lo = origin_xy + np.asarray(key) * tile_m - GROUND_PAD_M
            tris = index.over(lo, lo + n * cell_m)
            h = rasterise(tris, lo, cell_m, (n, n)) if len(tris) else np.full((n, n), np.nan)
            missing = np.isnan(h)
            if missing.all():
                tiles[key] = None
            else:
                _, (nj, ni) = ndimage.distance_transform_edt(missing, return_indices=True)
                tiles[key] = h[nj, ni].astype(np.float32)
        return tiles[key]

    def ground_z(xy: F64) -> F64:
        q = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        keys = _tile_keys(q, origin_xy, tile_m)
        out = np.full(len(q), float(fallback_z))
        for key in {tuple(k) for k in keys.tolist()}:
            h = tile(key)
            if h is None:
                continue
            sel = np.all(keys == key, axis=1)
            lo = origin_xy + np.asarray(key) * tile_m - GROUND_PAD_M
            ij = np.clip(((q[sel] - lo) / cell_m).astype(int), 0, n - 1)
            out[sel] = h[ij[:, 1], ij[:, 0]]
        return out

    return ground_z


def tiled_openness(
    boxes_lo: F64, boxes_hi: F64, origin_xy: F64, tile_m: float = TILE_M
) -> Callable[[F64], F64]:
    """Sky openness (as :mod:`stereoloc_gym.world.city` computes it) tile by tile.

    Each tile of ``tile_m`` (anchored at ``origin_xy``) gets its own openness grid from
    the buildings' boxes within ``OPENNESS_REACH_M`` of it, when first asked for.
    Buildings count with their height above their own base (``hi - lo``), so that the
    openness is the same wherever the model stands (NAP 0 m or 400 m up).

    Args:
        boxes_lo, boxes_hi: ``(B, 3)`` corners of the buildings' bounding boxes, metres.
        origin_xy: ``(2,)`` corner of tile ``(0, 0)``, metres.
        tile_m: tile edge, metres (a multiple of the openness grid's 4 m).

    Returns:
        A ``(N, 2) -> (N,)`` lookup of the openness in ``[0, 1]``.
    """
    origin_xy = np.asarray(origin_xy, dtype=np.float64)
    boxes_lo = np.asarray(boxes_lo, dtype=np.float64)
    boxes_hi = np.asarray(boxes_hi, dtype=np.float64).copy()
    boxes_hi[:, 2] -= boxes_lo[:, 2]
    tiles: dict[tuple[int, int], Callable[[F64], F64] | None] = {}

    def tile(key: tuple[int, int]) -> Callable[[F64], F64] | None:
        if key not in tiles:
            lo = origin_xy + np.asarray(key) * tile_m
            hi = lo + tile_m
            near = np.all(
                (boxes_hi[:, :2] >= lo - OPENNESS_REACH_M)
                & (boxes_lo[:, :2] <= hi + OPENNESS_REACH_M),
                axis=1,
            )
            tiles[key] = (
                _openness_fn(
                    boxes_lo[near],
                    boxes_hi[near],
                    np.array([lo, hi]),
                    {},
                    max_dist_m=OPENNESS_REACH_M,
                    pad_m=OPENNESS_REACH_M,
                )
                if near.any()
                else None
            )
        return tiles[key]

    def openness(xy: F64) -> F64:
        q = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        keys = _tile_keys(q, origin_xy, tile_m)
        out = np.ones(len(q))
        for key in {tuple(k) for k in keys.tolist()}:
            fn = tile(key)
            if fn is not None:
                sel = np.all(keys == key, axis=1)
                out[sel] = fn(q[sel])
        return out

    return openness


def ground_plane(lo_xy: F64, hi_xy: F64, z: float, rng: np.random.Generator) -> trimesh.Trimesh:
    """A flat, asphalt-textured ground over a rectangle, in squares of ``PLANE_CELL_M``.

    Args:
        lo_xy, hi_xy: ``(2,)`` corners of the rectangle, metres.
        z: its height, metres.
        rng: source of the texture.

    Returns:
        The textured mesh (faces up).
    """
    xs = np.append(np.arange(lo_xy[0], hi_xy[0], PLANE_CELL_M), hi_xy[0])
    ys = np.append(np.arange(lo_xy[1], hi_xy[1], PLANE_CELL_M), hi_xy[1])
    x0, y0 = np.meshgrid(xs[:-1], ys[:-1])
    x1, y1 = np.meshgrid(xs[1:], ys[1:])
    a = np.stack([x0, y0], -1).reshape(-1, 2)
    b = np.stack([x1, y0], -1).reshape(-1, 2)
    c = np.stack([x1, y1], -1).reshape(-1, 2)
    d = np.stack([x0, y1], -1).reshape(-1, 2)
    tri2 = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    tris = np.concatenate([tri2, np.full(tri2.shape[:2] + (1,), float(z))], axis=2)
    normals = np.tile([0.0, 0.0, 1.0], (len(tris), 1))
    uv = planar_uv(tris, normals, tex.ASPHALT_TILE_M).reshape(-1, 2)
    vis = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(tex.asphalt(rng)))
    v = tris.reshape(-1, 3)
    return trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), visual=vis, process=False)
