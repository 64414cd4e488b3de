"""The prior map handed to trackers: a plain data type (no OpenGL)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from stereoloc_gym.world.types import MeshPart


@dataclass(frozen=True)
class MapModel:
    """The prior map handed to trackers.

    Attributes:
        kind: ``"mesh"`` or ``"points"``.
        mesh: the static mesh with visuals (``kind == "mesh"``).
        points_m: ``(M, 3) float32`` world points (``kind == "points"``).
        parts: the textured static parts, for virtual colour images of a mesh map.
    """

    kind: str
    mesh: trimesh.Trimesh | None = None
    points_m: NDArray[np.float32] | None = None
    parts: tuple[MeshPart, ...] = ()
