"""CityJSON city models (versions 1.0, 1.1, 2.0) as triangles in a local metric frame.

:func:`load_cityjson` reads a CityJSON file and returns a :class:`CityModel`: per city
object the triangles of one level of detail, moved into the project's local ENU frame,
with the object's semantic :class:`~stereoloc_gym.world.types.Label`. Turning the model
into a textured :class:`~stereoloc_gym.world.types.World` is
:func:`stereoloc_gym.world.city_model.city_world`.

What is read:

- ``vertices``: integers with a ``transform`` (``scale``, ``translate``; optional in 1.0,
  mandatory from 1.1), or plain coordinates in 1.0 files without one.
- Geometry types ``MultiSurface`` and ``CompositeSurface`` (boundaries: surface, ring,
  index), ``Solid`` (shell, surface, ring, index), ``MultiSolid`` and
  ``CompositeSolid`` (solid, shell, surface, ring, index). Other types (e.g.
  ``GeometryInstance``, ``MultiPoint``, ``MultiLineString``) are skipped with a
  ``UserWarning`` naming file, object and type.
- Levels of detail: by default the highest LoD each object has (LoD strings compare
  as numbers, ``"2.2" > "2" > "1.3" > "1"``); ``lod="1"`` keeps the geometries whose LoD
  is ``"1"`` or ``"1.x"``, ``lod="1.2"`` exactly ``"1.2"``; objects without it are left out.
- Surfaces with holes: each surface (outer ring, then holes) is projected onto the
  best-fit plane of its outer ring and triangulated with earcut; triangles keep the
  outer ring's orientation. Degenerate rings (fewer than 3 distinct points, or no area)
  are dropped with one ``UserWarning`` per object naming it.
- ``CityObjects`` types: see :data:`TYPE_LABELS`. Unknown types (extension types
  ``+Foo`` included) are skipped with a ``UserWarning``; objects without geometry (e.g.
  a ``Building`` whose geometry lives in its ``BuildingPart`` children, or a
  ``CityObjectGroup``) contribute nothing.
- ``metadata.referenceSystem``: an EPSG URL or URN (``.../EPSG/0/7415``,
  ``urn:ogc:def:crs:EPSG::7415``). Projected metric CRSs (e.g. EPSG:7415, 28992, UTM)
  only need a translation into the local frame. Geographic CRSs (degrees, e.g.
  EPSG:4326, 4979; pyproj decides) are reprojected with pyproj to a local transverse
  Mercator about the model (vertex ``x`` is the longitude, ``y`` the latitude, ``z``
  the height in metres); the projection is kept in :attr:`CityModel.local_projection`.
- Sanity of the extent: a model wider than :data:`MAX_EXTENT_M` (or taller than
  :data:`MAX_HEIGHT_RANGE_M`) is refused before anything is allocated, naming
  ``transform.scale`` where the file has one (a scale in the wrong unit).
- A model without a single building is read (e.g. roads and terrain alone) with a
  ``UserWarning`` naming the file.

The local frame: x east, y north, z up, metres; ``local = crs - origin`` (projected
CRSs) or ``local = tmerc(lon, lat) - origin`` (geographic ones). With
``origin="centre"`` the origin is the centre of the xy extent of the kept vertices,
rounded to the metre, with ``z = 0`` so heights stay those of the file (NAP for Dutch
data, 400 m and more for Swiss data: the env's pose box follows the map's heights).
The origin is stored in :attr:`CityModel.origin_crs` (longitude, latitude, height for
geographic CRSs) and :meth:`CityModel.frame_metadata`.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mapbox_earcut
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError, MissingFileError, StereoLocError
from stereoloc_gym.world.types import Label

F64 = NDArray[np.float64]

SUPPORTED_VERSIONS = ("1.0", "1.1", "2.0")

#: CityObject type -> label. Types not listed are skipped with a warning.
TYPE_LABELS: dict[str, Label] = {
    "Building": Label.BUILDING,
    "BuildingPart": Label.BUILDING,
    "BuildingInstallation": Label.BUILDING,
    "BuildingConstructiveElement": Label.BUILDING,
    "Road": Label.ROAD,
    "TransportSquare": Label.ROAD,
    "Railway": Label.ROAD,
    "Waterway": Label.WATER,
    "WaterBody": Label.WATER,
    "PlantCover": Label.VEGETATION,
    "SolitaryVegetationObject": Label.TREE,
    "LandUse": Label.TERRAIN,
    "TINRelief": Label.TERRAIN,
    "Bridge": Label.STRUCTURE,
    "BridgePart": Label.STRUCTURE,
    "BridgeInstallation": Label.STRUCTURE,
    "BridgeConstructiveElement": Label.STRUCTURE,
    "BridgeConstructionElement": Label.STRUCTURE,
    "Tunnel": Label.STRUCTURE,
    "TunnelPart": Label.STRUCTURE,
    "TunnelInstallation": Label.STRUCTURE,
    "TunnelConstructiveElement": Label.STRUCTURE,
    "OtherConstruction": Label.STRUCTURE,
    "CityFurniture": Label.STRUCTURE,
    "GenericCityObject": Label.STRUCTURE,
}

#: Boundary nesting depth (number of list levels above the vertex indices) per type.
GEOMETRY_DEPTH: dict[str, int] = {
    "MultiSurface": 3,
    "CompositeSurface": 3,
    "Solid": 4,
    "MultiSolid": 5,
    "CompositeSolid": 5,
}

#: Largest horizontal extent of a model (either axis), metres.
MAX_EXTENT_M = 200_000.0
#: Largest range of heights in a model, metres.
MAX_HEIGHT_RANGE_M = 20_000.0

_EPSG_RE = re.compile(r"EPSG(?:/\d+/|::?)(\d+)\s*$", re.IGNORECASE)


class CityJSONError(StereoLocError, ValueError):
    """A CityJSON file is malformed or unusable; the message names the file and object."""


@dataclass(frozen=True)
class CityObjectMesh:
    """The triangles of one city object at one level of detail.

    Attributes:
        object_id: the key of the object in ``CityObjects``.
        object_type: its CityJSON type, e.g. ``"Building"``.
        label: the project's semantic class (:data:`TYPE_LABELS`).
        lod: the level of detail the triangles come from, e.g. ``"1"`` or ``"2.2"``.
        triangles: ``(F, 3, 3) float64`` triangles in the local frame, metres.
    """

    object_id: str
    object_type: str
    label: Label
    lod: str
    triangles: F64


@dataclass(frozen=True)
class CityModel:
    """A city model in the local metric frame.

    Attributes:
        objects: the objects with triangles, in file order.
        origin_crs: ``(3,) float64`` the local frame's origin in CRS coordinates.
        epsg: EPSG code of ``metadata.referenceSystem`` (``None`` if the file has none).
        version: the file's CityJSON version.
        source: the file path.
        geographic: whether the file's CRS is geographic (degrees, reprojected).
        local_projection: the PROJ string of the local transverse Mercator the
            vertices were reprojected with (geographic CRSs), else ``""``.
    """

    objects: tuple[CityObjectMesh, ...]
    origin_crs: F64
    epsg: int | None
    version: str
    source: str
    geographic: bool = False
    local_projection: str = ""

    def frame_metadata(self) -> dict[str, object]:
        """Where the local frame stands: CRS, origin (easting/northing/height, or
        latitude/longitude/height for geographic CRSs) and the local projection."""
        o = [float(v) for v in self.origin_crs]
        meta: dict[str, object] = {"crs": f"EPSG:{self.epsg}" if self.epsg else "unknown"}
        if self.geographic:
            meta.update(
                origin_lon_deg=o[0],
                origin_lat_deg=o[1],
                origin_h_m=o[2],
                local_projection=self.local_projection,
            )
        else:
            meta.update(origin_easting_m=o[0], origin_northing_m=o[1], origin_h_m=o[2])
        return meta

    def count(self, object_type: str) -> int:
        """Number of objects of one CityJSON type that have triangles."""
        return sum(o.object_type == object_type for o in self.objects)

    def bounds(self) -> F64:
        """``(2, 3) float64`` ``[min, max]`` of all triangles, local frame, metres."""
        allv = np.concatenate([o.triangles.reshape(-1, 3) for o in self.objects])
        return np.stack([allv.min(axis=0), allv.max(axis=0)])


def _lod_key(lod: str) -> tuple[int, ...]:
    try:
        return tuple(int(p) for p in str(lod).split("."))
    except ValueError:
        return (-1,)


def _lod_matches(lod: str, wanted: str) -> bool:
    if "." in wanted:
        return str(lod) == wanted
    return str(lod).split(".")[0] == wanted


def parse_epsg(reference_system: str) -> int:
    """The EPSG code of a CityJSON ``referenceSystem`` string.

    Args:
        reference_system: e.g. ``"https://www.opengis.net/def/crs/EPSG/0/7415"`` (1.1,
            2.0) or ``"urn:ogc:def:crs:EPSG::7415"`` (1.0).

    Returns:
        The code, e.g. ``7415``.

    Raises:
        ValueError: the string names no EPSG code.
    """
    m = _EPSG_RE.search(str(reference_system))
    if m is None:
        raise InvalidValueError(f"not an EPSG reference system: {reference_system!r}")
    return int(m.group(1))


def _check_extent(out: F64, where: str, tr: dict[str, Any] | None, geographic: bool) -> None:
    """Refuse absurd extents (before any raster is sized from them), naming the field."""
    if geographic:
        lon, lat = out[:, 0], out[:, 1]
        if np.abs(lon).max() > 180.0 or np.abs(lat).max() > 90.0:
            field = "transform.scale" if tr is not None else "vertices"
            raise CityJSONError(
                f"{where}: field {field!r} gives coordinates outside longitude [-180, 180] "
                "and latitude [-90, 90] degrees (vertex x is the longitude, y the latitude)"
            )
        return
    ext = np.ptp(out, axis=0)
    if ext[:2].max() <= MAX_EXTENT_M and ext[2] <= MAX_HEIGHT_RANGE_M:
        return
    what = (
        f"a model {ext[0] / 1000:.4g} km x {ext[1] / 1000:.4g} km wide and "
        f"{ext[2] / 1000:.4g} km tall (limits: {MAX_EXTENT_M / 1000:g} km wide, "
        f"{MAX_HEIGHT_RANGE_M / 1000:g} km tall)"
    )
    if tr is not None:
        raise CityJSONError(
            f"{where}: field 'transform.scale' = {list(tr['scale'])} makes {what}; "
            "CityJSON scales are metres per integer unit (typically 0.001)"
        )
    raise CityJSONError(f"{where}: field 'vertices' spans {what}")


def _vertices(doc: dict[str, Any], where: str, geographic: bool = False) -> F64:
    raw = doc.get("vertices")
    if not isinstance(raw, list) or not raw:
        raise CityJSONError(f"{where}: 'vertices' must be a non-empty list")
    try:
        v = np.asarray(raw, dtype=np.float64)
    except (ValueError, TypeError):
        raise CityJSONError(f"{where}: 'vertices' must be a list of [x, y, z]") from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise CityJSONError(f"{where}: 'vertices' must be a list of [x, y, z], got {v.shape}")
    tr = doc.get("transform")
    if tr is None:
        if doc["version"] != "1.0":
            raise CityJSONError(f"{where}: 'transform' is required in CityJSON {doc['version']}")
        out = v
    else:
        try:
            scale = np.asarray(tr["scale"], dtype=np.float64).reshape(3)
            translate = np.asarray(tr["translate"], dtype=np.float64).reshape(3)
        except (KeyError, ValueError, TypeError):
            raise CityJSONError(
                f"{where}: 'transform' needs 'scale' and 'translate' of 3 numbers each"
            ) from None
        if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise CityJSONError(
                f"{where}: field 'transform.scale' must be 3 positive numbers, got {scale.tolist()}"
            )
        out = v * scale + translate
    if not np.all(np.isfinite(out)):
        raise CityJSONError(f"{where}: 'vertices' has non-finite coordinates")
    _check_extent(out, where, tr, geographic)
    return out


def _is_geographic(code: int, path: Path) -> bool:
    """Whether EPSG ``code`` is a geographic (degree-valued) CRS, by pyproj."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        crs = CRS.from_epsg(code)
    except CRSError:
        raise CityJSONError(
            f"{path}: metadata.referenceSystem is EPSG:{code}, which PROJ does not know"
        ) from None
    return bool(crs.is_geographic)


