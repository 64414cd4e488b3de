"""KITTI odometry reader on the shipped real clip of sequence 06 and poses 00/05/07."""

from __future__ import annotations

import importlib.resources
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from stereoloc_gym.core.geometry import invert
from stereoloc_gym.recordings import (
    NOMINAL_VEHICLE_T_CAM0,
    Recording,
    RecordingError,
    load_image,
    read_kitti_odometry,
    read_kitti_poses,
)
from stereoloc_gym.recordings.kitti_files import calib_matrix, read_calib_file, rigid_from_rt
from stereoloc_gym.recordings.kitti_odometry import VELO_T_IMU_2011_09_26

DATA = Path(str(importlib.resources.files("stereoloc_gym.scenarios") / "data"))
SEQ06 = DATA / "kitti_odometry" / "sequences" / "06"
POSES06 = SEQ06 / "poses_0000-0020.txt"
RAW_CALIB = DATA / "kitti_raw" / "2011_09_26"


def _read(**kwargs) -> Recording:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return read_kitti_odometry(SEQ06, POSES06, **kwargs)


@pytest.fixture(scope="module")
def rec() -> Recording:
    return _read()


def test_clip_facts(rec):
    assert len(rec) == 21 and rec.format == "kitti_odometry"
    assert rec.frames[0].frame_id == "000000" and rec.frames[-1].frame_id == "000020"
    assert (rec.rig.width, rec.rig.height) == (1226, 370)
    assert rec.rig.fx == pytest.approx(707.0912, abs=1e-6)
    assert rec.rig.fy == pytest.approx(707.0912, abs=1e-6)
    assert (rec.rig.cx, rec.rig.cy) == pytest.approx((601.8873, 183.1104), abs=1e-6)
    assert rec.rig.baseline_m == pytest.approx(0.537, abs=1e-3)
    assert rec.gnss is None and rec.odometry is None
    assert rec.world_T_vehicle.shape == (21, 4, 4)
    np.testing.assert_allclose(rec.t_s, np.arange(21) * 0.1, atol=1e-12)
    assert all(f.left.name == f.right.name == f"{f.frame_id}.png" for f in rec.frames)


def test_no_times_txt_warns_naming_the_directory():
    with pytest.warns(UserWarning, match=r"sequences/06.*no times\.txt.*10 Hz"):
        read_kitti_odometry(SEQ06, POSES06)


def test_first_pose_is_identity_so_frame0_is_the_nominal_pose(rec):
    kitti = read_kitti_poses(POSES06)
    np.testing.assert_allclose(kitti[0], np.eye(4), atol=1e-9)
    expected = np.eye(4)
    expected[2, 3] = 1.65 - NOMINAL_VEHICLE_T_CAM0[2, 3]
    np.testing.assert_allclose(rec.world_T_vehicle[0], expected, atol=1e-9)
    assert 0.85 < expected[2, 3] < 1.0  # KITTI's IMU sits about 0.93 m above the ground
    np.testing.assert_allclose(rec.rig.vehicle_T_camera, NOMINAL_VEHICLE_T_CAM0)
    assert any("nominal vehicle_T_cam0" in n for n in rec.notes)


def test_conversion_keeps_the_camera_motion_and_maps_axes(rec):
    kitti = read_kitti_poses(POSES06)
    world_T_cam = rec.world_T_vehicle @ rec.rig.vehicle_T_camera
    # relative camera motion is unchanged by the change of frames
    for k in (1, 10, 20):
        np.testing.assert_allclose(invert(world_T_cam[0]) @ world_T_cam[k], kitti[k], atol=1e-9)
    # the car drives forward (camera +z) about 24 m: world +x, little sideways
    p = rec.world_T_vehicle[:, :3, 3]
    assert 23.0 < p[20, 0] < 25.0 and abs(p[20, 1]) < 1.0
    # KITTI y points down: the camera rising (t_y < 0) is world +z
    rise = -kitti[20][1, 3]
    cam_z = world_T_cam[:, 2, 3]
    assert rise > 0.3
    assert cam_z[20] - cam_z[0] == pytest.approx(rise, abs=0.25)
    for T in rec.world_T_vehicle:
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_nominal_vehicle_T_cam0_is_the_2011_09_26_calibration():
    def rt(name: str) -> np.ndarray:
        path = RAW_CALIB / name
        c = read_calib_file(path)
        return rigid_from_rt(calib_matrix(c, "R", (3, 3), path), calib_matrix(c, "T", (3,), path))

    cam = read_calib_file(RAW_CALIB / "calib_cam_to_cam.txt")
    rect = rigid_from_rt(calib_matrix(cam, "R_rect_00", (3, 3), "cam"), np.zeros(3))
    expected = np.linalg.inv(rect @ rt("calib_velo_to_cam.txt") @ rt("calib_imu_to_velo.txt"))
    np.testing.assert_allclose(NOMINAL_VEHICLE_T_CAM0, expected, atol=1e-6)


