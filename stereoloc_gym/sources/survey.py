"""Point-cloud maps from a simulated mobile-mapping survey of the streets.

A survey vehicle drives the centreline of every street of ``world.streets`` and
stops every ``survey_step_m`` metres (both ends of each street included). At each
stop a 360-degree sensor ``survey_height_m`` above the ground scans the *static*
world: four level pinhole depth cameras at 90-degree yaw steps, each 90 degrees
wide and seeing ``survey_up_deg`` above and as far (at least ``SURVEY_DOWN_DEG``)
below the horizon, like a 360-degree lidar, rendered with
:class:`~stereoloc_gym.render.renderer.MapRenderer` from the mesh
map. Every depth pixel within ``max_range_m`` (3D range from the sensor) is
back-projected to a world point (through the position inside the pixel where the
renderer really samples depth, see :func:`depth_sample_offset_px`). The union of
all scans holds only surfaces that
a street survey can see: no roofs, no faces hidden behind facades.

The union is thinned on a voxel grid of edge ``1 / sqrt(points_per_m2)`` metres
(one exact surface point per occupied voxel, so about ``points_per_m2`` points per
square metre on flat axis-aligned surfaces, up to ~1.7 times that on oblique
ones); the grid is shifted by half a voxel so that the ground ``z = 0`` lies in
the middle of a voxel layer. Then isotropic Gaussian noise of ``noise_m`` is added.
The scans are deterministic; the noise is the only randomness.

Rendering cost is kept down by giving each street its own renderer holding only
the triangles within ``max_range_m`` (horizontally) of that street, which cannot
change any point within range.
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray

from stereoloc_gym.config.schema import MapConfig
from stereoloc_gym.config.validation import check_ranges
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.maps.voxels import voxel_thin
from stereoloc_gym.render.renderer import MapRenderer
from stereoloc_gym.world.types import Label, MeshPart, World

F64 = NDArray[np.float64]

#: Number of survey cameras (yaw steps of ``360 / SURVEY_CAMERAS`` degrees).
SURVEY_CAMERAS = 4
#: Width of each survey camera image, pixels (90 degrees horizontal field of view).
SURVEY_WIDTH_PX = 192
#: Least depression seen straight ahead of each survey camera, degrees (the ground
#: from ``survey_height_m`` up is seen from ~4 m out).
SURVEY_DOWN_DEG = 30.0


def survey_rig(max_range_m: float, up_deg: float = 25.0) -> StereoRig:
    """The pinhole model of one survey camera (level, 90 degrees wide).

    Args:
        max_range_m: survey range, metres (sets the renderer's far plane).
        up_deg: elevation of the top image row on the optical axis, degrees; the
            bottom row is as far below (``SURVEY_DOWN_DEG`` at the least).

    Returns:
        A :class:`StereoRig` (only its intrinsics and size are used): width
        ``SURVEY_WIDTH_PX``, ``fx = fy = width / 2``, principal point placed so
        that rows span ``up_deg`` above to ``max(up_deg, SURVEY_DOWN_DEG)`` below
        the optical axis.
    """
    if not 0.0 < up_deg < 80.0:
        raise InvalidValueError(f"map.survey_up_deg must be in (0, 80), got {up_deg}")
    w = SURVEY_WIDTH_PX
    f = w / 2.0
    up = np.tan(np.radians(up_deg)) * f
    down = np.tan(np.radians(max(up_deg, SURVEY_DOWN_DEG))) * f
    h = int(np.ceil(up + down))
    return StereoRig(
        width=w,
        height=h,
        fx=f,
        fy=f,
        cx=(w - 1) / 2.0,
        cy=up - 0.5,
        baseline_m=0.0,
        vehicle_T_camera=np.eye(4),
        max_depth_m=max_range_m,
    )


def depth_sample_offset_px(rig: StereoRig) -> tuple[float, float]:
    """Where inside a pixel the renderer's depth is actually sampled.

    The renderer draws into a multisampled buffer and resolves depth by taking one
    of the samples, which is not at the pixel centre (implementation-dependent,
    a few tenths of a pixel). That shifts every back-projected point by a fraction
    of a pixel footprint (centimetres at tens of metres), so it is measured: two
    tilted planes at known poses are rendered and each pixel's depth is inverted
    for the image coordinate it was sampled at.

    Args:
        rig: the camera whose renderer is measured (its size and intrinsics).

    Returns:
        ``(du, dv)``: the offset from the OpenCV pixel centre ``(u, v)`` to the
        sample position, pixels (``u`` right, ``v`` down).
    """
    c, k, big = 10.0, 0.3, 40.0
    g = np.array([-big, big])
    gx, gy = np.meshgrid(g, g)
    xy = np.stack([gx.ravel(), gy.ravel()], 1)  # 4 corners
    faces = np.array([[0, 1, 3], [0, 3, 2], [0, 3, 1], [0, 2, 3]])  # both windings
    out = []
    for axis in (0, 1):  # plane z = c + k * x, then z = c + k * y (camera frame)
        verts = np.concatenate([xy, (c + k * xy[:, axis])[:, None]], 1)
        part = MeshPart("plane", Label.NONE, trimesh.Trimesh(verts, faces, process=False))
        renderer = MapRenderer(MapModel(kind="mesh", parts=(part,)), rig)
        try:
            z = renderer.depth(np.eye(4)[None])[0].astype(np.float64)
        finally:
            renderer.close()
        v, u = np.mgrid[0 : rig.height, 0 : rig.width]
        ok = z > 0
        f, centre, pix = (rig.fx, rig.cx, u) if axis == 0 else (rig.fy, rig.cy, v)
        sampled = centre + f * (1.0 - c / z[ok]) / k
        out.append(float(np.median(sampled - pix[ok])))
    return out[0], out[1]


def survey_camera_poses(position_m: F64) -> F64:
    """OpenCV poses of the survey cameras at one stop.

    Args:
        position_m: ``(3,)`` sensor position, world frame, metres.

    Returns:
        ``(SURVEY_CAMERAS, 4, 4) float64`` ``world_T_camera`` (x right, y down,
        z forward), level, at yaws ``0, 90, 180, 270`` degrees from +x.
    """
    yaw = np.arange(SURVEY_CAMERAS) * 2 * np.pi / SURVEY_CAMERAS
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.zeros((SURVEY_CAMERAS, 4, 4))
    T[:, :3, 0] = np.stack([s, -c, np.zeros_like(c)], 1)  # x: right
    T[:, :3, 1] = [0.0, 0.0, -1.0]  # y: down
    T[:, :3, 2] = np.stack([c, s, np.zeros_like(c)], 1)  # z: forward
    T[:, :3, 3] = position_m
    T[:, 3, 3] = 1.0
    return T


def survey_stops(world: World, step_m: float, height_m: float) -> list[F64]:
    """Survey stops along every street centreline, one array per street.

    Args:
        world: a world with a street graph.
        step_m: largest distance between stops, metres.
        height_m: sensor height above ``z = 0``, metres.

    Returns:
        One ``(S_e, 3) float64`` array of positions per street edge, both end
        nodes included.
    """
    assert world.streets is not None
    st = world.streets
    out = []
    for a, b in st.edges:
        pa, pb = st.nodes_xy[a], st.nodes_xy[b]
        n = int(np.ceil(np.linalg.norm(pb - pa) / step_m)) + 1
        xy = pa + np.linspace(0.0, 1.0, n)[:, None] * (pb - pa)
        out.append(np.concatenate([xy, np.full((n, 1), height_m)], axis=1))
    return out


def _crop_parts(
    parts: tuple[MeshPart, ...], a: F64, b: F64, radius_m: float
) -> tuple[MeshPart, ...]:
    """Parts cut down to the triangles whose xy box meets the segment ``ab``'s box
    grown by ``radius_m`` (a superset of all geometry within that distance)."""
    lo_s = np.minimum(a, b) - radius_m
    hi_s = np.maximum(a, b) + radius_m
    out = []
    for p in parts:
        tri = p.mesh.vertices[p.mesh.faces][..., :2]  # (F, 3, 2)
        keep = np.all((tri.min(axis=1) <= hi_s) & (tri.max(axis=1) >= lo_s), axis=1)
        if keep.any():
            mesh = trimesh.Trimesh(p.mesh.vertices, p.mesh.faces[keep], process=False)
            out.append(MeshPart(p.name, p.label, mesh))
    return tuple(out)


def _scan_points(
    depth: NDArray[np.float32],
    rays_w: NDArray[np.float32],
    ray_len: NDArray[np.float32],
    position_m: F64,
    max_range_m: float,
) -> NDArray[np.float32]:
    """World points of one stop's depth pixels within range.

    Args:
        depth: ``(N, H, W)`` z-depth of the stop's cameras, metres, 0 where nothing
            was hit.
        rays_w: ``(N, H, W, 3)`` the cameras' pixel rays (unit z-depth) rotated into
            the world frame.
        ray_len: ``(N, H, W)`` norms of the rays.
        position_m: ``(3,)`` the sensor position, metres.
        max_range_m: largest 3D range kept, metres.

    Returns:
        ``(M, 3) float32`` world points.
    """
    ok = (depth > 0) & (depth * ray_len <= max_range_m)
    return rays_w[ok] * depth[ok][:, None] + position_m.astype(np.float32)


def survey_point_map(world: World, cfg: MapConfig, rng: np.random.Generator) -> NDArray[np.float32]:
    """A point-cloud map from a simulated mobile-mapping survey of every street.

    See the module docstring for the survey model.

    Args:
        world: the world; needs a street graph (``world.streets``).
        cfg: density on visible surfaces ``points_per_m2`` (points/m^2), noise
            ``noise_m`` (m, 1-sigma), range ``max_range_m`` (m), stop spacing
            ``survey_step_m`` (m) and sensor height ``survey_height_m`` (m).
        rng: source of randomness (the noise only).

    Returns:
        ``(M, 3) float32`` points in the world frame, metres, in voxel order.

    Raises:
        ValueError: the world has no street graph (a mesh-file world: use
            ``map.kind = "mesh"``); a ``ScenarioError`` for a ``cfg`` key outside
            its schema range (a non-positive density, range or step, ...).
    """
    if world.streets is None:
        raise InvalidValueError(
            'map.kind = "points" needs a world with a street graph to survey (a procedural '
            f'city); {world.name or "this world"} has none: use map.kind = "mesh"'
        )
    check_ranges(cfg, "map")  # the schema's ranges, for a config built in code too
    voxel = 1.0 / float(np.sqrt(cfg.points_per_m2))
    rig = survey_rig(cfg.max_range_m, cfg.survey_up_deg)
    du, dv = depth_sample_offset_px(rig)
    v, u = np.mgrid[0 : rig.height, 0 : rig.width].astype(np.float64)
    u, v = u + du, v + dv
    rays = np.stack([(u - rig.cx) / rig.fx, (v - rig.cy) / rig.fy, np.ones_like(u)], axis=-1)
    rot = survey_camera_poses(np.zeros(3))[:, :3, :3]
    rays_w = np.einsum("nij,hwj->nhwi", rot, rays).astype(np.float32)
    ray_len = np.linalg.norm(rays, axis=-1)[None].repeat(len(rot), 0).astype(np.float32)
    st = world.streets
    per_street = []
    for (a, b), stops in zip(
        st.edges, survey_stops(world, cfg.survey_step_m, cfg.survey_height_m), strict=True
    ):
        parts = _crop_parts(world.parts, st.nodes_xy[a], st.nodes_xy[b], cfg.max_range_m)
        if not parts:
            continue
        # one submap per street: the parts are already cropped to the street's reach
        renderer = MapRenderer(MapModel(kind="mesh", parts=parts), rig, cull_cell_m=1e6)
        try:
            pts = []
            for pos in stops:
                depth = renderer.depth(survey_camera_poses(pos))
                scan = _scan_points(depth, rays_w, ray_len, pos, cfg.max_range_m)
                pts.append(voxel_thin(scan, voxel))
        finally:
            renderer.close()
        per_street.append(voxel_thin(np.concatenate(pts), voxel))
    if not per_street:
        return np.zeros((0, 3), np.float32)
    p = voxel_thin(np.concatenate(per_street), voxel).astype(np.float64)
    p = p + rng.normal(0.0, cfg.noise_m, p.shape)
    return p.astype(np.float32)
