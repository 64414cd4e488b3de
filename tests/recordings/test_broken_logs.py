"""Broken copies of the shipped KITTI logs: each error names the file and frame/line."""

from __future__ import annotations

import importlib.resources
import re
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereoloc_gym.recordings import (
    RecordingError,
    load_depth,
    load_image,
    read_kitti_odometry,
    read_kitti_raw,
    read_velodyne_bin,
)

DATA = Path(str(importlib.resources.files("stereoloc_gym.scenarios") / "data"))
SEQ06 = DATA / "kitti_odometry" / "sequences" / "06"
RAW_DATE = DATA / "kitti_raw" / "2011_09_26"
RAW_DRIVE = RAW_DATE / "2011_09_26_drive_0001_sync"


def _seq(tmp_path: Path, n: int = 3) -> tuple[Path, Path]:
    """A real-file copy of the first ``n`` frames of the sequence 06 clip."""
    seq = tmp_path / "sequences" / "06"
    for side in ("image_0", "image_1"):
        (seq / side).mkdir(parents=True)
        for k in range(n):
            shutil.copy(SEQ06 / side / f"{k:06d}.png", seq / side)
    shutil.copy(SEQ06 / "calib.txt", seq)
    poses = seq / "poses.txt"
    poses.write_text("".join((SEQ06 / "poses_0000-0020.txt").read_text().splitlines(True)[:n]))
    return seq, poses


def _read(seq: Path, poses: Path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return read_kitti_odometry(seq, poses, **kwargs)


def _raises(pattern: str, fn, *args, **kwargs) -> str:
    with pytest.raises(RecordingError) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert re.search(pattern, msg), msg
    return msg


def test_intact_copy_reads(tmp_path):
    seq, poses = _seq(tmp_path)
    assert len(_read(seq, poses)) == 3


@pytest.mark.parametrize("side", ["image_0", "image_1"])
def test_missing_image_frame(tmp_path, side):
    seq, poses = _seq(tmp_path)
    (seq / side / "000001.png").unlink()
    msg = _raises(r"frame 000001 is missing", _read, seq, poses)
    assert str(seq / side / "000001.png") in msg


def test_truncated_image_file(tmp_path):
    seq, poses = _seq(tmp_path)
    rec = _read(seq, poses)
    path = seq / "image_0" / "000002.png"
    path.write_bytes(path.read_bytes()[:16])
    _raises(rf"frame 000002: .*{re.escape(str(path))}", rec.left_image, 2)


def test_poses_file_shorter_than_images(tmp_path):
    seq, poses = _seq(tmp_path)
    poses.write_text("".join(poses.read_text().splitlines(True)[:2]))
    msg = _raises(r"2 poses but 3 image frames", _read, seq, poses)
    assert str(poses) in msg and "frame 000002" in msg


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda v: v[:5] + ["nan"] + v[6:], r"line 2: non-finite value"),
        (
            lambda v: [f"{2 * float(x):e}" if i < 3 else x for i, x in enumerate(v)],
            r"line 2: .*not rigid",
        ),
        (lambda v: v[:11], r"line 2: 11 values, expected 12"),
    ],
    ids=["nan", "non_rigid", "short"],
)
def test_bad_pose_line(tmp_path, edit, pattern):
    seq, poses = _seq(tmp_path)
    lines = poses.read_text().splitlines()
    lines[1] = " ".join(edit(lines[1].split()))
    poses.write_text("\n".join(lines) + "\n")
    msg = _raises(pattern, _read, seq, poses)
    assert msg.startswith(str(poses))


