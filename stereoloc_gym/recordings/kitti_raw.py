"""Reader of the KITTI raw layout (``2011_09_26/2011_09_26_drive_0001_sync/...``).

Layout read by :func:`read_kitti_raw`::

    DATE/calib_cam_to_cam.txt       P_rect_00, P_rect_01, S_rect_00, R_rect_00
    DATE/calib_velo_to_cam.txt      R, T: cam0_T_velo (unrectified camera 0)
    DATE/calib_imu_to_velo.txt      R, T: velo_T_imu
    DATE/DRIVE/oxts/dataformat.txt  field names of the OXTS records
    DATE/DRIVE/oxts/data/*.txt      one GPS/INS record per frame
    DATE/DRIVE/*/timestamps.txt     YYYY-MM-DD HH:MM:SS.fffffffff, per sensor
    DATE/DRIVE/image_0[0-3]/data/*.png, velodyne_points/data/*.bin   (optional)

Frames: the OXTS records ``0..T-1`` define them; images (the grayscale rectified pair
``image_00``/``image_01``) and scans are attached where their ``data`` directories
exist (then every frame must have its file), else the :class:`FrameFiles` fields are
``None``; ``require_images=True`` turns their absence into an error.

Ground truth: the OXTS pose (vehicle = the OXTS IMU: x forward, y left, z up),
converted as in :mod:`stereoloc_gym.recordings.oxts`: world = local east-north-up, origin
at the first returned fix (the IMU, not the ground), whose ``(lat, lon, alt)`` is
``Recording.geodetic_origin``. The same fixes feed ``Recording.gnss`` (valid where
``pos_accuracy`` is finite and positive, ``sigma_m = pos_accuracy``, ``rpy_rad`` the
INS attitude), so the logged GNSS equals the ground truth: it is the log's own
solution, not an independent receiver. Odometry is ``(vf, wz)``.

Rig: ``fx, fy, cx, cy`` from ``P_rect_00``, baseline ``-P_rect_01[0, 3] /
P_rect_01[0, 0]``, size ``S_rect_00``; ``vehicle_T_camera = inv(R_rect_00 @
cam0_T_velo @ velo_T_imu)`` (the rectified camera 0); ``vehicle_T_lidar =
inv(velo_T_imu)``. Time: ``oxts/timestamps.txt``, ``t_s`` from the first returned
frame and ``Recording.start_time_ns`` its absolute time.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import invert
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.recordings.frames import check_image_sizes
from stereoloc_gym.recordings.kitti_files import (
    calib_matrix,
    check_intrinsics,
    nearest_rotation,
    read_calib_file,
    read_kitti_timestamps,
    rigid_from_rt,
)
from stereoloc_gym.recordings.kitti_odometry import KITTI_CAMERA_HEIGHT_M
from stereoloc_gym.recordings.oxts import oxts_to_poses, read_oxts_dataformat, read_oxts_record
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import FrameFiles, RecordedGnss, RecordingError

_INDEX = re.compile(r"^(\d+)$")


def _indexed_files(data_dir: Path, suffix: str) -> dict[int, Path]:
    out = {}
    for p in data_dir.iterdir():
        if p.suffix == suffix and _INDEX.match(p.stem):
            out[int(p.stem)] = p
    return out


def _contiguous(data_dir: Path, suffix: str, n: int | None) -> list[Path]:
    """Files ``0..n-1`` of ``data_dir`` (``n=None``: as many as there are); a gap is an
    error naming the first missing file."""
    files = _indexed_files(data_dir, suffix)
    if n is None:
        if not files:
            raise RecordingError(f"{data_dir}: no *{suffix} files")
        n = max(files) + 1
    width = max((len(p.stem) for p in files.values()), default=10)
    for k in range(n):
        if k not in files:
            raise RecordingError(
                f"{data_dir}: frame {k:0{width}d} is missing: expected file "
                f"{data_dir / (f'{k:0{width}d}' + suffix)}"
            )
    return [files[k] for k in range(n)]


def sensor_timestamps(drive_dir: str | Path) -> dict[str, NDArray[np.int64]]:
    """Every sensor's ``timestamps.txt`` of a raw drive.

    Args:
        drive_dir: e.g. ``.../2011_09_26/2011_09_26_drive_0001_sync``.

    Returns:
        ``{sensor directory name: (N,) int64 ns since the Unix epoch}`` for each of
        ``image_00..03``, ``oxts``, ``velodyne_points`` (and any other) that has one.
    """
    drive = Path(drive_dir)
    return {p.parent.name: read_kitti_timestamps(p) for p in sorted(drive.glob("*/timestamps.txt"))}


def _rt(path: Path) -> NDArray[np.float64]:
    calib = read_calib_file(path)
    R = nearest_rotation(calib_matrix(calib, "R", (3, 3), path))
    return rigid_from_rt(R, calib_matrix(calib, "T", (3,), path))


def _rig(calib_dir: Path) -> tuple[StereoRig, NDArray[np.float64]]:
    cam_path = calib_dir / "calib_cam_to_cam.txt"
    cam = read_calib_file(cam_path)
    P0 = calib_matrix(cam, "P_rect_00", (3, 4), cam_path)
    P1 = calib_matrix(cam, "P_rect_01", (3, 4), cam_path)
    size = calib_matrix(cam, "S_rect_00", (2,), cam_path)
    R_rect = rigid_from_rt(
        nearest_rotation(calib_matrix(cam, "R_rect_00", (3, 3), cam_path)), np.zeros(3)
    )
    check_intrinsics(P0, "P_rect_00", cam_path)
    check_intrinsics(P1, "P_rect_01", cam_path)
    if P0[0, 0] <= 0 or not np.isclose(P1[0, 0], P0[0, 0]):
        raise RecordingError(f"{cam_path}: P_rect_00/P_rect_01 focal lengths differ or are <= 0")
    baseline = -P1[0, 3] / P1[0, 0]
    if baseline <= 0:
        raise RecordingError(f"{cam_path}: P_rect_01 gives a non-positive baseline")
    velo_T_imu = _rt(calib_dir / "calib_imu_to_velo.txt")
    cam0_T_velo = _rt(calib_dir / "calib_velo_to_cam.txt")
    rig = StereoRig(
        width=int(size[0]),
        height=int(size[1]),
        fx=float(P0[0, 0]),
        fy=float(P0[1, 1]),
        cx=float(P0[0, 2]),
        cy=float(P0[1, 2]),
        baseline_m=float(baseline),
        vehicle_T_camera=invert(R_rect @ cam0_T_velo @ velo_T_imu),
        camera_height_m=KITTI_CAMERA_HEIGHT_M,
    )
    return rig, invert(velo_T_imu)


def _optional_dir(drive: Path, name: str) -> Path | None:
    d = drive / name / "data"
    return d if d.is_dir() else None


def read_kitti_raw(
    drive_dir: str | Path,
    calib_dir: str | Path | None = None,
    *,
    frames: slice | None = None,
    require_images: bool = False,
) -> Recording:
    """Read a KITTI raw drive into a :class:`Recording` (see the module docs).

    Args:
        drive_dir: the drive, e.g. ``.../2011_09_26/2011_09_26_drive_0001_sync``.
        calib_dir: the directory of the three calibration files (default: the
            drive's parent, the date directory).
        frames: a slice of the OXTS frames to keep (default: all); the world origin
            and ``t_s = 0`` are at its first frame.
        require_images: fail unless the stereo pair ``image_00``/``image_01`` is there.

    Returns:
        The recording, ``format="kitti_raw"``, with ``gnss``, ``odometry``,
        ``vehicle_T_lidar``, ``geodetic_origin`` and ``start_time_ns``.

    Raises:
        RecordingError: a missing or malformed file, a truncated OXTS line, a NaN in
            the ground-truth fields, a missing frame file, too few timestamps,
            mismatched image sizes, absent images with ``require_images``, or an
            empty frame selection; the message names the file and frame or line.
    """
    drive = Path(drive_dir)
    if not drive.is_dir():
        raise RecordingError(f"{drive}: drive directory not found")
    calib = Path(calib_dir) if calib_dir is not None else drive.parent
    rig, vehicle_T_lidar = _rig(calib)

    oxts_dir = drive / "oxts"
    fields = read_oxts_dataformat(oxts_dir / "dataformat.txt")
    if not (oxts_dir / "data").is_dir():
        raise RecordingError(f"{oxts_dir / 'data'}: OXTS data directory not found")
    oxts_files = _contiguous(oxts_dir / "data", ".txt", None)
    n = len(oxts_files)
    stamps = read_kitti_timestamps(oxts_dir / "timestamps.txt")
    if len(stamps) < n:
        raise RecordingError(
            f"{oxts_dir / 'timestamps.txt'}: {len(stamps)} timestamps for {n} OXTS records"
        )
    idx = np.arange(n)[frames if frames is not None else slice(None)]
    if idx.size == 0:
        raise RecordingError(f"{drive}: the frame selection {frames} is empty (of {n} frames)")

    records = np.stack([read_oxts_record(oxts_files[i], fields) for i in idx])
    col = {name: records[:, j] for j, name in enumerate(fields)}
    for name in ("lat", "lon", "alt", "roll", "pitch", "yaw", "vf", "wz"):
        bad = np.flatnonzero(~np.isfinite(col[name]))
        if bad.size:
            raise RecordingError(f"{oxts_files[idx[bad[0]]]}, line 1: field {name!r} is not finite")
    rpy = np.stack([col["roll"], col["pitch"], col["yaw"]], axis=1)
    world_T_vehicle = oxts_to_poses(col["lat"], col["lon"], col["alt"], rpy)

    t_ns = stamps[idx]
    if np.any(np.diff(t_ns) <= 0):
        k = int(np.flatnonzero(np.diff(t_ns) <= 0)[0]) + 1
        raise RecordingError(
            f"{oxts_dir / 'timestamps.txt'}, line {idx[k] + 1}: time does not increase"
        )

    sensor_files: dict[str, list[Path] | None] = {}
    for key, name, suffix in (
        ("left", "image_00", ".png"),
        ("right", "image_01", ".png"),
        ("lidar", "velodyne_points", ".bin"),
    ):
        d = _optional_dir(drive, name)
        sensor_files[key] = _contiguous(d, suffix, n) if d is not None else None
    if require_images:
        for key, name in (("left", "image_00"), ("right", "image_01")):
            if sensor_files[key] is None:
                raise RecordingError(
                    f"{drive}: images were required but {drive / name / 'data'} does not exist"
                )
    frame_files = tuple(
        FrameFiles(
            frame_id=oxts_files[i].stem,
            left=sensor_files["left"][i] if sensor_files["left"] else None,
            right=sensor_files["right"][i] if sensor_files["right"] else None,
            lidar=sensor_files["lidar"][i] if sensor_files["lidar"] else None,
        )
        for i in idx
    )
    size = check_image_sizes(frame_files)
    if size != (0, 0) and size != (rig.width, rig.height):
        raise RecordingError(
            f"{frame_files[0].left or frame_files[0].right} is {size[0]}x{size[1]} but "
            f"S_rect_00 of {calib / 'calib_cam_to_cam.txt'} says {rig.width}x{rig.height}"
        )

    sigma = col["pos_accuracy"]
    valid = np.isfinite(sigma) & (sigma > 0)
    gnss = RecordedGnss(
        valid=valid,
        position_m=np.where(valid[:, None], world_T_vehicle[:, :3, 3], 0.0),
        rpy_rad=np.where(valid[:, None], rpy, 0.0),
        sigma_m=np.where(valid, sigma, 0.0),
    )
    notes = [
        "ground truth = OXTS GPS/INS solution; logged GNSS = the same fixes",
        f"world origin at the OXTS unit at frame {frame_files[0].frame_id} (east-north-up)",
        f"calibration from {calib}",
    ]
    if sensor_files["left"] is None:
        notes.append("no images in this drive")
    return Recording(
        name=f"kitti_raw_{drive.name}",
        root=drive,
        format="kitti_raw",
        rig=rig,
        t_s=(t_ns - t_ns[0]).astype(np.float64) * 1e-9,
        world_T_vehicle=world_T_vehicle,
        frames=frame_files,
        gnss=gnss,
        odometry=np.stack([col["vf"], col["wz"]], axis=1),
        vehicle_T_lidar=vehicle_T_lidar,
        geodetic_origin=(float(col["lat"][0]), float(col["lon"][0]), float(col["alt"][0])),
        notes=tuple(notes),
        start_time_ns=int(t_ns[0]),
    )
