"""Reader of the KITTI odometry layout (``sequences/NN/image_0``, ``image_1``, ...).

Layout read by :func:`read_kitti_odometry`::

    dataset/sequences/NN/image_0/000000.png ...   left rectified grayscale images
    dataset/sequences/NN/image_1/000000.png ...   right rectified grayscale images
    dataset/sequences/NN/calib.txt                P0..P3 (3x4), Tr (3x4) where present
    dataset/sequences/NN/times.txt                seconds per frame (optional)
    dataset/poses/NN.txt                          ground truth (or ``poses_file=``)

Rig: ``fx, fy, cx, cy`` from ``P0``; baseline ``-P1[0, 3] / P1[0, 0]`` (sequence 06:
fx 707.0912 px, 0.537 m); image size from the first left image; every frame's left and
right images must have that size.

Frames. KITTI poses are ``kitti_T_cam0``: the rectified camera 0 (OpenCV axes: x
right, y down, z forward) in the camera-0 frame of the log's first frame. The project
wants ``world_T_vehicle`` with the world x/y horizontal, z up, and the vehicle x
forward, y left, z up, origin at the GNSS antenna (KITTI: the OXTS unit). With
``vehicle_T_cam0`` the fixed camera pose in the vehicle frame::

    world_T_vehicle[k] = world_T_vehicle0 @ vehicle_T_cam0 @ inv(kitti_T_cam0[k0])
                         @ kitti_T_cam0[k] @ inv(vehicle_T_cam0)

where ``k0`` is the first returned frame and ``world_T_vehicle0`` (the *nominal*
frame-0 pose) is a pure translation ``(0, 0, h)``: the world origin lies on the ground
under the vehicle origin at the first frame, world x along the first frame's heading,
and the vehicle is taken as level there (the log has no gravity reference).
``h = KITTI_CAMERA_HEIGHT_M - vehicle_T_cam0[2, 3]`` is the antenna height above the
ground, from KITTI's published rig (camera 0 at 1.65 m above the ground).

``vehicle_T_cam0``, in order of preference: the caller's argument; ``Tr`` of
``calib.txt`` (``cam0_T_velo``) composed with the IMU->Velodyne calibration of the
2011-09-26 raw recordings; otherwise :data:`NOMINAL_VEHICLE_T_CAM0`, the IMU->cam0
(rectified) transform of the 2011-09-26 raw calibration
(``scenarios/data/kitti_raw/2011_09_26``). Which one was used is written to
``Recording.notes``.

Time: ``times.txt`` when present; otherwise frames at ``rate_hz`` (KITTI runs at
10 Hz) with a :class:`UserWarning` naming the directory. ``t_s`` counts from the first
returned frame. GNSS: the odometry layout has none (``gnss=None``); the replay
simulates it from the ground truth with the scenario's receiver model.
"""

from __future__ import annotations

import re
import warnings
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
    read_kitti_poses,
    read_times_txt,
)
from stereoloc_gym.recordings.plausibility import check_pose_steps
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import FrameFiles, RecordingError

#: Height of KITTI's camera 0 above the ground, metres (the published sensor setup).
KITTI_CAMERA_HEIGHT_M = 1.65