def test_mismatched_sizes_between_frames(tmp_path):
    seq, poses = _seq(tmp_path)
    img = cv2.imread(str(seq / "image_0" / "000002.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(seq / "image_0" / "000002.png"), img[:, :1200])
    msg = _raises(r"frame 000002: image size mismatch.*1200x370.*1226x370", _read, seq, poses)
    assert str(seq / "image_0" / "000002.png") in msg
    assert str(seq / "image_0" / "000000.png") in msg


def test_mismatched_sizes_left_right(tmp_path):
    seq, poses = _seq(tmp_path)
    img = cv2.imread(str(seq / "image_1" / "000000.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(seq / "image_1" / "000000.png"), img[:360])
    msg = _raises(r"frame 000000: image size mismatch.*1226x360", _read, seq, poses)
    assert str(seq / "image_1" / "000000.png") in msg
    assert str(seq / "image_0" / "000000.png") in msg


@pytest.mark.parametrize("key", ["P0", "P1"])
def test_calib_missing_projection(tmp_path, key):
    seq, poses = _seq(tmp_path)
    calib = seq / "calib.txt"
    calib.write_text(
        "".join(ln for ln in calib.read_text().splitlines(True) if ln[:3] != f"{key}:")
    )
    msg = _raises(rf"no '{key}' entry", _read, seq, poses)
    assert str(calib) in msg


def test_calib_malformed_line(tmp_path):
    seq, poses = _seq(tmp_path)
    calib = seq / "calib.txt"
    calib.write_text(calib.read_text() + "garbage without a colon\n")
    _raises(rf"{re.escape(str(calib))}, line 3: expected 'KEY: values'", _read, seq, poses)


def test_calib_of_random_bytes_is_named(tmp_path):
    seq, poses = _seq(tmp_path)
    calib = seq / "calib.txt"
    calib.write_bytes(np.random.default_rng(3).integers(128, 256, 300, dtype=np.uint8).tobytes())
    _raises(rf"{re.escape(str(calib))}: not a text calibration file \(byte 0 is 0x", _read, seq,
            poses)  # fmt: skip


def test_calib_zero_focal_length_is_refused(tmp_path):
    """``fy = 0`` used to be accepted and fail later as "point map has no points"."""
    seq, poses = _seq(tmp_path)
    calib = seq / "calib.txt"
    lines = calib.read_text().splitlines(True)
    vals = lines[0].split()
    vals[6] = "0.0"  # P0[1, 1] = fy (after the "P0:" key)
    lines[0] = " ".join(vals) + "\n"
    calib.write_text("".join(lines))
    _raises(rf"{re.escape(str(calib))}: 'P0': focal length fy = 0.0 px, must be > 0", _read,
            seq, poses)  # fmt: skip


def test_pose_file_jump_is_a_defect_of_the_file(tmp_path):
    """A 500 m jump used to be scored as a tracker divergence."""
    seq, poses = _seq(tmp_path, n=4)
    lines = poses.read_text().splitlines()
    vals = lines[2].split()
    vals[3] = repr(float(vals[3]) + 500.0)  # frame 2's x
    lines[2] = " ".join(vals)
    poses.write_text("\n".join(lines) + "\n")
    _raises(rf"{re.escape(str(poses))}, line 3 \(frame 2\): the ground truth jumps 50\d\.\d m "
            r"in 0.1 s from the previous pose \(50\d\d m/s", _read, seq, poses)  # fmt: skip


def test_empty_npy_depth_is_named(tmp_path):
    path = tmp_path / "000000.npy"
    path.write_bytes(b"")
    _raises(rf"frame 0: {re.escape(str(path))} is not a readable .npy", load_depth, path,
            frame_id="0")  # fmt: skip


def test_times_txt_short_or_not_increasing(tmp_path):
    seq, poses = _seq(tmp_path)
    times = seq / "times.txt"
    times.write_text("0.0\n0.1\n")
    _raises(rf"{re.escape(str(times))}: 2 times but 3 image frames", _read, seq, poses)
    times.write_text("0.0\n0.1\n0.1\n")
    _raises(rf"{re.escape(str(times))}, line 3: time 0.1 does not increase", _read, seq, poses)


def _raw(tmp_path: Path, n: int = 3) -> Path:
    date = tmp_path / "2011_09_26"
    drive = date / RAW_DRIVE.name
    shutil.copytree(RAW_DRIVE, drive)
    for name in ("calib_cam_to_cam.txt", "calib_imu_to_velo.txt", "calib_velo_to_cam.txt"):
        shutil.copy(RAW_DATE / name, date)
    for k in range(1, n):
        shutil.copy(
            drive / "oxts" / "data" / "0000000000.txt", drive / "oxts" / "data" / f"{k:010d}.txt"
        )
    return drive


def test_truncated_oxts_line(tmp_path):
    drive = _raw(tmp_path)
    rec_file = drive / "oxts" / "data" / "0000000001.txt"
    rec_file.write_text(" ".join(rec_file.read_text().split()[:17]) + "\n")
    msg = _raises(r"line 1: 17 values, but dataformat\.txt lists 30 fields", read_kitti_raw, drive)
    assert msg.startswith(str(rec_file))


def test_nan_in_oxts_ground_truth(tmp_path):
    drive = _raw(tmp_path)
    rec_file = drive / "oxts" / "data" / "0000000002.txt"
    vals = rec_file.read_text().split()
    vals[5] = "nan"
    rec_file.write_text(" ".join(vals) + "\n")
    _raises(
        rf"{re.escape(str(rec_file))}, line 1: field 'yaw' is not finite", read_kitti_raw, drive
    )


def test_missing_oxts_record(tmp_path):
    drive = _raw(tmp_path)
    (drive / "oxts" / "data" / "0000000001.txt").unlink()
    msg = _raises(r"frame 0000000001 is missing", read_kitti_raw, drive)
    assert str(drive / "oxts" / "data" / "0000000001.txt") in msg


def test_missing_raw_image_frame(tmp_path):
    drive = _raw(tmp_path)
    for cam in ("image_00", "image_01"):
        (drive / cam / "data").mkdir()
        for k in range(3):
            img = np.full((375, 1242), 100 + k, np.uint8)
            cv2.imwrite(str(drive / cam / "data" / f"{k:010d}.png"), img)
    assert len(read_kitti_raw(drive, require_images=True)) == 3
    (drive / "image_01" / "data" / "0000000002.png").unlink()
    msg = _raises(r"frame 0000000002 is missing", read_kitti_raw, drive)
    assert str(drive / "image_01" / "data" / "0000000002.png") in msg


def test_bad_raw_timestamps(tmp_path):
    drive = _raw(tmp_path)
    stamps = drive / "oxts" / "timestamps.txt"
    lines = stamps.read_text().splitlines()
    lines[1] = "2011-09-26 13:02:26,074347616"
    stamps.write_text("\n".join(lines) + "\n")
    _raises(rf"{re.escape(str(stamps))}, line 2: expected 'YYYY-MM-DD", read_kitti_raw, drive)
    stamps.write_text("2011-09-26 13:02:25.964389445\n")
    _raises(r"1 timestamps for 3 OXTS records", read_kitti_raw, drive)


def test_bad_dataformat(tmp_path):
    drive = _raw(tmp_path)
    fmt = drive / "oxts" / "dataformat.txt"
    lines = fmt.read_text().splitlines()
    fmt.write_text("\n".join([lines[0], "lat: again", *lines[2:]]) + "\n")
    _raises(rf"{re.escape(str(fmt))}, line 2: field 'lat' repeats", read_kitti_raw, drive)
    fmt.write_text("\n".join(ln for ln in lines if not ln.startswith("wz")) + "\n")
    _raises(r"required OXTS fields missing: wz", read_kitti_raw, drive)


def test_bad_frame_files(tmp_path):
    npy = tmp_path / "d.npy"
    depth = np.ones((4, 5), np.float32)
    depth[1, 2] = np.nan
    np.save(npy, depth)
    _raises(
        r"frame 000007: .*d\.npy has 1 NaN/inf/negative depths \(first at row 1, column 2\)",
        load_depth,
        npy,
        None,
        "000007",
    )
    np.save(npy, np.ones((4, 5), np.float64))
    _raises(r"expected \(H, W\) float32", load_depth, npy, None, "000007")
    png = tmp_path / "d.png"
    cv2.imwrite(str(png), np.full((4, 5), 1500, np.uint16))
    np.testing.assert_allclose(load_depth(png, (4, 5), "000007"), 1.5)
    _raises(r"d\.png is 5x4 \(WxH\), the rig expects 6x4", load_depth, png, (4, 6), "000007")
    cv2.imwrite(str(png), np.full((4, 5), 15, np.uint8))
    _raises(r"expected a single-channel 16-bit PNG", load_depth, png, None, "000007")
    _raises(
        r"frame 000007: image file .*nope\.png not found",
        load_image,
        tmp_path / "nope.png",
        None,
        "000007",
    )
    scan = tmp_path / "s.bin"
    scan.write_bytes(np.zeros(10, np.float32).tobytes())
    _raises(
        r"frame 000003: .*s\.bin has 40 bytes, not a multiple of 16",
        read_velodyne_bin,
        scan,
        "000003",
    )
