"""Data types shared by the world generator, the route, the clutter and the renderer."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import trimesh
from numpy.typing import NDArray


class Label(IntEnum):
    """Semantic classes; the renderer's segmentation reports these ids."""

    NONE = 0
    ROAD = 1
    SIDEWALK = 2
    BUILDING = 3
    POLE = 4
    TREE = 5
    PARKED_CAR = 6
    MOVING_CAR = 7
    PEDESTRIAN = 8
    STRUCTURE = 9
    #: Low vegetation cover (grass, shrub areas) of a city model; static, in the map.
    VEGETATION = 10
    #: Other ground surfaces of a city model (land use, terrain); static, in the map.
    TERRAIN = 11
    #: Water surfaces of a city model; static, in the map.
    WATER = 12

    @property
    def dynamic(self) -> bool:
        """True for classes that are seen by the cameras but are not in the map."""
        return self in (Label.MOVING_CAR, Label.PEDESTRIAN)


@dataclass(frozen=True)
class MeshPart:
    """A piece of static world geometry of one class.

    Attributes:
        name: human-readable name, e.g. ``"buildings"``.
        label: semantic class.
        mesh: geometry in the world frame (ENU metres), with its visuals (a texture
            with UVs, or per-vertex/face colours) for the colour renderer.
    """

    name: str
    label: Label
    mesh: trimesh.Trimesh


@dataclass(frozen=True)
class Streets:
    """The street graph of a procedural city.

    Attributes:
        nodes_xy: ``(K, 2) float64`` intersection centres, metres.
        edges: ``(E, 2) int64`` node index pairs joined by a street.
        width_m: carriageway width, kerb to kerb, metres.
    """

    nodes_xy: NDArray[np.float64]
    edges: NDArray[np.int64]
    width_m: float


@dataclass(frozen=True)
class World:
    """The static world: what the cameras see minus the dynamic clutter.

    Attributes:
        parts: static geometry, one part per class (few parts keep rendering fast).
        streets: the street graph, or ``None`` for worlds loaded from a mesh file.
        zones: named areas, ``(P, 2) float64`` polygons in metres (e.g. ``"tunnel"``).
        bounds_xy: ``(2, 2) float64`` ``[[xmin, ymin], [xmax, ymax]]``.
        sky_openness: maps ``(N, 2)`` points to ``(N,)`` open-sky fractions in
            ``[0, 1]`` (1 = open sky, 0 = fully blocked), which degrades GNSS.
        name: where it came from (generator parameters or mesh file).
        ground_z: maps ``(N, 2)`` points to ``(N,) float64`` road-surface heights, metres
            (world frame), or ``None`` for a flat ground at ``route.ground_z_m``.
        route_xy: ``(K, 2) float64`` a drivable path derived from the world (e.g. along
            the road surfaces of a city model), driven when the route has no
            ``waypoints_xy``; ``None`` if the world offers none.
        metadata: facts about the world's origin (e.g. ``"origin_crs"``, ``"epsg"``).
    """

    parts: tuple[MeshPart, ...]
    streets: Streets | None
    zones: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    bounds_xy: NDArray[np.float64] = field(default_factory=lambda: np.zeros((2, 2)))
    sky_openness: Callable[[NDArray[np.float64]], NDArray[np.float64]] = field(
        default=lambda xy: np.ones(len(np.atleast_2d(xy)))
    )
    name: str = ""
    ground_z: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None
    route_xy: NDArray[np.float64] | None = None
    metadata: dict[str, object] = field(default_factory=dict)

    def static_mesh(self) -> trimesh.Trimesh:
        """All static geometry concatenated (no visuals): the map mesh."""
        return trimesh.util.concatenate(
            [trimesh.Trimesh(p.mesh.vertices, p.mesh.faces, process=False) for p in self.parts]
        )


@dataclass(frozen=True)
class Actor:
    """A dynamic object: seen by the cameras, absent from the map.

    Attributes:
        label: ``Label.MOVING_CAR`` or ``Label.PEDESTRIAN``.
        mesh: geometry in the actor frame (x forward, y left, z up, origin on the
            ground at the centre), with visuals.
        world_T_actor: ``(T, 4, 4) float64`` pose at every frame of the episode.
    """

    label: Label
    mesh: trimesh.Trimesh
    world_T_actor: NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """The true motion of the vehicle, sampled at the episode rate.

    Attributes:
        t_s: ``(T,) float64`` timestamps, seconds from episode start.
        world_T_vehicle: ``(T, 4, 4) float64`` true poses.
        speed_mps: ``(T,) float64`` forward speed.
        yaw_rate_rps: ``(T,) float64`` yaw rate, rad/s.
    """

    t_s: NDArray[np.float64]
    world_T_vehicle: NDArray[np.float64]
    speed_mps: NDArray[np.float64]
    yaw_rate_rps: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t_s)