#: ``velo_T_imu`` of the 2011-09-26 raw calibration (``calib_imu_to_velo.txt``),
#: rotation snapped to the nearest rotation.
VELO_T_IMU_2011_09_26 = np.array(
    [
        [9.999976e-01, 7.553071e-04, -2.035826e-03, -8.086759e-01],
        [-7.854027e-04, 9.998898e-01, -1.482298e-02, 3.195559e-01],
        [2.024406e-03, 1.482454e-02, 9.998881e-01, -7.997231e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)

#: ``vehicle_T_cam0`` (vehicle = OXTS IMU, cam0 = rectified camera 0) of the
#: 2011-09-26 raw calibration: ``inv(R_rect_00 @ cam0_T_velo @ velo_T_imu)``, rotation
#: snapped to the nearest rotation. Camera 0 sits 1.08 m ahead, 0.31 m right and
#: 0.73 m above the IMU.
NOMINAL_VEHICLE_T_CAM0 = np.array(
    [
        [0.000998747016, 0.008416901274, 0.999964108285, 1.083301977720],
        [-0.999990478046, -0.004250823535, 0.001034553654, -0.309888900800],
        [0.004259376261, -0.999955514626, 0.008412575801, 0.729919794892],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
NOMINAL_VEHICLE_T_CAM0[:3, :3] = nearest_rotation(NOMINAL_VEHICLE_T_CAM0[:3, :3])
VELO_T_IMU_2011_09_26[:3, :3] = nearest_rotation(VELO_T_IMU_2011_09_26[:3, :3])

_FRAME_NAME = re.compile(r"^(\d+)\.png$")


def _list_frames(image_dir: Path) -> dict[int, Path]:
    if not image_dir.is_dir():
        raise RecordingError(f"{image_dir}: image directory not found")
    out: dict[int, Path] = {}
    for p in image_dir.iterdir():
        m = _FRAME_NAME.match(p.name)
        if m:
            out[int(m.group(1))] = p
    return out


def _frame_files(seq: Path) -> tuple[list[FrameFiles], int]:
    """All frames ``0..N-1`` of ``image_0``/``image_1``; a gap in either is an error."""
    left = _list_frames(seq / "image_0")
    right = _list_frames(seq / "image_1")
    if not left and not right:
        raise RecordingError(f"{seq}: no PNG frames in image_0/ or image_1/")
    width = max(len(p.stem) for p in [*left.values(), *right.values()])
    n = max([*left, *right]) + 1
    out = []
    for k in range(n):
        fid = f"{k:0{width}d}"
        for side, files in (("image_0", left), ("image_1", right)):
            if k not in files:
                raise RecordingError(
                    f"{seq}: frame {fid} is missing: expected file {seq / side / (fid + '.png')}"
                )
        out.append(FrameFiles(frame_id=fid, left=left[k], right=right[k]))
    return out, n


def _sequence_poses_path(seq: Path) -> Path:
    return seq.parent.parent / "poses" / f"{seq.name}.txt"


def _vehicle_T_cam0(
    calib: dict[str, str], calib_path: Path, given: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], str]:
    if given is not None:
        T = np.asarray(given, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise RecordingError(f"vehicle_T_cam0 must be a finite (4, 4) pose, got {T.shape}")
        return T.copy(), "vehicle_T_cam0 given by the caller"
    if "Tr" in calib:
        cam0_T_velo = np.eye(4)
        cam0_T_velo[:3] = calib_matrix(calib, "Tr", (3, 4), calib_path)
        cam0_T_velo[:3, :3] = nearest_rotation(cam0_T_velo[:3, :3])
        T = invert(cam0_T_velo @ VELO_T_IMU_2011_09_26)
        return T, (
            f"vehicle_T_cam0 from Tr of {calib_path.name} and the IMU->Velodyne "
            "calibration of the 2011-09-26 KITTI raw recordings"
        )
    return NOMINAL_VEHICLE_T_CAM0.copy(), (
        f"{calib_path.name} has no Tr: nominal vehicle_T_cam0 (IMU->rectified cam0) of the "
        "2011-09-26 KITTI raw calibration"
    )


def read_kitti_odometry(
    sequence_dir: str | Path,
    poses_file: str | Path | None = None,
    *,
    frames: slice | None = None,
    rate_hz: float = 10.0,
    vehicle_T_cam0: NDArray[np.float64] | None = None,
) -> Recording:
    """Read a KITTI odometry sequence into a :class:`Recording` (see the module docs).

    Args:
        sequence_dir: ``.../sequences/NN`` with ``image_0``, ``image_1``, ``calib.txt``.
        poses_file: ground-truth poses; default ``.../poses/NN.txt`` beside
            ``sequences``. Line ``k`` belongs to image ``k``; extra lines are ignored.
        frames: a slice of the frames to keep (default: all); the world origin and
            ``t_s = 0`` are at its first frame.
        rate_hz: frame rate used when there is no ``times.txt``.
        vehicle_T_cam0: ``(4, 4)`` pose of the rectified camera 0 (OpenCV axes) in the
            vehicle frame, overriding ``Tr`` and the nominal one.

    Returns:
        The recording, ``format="kitti_odometry"``, ``gnss=None``, ``odometry=None``.

    Raises:
        RecordingError: a missing or malformed file, a missing image frame, mismatched
            image sizes, too few poses or times, a non-rigid or NaN pose, ``P0``/``P1``
            missing, or an empty frame selection; the message names the file and the
            frame or line.
    """
    seq = Path(sequence_dir)
    if not seq.is_dir():
        raise RecordingError(f"{seq}: sequence directory not found")
    if not rate_hz > 0:
        raise RecordingError(f"rate_hz must be positive, got {rate_hz}")
    calib_path = seq / "calib.txt"
    calib = read_calib_file(calib_path)
    P0 = calib_matrix(calib, "P0", (3, 4), calib_path)
    P1 = calib_matrix(calib, "P1", (3, 4), calib_path)
    check_intrinsics(P0, "P0", calib_path)
    check_intrinsics(P1, "P1", calib_path)
    if P1[0, 0] <= 0 or P0[0, 0] <= 0:
        raise RecordingError(f"{calib_path}: P0/P1 focal length is not positive")
    baseline = -P1[0, 3] / P1[0, 0]
    if baseline <= 0:
        raise RecordingError(f"{calib_path}: P1 gives a non-positive baseline {baseline:.4f} m")

    all_frames, n = _frame_files(seq)
    if poses_file is None:
        poses_path = _sequence_poses_path(seq)
        if not poses_path.is_file():
            beside = sorted(p.name for p in seq.glob("poses*.txt"))
            hint = f" ({', '.join(beside)} found in {seq}: pass it as poses_file)" if beside else ""
            raise RecordingError(f"{poses_path}: pose file not found{hint}")
    else:
        poses_path = Path(poses_file)
    kitti_T_cam0 = read_kitti_poses(poses_path)
    notes = []
    if len(kitti_T_cam0) < n:
        raise RecordingError(
            f"{poses_path}: {len(kitti_T_cam0)} poses but {n} image frames in {seq} "
            f"(no pose for frame {all_frames[len(kitti_T_cam0)].frame_id})"
        )
    if len(kitti_T_cam0) > n:
        notes.append(f"{poses_path.name} has {len(kitti_T_cam0)} poses; the first {n} used")

    times_path = seq / "times.txt"
    if times_path.is_file():
        t_all = read_times_txt(times_path)
        if len(t_all) < n:
            raise RecordingError(f"{times_path}: {len(t_all)} times but {n} image frames")
        t_all = t_all[:n]
    else:
        warnings.warn(
            f"{seq}: no times.txt; frames are timed at {rate_hz:g} Hz", UserWarning, stacklevel=2
        )
        t_all = np.arange(n, dtype=np.float64) / rate_hz
        notes.append(f"no times.txt: frames timed at {rate_hz:g} Hz")

    idx = np.arange(n)[frames if frames is not None else slice(None)]
    if idx.size == 0:
        raise RecordingError(f"{seq}: the frame selection {frames} is empty (of {n} frames)")
    sel = [all_frames[i] for i in idx]
    width, height = check_image_sizes(sel)

    v_T_c, how = _vehicle_T_cam0(calib, calib_path, vehicle_T_cam0)
    notes.append(how)
    antenna_h = KITTI_CAMERA_HEIGHT_M - v_T_c[2, 3]
    notes.append(
        f"world origin on the ground under the vehicle at frame {sel[0].frame_id}, vehicle "
        f"origin {antenna_h:.3f} m above it (camera 0 at {KITTI_CAMERA_HEIGHT_M} m), x along "
        "its heading, taken as level"
    )
    world_T_v0 = np.eye(4)
    world_T_v0[2, 3] = antenna_h
    c_T_v = invert(v_T_c)
    world_T_kitti = world_T_v0 @ v_T_c @ invert(kitti_T_cam0[idx[0]])
    world_T_vehicle = world_T_kitti @ kitti_T_cam0[idx] @ c_T_v
    world_T_vehicle[:, 3, :] = (0.0, 0.0, 0.0, 1.0)

    t = t_all[idx] - t_all[idx[0]]
    if np.any(np.diff(t) <= 0):
        raise RecordingError(f"{seq}: the selected frames' timestamps do not increase")
    check_pose_steps(
        kitti_T_cam0[idx, :3, 3], t, lambda j: f"{poses_path}, line {idx[j] + 1} (frame {idx[j]})"
    )
    rig = StereoRig(
        width=width,
        height=height,
        fx=float(P0[0, 0]),
        fy=float(P0[1, 1]),
        cx=float(P0[0, 2]),
        cy=float(P0[1, 2]),
        baseline_m=float(baseline),
        vehicle_T_camera=v_T_c,
        camera_height_m=KITTI_CAMERA_HEIGHT_M,
    )
    return Recording(
        name=f"kitti_odometry_{seq.name}",
        root=seq,
        format="kitti_odometry",
        rig=rig,
        t_s=t,
        world_T_vehicle=world_T_vehicle,
        frames=tuple(sel),
        gnss=None,
        odometry=None,
        notes=tuple(notes),
    )


def kitti_sequence_antenna_track(
    poses_path: str | Path, rate_hz: float = 10.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ground-truth OXTS positions of a KITTI odometry pose file at its nominal rate.

    Returns:
        ``(t_s (T,), xyz_m (T, 3))``: frame ``k`` at ``k / rate_hz``; positions of the
        vehicle origin (camera-0 poses moved by the nominal ``vehicle_T_cam0``) in the
        first camera-0 frame.
    """
    poses = read_kitti_poses(poses_path) @ invert(NOMINAL_VEHICLE_T_CAM0)
    return np.arange(len(poses)) / rate_hz, poses[:, :3, 3]
