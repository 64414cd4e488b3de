"""KITTI raw reader on the shipped 2011-09-26 fixture and on real-file variants of it."""

from __future__ import annotations

import importlib.resources
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereoloc_gym.core.geometry import matrix_to_xyzrpy
from stereoloc_gym.recordings import (
    NOMINAL_VEHICLE_T_CAM0,
    RecordingError,
    oxts_to_poses,
    read_kitti_raw,
    read_kitti_timestamps,
    read_velodyne_bin,
    sensor_timestamps,
)
from stereoloc_gym.recordings.oxts import read_oxts_dataformat

DATA = Path(str(importlib.resources.files("stereoloc_gym.scenarios") / "data"))
DATE = DATA / "kitti_raw" / "2011_09_26"
DRIVE = DATE / "2011_09_26_drive_0001_sync"
SENSORS = ("image_00", "image_01", "image_02", "image_03", "oxts", "velodyne_points")


@pytest.fixture(scope="module")
def rec():
    return read_kitti_raw(DRIVE)


def test_fixture_reads_one_frame_without_images(rec):
    assert len(rec) == 1 and rec.format == "kitti_raw"
    assert rec.frames[0].frame_id == "0000000000"
    f = rec.frames[0]
    assert f.left is None and f.right is None and f.lidar is None and f.depth is None
    np.testing.assert_array_equal(rec.t_s, [0.0])
    with pytest.raises(RecordingError, match=r"frame 0000000000 has no left image"):
        rec.left_image(0)
    with pytest.raises(RecordingError, match=r"images were required.*image_00/data"):
        read_kitti_raw(DRIVE, require_images=True)


def test_oxts_values_of_frame_0(rec):
    # the values of oxts/data/0000000000.txt, as written in the file
    assert rec.geodetic_origin == (49.015003823272, 8.4342971002335, 116.43032836914)
    np.testing.assert_allclose(rec.world_T_vehicle[0][:3, 3], 0.0, atol=1e-9)
    np.testing.assert_allclose(
        matrix_to_xyzrpy(rec.world_T_vehicle[0])[3:], [0.035752, 0.00903, -2.6087069803847]
    )
    np.testing.assert_allclose(rec.odometry, [[13.172716663769, -0.017909034508194]])
    assert rec.gnss is not None
    assert rec.gnss.valid.tolist() == [True]
    np.testing.assert_allclose(rec.gnss.sigma_m, [0.027658633371879])
    np.testing.assert_allclose(rec.gnss.rpy_rad, [[0.035752, 0.00903, -2.6087069803847]])
    assert rec.start_time_ns == 1317042145964389445  # 2011-09-26 13:02:25.964389445 UTC


def test_dataformat_fields_in_order():
    fields = read_oxts_dataformat(DRIVE / "oxts" / "dataformat.txt")
    assert len(fields) == 30
    assert fields[:6] == ("lat", "lon", "alt", "roll", "pitch", "yaw")
    assert fields[11:14] == ("ax", "ay", "az")  # the file prints "ay" twice
    assert fields[-7:] == (
        "pos_accuracy",
        "vel_accuracy",
        "navstat",
        "numsats",
        "posmode",
        "velmode",
        "orimode",
    )


def test_timestamps_per_sensor():
    stamps = sensor_timestamps(DRIVE)
    assert sorted(stamps) == sorted(SENSORS)
    assert {k: len(v) for k, v in stamps.items()} == dict.fromkeys(SENSORS, 108)
    oxts = read_kitti_timestamps(DRIVE / "oxts" / "timestamps.txt")
    assert oxts[0] % 1_000_000_000 == 964389445  # nanoseconds kept exactly
    assert oxts[1] - oxts[0] == 109958171
    dt = np.diff(stamps["image_00"]) * 1e-9
    assert np.all((dt > 0.09) & (dt < 0.12))  # 10 Hz


def test_rig_from_rectified_projections(rec):
    assert rec.rig.fx == pytest.approx(721.5377) and rec.rig.fy == pytest.approx(721.5377)
    assert (rec.rig.cx, rec.rig.cy) == pytest.approx((609.5593, 172.854))
    assert rec.rig.baseline_m == pytest.approx(387.5744 / 721.5377, abs=1e-9)
    assert rec.rig.baseline_m == pytest.approx(0.537, abs=1e-3)
    assert (rec.rig.width, rec.rig.height) == (1242, 375)
    # the odometry reader's nominal rig is this very calibration
    np.testing.assert_allclose(rec.rig.vehicle_T_camera, NOMINAL_VEHICLE_T_CAM0, atol=1e-6)
    # lidar above and slightly behind the camera; IMU behind both (KITTI's setup)
    lidar = rec.vehicle_T_lidar
    assert lidar is not None
    np.testing.assert_allclose(lidar[:3, 3], [0.81, -0.32, 0.80], atol=0.02)


