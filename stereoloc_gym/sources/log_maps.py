"""Prior maps built from a recorded drive (pure functions of the recording).

* :func:`stereo_mapping_pass`: the log's own stereo depth (SGBM and v-disparity
  pruning through :class:`~stereoloc_gym.sensing.pipeline.StereoPipeline`, exactly as
  the env makes its observations) back-projected with the ground-truth poses. Used
  on the frames an episode replays, this is a *self-map*: the map and the
  observations share the stereo errors, so it measures how well a tracker follows a
  map that fits, not how well it copes with a foreign map.
* the same pass over the frames of the clip the episode does *not* replay
  (``map.kind = "stereo_other_frames"`` with ``log.frame_step >= 2``, e.g. map from
  the even frames, localize on the odd ones): the localized frames' own matching
  errors are not in the map, but map and episode are still one drive, interleaved a
  frame apart: a lower bar of the seed papers' separate survey, not that setting.
* :func:`lidar_map`: the log's lidar scans accumulated with the ground-truth poses
  and ``vehicle_T_lidar``.

:func:`map_info` says which of these a scenario's map is (carried into benchmark
result rows, so that the leaderboard labels self-maps).

Both thin the union on a voxel grid (one point per occupied voxel, the same
thinning as the simulated street survey, :mod:`stereoloc_gym.world.survey`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import StereoConfig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.maps.voxels import voxel_keys, voxel_thin
from stereoloc_gym.recordings.native import load_disparity_file
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import RecordingError
from stereoloc_gym.sensing.frames import GnssSample, SensorFrame
from stereoloc_gym.sensing.pipeline import StereoPipeline

F32 = NDArray[np.float32]

__all__ = ["SELF_MAP_KINDS", "frame_sensor_data", "lidar_map", "map_info", "stereo_mapping_pass"]

#: Log map kinds built from the very frames the episode localizes (self-maps).
SELF_MAP_KINDS = frozenset({"stereo"})


def map_info(world_kind: str, map_kind: str) -> dict[str, str | bool]:
    """What a scenario's map is, for result rows.

    Args:
        world_kind: the scenario's ``world.kind``.
        map_kind: its ``map.kind``.

    Returns:
        ``{"kind": map_kind, "self_map": bool}``: ``self_map`` is true for a map
        built from the localized frames themselves (``world.kind = "log"`` and a kind
        in :data:`SELF_MAP_KINDS`).
    """
    return {"kind": map_kind, "self_map": world_kind == "log" and map_kind in SELF_MAP_KINDS}


def frame_sensor_data(
    recording: Recording, k: int
) -> tuple[NDArray[np.uint8] | None, NDArray[np.uint8] | None, F32 | None, F32 | None]:
    """Frame ``k``'s images and stereo data, loaded from disk.

    Returns:
        ``(left, right, depth_m, disparity_px)``: ``(H, W, 3) uint8`` images (grey
        ones repeated on three channels), ``(H, W) float32`` depth (m, 0 = invalid)
        and disparity (px, NaN = invalid); ``None`` for what the log lacks.

    Raises:
        RecordingError: naming the file and the frame, when it is missing, unreadable
            or of another size than the rig's.
    """
    f = recording.frames[k]
    rig = recording.rig
    disp = None
    if f.disparity is not None:
        disp = load_disparity_file(f.disparity)
        if disp.shape != (rig.height, rig.width):
            raise RecordingError(
                f"{f.disparity}: frame {f.frame_id} is {disp.shape[1]}x{disp.shape[0]}, the "
                f"rig says {rig.width}x{rig.height}"
            )
    return (
        recording.left_image(k) if f.left is not None else None,
        recording.right_image(k) if f.right is not None else None,
        recording.depth_m(k) if f.depth is not None else None,
        disp,
    )


def _back_project(
    depth_m: F32, keep: NDArray[np.bool_], K: NDArray[np.float64], max_range_m: float
) -> NDArray[np.float64]:
    """``(N, 3)`` camera-frame points of the kept pixels within ``max_range_m``."""
    v, u = np.nonzero(keep)
    z = depth_m[v, u].astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    p = np.stack([x, y, z], axis=1)
    return p[np.linalg.norm(p, axis=1) <= max_range_m]


def stereo_mapping_pass(
    recording: Recording,
    stereo_cfg: StereoConfig,
    *,
    voxel_m: float,
    stride: int,
    max_range_m: float | None = None,
    min_views: int = 1,
) -> F32:
    """A point map from the log's own stereo depth and ground-truth poses.

    Every ``stride``-th frame goes through the env's stereo pipeline (the recorded
    disparity or depth when the log has it, else SGBM on the pair; then pruning);
    the kept pixels are back-projected through the rig's pinhole model into the
    left camera frame, moved to the world with ``world_T_vehicle @
    vehicle_T_camera``, and the union is voxel-thinned.

    Args:
        recording: the log (needs a stereo pair, a disparity or a depth per frame).
        stereo_cfg: the matcher and pruning settings (the scenario's ``[stereo]``).
        voxel_m: voxel edge of the thinning, metres (> 0).
        stride: use frames ``0, stride, 2 stride, ...`` (>= 1).
        max_range_m: keep points at most this far from the camera, metres
            (default: the rig's ``max_depth_m``).
        min_views: keep only voxels that points of at least this many of the used
            frames fall in (matching outliers seldom repeat from frame to frame).

    Returns:
        ``(M, 3) float32`` world points, metres, in voxel order.

    Raises:
        ValueError: on a non-positive ``voxel_m``, ``stride`` or range.
        RecordingError: a frame has no stereo data, or a file is unreadable.
    """
    if not voxel_m > 0:
        raise InvalidValueError(f"map.voxel_m must be > 0, got {voxel_m}")
    if stride < 1:
        raise InvalidValueError(f"map.mapping_stride must be >= 1, got {stride}")
    if min_views < 1:
        raise InvalidValueError(f"map.mapping_min_views must be >= 1, got {min_views}")
    rig = recording.rig
    rng_m = rig.max_depth_m if max_range_m is None else float(max_range_m)
    if not rng_m > 0:
        raise InvalidValueError(f"max_range_m must be > 0, got {max_range_m}")
    pipeline = StereoPipeline(stereo_cfg, rig)
    no_gnss = GnssSample.no_fix()
    chunks = []
    for k in range(0, len(recording), stride):
        left, right, depth, disp = frame_sensor_data(recording, k)
        if disp is None and depth is None and (left is None or right is None):
            raise RecordingError(
                f"{recording.root}: frame {recording.frames[k].frame_id} has neither a "
                "stereo pair nor a depth or disparity map to map from"
            )
        frame = SensorFrame(
            index=k,
            t_s=float(recording.t_s[k]),
            left=left,
            right=right,
            depth_m=depth,
            gnss=no_gnss,
            speed_mps=0.0,
            yaw_rate_rps=0.0,
            world_T_vehicle_true=recording.world_T_vehicle[k],
            disparity_px=disp,
        )
        st = pipeline.process(frame)
        p_cam = _back_project(st.depth_m, st.keep, rig.K, rng_m)
        T = recording.world_T_vehicle[k] @ rig.vehicle_T_camera
        p_w = p_cam @ T[:3, :3].T + T[:3, 3]
        chunks.append(voxel_thin(p_w.astype(np.float32), voxel_m))
    if not chunks:
        return np.zeros((0, 3), np.float32)
    pts = np.concatenate(chunks).astype(np.float32)
    if min_views > 1:
        # each chunk holds one point per voxel: a key's count is its number of views
        keys, inverse, views = np.unique(
            voxel_keys(pts, voxel_m), return_inverse=True, return_counts=True
        )
        pts = pts[views[inverse.ravel()] >= min_views]
    return voxel_thin(pts, voxel_m)


def lidar_map(recording: Recording, *, voxel_m: float, max_range_m: float) -> F32:
    """A point map from the log's lidar scans and ground-truth poses.

    Each scan's points within ``max_range_m`` of the lidar (3D range) are moved to
    the world with ``world_T_vehicle @ vehicle_T_lidar``; the union is voxel-thinned.

    Args:
        recording: the log; needs ``vehicle_T_lidar`` and at least one scan.
        voxel_m: voxel edge, metres (> 0).
        max_range_m: largest range kept, metres (> 0).

    Returns:
        ``(M, 3) float32`` world points, metres, in voxel order.

    Raises:
        ValueError: on a non-positive ``voxel_m`` or ``max_range_m``.
        RecordingError: naming the log, when it has no scans or no ``vehicle_T_lidar``,
            or naming the file of an unreadable scan.
    """
    if not voxel_m > 0:
        raise InvalidValueError(f"map.voxel_m must be > 0, got {voxel_m}")
    if not max_range_m > 0:
        raise InvalidValueError(f"map.max_range_m must be > 0, got {max_range_m}")
    if recording.vehicle_T_lidar is None:
        raise RecordingError(f"{recording.root}: no vehicle_T_lidar: the log has no lidar")
    chunks = []
    for k, f in enumerate(recording.frames):
        if f.lidar is None:
            continue
        xyz = recording.lidar_points(k)[:, :3].astype(np.float64)
        xyz = xyz[np.linalg.norm(xyz, axis=1) <= max_range_m]
        T = recording.world_T_vehicle[k] @ recording.vehicle_T_lidar
        chunks.append(voxel_thin((xyz @ T[:3, :3].T + T[:3, 3]).astype(np.float32), voxel_m))
    if not chunks:
        raise RecordingError(f"{recording.root}: no frame of the log has a lidar scan")
    return voxel_thin(np.concatenate(chunks), voxel_m)
