"""Ray-cast horizontal 2D laser scans: the real scan in a world, the virtual one in a map.

:class:`MeshScanner` casts the beams of a :class:`~stereoloc_gym.sensing.laser.LaserConfig`
(the laser's x-y plane, ``config.angles_rad``) into triangle meshes with Embree
(``embreex``, the Embree binding trimesh's ray module uses; hit distances refined in
float64 on the hit triangle's plane); a beam
returns the distance to its first hit within ``max_range_m``, else 0. The static
scene's BVH is built once per scanner; meshes that move per frame (the clutter) are
passed to :meth:`MeshScanner.scan` as ``extra_meshes`` and cast in a small scene of
their own, the nearer hit winning.

- :func:`scan_world`: the *real* scan of a synthetic
  :class:`~stereoloc_gym.world.types.World` at frame ``k``: its static parts (scanner
  cached per world) plus the clutter actors posed at that frame (as
  :meth:`~stereoloc_gym.render.renderer.WorldRenderer.set_frame` poses them), with the
  scanner's range noise.
- :func:`map_scanner`: the *virtual* counterpart, a noiseless scanner over the prior
  map's mesh; point maps have no surfaces to cast into and raise
  :class:`~stereoloc_gym.errors.ServiceUnavailableError`.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import NDArray

from stereoloc_gym.errors import (
    InvalidTypeError,
    InvalidValueError,
    MissingDependencyError,
    ServiceUnavailableError,
)
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.sensing.laser import LaserConfig, LaserScan
from stereoloc_gym.world.types import Actor, World

FloatArray = NDArray[np.float64]


class _Scene:
    """An Embree scene of one mesh, shifted to its centre (float32 precision), with
    hit distances refined in float64 on the hit triangle's plane."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError as exc:  # embreex is a dependency; a broken install says so
            raise MissingDependencyError(
                f"the laser scanner ray casts with embreex, which cannot be imported: {exc}"
            ) from exc
        v = np.asarray(mesh.vertices, dtype=np.float64)
        self.shift = 0.5 * (v.min(axis=0) + v.max(axis=0))
        tri = v[np.asarray(mesh.faces, dtype=np.int64)] - self.shift  # (F, 3, 3)
        self.v0 = tri[:, 0]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.normal = n
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self.scene,
            vertices=(v - self.shift).astype(np.float32),
            indices=np.asarray(mesh.faces, dtype=np.int32),
        )

    def first_hits(self, origin: FloatArray, dirs: FloatArray) -> FloatArray:
        """``(K,)`` distance along each unit ray to its first hit, ``inf`` where none."""
        o = origin - self.shift
        res = self.scene.run(
            np.repeat(o[None], len(dirs), axis=0).astype(np.float32),
            dirs.astype(np.float32),
            output=1,
        )
        prim = np.asarray(res["primID"], dtype=np.int64)
        hit = np.asarray(res["geomID"]) >= 0
        out = np.full(len(dirs), np.inf)
        if hit.any():
            p = prim[hit]
            n = self.normal[p]
            den = np.einsum("ij,ij->i", n, dirs[hit])
            t = np.einsum("ij,ij->i", n, self.v0[p] - o) / np.where(den == 0, 1.0, den)
            t32 = np.asarray(res["tfar"], dtype=np.float64)[hit]
            # the float64 plane distance unless degenerate (grazing, zero-area)
            good = (den != 0) & np.isfinite(t) & (np.abs(t - t32) < 1e-3 * (1.0 + t32))
            out[hit] = np.where(good, t, t32)
        return out