def test_oxts_to_poses_devkit_mercator():
    lat0, lon0 = 49.0, 8.4
    lat = np.array([lat0, lat0, lat0 + 0.001])
    lon = np.array([lon0, lon0 + 0.001, lon0])
    alt = np.array([100.0, 100.5, 99.0])
    rpy = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2], [0.1, -0.05, 0.3]])
    T = oxts_to_poses(lat, lon, alt, rpy)
    east = np.cos(np.radians(lat0)) * 6378137.0 * np.radians(0.001)
    assert T[1][0, 3] == pytest.approx(east, rel=1e-12) and T[1][1, 3] == pytest.approx(0.0)
    assert T[2][1, 3] == pytest.approx(111.3, abs=0.2)  # 0.001 deg of latitude
    np.testing.assert_allclose(T[:, 2, 3], [0.0, 0.5, -1.0])
    np.testing.assert_allclose(T[1][:3, 0], [0.0, 1.0, 0.0], atol=1e-12)  # yaw 90: x north
    np.testing.assert_allclose(matrix_to_xyzrpy(T[2])[3:], rpy[2])
    assert lat.tolist() == [lat0, lat0, lat0 + 0.001]  # inputs untouched


def _drive_copy(tmp_path: Path, n: int) -> Path:
    """A real-file drive of ``n`` OXTS records (frame 0 of the fixture, moved north)."""
    date = tmp_path / "2011_09_26"
    drive = date / DRIVE.name
    shutil.copytree(DRIVE, drive)
    for name in ("calib_cam_to_cam.txt", "calib_imu_to_velo.txt", "calib_velo_to_cam.txt"):
        shutil.copy(DATE / name, date)
    values = (DRIVE / "oxts" / "data" / "0000000000.txt").read_text().split()
    for k in range(n):
        v = list(values)
        v[0] = f"{float(values[0]) + k * 1e-5:.12f}"
        (drive / "oxts" / "data" / f"{k:010d}.txt").write_text(" ".join(v) + "\n")
    return drive


def test_images_and_scans_attach_and_load(tmp_path):
    drive = _drive_copy(tmp_path, 3)
    rng = np.random.default_rng(7)
    for cam in ("image_00", "image_01"):
        (drive / cam / "data").mkdir()
        for k in range(3):
            img = rng.integers(0, 256, size=(375, 1242), dtype=np.uint8)
            cv2.imwrite(str(drive / cam / "data" / f"{k:010d}.png"), img)
    (drive / "velodyne_points" / "data").mkdir()
    scan = rng.normal(size=(100, 4)).astype(np.float32)
    for k in range(3):
        scan.tofile(drive / "velodyne_points" / "data" / f"{k:010d}.bin")
    rec = read_kitti_raw(drive, require_images=True, frames=slice(1, None))
    assert [f.frame_id for f in rec.frames] == ["0000000001", "0000000002"]
    assert rec.geodetic_origin[0] == pytest.approx(49.015003823272 + 1e-5, abs=1e-12)
    assert rec.world_T_vehicle[1][1, 3] == pytest.approx(1.113, abs=0.01)  # 1e-5 deg north
    np.testing.assert_allclose(rec.t_s, [0.0, 0.100250583])
    left = rec.left_image(0)
    assert left.shape == (375, 1242, 3)
    expected = cv2.imread(str(drive / "image_00" / "data" / "0000000001.png"), 0)
    np.testing.assert_array_equal(left[..., 2], expected)
    np.testing.assert_array_equal(rec.lidar_points(1), scan)
    np.testing.assert_array_equal(read_velodyne_bin(rec.frames[0].lidar), scan)


def test_images_of_the_wrong_size_for_the_rig(tmp_path):
    drive = _drive_copy(tmp_path, 1)
    odo = DATA / "kitti_odometry" / "sequences" / "06"
    for cam, src in (("image_00", "image_0"), ("image_01", "image_1")):
        (drive / cam / "data").mkdir()
        shutil.copy(odo / src / "000000.png", drive / cam / "data" / "0000000000.png")
    with pytest.raises(RecordingError, match=r"0000000000\.png is 1226x370 but S_rect_00"):
        read_kitti_raw(drive)
