"""What the sensors deliver at one frame: the GNSS-INS reading and the sensor frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import xyzrpy_to_matrix


@dataclass(frozen=True)
class GnssSample:
    """One frame's GNSS-INS reading.

    Fill rule: when ``valid`` is False the receiver has no fix and the numeric fields
    are zeros (never NaN, so observations stay inside their space); consumers must
    check ``valid``.

    Attributes:
        valid: a fix is available.
        position_m: ``(3,) float64`` antenna position in the world frame.
        rpy_rad: ``(3,) float64`` INS roll, pitch, yaw.
        sigma_m: reported horizontal 1-sigma, metres.
    """

    valid: bool
    position_m: NDArray[np.float64]
    rpy_rad: NDArray[np.float64]
    sigma_m: float

    @property
    def world_T_vehicle(self) -> NDArray[np.float64]:
        """``(4, 4)`` pose of the reading (identity when invalid)."""
        if not self.valid:
            return np.eye(4)
        return xyzrpy_to_matrix(np.concatenate([self.position_m, self.rpy_rad]))


@dataclass(frozen=True)
class SensorFrame:
    """Everything the sensors deliver at one frame, plus the hidden ground truth.

    Attributes:
        index: frame index.
        t_s: timestamp, seconds from episode start.
        left, right: ``(H, W, 3) uint8`` rectified images, or ``None``.
        depth_m: ``(H, W) float32`` stereo depth already computed by the source (0 =
            invalid), or ``None`` to have the env run the stereo matcher on the images.
        gnss: the GNSS-INS reading.
        speed_mps, yaw_rate_rps: odometry (always available).
        world_T_vehicle_true: ``(4, 4)`` ground truth, for the scorer only.
        true_depth_m: ``(H, W) float32`` exact depth where the source knows it.
        labels: ``(H, W) uint8`` semantic labels where the source knows them.
        disparity_px: ``(H, W) float32`` the matcher's disparity (pixels, NaN =
            invalid) where the source has it (a replayed log); the env then uses it
            instead of ``depth_m``, so a replay sees exactly the numbers the matcher
            gave.
    """

    index: int
    t_s: float
    left: NDArray[np.uint8] | None
    right: NDArray[np.uint8] | None
    depth_m: NDArray[np.float32] | None
    gnss: GnssSample
    speed_mps: float
    yaw_rate_rps: float
    world_T_vehicle_true: NDArray[np.float64]
    true_depth_m: NDArray[np.float32] | None = None
    labels: NDArray[np.uint8] | None = None
    disparity_px: NDArray[np.float32] | None = None

