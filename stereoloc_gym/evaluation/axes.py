"""Pose errors split along the vehicle's axes: along the road, across it, vertical, and
the heading error, so a tracker that slides along a street is told apart from one that
drifts sideways."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.core.metrics import check_poses
from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrackWindow:
    """Where a run held the track: from its start until the first tracked frame beyond
    the loss radius.

    Attributes:
        start_frame: the first frame of the window (the first tracked frame, or with
            ``after_convergence`` the first tracked frame within the radius); ``None``
            if there is none (then ``holds`` is all false).
        lost_frame: the first tracked frame at or after ``start_frame`` beyond the
            radius, or ``None`` if the track holds to the end.
        holds: ``(T,) bool`` the tracked frames from ``start_frame`` up to (not
            including) ``lost_frame``.
    """

    start_frame: int | None
    lost_frame: int | None
    holds: NDArray[np.bool_]


def track_window(
    tracked: ArrayLike, error_m: ArrayLike, lost_m: float, *, after_convergence: bool = False
) -> TrackWindow:
    """The :class:`TrackWindow` of one run.

    Args:
        tracked: ``(T,) bool`` the frames the tracker estimated from depth alone.
        error_m: ``(T,) float64`` the translation error per frame, metres.
        lost_m: the error that counts as the track lost, metres.
        after_convergence: start the window at the first tracked frame within
            ``lost_m`` instead of the first tracked frame, so a run that starts from a
            bootstrap farther off than ``lost_m`` and converges is not counted as lost at
            its first frame.

    Raises:
        InvalidValueError: the shapes differ or are not ``(T,)``.
    """
    trk = np.asarray(tracked, bool)
    err = np.asarray(error_m, np.float64)
    if trk.ndim != 1 or trk.shape != err.shape:
        raise InvalidValueError(f"tracked has shape {trk.shape}, error_m {err.shape}: "
                                "expected both (T,)")  # fmt: skip
    candidates = trk & (err <= lost_m) if after_convergence else trk
    first = np.flatnonzero(candidates)
    holds = np.zeros(trk.shape, bool)
    if not first.size:
        return TrackWindow(None, None, holds)
    start = int(first[0])
    beyond = np.flatnonzero(trk & (err > lost_m))
    beyond = beyond[beyond >= start]
    lost = int(beyond[0]) if beyond.size else None
    holds[start : len(trk) if lost is None else lost] = True
    return TrackWindow(start, lost, holds & trk)


@dataclass(frozen=True)
class AxisErrors:
    """Signed errors of estimated poses in the true vehicle frame (x forward, y left,
    z up) per frame.

    Attributes:
        along_m: ``(T,) float64`` position error along the true heading, metres
            (positive: the estimate is ahead).
        cross_m: ``(T,) float64`` across it, metres (positive: to the left).
        up_m: ``(T,) float64`` vertical, metres (positive: above).
        yaw_deg: ``(T,) float64`` heading of the estimate minus the true heading, in
            (-180, 180] degrees (positive: turned left).
    """

    along_m: FloatArray
    cross_m: FloatArray
    up_m: FloatArray
    yaw_deg: FloatArray

    def __len__(self) -> int:
        return len(self.along_m)

    def rms(self, mask: ArrayLike | None = None) -> dict[str, float]:
        """RMS of each component over the frames of ``mask`` (``(T,) bool``; all if
        ``None``): ``along_m``, ``cross_m``, ``up_m``, ``yaw_deg`` (NaN over no
        frames)."""
        sel = np.ones(len(self), bool) if mask is None else np.asarray(mask, bool)
        if sel.shape != (len(self),):
            raise InvalidValueError(f"mask has shape {sel.shape}, expected ({len(self)},)")
        out = {}
        for name in ("along_m", "cross_m", "up_m", "yaw_deg"):
            v = getattr(self, name)[sel]
            out[name] = float(np.sqrt(np.mean(v**2))) if v.size else float("nan")
        return out


def heading_deg(world_T_vehicle: ArrayLike) -> FloatArray:
    """``(T,) float64`` heading (yaw about world z of the vehicle's x axis), degrees in
    (-180, 180], of ``(T, 4, 4)`` poses."""
    T = check_poses(world_T_vehicle, "world_T_vehicle")
    return np.degrees(np.arctan2(T[:, 1, 0], T[:, 0, 0]))


def axis_errors(world_T_est: ArrayLike, world_T_true: ArrayLike) -> AxisErrors:
    """The errors of ``world_T_est`` against ``world_T_true``, both ``(T, 4, 4)``
    world_T_vehicle, split along the true vehicle's axes (see :class:`AxisErrors`).

    Raises:
        InvalidValueError: shapes differ or are not ``(T, 4, 4)``, or a pose is not finite.
    """
    est = check_poses(world_T_est, "world_T_est")
    true = check_poses(world_T_true, "world_T_true")
    if est.shape != true.shape:
        raise InvalidValueError(f"world_T_est has shape {est.shape}, world_T_true {true.shape}")
    d_world = est[:, :3, 3] - true[:, :3, 3]
    d_vehicle = np.einsum("tji,tj->ti", true[:, :3, :3], d_world)  # R^T d
    dyaw = heading_deg(est) - heading_deg(true)
    dyaw = -((-dyaw + 180.0) % 360.0 - 180.0)  # wrap to (-180, 180]
    return AxisErrors(d_vehicle[:, 0].copy(), d_vehicle[:, 1].copy(), d_vehicle[:, 2].copy(),
                      dyaw)  # fmt: skip