def local_tmerc(lon0_deg: float, lat0_deg: float, a_m: float, rf: float) -> str:
    """The PROJ string of the local transverse Mercator about a point.

    Args:
        lon0_deg, lat0_deg: the point (the local frame's origin), degrees.
        a_m, rf: the ellipsoid's semi-major axis (metres) and inverse flattening
            (those of the file's CRS, so that no datum shift is applied).

    Returns:
        ``+proj=tmerc ...``: scale 1, false easting and northing 0 (x east, y north,
        metres from the point).
    """
    return (
        f"+proj=tmerc +lat_0={lat0_deg:.9f} +lon_0={lon0_deg:.9f} +k=1 +x_0=0 +y_0=0 "
        f"+a={a_m:.4f} +rf={rf:.9f} +units=m +no_defs"
    )


def _reproject(verts: F64, code: int, origin_lonlat: F64) -> tuple[F64, str]:
    """``(N, 3)`` lon/lat (degrees)/h (metres) vertices to the local transverse Mercator
    about ``origin_lonlat``; heights are kept. Returns the vertices and the projection."""
    from pyproj import CRS, Proj

    ell = CRS.from_epsg(code).ellipsoid
    rf = ell.inverse_flattening if ell.inverse_flattening else 1e12
    proj = local_tmerc(float(origin_lonlat[0]), float(origin_lonlat[1]), ell.semi_major_metre, rf)
    x, y = Proj(proj)(verts[:, 0], verts[:, 1])
    return np.stack([np.asarray(x), np.asarray(y), verts[:, 2]], axis=1), proj


