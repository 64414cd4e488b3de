"""Procedural city: a street grid with textured buildings, sidewalks and furniture.

Layout (world frame ENU, metres, ground at ``z = 0``): street centrelines run along
``x = i * P`` and ``y = j * P`` with pitch ``P = block_size_m + street_width_m``,
``i = 0..blocks_x``, ``j = 0..blocks_y``; intersection ``(i, j)`` is street node
``j * (blocks_x + 1) + i``. Each block is a raised slab (``SIDEWALK_HEIGHT_M``) whose
vertical sides are the curbs and whose rim is the sidewalk; buildings stand inside
the sidewalk along every block side, with setbacks, recesses, recessed doorways,
balconies and gaps scaled by ``facade_relief``. Outside the outer ring streets a
raised band carries one more row of buildings so that every street has a facade.
Poles, trees and parked cars line the curbs. All of it is static map geometry.

Geometry is built as triangle soups (no shared vertices) and concatenated into a
handful of :class:`MeshPart` s, one per class and texture; textures repeat with
UVs in metres divided by the texture tile size.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image

from stereoloc_gym.config.schema import CityConfig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.world import textures as tex
from stereoloc_gym.world.types import Label, MeshPart, Streets, World

F64 = NDArray[np.float64]

SIDEWALK_HEIGHT_M = 0.15
MARKING_HEIGHT_M = 0.01
POLE_RADIUS_M = 0.15
POLE_HEIGHT_M = 6.0
CAR_SIZE_M = (4.3, 1.8, 1.5)
#: Distance of a parked car's centre from the curb line, metres.
PARKED_CAR_CURB_OFFSET_M = 1.1
TUNNEL_HEIGHT_M = 5.0
#: Eye height used for the sky-openness horizon, metres.
OPENNESS_EYE_M = 1.7

_CUBE = trimesh.creation.box(bounds=[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
_CUBE_TRI = _CUBE.vertices[_CUBE.faces]  # (12, 3, 3)
_CUBE_N = _CUBE.face_normals
_CUBE_KEEP = _CUBE_N[:, 2] > -0.5  # drop the two bottom triangles


# ----------------------------------------------------------------------- geometry


def boxes_to_soup(lo: F64, hi: F64, bottom: bool = False) -> tuple[F64, F64]:
    """Axis-aligned boxes as a triangle soup.

    Args:
        lo, hi: ``(N, 3)`` box corners, metres.
        bottom: keep the bottom faces (hidden for things standing on the ground).

    Returns:
        ``(tris (N*k, 3, 3), normals (N*k, 3))`` with ``k = 12`` or ``10``.
    """
    lo = np.atleast_2d(np.asarray(lo, dtype=np.float64))
    hi = np.atleast_2d(np.asarray(hi, dtype=np.float64))
    keep = np.ones(12, bool) if bottom else _CUBE_KEEP
    t = lo[:, None, None, :] + _CUBE_TRI[None, keep] * (hi - lo)[:, None, None, :]
    n = np.broadcast_to(_CUBE_N[keep], (len(lo), int(keep.sum()), 3))
    return t.reshape(-1, 3, 3), n.reshape(-1, 3).copy()


def template_soup(
    template: trimesh.Trimesh, offsets: F64, scales: F64 | None = None
) -> tuple[F64, F64]:
    """Copies of a template mesh, scaled per axis then translated.

    Args:
        template: mesh in its own frame.
        offsets: ``(N, 3)`` translations, metres.
        scales: ``(N, 3)`` per-axis scales (default 1).

    Returns:
        ``(tris (N*F, 3, 3), normals (N*F, 3))``.
    """
    tri = template.vertices[template.faces]
    s = np.ones_like(offsets) if scales is None else scales
    t = tri[None] * s[:, None, None, :] + offsets[:, None, None, :]
    t = t.reshape(-1, 3, 3)
    return t, _normals(t)


def _normals(tris: F64) -> F64:
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def planar_uv(tris: F64, normals: F64, tile_m: float) -> F64:
    """Metric UVs by projection on the plane of the dominant normal axis.

    Vertical faces get ``v = z / tile_m`` (so facade floors line up with heights)
    and ``u`` along the horizontal axis in the face; horizontal faces get ``(x, y)``.

    Args:
        tris: ``(F, 3, 3)`` triangles, metres.
        normals: ``(F, 3)`` unit normals.
        tile_m: metres per texture repeat.

    Returns:
        ``(F, 3, 2)`` UVs (repeating beyond ``[0, 1]``).
    """
    ax = np.argmax(np.abs(normals), axis=1)
    uv = np.empty(tris.shape[:2] + (2,))
    x, y, z = tris[..., 0], tris[..., 1], tris[..., 2]
    m = ax == 0
    uv[m] = np.stack([y[m], z[m]], -1)
    m = ax == 1
    uv[m] = np.stack([x[m], z[m]], -1)
    m = ax == 2
    uv[m] = np.stack([x[m], y[m]], -1)
    return uv / tile_m


def atlas_uv(tris: F64, normals: F64, lo: F64, hi: F64, cells: NDArray[np.int64]) -> F64:
    """UVs mapping each box face onto one cell of a :func:`textures.car_paint_atlas`.

    Args:
        tris: ``(F, 3, 3)`` triangles.
        normals: ``(F, 3)`` unit normals.
        lo, hi: ``(F, 3)`` extents of the box each triangle belongs to.
        cells: ``(F, 2)`` ``(row, col)`` atlas cell of each triangle.

    Returns:
        ``(F, 3, 2)`` UVs inside the cells (inset to avoid bleeding).
    """
    rel = (tris - lo[:, None, :]) / np.maximum(hi - lo, 1e-9)[:, None, :]
    flat = planar_uv(rel, normals, 1.0)
    n = tex.ATLAS_CELLS
    inset = 0.06
    flat = inset + (1 - 2 * inset) * np.clip(flat, 0.0, 1.0)
    cu = cells[:, 1, None, None].astype(np.float64)
    cv = cells[:, 0, None, None].astype(np.float64)
    return np.concatenate([(cu + flat[..., :1]) / n, (cv + flat[..., 1:]) / n], axis=-1)


class Soup:
    """Accumulates triangle soups (with UVs or colours) for one mesh part."""

    def __init__(self) -> None:
        self.tris: list[F64] = []
        self.uvs: list[F64] = []
        self.cols: list[NDArray[np.uint8]] = []

    def add(
        self, tris: F64, uv: F64 | None = None, colours: NDArray[np.uint8] | None = None
    ) -> None:
        """Append ``(F, 3, 3)`` triangles with ``(F, 3, 2)`` UVs or ``(F, 3, 4)`` colours."""
        self.tris.append(tris)
        if uv is not None:
            self.uvs.append(uv)
        if colours is not None:
            self.cols.append(colours)

    def __len__(self) -> int:
        return int(sum(len(t) for t in self.tris))

    def mesh(self, image: tex.Image | None = None) -> trimesh.Trimesh:
        """One trimesh: textured if ``image`` is given, else vertex-coloured."""
        v = np.concatenate(self.tris).reshape(-1, 3)
        f = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
        if image is not None:
            uv = np.concatenate(self.uvs).reshape(-1, 2)
            vis = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(image))
            return trimesh.Trimesh(v, f, visual=vis, process=False)
        c = np.concatenate(self.cols).reshape(-1, 4)
        return trimesh.Trimesh(v, f, vertex_colors=c, process=False)


def _flattened(part: MeshPart, contrast: float) -> MeshPart:
    """``part`` with its texture (or vertex colours) at ``contrast`` (see
    :func:`textures.with_contrast`)."""
    m = part.mesh
    if isinstance(m.visual, trimesh.visual.TextureVisuals):
        img = np.asarray(m.visual.material.image.convert("RGB"))
        vis = trimesh.visual.TextureVisuals(
            uv=m.visual.uv, image=Image.fromarray(tex.with_contrast(img, contrast))
        )
        mesh = trimesh.Trimesh(m.vertices, m.faces, visual=vis, process=False)
    else:
        c = np.asarray(m.visual.vertex_colors)
        rgb = tex.with_contrast(c[None, :, :3], contrast)[0]
        cols = np.concatenate([rgb, c[:, 3:]], axis=1)
        mesh = trimesh.Trimesh(m.vertices, m.faces, vertex_colors=cols, process=False)
    return MeshPart(part.name, part.label, mesh)


def noisy_colours(
    rng: np.random.Generator, n_tris: int, rgb: F64, sigma: float
) -> NDArray[np.uint8]:
    """``(n_tris, 3, 4)`` RGBA vertex colours: ``rgb`` (``(3,)`` or ``(n_tris, 3)``) + noise."""
    base = np.broadcast_to(np.asarray(rgb, dtype=np.float64), (n_tris, 3))
    c = base[:, None, :] + rng.normal(0.0, sigma, (n_tris, 3, 1))
    out = np.full((n_tris, 3, 4), 255, np.uint8)
    out[..., :3] = np.clip(np.rint(c), 0, 255).astype(np.uint8)
    return out


def car_boxes(length: float, width: float, height: float) -> tuple[F64, F64, NDArray[np.int64]]:
    """The boxes of a car in its own frame (x forward, origin on the ground, centred).

    Args:
        length, width, height: overall size, metres.

    Returns:
        ``(lo (B, 3), hi (B, 3), kind (B,))`` with kind 0 body, 1 cabin, 2 wheel.
    """
    lx, wy = length / 2, width / 2
    body_z = (0.3, 0.55 * height + 0.2)
    lo = [[-lx, -wy, body_z[0]], [-0.55 * lx, -0.88 * wy, body_z[1]]]
    hi = [[lx, wy, body_z[1]], [0.35 * lx, 0.88 * wy, height]]
    kind = [0, 1]
    r = 0.33
    for sx in (-0.62 * lx, 0.62 * lx):
        for sy in (-wy + 0.02, wy - 0.24):
            lo.append([sx - r, sy, 0.0])
            hi.append([sx + r, sy + 0.22, 2 * r])
            kind.append(2)
    return np.array(lo), np.array(hi), np.array(kind, dtype=np.int64)


def car_soup(
    lo: F64, hi: F64, kind: NDArray[np.int64], paint_cell: tuple[int, int], rng: np.random.Generator
) -> tuple[F64, F64]:
    """Triangles and atlas UVs of one car's boxes (from :func:`car_boxes`, any frame)."""
    tris, nrm = boxes_to_soup(lo, hi, bottom=True)
    k = len(tris) // len(lo)
    glass = tex.GLASS_CELLS[int(rng.integers(len(tex.GLASS_CELLS)))]
    tyre = tex.TYRE_CELLS[int(rng.integers(len(tex.TYRE_CELLS)))]
    cell_of = np.array([paint_cell, glass, tyre], dtype=np.int64)[kind]
    rep = np.repeat
    uv = atlas_uv(tris, nrm, rep(lo, k, 0), rep(hi, k, 0), rep(cell_of, k, 0))
    return tris, uv


