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
  only need a translation into the local frame. Geographic CRSs (degrees, see
  :data:`GEOGRAPHIC_EPSG`) raise :class:`CityJSONError`: reproject the file first
  (e.g. ``cjio in.json crs_reproject 7415 save out.json``).

The local frame: x east, y north, z up, metres; ``local = crs - origin``. With
``origin="centre"`` the origin is the centre of the xy extent of the kept vertices,
rounded to the metre, with ``z = 0`` so heights stay those of the file (NAP for Dutch
data). The origin is stored in :attr:`CityModel.origin_crs`.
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

#: Geographic (degree-valued) EPSG codes that are refused.
GEOGRAPHIC_EPSG = frozenset({4326, 4258, 4269, 4283, 4289, 4937, 4959, 4979, 7844, 9057})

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
    """

    objects: tuple[CityObjectMesh, ...]
    origin_crs: F64
    epsg: int | None
    version: str
    source: str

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


def _vertices(doc: dict[str, Any], where: str) -> F64:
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
        out = v * scale + translate
    if not np.all(np.isfinite(out)):
        raise CityJSONError(f"{where}: 'vertices' has non-finite coordinates")
    return out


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
    if code in GEOGRAPHIC_EPSG:
        raise CityJSONError(
            f"{path}: metadata.referenceSystem is EPSG:{code}, a geographic CRS (degrees); "
            "reproject the file to a projected metric CRS first (e.g. with cjio crs_reproject)"
        )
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
            metre, ``z = 0``) or ``(x, y, z)`` in CRS coordinates.

    Returns:
        The model; triangles are ``crs - origin`` (x east, y north, z up, metres).

    Raises:
        MissingFileError: the file does not exist (a ``FileNotFoundError``).
        CityJSONError: unreadable, not JSON, not CityJSON, an unsupported version, a
            geographic CRS, malformed metadata, vertices, transform or boundaries (naming
            file and object id), or no object with usable triangles.
    """
    path = Path(path)
    doc = _read_doc(path)
    epsg = _epsg(doc, path)
    verts = _vertices(doc, str(path))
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
    if isinstance(origin, str):
        if origin != "centre":
            raise InvalidValueError(f"origin must be 'centre' or (x, y, z), got {origin!r}")
        allv = np.concatenate([t.reshape(-1, 3) for *_, t in objects])
        mid = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
        org = np.array([np.round(mid[0]), np.round(mid[1]), 0.0])
    else:
        org = np.asarray(origin, dtype=np.float64).reshape(3)
    return CityModel(
        objects=tuple(CityObjectMesh(o, t, lab, lv, tr - org) for o, t, lab, lv, tr in objects),
        origin_crs=org,
        epsg=epsg,
        version=doc["version"],
        source=str(path),
    )
