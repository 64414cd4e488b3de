"""Loading one frame's sensor files: images, depth maps, lidar scans.

The replay reads these lazily, frame by frame, through the paths of
:class:`~stereoloc_gym.recordings.types.FrameFiles`. Every failure is a
:class:`~stereoloc_gym.recordings.types.RecordingError` naming the file and the frame.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.recordings.types import FrameFiles, RecordingError

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image file, from the PNG header when it is a PNG
    (no decoding), otherwise by decoding it with OpenCV.

    Raises:
        RecordingError: the file is missing or not a readable image.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            head = f.read(24)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read image ({exc.strerror})") from None
    if head[:8] == _PNG_MAGIC and head[12:16] == b"IHDR":
        w, h = struct.unpack(">II", head[16:24])
        return int(w), int(h)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingError(f"{path}: not a readable image")
    return int(img.shape[1]), int(img.shape[0])


def check_image_sizes(frames: list[FrameFiles] | tuple[FrameFiles, ...]) -> tuple[int, int]:
    """The common size of all left and right images of ``frames`` (PNG headers only).

    Returns:
        ``(width, height)`` pixels of the first frame's left image (or right, when
        there is no left image); ``(0, 0)`` when no frame has images.

    Raises:
        RecordingError: an image differs in size from the first one; the message names
            the frame and both files.
    """
    first: Path | None = None
    size = (0, 0)
    for f in frames:
        for p in (f.left, f.right):
            if p is None:
                continue
            s = image_size(p)
            if first is None:
                first, size = p, s
            elif s != size:
                raise RecordingError(
                    f"frame {f.frame_id}: image size mismatch: {p} is {s[0]}x{s[1]} but "
                    f"{first} is {size[0]}x{size[1]}"
                )
    return size


def load_image(
    path: str | Path, expect_hw: tuple[int, int] | None = None, frame_id: str = "?"
) -> NDArray[np.uint8]:
    """Read a rectified camera image as RGB.

    Args:
        path: a PNG (or any 8-bit format OpenCV reads), grayscale or colour.
        expect_hw: ``(height, width)`` the rig expects, or ``None`` to skip the check.
        frame_id: the frame's name in the log, for messages.

    Returns:
        ``(H, W, 3) uint8`` RGB; a grayscale image is replicated to three channels.

    Raises:
        RecordingError: the file is missing, unreadable, not 8-bit, or of another size
            than ``expect_hw``; the message names the file and the frame.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"frame {frame_id}: image file {path} not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingError(f"frame {frame_id}: {path} is not a readable image")
    if img.dtype != np.uint8:
        raise RecordingError(f"frame {frame_id}: {path} is {img.dtype}, expected 8-bit")
    if img.ndim == 2:
        rgb = np.repeat(img[:, :, None], 3, axis=2)
    elif img.shape[2] == 3:
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.shape[2] == 4:
        rgb = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    else:
        raise RecordingError(f"frame {frame_id}: {path} has {img.shape[2]} channels")
    if expect_hw is not None and rgb.shape[:2] != tuple(expect_hw):
        raise RecordingError(
            f"frame {frame_id}: {path} is {rgb.shape[1]}x{rgb.shape[0]} (WxH), "
            f"the rig expects {expect_hw[1]}x{expect_hw[0]}"
        )
    return np.ascontiguousarray(rgb)


def load_depth(
    path: str | Path, expect_hw: tuple[int, int] | None = None, frame_id: str = "?"
) -> NDArray[np.float32]:
    """Read a stereo depth map in metres (0 = invalid).

    Args:
        path: ``.npy`` holding an ``(H, W)`` float32 array of metres, or a 16-bit
            PNG of millimetres.
        expect_hw: ``(height, width)`` the rig expects, or ``None`` to skip the check.
        frame_id: the frame's name in the log, for messages.

    Returns:
        ``(H, W) float32`` depth_m, finite and non-negative, 0 where invalid.

    Raises:
        RecordingError: the file is missing or unreadable, of the wrong dtype, shape
            or size, or (``.npy``) holds NaN/inf/negative values; the message names
            the file and the frame.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"frame {frame_id}: depth file {path} not found")
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise RecordingError(
                f"frame {frame_id}: {path} is not a readable .npy ({exc})"
            ) from None
        if arr.dtype != np.float32 or arr.ndim != 2:
            raise RecordingError(
                f"frame {frame_id}: {path} holds {arr.dtype} {arr.shape}, expected (H, W) float32"
            )
        bad = ~np.isfinite(arr) | (arr < 0)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise RecordingError(
                f"frame {frame_id}: {path} has {int(bad.sum())} NaN/inf/negative depths "
                f"(first at row {r}, column {c}); write 0 for invalid pixels"
            )
        depth = arr
    elif path.suffix.lower() == ".png":
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise RecordingError(f"frame {frame_id}: {path} is not a readable PNG")
        if img.dtype != np.uint16 or img.ndim != 2:
            raise RecordingError(
                f"frame {frame_id}: {path} is {img.dtype} with shape {img.shape}, "
                "expected a single-channel 16-bit PNG of millimetres"
            )
        depth = img.astype(np.float32) / np.float32(1000.0)
    else:
        raise RecordingError(f"frame {frame_id}: {path}: depth must be .npy or .png")
    if expect_hw is not None and depth.shape != tuple(expect_hw):
        raise RecordingError(
            f"frame {frame_id}: {path} is {depth.shape[1]}x{depth.shape[0]} (WxH), "
            f"the rig expects {expect_hw[1]}x{expect_hw[0]}"
        )
    return np.ascontiguousarray(depth, dtype=np.float32)


def read_velodyne_bin(path: str | Path, frame_id: str = "?") -> NDArray[np.float32]:
    """Read a KITTI Velodyne scan.

    Args:
        path: a ``velodyne_points/data/*.bin`` file of little-endian float32 quadruples.
        frame_id: the frame's name in the log, for messages.

    Returns:
        ``(N, 4) float32`` x, y, z (metres, lidar frame) and reflectance.

    Raises:
        RecordingError: the file is missing, its size is not a multiple of 16 bytes,
            or it holds non-finite values.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"frame {frame_id}: lidar scan {path} not found")
    size = path.stat().st_size
    if size % 16:
        raise RecordingError(
            f"frame {frame_id}: {path} has {size} bytes, not a multiple of 16 "
            "(x, y, z, reflectance float32 records)"
        )
    raw = np.fromfile(path, dtype="<f4")
    pts = raw.reshape(-1, 4).astype(np.float32)
    if not np.all(np.isfinite(pts)):
        raise RecordingError(f"frame {frame_id}: {path} holds non-finite values")
    return pts