# ----------------------------------------------------------------------- layout


def _street_graph(cfg: CityConfig) -> tuple[Streets, float]:
    p = cfg.block_size_m + cfg.street_width_m
    nx, ny = cfg.blocks_x + 1, cfg.blocks_y + 1
    jj, ii = np.mgrid[0:ny, 0:nx]
    nodes = np.stack([ii.ravel() * p, jj.ravel() * p], axis=1).astype(np.float64)
    edges = []
    for j in range(ny):
        for i in range(nx):
            k = j * nx + i
            if i + 1 < nx:
                edges.append((k, k + 1))
            if j + 1 < ny:
                edges.append((k, k + nx))
    return Streets(nodes, np.array(edges, dtype=np.int64), float(cfg.street_width_m)), p


def _curb_segments(streets: Streets) -> list[tuple[F64, F64, F64, float, int]]:
    """Curb lines: ``(start_xy, along, outward_normal, length, edge_index)``.

    ``outward_normal`` points from the street into the sidewalk.
    """
    half = streets.width_m / 2
    out = []
    for e, (a, b) in enumerate(streets.edges):
        pa, pb = streets.nodes_xy[a], streets.nodes_xy[b]
        d = (pb - pa) / np.linalg.norm(pb - pa)
        length = float(np.linalg.norm(pb - pa)) - 2 * half
        for side in (-1.0, 1.0):
            n = side * np.array([-d[1], d[0]])
            out.append((pa + d * half + n * half, d, n, length, e))
    return out