def _surfaces(boundaries: Any, depth: int, where: str) -> list[list[list[int]]]:
    """Flatten a boundaries array of nesting ``depth`` into surfaces (lists of rings)."""

    def fail(msg: str) -> CityJSONError:
        return CityJSONError(f"{where}: malformed boundaries: {msg}")

    def is_ring(x: Any) -> bool:
        return isinstance(x, list) and all(
            isinstance(i, int) and not isinstance(i, bool) for i in x
        )

    out: list[list[list[int]]] = []

    def walk(node: Any, level: int) -> None:
        if not isinstance(node, list):
            raise fail(f"expected a list at nesting level {depth - level}, got {node!r:.40}")
        if level == 2:  # a surface: a list of rings
            if not node:
                raise fail("empty surface")
            for ring in node:
                if not is_ring(ring):
                    raise fail(f"expected a ring of vertex indices, got {ring!r:.40}")
            out.append(node)
            return
        for child in node:
            walk(child, level - 1)

    walk(boundaries, depth)
    return out


def _plane_basis(pts: F64) -> tuple[F64, F64, float]:
    """Best-fit plane of a ring: (centroid, (2, 3) in-plane axes, area share)."""
    c = pts.mean(axis=0)
    _, s, vt = np.linalg.svd(pts - c, full_matrices=False)
    flat = float(s[1] / max(s[0], 1e-12)) if len(s) > 1 else 0.0
    return c, vt[:2], flat


