"""The plain types of a recording: its error, its GNSS readings, one frame's files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import StereoLocError


class RecordingError(StereoLocError, ValueError):
    """A recording is missing, malformed or inconsistent; the message names the file
    and, where it applies, the frame or the line."""


@dataclass(frozen=True)
class RecordedGnss:
    """GNSS-INS readings as logged, one per frame.

    Fill rule as :class:`stereoloc_gym.sensing.frames.GnssSample`: zeros where ``valid`` is
    False, never NaN.

    Attributes:
        valid: ``(T,) bool`` a fix is available.
        position_m: ``(T, 3) float64`` antenna position in the world frame.
        rpy_rad: ``(T, 3) float64`` INS roll, pitch, yaw.
        sigma_m: ``(T,) float64`` reported horizontal 1-sigma, metres.
    """

    valid: NDArray[np.bool_]
    position_m: NDArray[np.float64]
    rpy_rad: NDArray[np.float64]
    sigma_m: NDArray[np.float64]


@dataclass(frozen=True)
class FrameFiles:
    """Where one frame's sensor data lives (``None``: the log has none of it).

    Attributes:
        frame_id: the log's own name of the frame (``"000042"``), used in messages.
        left, right: rectified images (PNG; grayscale or colour).
        depth: stereo depth (``.npy`` float32 metres, or 16-bit PNG in millimetres).
        lidar: a scan (KITTI ``.bin``: ``(N, 4) float32`` x, y, z, reflectance in the
            lidar frame).
        disparity: stereo disparity (``.npy`` float32 pixels, NaN where invalid), when
            the log keeps the matcher's own output (the replay then uses it as is).
    """

    frame_id: str
    left: Path | None = None
    right: Path | None = None
    depth: Path | None = None
    lidar: Path | None = None
    disparity: Path | None = None