def _local_box(
    o: F64, t: F64, n: F64, u: tuple[float, float], w: tuple[float, float], z: tuple[float, float]
) -> tuple[list[float], list[float]]:
    """World AABB of a box given in frontage coordinates (u along, w inward)."""
    c0 = o + t * u[0] + n * w[0]
    c1 = o + t * u[1] + n * w[1]
    lo = np.minimum(c0, c1)
    hi = np.maximum(c0, c1)
    return [lo[0], lo[1], z[0]], [hi[0], hi[1], z[1]]


def _building_boxes(
    rng: np.random.Generator,
    cfg: CityConfig,
    o: F64,
    t: F64,
    n: F64,
    u0: float,
    u1: float,
    depth: float,
) -> list[tuple[list[float], list[float], int]]:
    """Boxes ``(lo, hi, building index)`` of the buildings along one frontage.

    The front line (inner sidewalk edge) is at ``w = 0``; ``w`` grows into the block.
    """
    r = cfg.facade_relief
    nb = int(rng.integers(cfg.buildings_per_side[0], cfg.buildings_per_side[1] + 1))
    nb = max(1, nb)
    share = rng.uniform(0.6, 1.4, nb)
    edges = u0 + (u1 - u0) * np.concatenate([[0.0], np.cumsum(share) / share.sum()])
    boxes: list[tuple[list[float], list[float], int]] = []
    for i in range(nb):

        def add(
            u: tuple[float, float], w: tuple[float, float], z: tuple[float, float], i: int = i
        ) -> None:
            boxes.append((*_local_box(o, t, n, u, w, z), i))

        ua, ub = float(edges[i]), float(edges[i + 1])
        if i > 0 and ub - ua > 10.0 and rng.random() < 0.3:
            ua += rng.uniform(2.0, 5.0) * max(r, 0.3)  # gap to the previous building
        h = float(rng.uniform(*cfg.building_height_m))
        d = float(rng.uniform(0.6, 1.0) * depth)
        if r <= 0:
            add((ua, ub), (0.0, d), (0.0, h))
            continue
        s = float(rng.uniform(0.0, 2.0) * r)
        a = float(rng.uniform(0.5, 1.2) * r)
        d = max(d, s + a + 4.0)
        add((ua, ub), (s + a, d), (0.0, h))
        width = ub - ua
        # front layer [s, s + a]: a recessed doorway in one half, a recess in the other
        mid = ua + width / 2
        door_w = min(rng.uniform(1.4, 2.4), 0.4 * width)
        door_half = (ua, mid) if rng.random() < 0.5 else (mid, ub)
        dc = rng.uniform(
            door_half[0] + door_w / 2, max(door_half[1] - door_w / 2, door_half[0] + door_w / 2)
        )
        cuts = [(dc - door_w / 2, dc + door_w / 2, 2.6)]  # (start, end, z where it resumes)
        if rng.random() < 0.6 and width > 8.0:
            other = (mid, ub) if door_half[0] == ua else (ua, mid)
            rw = rng.uniform(0.5, 0.9) * (other[1] - other[0])
            rc = rng.uniform(other[0] + rw / 2, other[1] - rw / 2)
            resume = h if rng.random() < 0.5 else min(h, 3.6)  # full height or arcade
            cuts.append((rc - rw / 2, rc + rw / 2, resume))
        cuts.sort()
        cur = ua
        for c0, c1, resume in cuts:
            if c0 > cur:
                add((cur, c0), (s, s + a), (0.0, h))
            if resume < h:
                add((c0, c1), (s, s + a), (resume, h))
            cur = c1
        if cur < ub:
            add((cur, ub), (s, s + a), (0.0, h))
        # balconies: slab + parapet on every floor above the ground floor
        if rng.random() < 0.55 and h > 7.0:
            b = min(float(rng.uniform(0.8, 1.4) * r), s + cfg.sidewalk_width_m - 0.5)
            for _ in range(int(rng.integers(1, 3))):
                bw = rng.uniform(2.5, 3.5)
                if width < bw + 1.0:
                    break
                bc = rng.uniform(ua + bw / 2 + 0.5, ub - bw / 2 - 0.5)
                for fz in np.arange(3.0, h - 2.0, tex.FLOOR_HEIGHT_M)[:8]:
                    span = (bc - bw / 2, bc + bw / 2)
                    add(span, (s - b, s + a), (fz, fz + 0.15))
                    add(span, (s - b, s - b + 0.08), (fz + 0.15, fz + 1.0))
    return boxes