def _newell(pts: F64) -> F64:
    nxt = np.roll(pts, -1, axis=0)
    return np.array(
        [
            np.sum((pts[:, 1] - nxt[:, 1]) * (pts[:, 2] + nxt[:, 2])),
            np.sum((pts[:, 2] - nxt[:, 2]) * (pts[:, 0] + nxt[:, 0])),
            np.sum((pts[:, 0] - nxt[:, 0]) * (pts[:, 1] + nxt[:, 1])),
        ]
    )


def _clean_ring(idx: list[int], verts: F64) -> F64:
    pts = verts[np.asarray(idx, dtype=np.int64)]
    if len(pts) > 1 and np.all(np.abs(pts[0] - pts[-1]) <= 1e-9):
        pts = pts[:-1]
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 1e-9, axis=1)
    return pts[keep]


def triangulate_surface(rings: Sequence[F64]) -> F64 | None:
    """Triangulate one planar surface with holes.

    Args:
        rings: ``(K_i, 3) float64`` rings, the outer one first, then the holes, metres;
            consecutive duplicates and a repeated closing point are allowed.

    Returns:
        ``(F, 3, 3) float64`` triangles oriented like the outer ring (Newell normal),
        or ``None`` when the outer ring is degenerate (under 3 distinct points or no
        area). Degenerate holes are left out.
    """
    outer = rings[0]
    if len(outer) < 3:
        return None
    normal = _newell(outer)
    if np.linalg.norm(normal) < 1e-9:
        return None
    if len(outer) == 3 and len(rings) == 1:
        return outer[None].copy()
    c, axes, flat = _plane_basis(outer)
    if flat < 1e-6:
        return None
    keep = [outer] + [h for h in rings[1:] if len(h) >= 3 and np.linalg.norm(_newell(h)) > 1e-9]
    pts3 = np.concatenate(keep)
    pts2 = (pts3 - c) @ axes.T
    ends = np.cumsum([len(r) for r in keep]).astype(np.uint32)
    tri = np.asarray(mapbox_earcut.triangulate_float64(pts2, ends), dtype=np.int64)
    if tri.size == 0:
        return None
    tris = pts3[tri.reshape(-1, 3)]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    flip = n @ normal < 0
    tris[flip] = tris[flip][:, ::-1]
    return tris


