"""The native log format: round trips, atomic writes, broken-file errors."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.recordings.frames import load_depth, load_image
from stereoloc_gym.recordings.geodetic import local_to_geodetic
from stereoloc_gym.recordings.native import (
    GNSS_GEODETIC_COLUMNS,
    NativeLogWriter,
    load_disparity_file,
    read_native,
    write_native,
)
from stereoloc_gym.recordings.types import RecordingError
from stereoloc_gym.sources.recorded import clip_recording, load_log

RIG = StereoRig(
    width=48, height=20, fx=40.0, fy=41.0, cx=23.5, cy=9.5, baseline_m=0.5,
    vehicle_T_camera=xyzrpy_to_matrix([1.0, 0.1, -0.1, -np.pi / 2, 0.0, -np.pi / 2]),
    max_depth_m=60.0, camera_height_m=1.6,
)  # fmt: skip
N = 4


def _frames(rng: np.random.Generator):
    """``N`` frames of random content (exactly representable data is not needed:
    the format must round-trip any float64/float32)."""
    out = []
    start = rng.normal(0, 50, 3)
    for k in range(N):
        # a drive: ~1 m a frame (the reader refuses implausible jumps)
        xyz = start + [1.0 * k, 0.0, 0.0] + rng.normal(0, 0.2, 3)
        T = xyzrpy_to_matrix([*xyz, *rng.uniform(-3, 3, 3)])
        left = rng.integers(0, 256, (RIG.height, RIG.width, 3), dtype=np.uint8)
        right = rng.integers(0, 256, (RIG.height, RIG.width), dtype=np.uint8)
        depth = rng.uniform(0, 60, (RIG.height, RIG.width)).astype(np.float32)
        depth[0, :5] = 0.0
        disp = rng.uniform(0.5, 60, (RIG.height, RIG.width)).astype(np.float32)
        disp[1, :3] = np.nan
        gnss = (bool(k != 2), rng.normal(0, 50, 3), rng.uniform(-3, 3, 3), float(rng.uniform(0, 1)))
        odo = (float(rng.normal(10, 1)), float(rng.normal(0, 0.1)))
        out.append((0.1 * k + rng.uniform(0, 0.01), T, left, right, depth, disp, gnss, odo))
    return out


def _write(out: Path, frames, **kw) -> Path:
    with NativeLogWriter(out, RIG, 10.0, gnss_origin="simulated", notes=["a test"], **kw) as w:
        for t, T, left, right, depth, disp, gnss, odo in frames:
            w.add_frame(t, T, left, right=right, depth_m=depth, disparity_px=disp,
                        gnss=gnss, odometry=odo)  # fmt: skip
    return out


@pytest.fixture
def log(tmp_path):
    frames = _frames(np.random.default_rng(7))
    return _write(
        tmp_path / "drive", frames, bounds_xy=np.array([[-5.0, -6.0], [7.0, 8.0]])
    ), frames


def test_round_trip_is_exact(log):
    path, frames = log
    rec = read_native(path)
    assert rec.format == "native" and len(rec) == N and rec.rate_hz == 10.0
    for key in ("width", "height", "fx", "fy", "cx", "cy", "baseline_m", "max_depth_m"):
        assert getattr(rec.rig, key) == getattr(RIG, key)
    assert np.array_equal(rec.rig.vehicle_T_camera, RIG.vehicle_T_camera)
    assert rec.rig.camera_height_m == RIG.camera_height_m
    t0 = frames[0][0]
    for k, (t, T, left, right, depth, disp, gnss, odo) in enumerate(frames):
        assert rec.t_s[k] == t - t0
        assert np.array_equal(rec.world_T_vehicle[k], T)
        f = rec.frames[k]
        assert np.array_equal(load_image(f.left), left)
        assert np.array_equal(load_image(f.right), np.repeat(right[:, :, None], 3, 2))
        assert np.array_equal(load_depth(f.depth), depth)
        assert np.array_equal(load_disparity_file(f.disparity), disp, equal_nan=True)
        assert rec.gnss.valid[k] == gnss[0]
        if gnss[0]:
            assert np.array_equal(rec.gnss.position_m[k], gnss[1])
            assert np.array_equal(rec.gnss.rpy_rad[k], gnss[2])
            assert rec.gnss.sigma_m[k] == gnss[3]
        else:  # fill rule: zeros where invalid
            assert not rec.gnss.position_m[k].any() and rec.gnss.sigma_m[k] == 0
        assert tuple(rec.odometry[k]) == odo
    assert np.array_equal(rec.bounds_xy, [[-5.0, -6.0], [7.0, 8.0]])
    assert "a test" in rec.notes and "GNSS readings: simulated" in rec.notes


def test_write_native_of_a_read_log_round_trips(log, tmp_path):
    path, _ = log
    a = read_native(path)
    b = read_native(write_native(a, tmp_path / "copy"))
    assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.world_T_vehicle, b.world_T_vehicle)
    assert np.array_equal(a.gnss.position_m, b.gnss.position_m)
    assert a.notes == b.notes
    for fa, fb in zip(a.frames, b.frames, strict=True):
        assert np.array_equal(load_depth(fa.depth), load_depth(fb.depth))


def test_png_depth_is_millimetres(tmp_path):
    frames = _frames(np.random.default_rng(1))
    rec = read_native(_write(tmp_path / "d", frames, depth="png"))
    d = load_depth(rec.frames[0].depth)
    assert rec.frames[0].depth.suffix == ".png"
    assert np.abs(d - frames[0][4]).max() <= 0.0005 + 1e-5  # float32 at 60 m


def test_kitti_clip_converts_to_native(tmp_path):
    from stereoloc_gym.config.loading import load_scenario
    from stereoloc_gym.config.paths import resolve_log_path, resolve_log_poses_file

    s = load_scenario("kitti06_clip")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the clip has no times.txt
        kitti = load_log(s.log.format, str(resolve_log_path(s)), str(resolve_log_poses_file(s)))
    rec = clip_recording(kitti, 3, 2)
    out = read_native(write_native(rec, tmp_path / "k06"))
    assert len(out) == 2 and out.rig.width == 1226 and out.rig.height == 370
    assert np.array_equal(out.world_T_vehicle, kitti.world_T_vehicle[3:5])
    assert np.array_equal(load_image(out.frames[1].left), kitti.left_image(4))
    assert out.gnss is None and out.odometry is None


# --------------------------------------------------------------------------- atomic


def test_existing_log_is_not_overwritten(log):
    path, frames = log
    before = (path / "poses.csv").read_text()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        _write(path, frames)
    assert (path / "poses.csv").read_text() == before
    _write(path, frames[:2], overwrite=True)
    assert len(read_native(path)) == 2
    assert sorted(p.name for p in path.parent.iterdir()) == ["drive"]  # no temp dirs left


def test_failed_write_leaves_nothing(tmp_path):
    frames = _frames(np.random.default_rng(2))
    with pytest.raises(ValueError, match="frame 1: channels"):
        with NativeLogWriter(tmp_path / "x", RIG, 10.0) as w:
            w.add_frame(0.0, frames[0][1], frames[0][2])
            w.add_frame(0.1, frames[1][1], frames[1][2], depth_m=frames[1][4])
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- broken


def _edit_csv(path: Path, line: int, col: int, value: str) -> None:
    rows = path.read_text().splitlines()
    cells = rows[line - 1].split(",")
    cells[col] = value
    rows[line - 1] = ",".join(cells)
    path.write_text("\n".join(rows) + "\n")


def _edit_manifest(path: Path, **changes) -> None:
    m = json.loads((path / "manifest.json").read_text())
    m.update(changes)
    (path / "manifest.json").write_text(json.dumps(m))


def _non_rigid(path: Path) -> None:
    _edit_csv(path / "poses.csv", 3, 1, "1.5")


def _time_back(path: Path) -> None:
    t1 = (path / "poses.csv").read_text().splitlines()[2].split(",")[0]
    for name in ("poses.csv", "gnss.csv", "odometry.csv"):
        _edit_csv(path / name, 4, 0, t1)


def _small_image(path: Path) -> None:
    Image.fromarray(np.zeros((20, 40, 3), np.uint8)).save(path / "left" / "000002.png")


def _jump_500m(path: Path) -> None:
    x = float((path / "poses.csv").read_text().splitlines()[3].split(",")[4])
    _edit_csv(path / "poses.csv", 4, 4, repr(x + 500.0))


def _geodetic_header(path: Path) -> None:
    g = path / "gnss.csv"
    rows = g.read_text().splitlines()
    rows[0] = ",".join(GNSS_GEODETIC_COLUMNS)
    g.write_text("\n".join(rows) + "\n")


BROKEN = [
    ("no manifest", lambda p: (p / "manifest.json").unlink(), "manifest.json: missing"),
    ("format", lambda p: _edit_manifest(p, format="other"), "manifest.json: format"),
    ("rig key", lambda p: _edit_manifest(p, rig={"width": 48}), "rig.height"),
    (
        "channel",
        lambda p: _edit_manifest(p, channels={"left": "png", "radar": "bin"}),
        "unknown channel 'radar'",
    ),  # fmt: skip
    ("count", lambda p: _edit_manifest(p, num_frames=5), "poses.csv: 4 data rows, but"),
    ("header", lambda p: _edit_csv(p / "poses.csv", 1, 2, "r01"), "poses.csv: line 1: header"),
    (
        "nan",
        lambda p: _edit_csv(p / "poses.csv", 3, 5, "nan"),
        r"poses.csv: line 3 \(frame 1\): T10 = 'nan' is not finite",
    ),  # fmt: skip
    (
        "text",
        lambda p: _edit_csv(p / "odometry.csv", 2, 1, "fast"),
        r"odometry.csv: line 2 \(frame 0\): speed_mps = 'fast' is not a number",
    ),  # fmt: skip
    ("rigid", _non_rigid, r"poses.csv: line 3 \(frame 1\): rotation is not a proper rotation"),
    ("time", _time_back, r"poses.csv: line 4 \(frame 2\): t_s = .* is not after"),
    (
        "gnss time",
        lambda p: _edit_csv(p / "gnss.csv", 5, 0, "9.0"),
        r"gnss.csv: line 5 \(frame 3\): t_s = 9.0 differs from poses.csv",
    ),  # fmt: skip
    (
        "valid",
        lambda p: _edit_csv(p / "gnss.csv", 2, 1, "2"),
        r"gnss.csv: line 2 \(frame 0\): valid",
    ),
    (
        "missing image",
        lambda p: (p / "right" / "000003.png").unlink(),
        "right/000003.png: missing: the right image of frame 3",
    ),  # fmt: skip
    ("image size", _small_image, "left/000002.png: frame 2: image is 40x20, the rig"),
    (
        "depth size",
        lambda p: np.save(p / "depth" / "000001.npy", np.zeros((3, 3), np.float32)),
        r"depth/000001.npy: frame 1: depth map has shape \(3, 3\)",
    ),  # fmt: skip
    ("no csv", lambda p: (p / "gnss.csv").unlink(), "gnss.csv: missing"),
    (
        "empty npy",
        lambda p: (p / "depth" / "000001.npy").write_bytes(b""),
        r"depth/000001.npy: frame 1: not a readable .npy file",
    ),  # fmt: skip
    (
        "nan origin",
        lambda p: _edit_manifest(p, geodetic_origin=[float("nan"), 4.36, 0.0]),
        r"manifest.json: geodetic_origin: latitude nan is not finite",
    ),  # fmt: skip
    (
        "latitude range",
        lambda p: _edit_manifest(p, geodetic_origin=[91.0, 4.36, 0.0]),
        r"manifest.json: geodetic_origin: latitude 91.0 deg is outside \[-90, 90\]",
    ),  # fmt: skip
    (
        "longitude range",
        lambda p: _edit_manifest(p, geodetic_origin=[52.0, 181.0, 0.0]),
        r"manifest.json: geodetic_origin: longitude 181.0 deg is outside \[-180, 180\]",
    ),  # fmt: skip
    (
        "altitude",
        lambda p: _edit_manifest(p, geodetic_origin=[52.0, 4.36, 52000.0]),
        r"manifest.json: geodetic_origin: altitude 52000.0 m is not plausible",
    ),  # fmt: skip
    (
        "jump",
        _jump_500m,
        r"poses.csv: line 4 \(frame 2\): the ground truth jumps 50\d.\d m in 0.\d+ s from "
        r"the previous pose .*a defect of the pose file",
    ),  # fmt: skip
    (
        "geodetic gnss without origin",
        _geodetic_header,
        r"gnss.csv: line 1: latitude/longitude columns need the world frame's geodetic_origin",
    ),  # fmt: skip
]


@pytest.mark.parametrize("name, breaker, message", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_logs_name_file_and_frame(log, name, breaker, message):
    path, _ = log
    breaker(path)
    with pytest.raises(RecordingError, match=message):
        read_native(path)


def test_bad_frame_data_is_named_when_loaded(log):
    path, _ = log
    rec = read_native(path)
    d = np.zeros((RIG.height, RIG.width), np.float32)
    d[4, 7] = np.nan
    np.save(rec.frames[1].depth, d)
    with pytest.raises(RecordingError, match=r"depth/000001.npy has 1 NaN.*row 4, column 7"):
        load_depth(rec.frames[1].depth)
    np.save(rec.frames[2].disparity, -np.ones((RIG.height, RIG.width), np.float32))
    with pytest.raises(RecordingError, match=r"disparity/000002.npy: disparity at row 0"):
        load_disparity_file(rec.frames[2].disparity)


def test_missing_directory():
    with pytest.raises(RecordingError, match="no such log directory"):
        read_native("/nonexistent/log")


def test_geodetic_gnss_is_turned_into_the_local_frame(tmp_path):
    """WGS-84 fixes in gnss.csv (lat_deg, lon_deg, alt_m) come back in the local ENU
    frame at geodetic_origin (pymap3d); an invalid row keeps zeros."""
    frames = _frames(np.random.default_rng(3))
    origin = (52.0116, 4.3571, 40.0)
    enu = np.array([[0.0, 0.0, 0.0], [120.0, -35.0, 2.0], [0.0, 0.0, 0.0], [-800.0, 950.0, -4.0]])
    geo = local_to_geodetic(enu, origin)
    with NativeLogWriter(tmp_path / "g", RIG, 10.0, geodetic_origin=origin,
                         gnss_geodetic=True) as w:  # fmt: skip
        for k, (t, T, left, *_rest) in enumerate(frames):
            w.add_frame(t, T, left, gnss=(k != 2, geo[k], np.zeros(3), 0.5))
    head = (tmp_path / "g" / "gnss.csv").read_text().splitlines()[0]
    assert head == ",".join(GNSS_GEODETIC_COLUMNS)
    rec = read_native(tmp_path / "g")
    assert rec.geodetic_origin == origin
    assert rec.gnss.valid.tolist() == [True, True, False, True]
    np.testing.assert_allclose(rec.gnss.position_m, enu, atol=1e-6)
    # 800 m east of Delft is ~0.0117 deg of longitude: the fix is really geodetic
    assert geo[3, 1] - origin[1] == pytest.approx(800 / (6378137 * np.cos(np.radians(52.01))) * 180
                                                  / np.pi * -1, rel=5e-3)  # fmt: skip
    with pytest.raises(InvalidValueError, match="gnss_geodetic needs the geodetic_origin"):
        NativeLogWriter(tmp_path / "h", RIG, 10.0, gnss_geodetic=True)
    with pytest.raises(RecordingError, match="geodetic_origin: latitude nan is not finite"):
        NativeLogWriter(tmp_path / "h", RIG, 10.0, geodetic_origin=(float("nan"), 4.0, 0.0))