def _geometry_repr(cfg: CityConfig) -> str:
    """``repr(cfg)`` without ``texture_contrast``: the key of the city's random streams,
    so a texture-poor city has the same geometry and texture noise as its full-contrast
    twin (and the streams are those of the schema before the field existed)."""
    inner = ", ".join(
        f"{f.name}={getattr(cfg, f.name)!r}"
        for f in dataclasses.fields(cfg)
        if f.name != "texture_contrast"
    )
    return f"CityConfig({inner})"


def _seed_rng(seed: int, cfg: CityConfig) -> np.random.Generator:
    key = hashlib.sha256(f"({seed!r}, {_geometry_repr(cfg)})".encode()).digest()
    return np.random.default_rng(int.from_bytes(key[:8], "little"))


# ----------------------------------------------------------------------- openness


def _openness_fn(
    boxes_lo: F64,
    boxes_hi: F64,
    bounds: F64,
    zones: dict[str, F64],
    res_m: float = 4.0,
    n_az: int = 24,
    max_dist_m: float = 120.0,
    pad_m: float = 0.0,
) -> Callable[[F64], F64]:
    """Precompute a sky-openness grid from building boxes; return its bilinear lookup.

    The grid covers ``bounds``; the buildings' height map covers ``bounds`` widened by
    ``pad_m`` metres (a tile of a larger model sees the buildings around it).
    """
    hres = 1.0
    x0, y0 = bounds[0] - pad_m
    nxh = int(np.ceil((bounds[1, 0] + pad_m - x0) / hres)) + 1
    nyh = int(np.ceil((bounds[1, 1] + pad_m - y0) / hres)) + 1
    hmap = np.zeros((nyh, nxh))
    ix0 = np.clip(np.floor((boxes_lo[:, 0] - x0) / hres).astype(int), 0, nxh - 1)
    ix1 = np.clip(np.ceil((boxes_hi[:, 0] - x0) / hres).astype(int), 0, nxh - 1)
    iy0 = np.clip(np.floor((boxes_lo[:, 1] - y0) / hres).astype(int), 0, nyh - 1)
    iy1 = np.clip(np.ceil((boxes_hi[:, 1] - y0) / hres).astype(int), 0, nyh - 1)
    for a, b, c, d, z in zip(ix0, ix1, iy0, iy1, boxes_hi[:, 2], strict=True):
        sl = hmap[c : d + 1, a : b + 1]
        np.maximum(sl, z, out=sl)
    gx = np.arange(bounds[0, 0], bounds[1, 0] + res_m, res_m)
    gy = np.arange(bounds[0, 1], bounds[1, 1] + res_m, res_m)
    px, py = np.meshgrid(gx, gy)
    az = np.arange(n_az) * 2 * np.pi / n_az
    dists = np.arange(2.0, max_dist_m, 2.0)
    elev = np.zeros(px.shape + (n_az,))
    for k, a in enumerate(az):
        qx = px[..., None] + np.cos(a) * dists
        qy = py[..., None] + np.sin(a) * dists
        jx = np.clip(np.rint((qx - x0) / hres).astype(int), 0, nxh - 1)
        jy = np.clip(np.rint((qy - y0) / hres).astype(int), 0, nyh - 1)
        hz = hmap[jy, jx] - OPENNESS_EYE_M
        elev[..., k] = np.max(np.arctan2(np.maximum(hz, 0.0), dists), axis=-1)
    here = hmap[
        np.clip(np.rint((py - y0) / hres).astype(int), 0, nyh - 1),
        np.clip(np.rint((px - x0) / hres).astype(int), 0, nxh - 1),
    ]
    grid = 1.0 - elev.mean(axis=-1) / (np.pi / 2)
    grid[here > 0] = 0.0  # inside a building
    polys = [np.asarray(p) for p in zones.values()]

    def openness(xy: F64) -> F64:
        q = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        fx = np.clip((q[:, 0] - gx[0]) / res_m, 0, len(gx) - 1.000001)
        fy = np.clip((q[:, 1] - gy[0]) / res_m, 0, len(gy) - 1.000001)
        i, j = fx.astype(int), fy.astype(int)
        ax, ay = fx - i, fy - j
        v = (
            grid[j, i] * (1 - ax) * (1 - ay)
            + grid[j, i + 1] * ax * (1 - ay)
            + grid[j + 1, i] * (1 - ax) * ay
            + grid[j + 1, i + 1] * ax * ay
        )
        for p in polys:
            v = np.where(_in_rect(q, p), 0.0, v)
        return np.clip(v, 0.0, 1.0)

    return openness


