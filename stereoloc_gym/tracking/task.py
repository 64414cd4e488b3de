"""One frame's optimizer task: the search box around the previous estimate and the
constant-velocity and odometry predictions.

:func:`offset_task` is the one builder of a search over offsets from a centre pose;
:func:`make_frame_task` (tracking) and the calibration task both use it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.core.geometry import (
    invert,
    perturb,
    relative_delta,
)
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.localization.problem import LocalizationProblem, Prior
from stereoloc_gym.optimizers import FrameTask, Optimizer
from stereoloc_gym.optimizers.base import PREDICTIONS

FloatArray = NDArray[np.float64]


def search_limits(cfg: TrackerConfig, dt_s: float) -> FloatArray:
    """Nominal half-widths ``(6,)`` ``[dx, dy, dz, rx, ry, rz]`` (m, rad) of one frame.

    ``dx = max_speed * dt``; ``dy = dz = max(lateral_fraction * dx, min_lateral_m)``;
    ``rx = ry = max_roll_pitch``; ``rz = max_yaw_rate * dt``. At the defaults and 10 Hz:
    2 m, 0.6 m, 0.6 m, 1 deg, 1 deg, 3 deg.
    """
    fwd = cfg.max_speed_mps * dt_s
    lat = max(cfg.lateral_fraction * fwd, cfg.min_lateral_m)
    rp = math.radians(cfg.max_roll_pitch_deg)
    return np.array([fwd, lat, lat, rp, rp, math.radians(cfg.max_yaw_rate_dps) * dt_s])


def constant_velocity_prediction(previous: FloatArray) -> FloatArray:
    """``T1 @ inv(T0) @ T1`` from ``(2, 4, 4)`` poses ``[T0, T1]`` (or ``T1`` if only one)."""
    P = np.asarray(previous, dtype=np.float64).reshape(-1, 4, 4)
    if len(P) < 2:
        return P[-1].copy()
    T0, T1 = P[-2], P[-1]
    return T1 @ (invert(T0) @ T1)


def odometry_delta(speed_mps: float, yaw_rate_rps: float, dt_s: float) -> FloatArray:
    """``(6,)`` motion over ``dt_s`` in the vehicle frame: a circular arc's chord and yaw."""
    dyaw = yaw_rate_rps * dt_s
    dist = speed_mps * dt_s
    return np.array([dist * math.cos(dyaw / 2), dist * math.sin(dyaw / 2), 0.0, 0.0, 0.0, dyaw])


def make_frame_task(
    problem: LocalizationProblem,
    optimizer: Optimizer,
    cfg: TrackerConfig,
    previous_estimates: FloatArray,
    *,
    box_factor: float = 1.0,
    budget: int | None = None,
    reinitialized: bool = False,
    rotation_interval: tuple[ArrayLike, ArrayLike] | None = None,
) -> FrameTask:
    """The frame's search task around the previous estimate.

    The d-vector ``X = [dx, dy, dz, rx, ry, rz]`` (m, rad) is a perturbation in the
    centre's frame: pose ``= perturb(centre, X)``, ``centre`` the last of
    ``previous_estimates``. Box: ``+-search_limits * optimizer.box_scale *
    box_factor``. Anchors: ``"previous"`` (zeros) and ``"predicted"`` (the
    constant-velocity prediction ``T1 @ inv(T0) @ T1`` of the seed paper, or the
    odometry displacement when ``cfg.prediction == "odometry"``, unless the
    optimizer's ``prediction`` names one; clipped into the box). ``motion``: the odometry
    displacement; ``motion_sigma``: ``motion_sigma_fraction * search_limits``.

    Args:
        problem: the frame's problem (its cost and prior).
        optimizer: the optimizer the task is for (its ``box_scale``).
        cfg: the tracker configuration.
        previous_estimates: ``(k, 4, 4)``, ``k`` in 1..2, oldest first.
        box_factor: extra scale of the box (> 0).
        budget: evaluations; default ``problem.max_evaluations`` else ``cfg.budget``.
        reinitialized: first tracked frame after (re)initialisation.
        rotation_interval: ``(offsets, half_widths)``, each ``(3,)`` rad (roll, pitch,
            yaw): the rotation search is narrowed to ``offsets +- half_widths`` inside
            the box (:func:`narrow_rotation`; the hand-over frame passes the Kalman
            filter's prediction and uncertainty, see
            :class:`~stereoloc_gym.tracking.tracker.Tracker`). ``None``: the box.

    Returns:
        The :class:`~stereoloc_gym.optimizers.base.FrameTask`.
    """
    prev = np.asarray(previous_estimates, dtype=np.float64).reshape(-1, 4, 4)
    if len(prev) == 0:
        raise InvalidValueError("make_frame_task needs at least one previous estimate")
    if not (math.isfinite(box_factor) and box_factor > 0):
        raise InvalidValueError(f"box_factor must be > 0, got {box_factor!r}")
    scale = float(optimizer.box_scale)
    if not (math.isfinite(scale) and scale >= 0):
        raise InvalidValueError(
            f"optimizer {optimizer.name!r}: box_scale must be >= 0, got {scale!r}"
        )
    prior: Prior = problem.prior
    centre = prev[-1].copy()
    nominal = search_limits(cfg, prior.dt_s)
    half = nominal * scale * float(box_factor)
    motion = odometry_delta(prior.speed_mps, prior.yaw_rate_rps, prior.dt_s)
    mode = getattr(optimizer, "prediction", None) or cfg.prediction
    if mode not in PREDICTIONS:
        raise InvalidValueError(
            f"optimizer {optimizer.name!r}: prediction must be one of {PREDICTIONS}, "
            f"got {mode!r}"
        )
    if mode == "odometry":
        predicted = motion
    else:
        predicted = relative_delta(centre, constant_velocity_prediction(prev[-2:]))
    if budget is None:
        budget = problem.max_evaluations if problem.max_evaluations is not None else cfg.budget

    def cost(X: FloatArray) -> FloatArray:
        return problem.cost(perturb(centre, np.asarray(X, dtype=np.float64).reshape(-1, 6)))

    def to_pose(X: FloatArray) -> FloatArray:
        return perturb(centre, np.asarray(X, dtype=np.float64).reshape(-1, 6))

    def from_pose(T: FloatArray) -> FloatArray:
        return relative_delta(centre, np.asarray(T, dtype=np.float64).reshape(-1, 4, 4))

    task = offset_task(
        cost,
        half,
        budget,
        predicted=predicted,
        motion=motion,
        motion_sigma=cfg.motion_sigma_fraction * nominal,
        frame=prior.frame,
        reinitialized=reinitialized,
        to_pose=to_pose,
        from_pose=from_pose,
    )
    if rotation_interval is not None:
        narrow_rotation(task, *rotation_interval)
    return task


