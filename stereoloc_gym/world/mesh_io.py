"""Worlds from mesh files, and survey-like point-cloud maps sampled from a world.

:func:`load_mesh_world` reads OBJ, PLY or GLB/GLTF with trimesh; scenes are
flattened (node transforms applied) into one mesh, keeping visuals where trimesh
can merge them. Coordinates are taken as world ENU metres with z up (pass
``up="y"`` for y-up exports such as glTF from Blender). Such worlds have no street
graph: routes over them need ``route.waypoints_xy``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from stereoloc_gym.scenario import MapConfig
from stereoloc_gym.world.types import Label, MeshPart, World

SUPPORTED_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")
_CHUNK = 200_000


def load_mesh_world(path: Path, up: Literal["z", "y"] = "z") -> World:
    """Load a static world from a mesh file.

    Args:
        path: an OBJ, PLY, GLB or GLTF file.
        up: the file's up axis; ``"y"`` rotates y-up to the world's z-up.

    Returns:
        A :class:`World` with one BUILDING part named after the file, no streets,
        ``bounds_xy`` from the mesh and open sky everywhere.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: unsupported suffix, unreadable file, or no triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file {str(path)!r} does not exist")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise ValueError(
            f"mesh file {str(path)!r}: unsupported format {path.suffix!r}; expected one of "
            f"{', '.join(SUPPORTED_SUFFIXES)}"
        )
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many kinds on corrupt input
        raise ValueError(f"mesh file {str(path)!r} could not be read: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        if not meshes:
            raise ValueError(f"mesh file {str(path)!r} contains no triangles")
        mesh = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        raise ValueError(f"mesh file {str(path)!r} holds {type(loaded).__name__}, not a mesh")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"mesh file {str(path)!r} contains no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"mesh file {str(path)!r} has non-finite vertices")
    if up == "y":
        mesh = mesh.copy()
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    lo, hi = mesh.bounds
    return World(
        parts=(MeshPart(path.stem, Label.BUILDING, mesh),),
        streets=None,
        bounds_xy=np.array([lo[:2], hi[:2]], dtype=np.float64),
        name=f"mesh {path}",
    )


def _street_range_lookup(
    world: World, bounds: NDArray[np.float64], max_range_m: float, res_m: float = 0.5
) -> Callable[[NDArray[np.float64]], NDArray[np.bool_]]:
    """A test "within ``max_range_m`` of a street centreline" on a ``res_m`` grid."""
    assert world.streets is not None
    st = world.streets
    lo = np.minimum(bounds[0, :2], st.nodes_xy.min(axis=0)) - res_m
    hi = np.maximum(bounds[1, :2], st.nodes_xy.max(axis=0)) + res_m
    shape = (int(np.ceil((hi[1] - lo[1]) / res_m)) + 1, int(np.ceil((hi[0] - lo[0]) / res_m)) + 1)
    free = np.ones(shape, bool)
    for i, j in st.edges:
        a, b = st.nodes_xy[i], st.nodes_xy[j]
        n = int(np.ceil(np.linalg.norm(b - a) / (res_m / 2))) + 1
        pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        ij = np.rint((pts - lo) / res_m).astype(int)
        free[ij[:, 1], ij[:, 0]] = False
    inside = distance_transform_edt(free) * res_m <= max_range_m

    def near(xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        ij = np.rint((xy - lo) / res_m).astype(int)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[0])
        res = np.zeros(len(xy), bool)
        res[ok] = inside[ij[ok, 1], ij[ok, 0]]
        return res

    return near


def sample_point_map(world: World, cfg: MapConfig, rng: np.random.Generator) -> NDArray[np.float32]:
    """A point-cloud map of the static mesh, like a mobile-mapping survey.

    Each triangle gets a Poisson number of uniformly placed points with mean
    ``area * cfg.points_per_m2``; with a street graph only points within
    ``cfg.max_range_m`` (horizontal distance, on a 0.5 m grid) of a street
    centreline are kept;
    then isotropic Gaussian noise of ``cfg.noise_m`` is added.

    Args:
        world: the world whose :meth:`World.static_mesh` is surveyed.
        cfg: density (points/m^2), noise (m, 1-sigma) and range (m).
        rng: source of randomness.

    Returns:
        ``(M, 3) float32`` points in the world frame, metres.
    """
    mesh = world.static_mesh()
    tris = mesh.vertices[mesh.faces]
    area = trimesh.triangles.area(tris)
    counts = rng.poisson(area * cfg.points_per_m2)
    near = None
    if world.streets is not None:
        near = _street_range_lookup(world, mesh.bounds, cfg.max_range_m)
    out: list[NDArray[np.float32]] = []
    idx = np.repeat(np.arange(len(tris)), counts)
    for k in range(0, len(idx), _CHUNK):
        sel = idx[k : k + _CHUNK]
        r1 = np.sqrt(rng.random(len(sel)))
        r2 = rng.random(len(sel))
        t = tris[sel]
        p = (
            t[:, 0] * (1 - r1)[:, None]
            + t[:, 1] * (r1 * (1 - r2))[:, None]
            + t[:, 2] * (r1 * r2)[:, None]
        )
        if near is not None:
            p = p[near(p[:, :2])]
        p = p + rng.normal(0.0, cfg.noise_m, p.shape)
        out.append(p.astype(np.float32))
    if not out:
        return np.zeros((0, 3), np.float32)
    return np.concatenate(out)
