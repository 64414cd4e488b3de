"""Maps from a log: lidar accumulation over real .bin files, the stereo mapping pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stereoloc_gym.config.schema import StereoConfig
from stereoloc_gym.core.geometry import invert, xyzrpy_to_matrix
from stereoloc_gym.core.rig import ALIGNED_T_OPTICAL, StereoRig
from stereoloc_gym.maps.voxels import voxel_keys
from stereoloc_gym.recordings.native import NativeLogWriter, read_native
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import FrameFiles, RecordingError
from stereoloc_gym.sources.log_maps import lidar_map, stereo_mapping_pass

VEHICLE_T_LIDAR = xyzrpy_to_matrix([0.5, 0.0, 1.0, 0.0, 0.0, 0.0])
POSES = np.array(
    [xyzrpy_to_matrix([0.0, 0.0, 0.0, 0, 0, 0]), xyzrpy_to_matrix([6.0, 1.0, 0.0, 0, 0, 0.3])]
)
BOX_LO, BOX_HI = np.array([10.0, -1.0, 0.0]), np.array([12.0, 1.0, 2.0])


def _box_surface(step: float) -> np.ndarray:
    """Points on the four walls and the roof of the box."""
    pts = []
    u = np.arange(0.0, 1.0 + 1e-9, step / 2.0)
    a, b = np.meshgrid(u, u)
    a, b = a.ravel(), b.ravel()
    lo, hi = BOX_LO, BOX_HI
    span = hi - lo
    for x in (lo[0], hi[0]):
        pts.append(np.stack([np.full_like(a, x), lo[1] + a * span[1], lo[2] + b * span[2]], 1))
    for y in (lo[1], hi[1]):
        pts.append(np.stack([lo[0] + a * span[0], np.full_like(a, y), lo[2] + b * span[2]], 1))
    pts.append(np.stack([lo[0] + a * span[0], lo[1] + b * span[1], np.full_like(a, hi[2])], 1))
    return np.concatenate(pts)


def _scene_world() -> np.ndarray:
    g = np.arange(-30.0, 60.0, 0.05)
    x, y = np.meshgrid(g, np.arange(-20.0, 20.0, 0.05))
    plane = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    inside = np.all((plane[:, :2] >= BOX_LO[:2]) & (plane[:, :2] <= BOX_HI[:2]), axis=1)
    far = np.array([[150.0, 0.0, 0.0], [0.0, 140.0, 0.0]])  # beyond any range used
    return np.concatenate([plane[~inside], _box_surface(0.05), far])


def _dist_to_scene(p: np.ndarray) -> np.ndarray:
    """Distance of world points to the ground (outside the box) or the box surface."""
    d_plane = np.abs(p[:, 2])
    q = np.clip(p, BOX_LO, BOX_HI)
    outside = np.linalg.norm(p - q, axis=1)
    inner = np.min(np.concatenate([p - BOX_LO, BOX_HI - p], axis=1), axis=1)
    in_box = np.all((p >= BOX_LO) & (p <= BOX_HI), axis=1)
    d_box = np.where(in_box, np.maximum(inner, 0.0), outside)
    return np.minimum(d_plane, d_box)


def _lidar_recording(tmp_path: Path, *, with_scans=(True, True), vTl=VEHICLE_T_LIDAR) -> Recording:
    world = _scene_world()
    frames = []
    for k, has in enumerate(with_scans):
        path = None
        if has:
            lidar_T_world = invert(POSES[k] @ VEHICLE_T_LIDAR)
            p = world @ lidar_T_world[:3, :3].T + lidar_T_world[:3, 3]
            scan = np.concatenate([p, np.full((len(p), 1), 0.5)], 1).astype(np.float32)
            path = tmp_path / f"{k:06d}.bin"
            scan.tofile(path)
        frames.append(FrameFiles(frame_id=f"{k:06d}", lidar=path))
    rig = StereoRig(64, 24, 30.0, 30.0, 31.5, 11.5, 0.5, ALIGNED_T_OPTICAL.copy())
    return Recording(
        name="synthetic", root=tmp_path, format="native", rig=rig, t_s=np.array([0.0, 0.1]),
        world_T_vehicle=POSES.copy(), frames=tuple(frames), vehicle_T_lidar=vTl,
    )  # fmt: skip


def test_lidar_map_of_a_known_plane_and_box(tmp_path):
    rec = _lidar_recording(tmp_path)
    voxel, rng = 0.25, 40.0
    m = lidar_map(rec, voxel_m=voxel, max_range_m=rng)
    assert m.dtype == np.float32 and m.shape[1] == 3
    # every point is on the scene's surfaces (the scans were moved back exactly)
    assert _dist_to_scene(m.astype(np.float64)).max() < 1e-4
    # within range of one of the two lidar positions, and no far point
    lidar_xyz = (POSES @ VEHICLE_T_LIDAR)[:, :3, 3]
    d = np.linalg.norm(m[:, None, :] - lidar_xyz[None], axis=2).min(axis=1)
    assert d.max() <= rng + 1e-3
    # one point per voxel, and the ground is covered densely within range
    keys = voxel_keys(m, voxel)
    assert len(np.unique(keys)) == len(m)
    ground = m[np.abs(m[:, 2]) < 1e-4]
    near0 = np.linalg.norm(ground[:, :2] - lidar_xyz[0, :2], axis=1) < 20.0
    area = np.pi * 20.0**2 - 4.0  # minus the box footprint
    assert 0.9 < near0.sum() * voxel**2 / area < 1.1
    # the box is in the map: walls and roof
    assert (np.abs(m[:, 2] - 2.0) < 1e-4).sum() > 20
    assert (np.abs(m[:, 0] - 10.0) < 1e-4).sum() > 20
    # the second scan adds what only it sees (ground beyond 40 m of the first lidar)
    assert (np.linalg.norm(m[:, :2] - lidar_xyz[0, :2], axis=1) > rng + 1).sum() > 100


def test_lidar_map_errors(tmp_path):
    with pytest.raises(RecordingError, match="no vehicle_T_lidar"):
        lidar_map(_lidar_recording(tmp_path, vTl=None), voxel_m=0.5, max_range_m=20)
    with pytest.raises(RecordingError, match="no frame of the log has a lidar scan"):
        lidar_map(
            _lidar_recording(tmp_path, with_scans=(False, False)), voxel_m=0.5, max_range_m=20
        )
    rec = _lidar_recording(tmp_path, with_scans=(True, False))
    assert len(lidar_map(rec, voxel_m=0.5, max_range_m=20)) > 100
    rec.frames[0].lidar.write_bytes(b"\0" * 10)
    with pytest.raises(RecordingError, match=r"000000.bin has 10 bytes, not a multiple of 16"):
        lidar_map(rec, voxel_m=0.5, max_range_m=20)
    with pytest.raises(ValueError, match="map.voxel_m must be > 0"):
        lidar_map(rec, voxel_m=0.0, max_range_m=20)


# --------------------------------------------------------------------------- stereo pass

WALL_X = 20.0  # a wall x = 20 m, facing the cameras that look along +x


def _wall_log(tmp_path: Path) -> Path:
    rig = StereoRig(
        64, 24, 30.0, 30.0, 31.5, 11.5, 0.5,
        xyzrpy_to_matrix([1.0, 0.0, 0.0, 0, 0, 0]) @ ALIGNED_T_OPTICAL, max_depth_m=60.0,
    )  # fmt: skip
    poses = [xyzrpy_to_matrix([0.0, 0.0, 0.0, 0, 0, 0]), xyzrpy_to_matrix([2.0, 6.0, 0.0, 0, 0, 0])]
    with NativeLogWriter(tmp_path / "wall", rig, 10.0) as w:
        for k, T in enumerate(poses):
            z = WALL_X - (T @ rig.vehicle_T_camera)[0, 3]
            disp = np.full((rig.height, rig.width), np.float32(rig.fx * rig.baseline_m / z))
            disp[:2] = np.nan  # invalid rows are not mapped
            left = np.zeros((rig.height, rig.width), np.uint8)
            w.add_frame(0.1 * k, T, left, disparity_px=disp)
    return tmp_path / "wall"


def test_stereo_mapping_pass_back_projects_with_the_poses(tmp_path):
    rec = read_native(_wall_log(tmp_path))
    cfg = StereoConfig(prune=False)
    voxel = 0.1
    both = stereo_mapping_pass(rec, cfg, voxel_m=voxel, stride=1)
    assert np.abs(both[:, 0] - WALL_X).max() < 1e-3  # on the wall
    assert len(np.unique(voxel_keys(both, voxel))) == len(both)
    # the image spans u in [0, 63] about cx = 31.5: y = -(u - cx) / fx * z
    z0 = WALL_X - 1.0
    half0 = 31.5 / 30.0 * z0
    first = stereo_mapping_pass(rec, cfg, voxel_m=voxel, stride=2)  # frame 0 only
    assert np.isclose(first[:, 1].min(), -half0, atol=voxel) and np.isclose(
        first[:, 1].max(), half0, atol=voxel
    )
    # rows 0-1 are invalid: nothing above the row-2 ray
    top = (11.5 - 2) / 30.0 * z0
    assert first[:, 2].max() <= top + voxel
    # frame 1 stands 6 m to the left: the union is wider, the 2-view map is the overlap
    z1 = WALL_X - 3.0
    half1 = 31.5 / 30.0 * z1
    assert np.isclose(both[:, 1].max(), 6.0 + half1, atol=voxel)
    two = stereo_mapping_pass(rec, cfg, voxel_m=voxel, stride=1, min_views=2)
    assert two[:, 1].min() >= 6.0 - half1 - voxel and two[:, 1].max() <= half0 + voxel
    assert 0 < len(two) < len(both)
    rng = stereo_mapping_pass(rec, cfg, voxel_m=voxel, stride=2, max_range_m=19.5)
    assert len(rng) < len(first)  # the wall's corners lie beyond 19.5 m


def test_stereo_mapping_pass_needs_stereo_data(tmp_path):
    rec = _lidar_recording(tmp_path)
    with pytest.raises(RecordingError, match="frame 000000 has neither a stereo pair"):
        stereo_mapping_pass(rec, StereoConfig(), voxel_m=0.2, stride=1)
    with pytest.raises(ValueError, match="map.mapping_stride must be >= 1"):
        stereo_mapping_pass(rec, StereoConfig(), voxel_m=0.2, stride=0)