def _pick_geometries(geoms: list[Any], lod: str | None, where: str) -> list[dict[str, Any]]:
    if not isinstance(geoms, list):
        raise CityJSONError(f"{where}: 'geometry' must be a list")
    for i, g in enumerate(geoms):
        if not isinstance(g, dict) or "type" not in g:
            raise CityJSONError(f"{where}: geometry {i} must be an object with a 'type'")
    with_lod = [g for g in geoms if "lod" in g]
    if lod is not None:
        return [g for g in with_lod if _lod_matches(str(g["lod"]), lod)]
    if not with_lod:
        return list(geoms)
    best = max(_lod_key(str(g["lod"])) for g in with_lod)
    return [g for g in with_lod if _lod_key(str(g["lod"])) == best]


def _object_triangles(
    oid: str, obj: dict[str, Any], verts: F64, lod: str | None, file: str
) -> tuple[F64 | None, str]:
    """Triangles (CRS frame) and LoD of one object; warns on skipped parts."""
    where = f"{file}: object {oid!r}"
    tris: list[F64] = []
    dropped = 0
    used_lod = ""
    for g in _pick_geometries(obj.get("geometry", []), lod, where):
        gtype = g["type"]
        if gtype not in GEOMETRY_DEPTH:
            warnings.warn(
                f"{file}: object {oid!r}: geometry type {gtype!r} is not supported; skipped",
                UserWarning,
                stacklevel=4,
            )
            continue
        if "boundaries" not in g:
            raise CityJSONError(f"{where}: {gtype} geometry has no 'boundaries'")
        for surface in _surfaces(g["boundaries"], GEOMETRY_DEPTH[gtype], f"{where} ({gtype})"):
            for ring in surface:
                bad = [i for i in ring if not 0 <= i < len(verts)]
                if bad:
                    raise CityJSONError(
                        f"{where} ({gtype}): malformed boundaries: vertex index {bad[0]} out "
                        f"of range (the file has {len(verts)} vertices)"
                    )
            t = triangulate_surface([_clean_ring(r, verts) for r in surface])
            if t is None:
                dropped += 1
            else:
                tris.append(t)
        used_lod = str(g.get("lod", ""))
    if dropped:
        warnings.warn(
            f"{file}: object {oid!r}: {dropped} degenerate surface(s) (under 3 distinct "
            "points or no area) left out",
            UserWarning,
            stacklevel=3,
        )
    return (np.concatenate(tris) if tris else None), used_lod


