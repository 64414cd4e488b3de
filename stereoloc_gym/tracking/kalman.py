"""The constant-velocity Kalman filter (filterpy) that stabilises GNSS-INS readings."""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import (
    wrap_angle,
    xyzrpy_to_matrix,
)
from stereoloc_gym.errors import InvalidValueError, StateError

FloatArray = NDArray[np.float64]


class PoseKalman:
    """Constant-velocity Kalman filter of the vehicle pose (world frame, planar yaw).

    State ``[x, y, z, yaw, vx, vy, vz, yaw_rate]`` (m, rad, m/s, rad/s), velocities in
    the world frame. Process noise: white acceleration (piecewise constant per step,
    ``filterpy.common.Q_discrete_white_noise``) of 1-sigma ``accel_sigma_mps2`` on each
    axis and ``yaw_accel_sigma_rps2`` on yaw. Measurements:

    * GNSS-INS (:meth:`update_gnss`): position with the reported 1-sigma on every axis,
      and the INS yaw with ``heading_sigma_rad``. Yaw is wrapped: the measurement is
      unwrapped next to the state before the update and the state wrapped after.
    * odometry (:meth:`update_odometry`): forward speed ``vx cos(yaw) + vy sin(yaw)``,
      zero lateral speed ``-vx sin(yaw) + vy cos(yaw)`` and the yaw rate, linearised
      at the current yaw.

    Args:
        dt_s: time step of :meth:`predict`, seconds.
        accel_sigma_mps2: white-acceleration 1-sigma.
        yaw_accel_sigma_rps2: white yaw-acceleration 1-sigma, rad/s^2.
        heading_sigma_rad: 1-sigma of the INS yaw reading.
    """

    def __init__(
        self,
        dt_s: float,
        accel_sigma_mps2: float = 1.0,
        yaw_accel_sigma_rps2: float = math.radians(20.0),
        heading_sigma_rad: float = math.radians(1.0),
    ) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidValueError(f"dt_s must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.heading_sigma_rad = float(heading_sigma_rad)
        kf = KalmanFilter(dim_x=8, dim_z=4)
        kf.F = np.eye(8)
        kf.F[:4, 4:] = np.eye(4) * self.dt_s
        Q = np.zeros((8, 8))
        sig = [accel_sigma_mps2] * 3 + [yaw_accel_sigma_rps2]
        for i, s in enumerate(sig):
            q = Q_discrete_white_noise(dim=2, dt=self.dt_s, var=float(s) ** 2)
            Q[np.ix_([i, i + 4], [i, i + 4])] = q
        kf.Q = Q
        kf.H = np.hstack([np.eye(4), np.zeros((4, 4))])
        self.kf = kf
        self.initialized = False

    def reset(
        self,
        position_m: FloatArray,
        yaw_rad: float,
        sigma_m: float,
        velocity_mps: FloatArray | None = None,
        yaw_rate_rps: float = 0.0,
        velocity_sigma_mps: float = 20.0,
        yaw_rate_sigma_rps: float = math.radians(30.0),
    ) -> None:
        """Start from one reading: position ``(3,)`` m with 1-sigma ``sigma_m``, yaw rad."""
        v = np.zeros(3) if velocity_mps is None else np.asarray(velocity_mps, float)
        self.kf.x = np.concatenate([np.asarray(position_m, float), [yaw_rad], v, [yaw_rate_rps]])
        self.kf.x[3] = wrap_angle(self.kf.x[3])
        var = [sigma_m**2] * 3 + [self.heading_sigma_rad**2]
        var += [velocity_sigma_mps**2] * 3 + [yaw_rate_sigma_rps**2]
        self.kf.P = np.diag(np.asarray(var, float))
        self.initialized = True

    def predict(self) -> None:
        """Propagate one step of ``dt_s``."""
        self._need()
        self.kf.predict()
        self.kf.x[3] = wrap_angle(self.kf.x[3])

    def update_gnss(self, position_m: FloatArray, yaw_rad: float, sigma_m: float) -> None:
        """Fuse a GNSS-INS reading: position ``(3,)`` m (1-sigma ``sigma_m``), yaw rad."""
        self._need()
        if not (math.isfinite(sigma_m) and sigma_m > 0):
            raise InvalidValueError(f"GNSS sigma_m must be > 0, got {sigma_m!r}")
        yaw = self.kf.x[3] + wrap_angle(yaw_rad - self.kf.x[3])
        z = np.concatenate([np.asarray(position_m, float), [yaw]])
        R = np.diag([sigma_m**2] * 3 + [self.heading_sigma_rad**2])
        self.kf.update(z, R=R)
        self.kf.x[3] = wrap_angle(self.kf.x[3])

    def update_odometry(
        self,
        speed_mps: float,
        yaw_rate_rps: float,
        speed_sigma_mps: float = 0.1,
        lateral_sigma_mps: float = 0.2,
        yaw_rate_sigma_rps: float = math.radians(0.5),
    ) -> None:
        """Fuse wheel speed, the zero-lateral-speed constraint and the yaw rate."""
        self._need()
        c, s = math.cos(self.kf.x[3]), math.sin(self.kf.x[3])
        H = np.zeros((3, 8))
        H[0, 4:6] = [c, s]
        H[1, 4:6] = [-s, c]
        H[2, 7] = 1.0
        R = np.diag([speed_sigma_mps**2, lateral_sigma_mps**2, yaw_rate_sigma_rps**2])
        self.kf.update(np.array([speed_mps, 0.0, yaw_rate_rps]), R=R, H=H)
        self.kf.x[3] = wrap_angle(self.kf.x[3])

    @property
    def state(self) -> FloatArray:
        """``(8,)`` copy of ``[x, y, z, yaw, vx, vy, vz, yaw_rate]``."""
        return np.array(self.kf.x, dtype=np.float64).reshape(8)

    @property
    def covariance(self) -> FloatArray:
        """``(8, 8)`` copy of the state covariance."""
        return np.array(self.kf.P, dtype=np.float64)

    def predicted_heading(self) -> tuple[float, float]:
        """The yaw one step of ``dt_s`` ahead and its 1-sigma, rad (the filter is unchanged).

        Returns:
            ``(yaw, sigma)``: the predicted state's yaw (wrapped) and the square root of
            its predicted variance ``(F P F^T + Q)[3, 3]``.
        """
        self._need()
        kf = self.kf
        x = kf.F @ np.asarray(kf.x, dtype=np.float64).reshape(8)
        P = kf.F @ np.asarray(kf.P, dtype=np.float64) @ kf.F.T + kf.Q
        return float(wrap_angle(x[3])), float(math.sqrt(max(P[3, 3], 0.0)))

    def pose(self, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> FloatArray:
        """The ``(4, 4)`` pose of the state, with roll and pitch given (from the INS)."""
        x = self.state
        return xyzrpy_to_matrix([x[0], x[1], x[2], roll_rad, pitch_rad, x[3]])

    def pose_one_step_back(self, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> FloatArray:
        """The pose ``dt_s`` earlier under the state's velocity and yaw rate."""
        x = self.state
        p = x[:3] - x[4:7] * self.dt_s
        yaw = float(wrap_angle(x[3] - x[7] * self.dt_s))
        return xyzrpy_to_matrix([p[0], p[1], p[2], roll_rad, pitch_rad, yaw])

    def _need(self) -> None:
        if not self.initialized:
            raise StateError("PoseKalman used before reset()")
