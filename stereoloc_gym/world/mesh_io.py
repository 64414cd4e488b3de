"""Worlds from mesh files, and point-cloud maps of a world from a simulated survey.

:func:`load_mesh_world` reads OBJ, PLY or GLB/GLTF with trimesh; scenes are
flattened (node transforms applied) into one mesh, keeping visuals where trimesh
can merge them. Coordinates are taken as world ENU metres with z up (pass
``up="y"`` for y-up exports such as glTF from Blender). Such worlds have no street
graph: routes over them need ``route.waypoints_xy``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from stereoloc_gym.errors import MissingFileError, StereoLocError
from stereoloc_gym.world.types import Label, MeshPart, World

SUPPORTED_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")


class MeshFileError(StereoLocError, ValueError):
    """A world mesh file is unsupported, unreadable or empty; the message names it."""


def load_mesh_world(path: Path, up: Literal["z", "y"] = "z") -> World:
    """Load a static world from a mesh file.

    Args:
        path: an OBJ, PLY, GLB or GLTF file.
        up: the file's up axis; ``"y"`` rotates y-up to the world's z-up.

    Returns:
        A :class:`World` with one BUILDING part named after the file, no streets,
        ``bounds_xy`` from the mesh and open sky everywhere.

    Raises:
        MissingFileError: the file does not exist (a ``FileNotFoundError``).
        MeshFileError: unsupported suffix, unreadable file (whatever trimesh raised is the
            ``__cause__``), no triangles or non-finite vertices (a ``ValueError``).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"mesh file {str(path)!r} does not exist")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshFileError(
            f"mesh file {str(path)!r}: unsupported format {path.suffix!r}; expected one of "
            f"{', '.join(SUPPORTED_SUFFIXES)}"
        )
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many kinds on corrupt input
        raise MeshFileError(
            f"mesh file {str(path)!r} could not be read: {type(exc).__name__}: {exc}"
        ) from exc
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        if not meshes:
            raise MeshFileError(f"mesh file {str(path)!r} contains no triangles")
        mesh = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        raise MeshFileError(f"mesh file {str(path)!r} holds {type(loaded).__name__}, not a mesh")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshFileError(f"mesh file {str(path)!r} contains no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshFileError(f"mesh file {str(path)!r} has non-finite vertices")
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