def _read_doc(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise MissingFileError(f"CityJSON file {str(path)!r} does not exist")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise CityJSONError(f"{path}: not valid JSON: {exc}") from None
    except OSError as exc:
        raise CityJSONError(f"{path}: cannot be read: {exc.strerror or exc}") from exc
    if not isinstance(doc, dict) or doc.get("type") != "CityJSON":
        raise CityJSONError(f"{path}: not a CityJSON file (field 'type' must be 'CityJSON')")
    version = str(doc.get("version", ""))
    major_minor = ".".join(version.split(".")[:2])
    if major_minor not in SUPPORTED_VERSIONS:
        raise CityJSONError(
            f"{path}: field 'version' is {version!r}; supported: {', '.join(SUPPORTED_VERSIONS)}"
        )
    doc["version"] = major_minor
    if not isinstance(doc.get("CityObjects"), dict):
        raise CityJSONError(f"{path}: field 'CityObjects' must be an object")
    return doc


def _epsg(doc: dict[str, Any], path: Path) -> int | None:
    meta = doc.get("metadata") or {}
    if not isinstance(meta, dict):
        raise CityJSONError(f"{path}: field 'metadata' must be an object")
    ref = meta.get("referenceSystem")
    if ref is None:
        warnings.warn(
            f"{path}: no metadata.referenceSystem; coordinates are taken as metres",
            UserWarning,
            stacklevel=3,
        )
        return None
    try:
        code = parse_epsg(ref)
    except ValueError as exc:
        raise CityJSONError(f"{path}: metadata.referenceSystem: {exc}") from None
    return code


def load_cityjson(
    path: str | Path,
    *,
    lod: str | None = None,
    origin: str | Sequence[float] = "centre",
) -> CityModel:
    """Read a CityJSON file into a :class:`CityModel` in a local metric frame.

    Args:
        path: a ``.json`` / ``.city.json`` CityJSON 1.0, 1.1 or 2.0 file.
        lod: the level of detail to keep (``"1"``, ``"2"``, ``"1.2"``, ...); ``None``
            keeps each object's highest.
        origin: ``"centre"`` (centre of the kept vertices' xy extent rounded to the
            metre, ``z = 0``; for geographic CRSs the centre of all vertices' lon/lat
            extent rounded to 1e-7 degrees) or ``(x, y, z)`` in CRS coordinates
            (``(lon, lat, h)`` for geographic CRSs).

    Returns:
        The model; triangles are ``crs - origin`` (x east, y north, z up, metres), or
        the local transverse Mercator about the origin minus its height.

    Raises:
        MissingFileError: the file does not exist (a ``FileNotFoundError``).
        CityJSONError: unreadable, not JSON, not CityJSON, an unsupported version, an
            EPSG code PROJ does not know, malformed metadata, vertices, transform or
            boundaries (naming file and object id), an extent over
            :data:`MAX_EXTENT_M` (naming ``transform.scale``), or no object with usable
            triangles.

    Warns:
        UserWarning: the model has no buildings (naming the file), no
            ``referenceSystem``, skipped types or degenerate surfaces.
    """
    path = Path(path)
    doc = _read_doc(path)
    epsg = _epsg(doc, path)
    geographic = epsg is not None and _is_geographic(epsg, path)
    verts = _vertices(doc, str(path), geographic)
    if isinstance(origin, str) and origin != "centre":
        raise InvalidValueError(f"origin must be 'centre' or (x, y, z), got {origin!r}")
    projection = ""
    if geographic:
        assert epsg is not None
        if isinstance(origin, str):  # the centre of the lon/lat extent, about 1 cm
            mid = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
            org = np.array([np.round(mid[0], 7), np.round(mid[1], 7), 0.0])
        else:
            org = np.asarray(origin, dtype=np.float64).reshape(3)
        verts, projection = _reproject(verts, epsg, org[:2])
        _check_extent(verts, str(path), doc.get("transform"), False)
        verts[:, 2] -= org[2]  # the projection is centred on the origin already
    objects: list[tuple[str, str, Label, str, F64]] = []
    for oid, obj in doc["CityObjects"].items():
        if not isinstance(obj, dict) or "type" not in obj:
            raise CityJSONError(f"{path}: object {oid!r} must be an object with a 'type'")
        otype = str(obj["type"])
        if otype == "CityObjectGroup":
            continue
        if otype not in TYPE_LABELS:
            if obj.get("geometry"):
                warnings.warn(
                    f"{path}: object {oid!r}: CityObject type {otype!r} is not supported; skipped",
                    UserWarning,
                    stacklevel=2,
                )
            continue
        tris, used = _object_triangles(oid, obj, verts, lod, str(path))
        if tris is not None:
            objects.append((oid, otype, TYPE_LABELS[otype], used, tris))
    if not objects:
        wanted = f" at LoD {lod}" if lod is not None else ""
        raise CityJSONError(f"{path}: no city object with usable surfaces{wanted}")
    if not any(lab == Label.BUILDING for _, _, lab, _, _ in objects):
        wanted = f" at LoD {lod}" if lod is not None else ""
        warnings.warn(
            f"{path}: the model has no buildings{wanted}; its world is made of "
            f"{', '.join(sorted({t for _, t, *_ in objects}))} alone",
            UserWarning,
            stacklevel=2,
        )
    if geographic:
        shift = np.zeros(3)
    elif isinstance(origin, str):
        allv = np.concatenate([t.reshape(-1, 3) for *_, t in objects])
        mid = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
        org = shift = np.array([np.round(mid[0]), np.round(mid[1]), 0.0])
    else:
        org = shift = np.asarray(origin, dtype=np.float64).reshape(3)
    return CityModel(
        objects=tuple(CityObjectMesh(o, t, lab, lv, tr - shift) for o, t, lab, lv, tr in objects),
        origin_crs=org,
        epsg=epsg,
        version=doc["version"],
        source=str(path),
        geographic=geographic,
        local_projection=projection,
    )