def narrow_rotation(task: FrameTask, offset_rad: ArrayLike, half_width_rad: ArrayLike) -> None:
    """Narrow a pose task's rotation ranges (indices 3-5: roll, pitch, yaw) to
    ``offset +- half_width`` inside its box, in place; the anchors are clipped into the
    new box.

    Args:
        task: a pose task (``d = 6``).
        offset_rad: ``(3,)`` centres of the roll, pitch and yaw ranges, rad.
        half_width_rad: ``(3,)`` half-widths, rad (>= 0).

    Raises:
        InvalidValueError: a malformed or non-finite offset, or a negative half-width.
    """
    c = np.asarray(offset_rad, dtype=np.float64)
    w = np.asarray(half_width_rad, dtype=np.float64)
    if c.shape != (3,) or w.shape != (3,) or not np.isfinite(c).all() or not np.isfinite(w).all():
        raise InvalidValueError(
            f"rotation interval must be (3,) finite offsets and half-widths, got "
            f"{offset_rad!r}, {half_width_rad!r}"
        )
    if (w < 0).any():
        raise InvalidValueError(f"rotation half-widths must be >= 0, got {half_width_rad!r}")
    lo, hi = task.low[3:6].copy(), task.high[3:6].copy()
    c = np.clip(c, lo, hi)
    task.low = task.low.copy()
    task.high = task.high.copy()
    task.low[3:6] = np.maximum(lo, c - w)
    task.high[3:6] = np.minimum(hi, c + w)
    task.anchors = {k: np.clip(v, task.low, task.high) for k, v in task.anchors.items()}


def offset_task(
    cost: Callable[[FloatArray], FloatArray],
    half_width: ArrayLike,
    budget: int,
    *,
    predicted: ArrayLike | None = None,
    motion: FloatArray | None = None,
    motion_sigma: FloatArray | None = None,
    frame: int = 0,
    reinitialized: bool = True,
    to_pose: Callable[[FloatArray], FloatArray] | None = None,
    from_pose: Callable[[FloatArray], FloatArray] | None = None,
) -> FrameTask:
    """A search over offsets ``X`` from a centre: the one builder of the tracking and
    calibration tasks.

    ``X = 0`` is the centre (the previous estimate of a tracked frame, the hand-measured
    guess of a calibration). The box is ``+-half_width``; the anchors are
    ``"previous"`` (zeros: the centre) and ``"predicted"`` (``predicted`` clipped into
    the box, zeros when ``None``).

    Args:
        cost: batched objective ``(N, d) -> (N,)`` of offsets.
        half_width: ``(d,)`` half-widths of the box, ``>= 0`` (for poses: m, rad).
        budget: evaluations allowed, ``>= 0``.
        predicted: ``(d,)`` predicted offset, or ``None``.
        motion: ``(d,)`` odometry displacement (particle filters), or ``None``.
        motion_sigma: ``(d,)`` process noise 1-sigma, or ``None``.
        frame: frame index, for error messages.
        reinitialized: stateful optimizers drop their state.
        to_pose, from_pose: offsets to ``(N, 4, 4)`` poses and back, or ``None``.

    Returns:
        The :class:`~stereoloc_gym.optimizers.FrameTask`.

    Raises:
        ValueError: a malformed or negative half-width, a predicted offset of another
            shape, or a negative budget.
    """
    half = np.asarray(half_width, dtype=np.float64)
    if half.ndim != 1 or not np.isfinite(half).all() or (half < 0).any():
        raise InvalidValueError(f"half_width must be (d,) finite values >= 0, got {half_width!r}")
    if int(budget) < 0:
        raise InvalidValueError(f"budget must be >= 0, got {budget!r}")
    low, high = -half, half.copy()
    if predicted is None:
        anchor = np.zeros(len(half))
    else:
        p = np.asarray(predicted, dtype=np.float64)
        if p.shape != half.shape:
            raise InvalidValueError(f"predicted has shape {p.shape}, the box {half.shape}")
        anchor = np.clip(p, low, high)
    return FrameTask(
        cost=cost,
        low=low,
        high=high,
        budget=int(budget),
        anchors={"previous": np.zeros(len(half)), "predicted": anchor},
        motion=motion,
        motion_sigma=motion_sigma,
        frame=int(frame),
        reinitialized=bool(reinitialized),
        to_pose=to_pose,
        from_pose=from_pose,
    )
