"""What the sensors deliver at one frame: the GNSS-INS reading and the sensor frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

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

    @classmethod
    def no_fix(cls) -> GnssSample:
        """The reading of a frame without a fix (the fill rule: zeros, ``valid`` False)."""
        return cls(valid=False, position_m=np.zeros(3), rpy_rad=np.zeros(3), sigma_m=0.0)

    @classmethod
    def from_arrays(
        cls,
        valid: ArrayLike,
        position_m: ArrayLike,
        rpy_rad: ArrayLike,
        sigma_m: ArrayLike,
        k: int,
    ) -> GnssSample:
        """Frame ``k``'s reading from per-frame arrays (a simulated or recorded series).

        The position and attitude are copied, so the sample does not alias the series.

        Args:
            valid: ``(T,) bool`` fix available per frame.
            position_m: ``(T, 3)`` antenna positions in the world frame, metres.
            rpy_rad: ``(T, 3)`` INS roll, pitch, yaw, radians.
            sigma_m: ``(T,)`` reported horizontal 1-sigma, metres.
            k: the frame index.

        Returns:
            The :class:`GnssSample` of frame ``k`` (the series' fill rule is kept:
            zeros where it has no fix).
        """
        return cls(
            valid=bool(np.asarray(valid)[k]),
            position_m=np.array(np.asarray(position_m)[k], dtype=np.float64),
            rpy_rad=np.array(np.asarray(rpy_rad)[k], dtype=np.float64),
            sigma_m=float(np.asarray(sigma_m)[k]),
        )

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