def _in_rect(q: F64, poly: F64) -> NDArray[np.bool_]:
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    return np.all((q >= lo) & (q <= hi), axis=1)


# ----------------------------------------------------------------------- generator


def generate_city(cfg: CityConfig, seed: int) -> World:
    """Generate the procedural city.

    Args:
        cfg: generator parameters (sizes in metres, densities per 100 m of curb).
        seed: world seed; the same ``(cfg, seed)`` gives bit-identical meshes.

    Returns:
        The :class:`World`, with parts ``buildings_brick_*``, ``buildings_plaster_*``,
        ``roofs`` (BUILDING), ``road``, ``markings`` (ROAD), ``sidewalk`` (SIDEWALK),
        ``poles`` (POLE), ``tree_trunks``, ``tree_crowns`` (TREE), ``parked_cars``
        (PARKED_CAR) and, with a tunnel, ``tunnel`` (STRUCTURE) plus
        ``zones["tunnel"]``.
    """
    if cfg.blocks_x < 1 or cfg.blocks_y < 1:
        raise InvalidValueError("world.city.blocks_x and blocks_y must be >= 1")
    rng = _seed_rng(seed, cfg)
    trng = np.random.default_rng(rng.integers(2**63))
    streets, pitch = _street_graph(cfg)
    w, sw, bs = cfg.street_width_m, cfg.sidewalk_width_m, cfg.block_size_m
    half = w / 2
    depth = float(min(18.0, (bs - 2 * sw) / 2 - 1.0))
    margin = sw + depth + 8.0
    xmax, ymax = cfg.blocks_x * pitch, cfg.blocks_y * pitch
    bounds = np.array(
        [[-half - margin, -half - margin], [xmax + half + margin, ymax + half + margin]]
    )
    zh = SIDEWALK_HEIGHT_M

    # tunnel along the middle horizontal street
    tunnel: tuple[float, float, float] | None = None  # (x0, x1, y)
    zones: dict[str, F64] = {}
    if cfg.tunnel_length_m > 0:
        ty = (cfg.blocks_y // 2) * pitch if cfg.blocks_y > 1 else 0.0
        length = min(cfg.tunnel_length_m, xmax)
        tx0 = xmax / 2 - length / 2
        tunnel = (tx0, tx0 + length, ty)
        zones["tunnel"] = np.array(
            [
                [tx0, ty - half],
                [tx0 + length, ty - half],
                [tx0 + length, ty + half],
                [tx0, ty + half],
            ]
        )

    def in_tunnel_street(p: F64, along: F64) -> bool:
        if tunnel is None or abs(along[0]) < 0.5:
            return False
        return tunnel[0] - 5 <= p[0] <= tunnel[1] + 5 and abs(p[1] - tunnel[2]) < half + sw + 1

    # --- ground: road strips and raised blocks (curbs are their vertical sides)
    road = Soup()
    rl = np.array([[-half, j * pitch - half, 0.0] for j in range(cfg.blocks_y + 1)])
    rh = np.array([[xmax + half, j * pitch + half, 0.0] for j in range(cfg.blocks_y + 1)])
    vl_a = np.array(
        [
            [i * pitch - half, j * pitch + half, 0.0]
            for i in range(cfg.blocks_x + 1)
            for j in range(cfg.blocks_y)
        ]
    )
    vh_a = np.array(
        [
            [i * pitch + half, (j + 1) * pitch - half, 0.0]
            for i in range(cfg.blocks_x + 1)
            for j in range(cfg.blocks_y)
        ]
    )
    lo_r, hi_r = np.concatenate([rl, vl_a]), np.concatenate([rh, vh_a])
    quads = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], dtype=np.float64)
    rt = np.zeros((len(lo_r), 2, 3, 3))
    rt[..., :2] = lo_r[:, None, None, :2] + quads[None] * (hi_r - lo_r)[:, None, None, :2]
    rt = rt.reshape(-1, 3, 3)
    road.add(rt, planar_uv(rt, np.tile([0.0, 0.0, 1.0], (len(rt), 1)), tex.ASPHALT_TILE_M))

    side = Soup()
    blo, bhi = [], []
    for j in range(cfg.blocks_y):
        for i in range(cfg.blocks_x):
            blo.append([i * pitch + half, j * pitch + half, 0.0])
            bhi.append([(i + 1) * pitch - half, (j + 1) * pitch - half, zh])
    # outer band (left, right, bottom, top)
    b0, b1 = bounds
    blo += [[b0[0], b0[1], 0], [xmax + half, b0[1], 0], [-half, b0[1], 0], [-half, ymax + half, 0]]
    bhi += [
        [-half, b1[1], zh],
        [b1[0], b1[1], zh],
        [xmax + half, -half, zh],
        [xmax + half, b1[1], zh],
    ]
    t_, n_ = boxes_to_soup(np.array(blo), np.array(bhi))
    side.add(t_, planar_uv(t_, n_, tex.SIDEWALK_TILE_M))

    # --- markings: dashed centre lines and zebra crossings
    marks_lo, marks_hi = [], []
    for a, b in streets.edges:
        pa, pb = streets.nodes_xy[a], streets.nodes_xy[b]
        d = (pb - pa) / np.linalg.norm(pb - pa)
        nrm = np.array([-d[1], d[0]])
        length = float(np.linalg.norm(pb - pa))
        for s0 in np.arange(half + 6.0, length - half - 6.0, 9.0):
            c0 = pa + d * s0 - nrm * 0.06
            c1 = pa + d * (s0 + 3.0) + nrm * 0.06
            marks_lo.append([*np.minimum(c0, c1), 0.0])
            marks_hi.append([*np.maximum(c0, c1), MARKING_HEIGHT_M])
        for s0, sgn in ((half + 0.5, 1.0), (length - half - 0.5, -1.0)):
            for q in np.arange(-half + 1.0, half - 0.9, 1.0):
                c0 = pa + d * s0 + nrm * q
                c1 = pa + d * (s0 + sgn * 3.0) + nrm * (q + 0.5)
                marks_lo.append([*np.minimum(c0, c1), 0.0])
                marks_hi.append([*np.maximum(c0, c1), MARKING_HEIGHT_M])
    marks = Soup()
    t_, _ = boxes_to_soup(np.array(marks_lo), np.array(marks_hi))
    marks.add(t_, colours=noisy_colours(rng, len(t_), np.array([228.0, 228.0, 220.0]), 12.0))

    # --- buildings
    n_var = 3
    b_soups = {f"buildings_{k}_{v}": Soup() for k in ("brick", "plaster") for v in range(n_var)}
    roofs = Soup()
    all_lo, all_hi = [], []
    curbs = _curb_segments(streets)
    for start, along, out, length, _e in curbs:
        o = start + out * sw  # front line at the inner sidewalk edge
        n3 = np.array([*out])
        is_vertical = abs(along[0]) < 0.5
        u0, u1 = (sw + depth, length - sw - depth) if is_vertical else (sw, length - sw)
        if u1 - u0 < 6.0:
            continue
        boxes = _building_boxes(rng, cfg, o, along, n3, u0, u1, depth)
        lo, hi = np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])
        bid = np.array([b[2] for b in boxes])
        all_lo.append(lo)
        all_hi.append(hi)
        t_, n_ = boxes_to_soup(lo, hi)
        per = len(t_) // len(lo)
        # one facade variant per building, shared by all of that building's boxes
        variant = rng.integers(0, 2 * n_var, int(bid.max()) + 1)
        var_of = np.repeat(variant[bid], per)
        top = n_[:, 2] > 0.5
        roofs.add(t_[top], planar_uv(t_[top], n_[top], tex.CONCRETE_TILE_M))
        for vi in range(2 * n_var):
            m = (var_of == vi) & ~top
            if m.any():
                name = f"buildings_{'brick' if vi < n_var else 'plaster'}_{vi % n_var}"
                b_soups[name].add(t_[m], planar_uv(t_[m], n_[m], tex.FACADE_TILE_M))

    # --- street furniture along the curbs
    pole_off, tree_off, car_off = [], [], []
    car_dirs = []
    for start, along, out, length, _e in curbs:
        for spacing, lat, dest, lim in (
            (100.0 / max(cfg.poles_per_100m, 1e-9), 0.5, pole_off, 1.0),
            (100.0 / max(cfg.trees_per_100m, 1e-9), 1.3, tree_off, 2.0),
            (100.0 / max(cfg.parked_cars_per_100m, 1e-9), -PARKED_CAR_CURB_OFFSET_M, car_off, 8.0),
        ):
            if spacing > 1e8:
                continue
            phase = rng.uniform(0.0, spacing)
            us = np.arange(lim + phase * (0.5 if dest is tree_off else 1.0), length - lim, spacing)
            us = us + rng.uniform(-0.15, 0.15, len(us)) * spacing
            us = us[(us > lim) & (us < length - lim)]
            for u in us:
                p = start + along * u + out * lat
                if in_tunnel_street(p, along):
                    continue
                dest.append(p)
                if dest is car_off:
                    car_dirs.append(along * (1 if rng.random() < 0.8 else -1))
    poles = Soup()
    if pole_off:
        po = np.array([[x, y, zh] for x, y in pole_off])
        cyl = trimesh.creation.cylinder(radius=POLE_RADIUS_M, height=POLE_HEIGHT_M, sections=8)
        cyl.apply_translation([0, 0, POLE_HEIGHT_M / 2])
        t_, _ = template_soup(cyl, po)
        poles.add(t_, colours=noisy_colours(rng, len(t_), np.array([95.0, 98.0, 100.0]), 18.0))
    trunks, crowns = Soup(), Soup()
    if tree_off:
        to = np.array([[x, y, zh] for x, y in tree_off])
        nt = len(to)
        th = rng.uniform(2.5, 3.5, nt)
        cyl = trimesh.creation.cylinder(radius=0.18, height=1.0, sections=6)
        cyl.apply_translation([0, 0, 0.5])
        t_, n_ = template_soup(cyl, to, np.stack([np.ones(nt), np.ones(nt), th + 0.8], 1))
        trunks.add(t_, planar_uv(t_, n_, tex.BARK_TILE_M))
        ico = trimesh.creation.icosphere(subdivisions=1)
        radii = rng.uniform(1.5, 2.5, (nt, 1)) * np.array([[1.0, 1.0, 1.1]])
        radii = radii * rng.uniform(0.85, 1.15, (nt, 3))
        centres = to + np.stack([np.zeros(nt), np.zeros(nt), th + 0.7 * radii[:, 2]], 1)
        verts = ico.vertices[None] * (1.0 + rng.uniform(-0.18, 0.18, (nt, len(ico.vertices), 1)))
        verts = verts * radii[:, None, :] + centres[:, None, :]
        t_ = verts[:, ico.faces].reshape(-1, 3, 3)
        crowns.add(t_, planar_uv(t_, _normals(t_), tex.FOLIAGE_TILE_M))
    cars = Soup()
    clo, chi, ckind = car_boxes(*CAR_SIZE_M)
    for p, d in zip(car_off, car_dirs, strict=True):
        yaw = np.arctan2(d[1], d[0])
        c, s = np.rint(np.cos(yaw)), np.rint(np.sin(yaw))
        rot = np.array([[c, -s], [s, c]])
        a = clo[:, :2] @ rot.T
        b = chi[:, :2] @ rot.T
        lo = np.concatenate([np.minimum(a, b) + p, clo[:, 2:]], 1)
        hi = np.concatenate([np.maximum(a, b) + p, chi[:, 2:]], 1)
        cell = tex.PAINT_CELLS[int(rng.integers(len(tex.PAINT_CELLS)))]
        t_, uv = car_soup(lo, hi, ckind, cell, rng)
        cars.add(t_, uv)

    # --- tunnel
    tun = Soup()
    if tunnel is not None:
        tx0, tx1, ty = tunnel
        tlo, thi = [[tx0, ty - half, TUNNEL_HEIGHT_M]], [[tx1, ty + half, TUNNEL_HEIGHT_M + 0.5]]
        cuts = [(i * pitch - half, i * pitch + half) for i in range(cfg.blocks_x + 1)]
        for yy in (ty - half, ty + half - 0.3):
            cur = tx0
            for c0, c1 in [*cuts, (tx1, tx1)]:
                if c1 < cur:
                    continue
                if min(c0, tx1) > cur:
                    tlo.append([cur, yy, 0.0])
                    thi.append([min(c0, tx1), yy + 0.3, TUNNEL_HEIGHT_M])
                cur = max(cur, c1)
                if cur >= tx1:
                    break
        tlo_a, thi_a = np.array(tlo), np.array(thi)
        t_, n_ = boxes_to_soup(tlo_a, thi_a, bottom=True)
        tun.add(t_, planar_uv(t_, n_, tex.CONCRETE_TILE_M))
        all_lo.append(tlo_a)
        all_hi.append(thi_a)

    # --- parts
    parts = [
        MeshPart("road", Label.ROAD, road.mesh(tex.asphalt(trng))),
        MeshPart("markings", Label.ROAD, marks.mesh()),
        MeshPart("sidewalk", Label.SIDEWALK, side.mesh(tex.sidewalk(trng))),
    ]
    for name, soup in b_soups.items():
        tint_rng = np.random.default_rng(trng.integers(2**63))
        img = tex.brick_facade(tint_rng) if "brick" in name else tex.plaster_facade(tint_rng)
        if len(soup):
            parts.append(MeshPart(name, Label.BUILDING, soup.mesh(img)))
    if len(roofs):
        roof_img = tex.concrete(trng, lights=False)
        parts.append(MeshPart("roofs", Label.BUILDING, roofs.mesh(roof_img)))
    if len(poles):
        parts.append(MeshPart("poles", Label.POLE, poles.mesh()))
    if len(trunks):
        parts.append(MeshPart("tree_trunks", Label.TREE, trunks.mesh(tex.bark(trng))))
        parts.append(MeshPart("tree_crowns", Label.TREE, crowns.mesh(tex.foliage(trng))))
    if len(cars):
        atlas = tex.car_paint_atlas(trng)
        parts.append(MeshPart("parked_cars", Label.PARKED_CAR, cars.mesh(atlas)))
    if len(tun):
        parts.append(MeshPart("tunnel", Label.STRUCTURE, tun.mesh(tex.concrete(trng))))
    if cfg.texture_contrast != 1.0:
        parts = [_flattened(p, cfg.texture_contrast) for p in parts]

    openness = _openness_fn(np.concatenate(all_lo), np.concatenate(all_hi), bounds, zones)
    return World(
        parts=tuple(parts),
        streets=streets,
        zones=zones,
        bounds_xy=bounds,
        sky_openness=openness,
        name=f"procedural city seed={seed} {_geometry_repr(cfg)}"
        + ("" if cfg.texture_contrast == 1.0 else f" texture_contrast={cfg.texture_contrast}"),
    )