def _small_mesh_hits(mesh: trimesh.Trimesh, origin: FloatArray, dirs: FloatArray) -> FloatArray:
    """``(K,)`` first-hit distances into a small mesh (an actor of the clutter) by
    Moller-Trumbore on every ray-triangle pair, ``inf`` where none: building an Embree
    scene per frame costs more than this for the few beams that pass an actor."""
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces, dtype=np.int64)]
    v0 = tri[:, 0] - origin
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    pvec = np.cross(dirs[:, None, :], e2[None])  # (K, F, 3)
    det = np.einsum("kfi,fi->kf", pvec, e1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = -v0  # origin - v0
    u = np.einsum("kfi,fi->kf", pvec, tvec) * inv
    qvec = np.cross(tvec, e1)  # (F, 3)
    v = np.einsum("ki,fi->kf", dirs, qvec) * inv
    t = np.einsum("fi,fi->f", e2, qvec)[None] * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return np.where(hit, t, np.inf).min(axis=1) if len(tri) else np.full(len(dirs), np.inf)


def _concatenate(meshes: Sequence[trimesh.Trimesh], what: str) -> trimesh.Trimesh | None:
    plain = []
    for i, m in enumerate(meshes):
        if not isinstance(m, trimesh.Trimesh):
            raise InvalidTypeError(f"{what}[{i}] must be a trimesh.Trimesh, got {type(m).__name__}")
        if len(m.faces):
            plain.append(trimesh.Trimesh(m.vertices, m.faces, process=False))
    if not plain:
        return None
    return plain[0] if len(plain) == 1 else trimesh.util.concatenate(plain)


def _check_pose(world_T_laser: FloatArray) -> FloatArray:
    T = np.asarray(world_T_laser, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidValueError(
            f"world_T_laser must be a finite (4, 4) pose, got shape {T.shape}"
            + ("" if T.shape != (4, 4) else " with non-finite entries")
        )
    return T


class MeshScanner:
    """A horizontal 2D scanner ray casting triangle meshes.

    Args:
        meshes: static geometry in the world frame (metres); concatenated and built
            into one BVH, once.
        config: the scanner (beam angles, maximum range, range noise).

    Raises:
        InvalidTypeError: a mesh is not a :class:`trimesh.Trimesh` or ``config`` not a
            :class:`LaserConfig`.
        InvalidValueError: no triangles at all.
    """

    def __init__(self, meshes: Sequence[trimesh.Trimesh], config: LaserConfig) -> None:
        if not isinstance(config, LaserConfig):
            raise InvalidTypeError(f"config must be a LaserConfig, got {type(config).__name__}")
        mesh = _concatenate(list(meshes), "meshes")
        if mesh is None:
            raise InvalidValueError("MeshScanner needs at least one mesh with triangles")
        self.config = config
        self._mesh = mesh
        self._static = _Scene(mesh)
        self._angles = config.angles_rad
        self._beams = np.stack(
            [np.cos(self._angles), np.sin(self._angles), np.zeros_like(self._angles)], axis=1
        )

    @property
    def triangles(self) -> int:
        """Number of static triangles."""
        return int(len(self._mesh.faces))

    def with_config(self, config: LaserConfig) -> MeshScanner:
        """The same static scene (its BVH shared, not rebuilt) with another scanner."""
        if not isinstance(config, LaserConfig):
            raise InvalidTypeError(f"config must be a LaserConfig, got {type(config).__name__}")
        other = object.__new__(MeshScanner)
        other.config = config
        other._mesh = self._mesh
        other._static = self._static
        other._angles = config.angles_rad
        other._beams = np.stack(
            [np.cos(other._angles), np.sin(other._angles), np.zeros_like(other._angles)], axis=1
        )
        return other

    def scan(
        self,
        world_T_laser: FloatArray,
        rng: np.random.Generator | None = None,
        extra_meshes: Sequence[trimesh.Trimesh] = (),
    ) -> LaserScan:
        """One scan from a laser pose.

        Args:
            world_T_laser: ``(4, 4)`` pose of the laser (its x-y plane is the scan plane).
            rng: draws ``(K,)`` Gaussian range noise of ``config.sigma_m`` (one draw per
                beam, returns or not, so the stream does not depend on the scene);
                ``None``: no noise.
            extra_meshes: geometry present for this scan only (world frame), e.g. the
                clutter posed at the frame.

        Returns:
            The :class:`LaserScan`: ``(K,)`` ranges in metres, 0 where no surface lies
            within ``max_range_m`` (noisy returns are kept positive).

        Raises:
            InvalidValueError: a malformed pose.
            InvalidTypeError: ``rng`` is not a Generator or an extra mesh not a Trimesh.
        """
        T = _check_pose(world_T_laser)
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise InvalidTypeError(
                f"rng must be a numpy Generator or None, got {type(rng).__name__}"
            )
        origin = T[:3, 3].copy()
        dirs = self._beams @ T[:3, :3].T
        dist = self._static.first_hits(origin, dirs)
        for i, m in enumerate(extra_meshes):
            if not isinstance(m, trimesh.Trimesh):
                raise InvalidTypeError(
                    f"extra_meshes[{i}] must be a trimesh.Trimesh, got {type(m).__name__}"
                )
            if not len(m.faces):
                continue
            # only the beams that pass the mesh's bounding sphere
            v = np.asarray(m.vertices, dtype=np.float64)
            centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
            radius = float(np.linalg.norm(v - centre, axis=1).max())
            w = centre - origin
            along = dirs @ w
            near = (along > -radius) & (w @ w - along**2 < radius**2)
            if near.any():
                dist[near] = np.minimum(dist[near], _small_mesh_hits(m, origin, dirs[near]))
        cfg = self.config
        hit = dist <= cfg.max_range_m
        ranges = np.where(hit, dist, 0.0)
        if rng is not None and cfg.sigma_m > 0:
            noise = rng.normal(0.0, cfg.sigma_m, size=len(ranges))
            ranges = np.where(hit, np.maximum(ranges + noise, 1e-3), 0.0)
        return LaserScan(self._angles.copy(), ranges, float(cfg.max_range_m))


# ---------------------------------------------------------------------- the world
_WORLD_SCANNERS: dict[int, tuple[weakref.ref[World], MeshScanner]] = {}


def world_scanner(world: World, config: LaserConfig) -> MeshScanner:
    """The scanner of a world's static parts (BVH built once per world, then shared).

    Args:
        world: the synthetic world.
        config: the scanner.
    """
    if not isinstance(world, World):
        raise InvalidTypeError(f"world must be a World, got {type(world).__name__}")
    key = id(world)
    hit = _WORLD_SCANNERS.get(key)
    if hit is None or hit[0]() is not world:
        scanner = MeshScanner([p.mesh for p in world.parts], config)
        _WORLD_SCANNERS[key] = (
            weakref.ref(world, lambda _r, k=key: _WORLD_SCANNERS.pop(k, None)),
            scanner,
        )
        return scanner
    return hit[1] if hit[1].config is config else hit[1].with_config(config)


def posed_actors(
    actors: Sequence[Actor], k: int, origin_xy: FloatArray, reach_m: float
) -> list[trimesh.Trimesh]:
    """The actors' meshes at frame ``k`` (world frame), those within reach only.

    An actor's pose at frame ``k`` is ``world_T_actor[min(k, T - 1)]``, as the renderer
    poses it. Actors whose bounding radius lies beyond ``reach_m`` of ``origin_xy`` are
    left out (no beam can reach them).

    Args:
        actors: the episode's clutter.
        k: frame index (>= 0).
        origin_xy: ``(2,)`` the laser's position, metres.
        reach_m: the scanner's range, metres.
    """
    out = []
    for a in actors:
        T = a.world_T_actor[min(k, len(a.world_T_actor) - 1)]
        radius = (
            float(np.linalg.norm(a.mesh.vertices, axis=1).max()) if len(a.mesh.vertices) else 0.0
        )
        if np.linalg.norm(T[:2, 3] - origin_xy) > reach_m + radius:
            continue
        out.append(
            trimesh.Trimesh(a.mesh.vertices @ T[:3, :3].T + T[:3, 3], a.mesh.faces, process=False)
        )
    return out


def scan_world(
    world: World,
    actors: Sequence[Actor],
    k: int,
    world_T_laser: FloatArray,
    config: LaserConfig,
    rng: np.random.Generator | None,
) -> LaserScan:
    """The real scan of a synthetic world at frame ``k``: static parts plus clutter.

    Args:
        world: the synthetic world (its static parts; the scanner is cached per world).
        actors: the episode's clutter actors, posed at frame ``k``.
        k: frame index (>= 0).
        world_T_laser: ``(4, 4)`` the laser's true pose at frame ``k``.
        config: the scanner.
        rng: the range noise's Generator (``None``: noiseless).

    Returns:
        The :class:`LaserScan`.

    Raises:
        InvalidValueError: a negative frame or a malformed pose.
    """
    if not isinstance(k, (int, np.integer)) or k < 0:
        raise InvalidValueError(f"scan_world: frame k must be an integer >= 0, got {k!r}")
    T = _check_pose(world_T_laser)
    scanner = world_scanner(world, config)
    extra = posed_actors(actors, int(k), T[:2, 3], config.max_range_m)
    return scanner.scan(T, rng, extra)


# ---------------------------------------------------------------------- the map
def map_scanner(map_model: MapModel, config: LaserConfig) -> MeshScanner:
    """The virtual scanner of a prior map (noiseless scans: call ``scan(world_T_laser)``).

    Args:
        map_model: the prior map; a mesh map (``mesh`` or ``parts``).
        config: the scanner.

    Raises:
        ServiceUnavailableError: a point map (no surfaces to ray cast).
    """
    if map_model.kind != "mesh":
        raise ServiceUnavailableError(
            f"a {map_model.kind!r} map has no virtual laser scan (the virtual_scan service "
            "ray casts surfaces: it needs a mesh map)"
        )
    if map_model.mesh is not None:
        meshes: list[trimesh.Trimesh] = [map_model.mesh]
    else:
        meshes = [p.mesh for p in map_model.parts]
    if not meshes:
        raise ServiceUnavailableError("the mesh map has no geometry: no virtual laser scan")
    return MeshScanner(meshes, config)


__all__ = ["MeshScanner", "map_scanner", "posed_actors", "scan_world", "world_scanner"]