def test_frame_slice_reanchors_world_and_time(rec):
    sub = _read(frames=slice(5, 15, 2))
    assert [f.frame_id for f in sub.frames] == ["000005", "000007", "000009", "000011", "000013"]
    np.testing.assert_allclose(sub.t_s, [0.0, 0.2, 0.4, 0.6, 0.8], atol=1e-12)
    np.testing.assert_allclose(sub.world_T_vehicle[0], rec.world_T_vehicle[0], atol=1e-9)
    rel_full = invert(rec.world_T_vehicle[5]) @ rec.world_T_vehicle[13]
    rel_sub = invert(sub.world_T_vehicle[0]) @ sub.world_T_vehicle[4]
    np.testing.assert_allclose(rel_sub, rel_full, atol=1e-9)
    with pytest.raises(RecordingError, match="selection"):
        _read(frames=slice(30, 40))


@pytest.mark.parametrize(("seq", "km"), [("00", 3.724), ("05", 2.206), ("07", 0.695)])
def test_path_length_of_ground_truth(seq, km):
    poses = read_kitti_poses(DATA / "kitti_odometry" / "poses" / f"{seq}.txt")
    length = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum()
    assert length / 1000.0 == pytest.approx(km, rel=0.03)
    assert {"00": 4541, "05": 2761, "07": 1101}[seq] == len(poses)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)


def test_images_load_as_grayscale_replicated_rgb(rec):
    left = rec.left_image(0)
    right = rec.right_image(20)
    assert left.shape == right.shape == (370, 1226, 3) and left.dtype == np.uint8
    assert np.array_equal(left[..., 0], left[..., 1]) and np.array_equal(left[..., 0], left[..., 2])
    assert left.std() > 10.0  # a real street scene, not a blank frame
    assert not np.array_equal(rec.left_image(0), rec.right_image(0))
    with pytest.raises(RecordingError, match=r"000003.*1226x370.*expects 100x50"):
        load_image(rec.frames[3].left, (50, 100), "000003")
    with pytest.raises(RecordingError, match="no depth"):
        rec.depth_m(0)


def test_times_txt_and_tr_are_used(tmp_path):
    seq = tmp_path / "sequences" / "06"
    for side in ("image_0", "image_1"):
        (seq / side).mkdir(parents=True)
        for k in range(3):
            shutil.copy(SEQ06 / side / f"{k:06d}.png", seq / side)
    # Tr is cam0_T_velo: write the one that the 2011-09-26 calibration implies
    cam0_T_velo = np.linalg.inv(NOMINAL_VEHICLE_T_CAM0) @ np.linalg.inv(VELO_T_IMU_2011_09_26)
    tr = "Tr: " + " ".join(f"{v:.12e}" for v in cam0_T_velo[:3].ravel())
    (seq / "calib.txt").write_text((SEQ06 / "calib.txt").read_text() + tr + "\n")
    (seq / "times.txt").write_text("0.000000e+00\n1.036e-01\n2.072e-01\n")
    (tmp_path / "poses").mkdir()
    (tmp_path / "poses" / "06.txt").write_text("".join(POSES06.read_text().splitlines(True)[:5]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = read_kitti_odometry(seq)
    np.testing.assert_allclose(rec.t_s, [0.0, 0.1036, 0.2072])
    assert any("from Tr" in n for n in rec.notes)
    assert any("5 poses; the first 3 used" in n for n in rec.notes)
    np.testing.assert_allclose(rec.rig.vehicle_T_camera, NOMINAL_VEHICLE_T_CAM0, atol=1e-9)
    shifted = NOMINAL_VEHICLE_T_CAM0.copy()
    shifted[:3, 3] += (0.1, 0.0, 0.2)
    explicit = read_kitti_odometry(seq, vehicle_T_cam0=shifted)
    np.testing.assert_allclose(explicit.rig.vehicle_T_camera, shifted)
    assert explicit.world_T_vehicle[0][2, 3] == pytest.approx(1.65 - shifted[2, 3])
    assert any("given by the caller" in n for n in explicit.notes)


def test_default_poses_path_error_points_to_the_file_beside_the_images():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        with pytest.raises(RecordingError, match=r"poses/06\.txt.*poses_0000-0020\.txt"):
            read_kitti_odometry(SEQ06)
