"""The fast backend that serves a reference renderer's map, grid and range."""

from __future__ import annotations

from stereoloc_gym.fast.pointcast import PointCaster
from stereoloc_gym.fast.raycast import RayCaster
from stereoloc_gym.render.renderer import MapRenderer


def fast_backend_for(
    renderer: MapRenderer, threads: int | None = None, tile_m: float | None = 100.0
) -> RayCaster | PointCaster:
    """The fast backend serving the same map, grid and range as a reference renderer.

    Args:
        renderer: the reference :class:`~stereoloc_gym.render.renderer.MapRenderer` of the cost.
        threads: threads per batch (default: :func:`default_threads`).
        tile_m: tile edge of the active submap, metres (``None``: the whole map).

    Returns:
        A :class:`RayCaster` for a mesh map, a
        :class:`~stereoloc_gym.fast.pointcast.PointCaster` (same splat size and cull
        radius as the renderer) for a point map; both have ``depth_at_cells``.
    """
    if renderer.map.kind == "points":
        return PointCaster(
            renderer.map,
            renderer.small_rig,
            point_size_px=renderer.point_size_px,
            cull_radius_m=renderer.cull_radius_m,
            threads=threads,
            tile_m=tile_m,
        )
    return RayCaster(renderer.map, renderer.small_rig, threads=threads, tile_m=tile_m)
