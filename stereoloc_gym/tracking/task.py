"""One frame's optimizer task: the search box around the previous estimate and the
constant-velocity and odometry predictions.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.core.geometry import (
    invert,
    perturb,
    relative_delta,
)
from stereoloc_gym.localization.problem import LocalizationProblem, Prior
from stereoloc_gym.optimizers import FrameTask, Optimizer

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
) -> FrameTask:
    """The frame's search task around the previous estimate.

    The d-vector ``X = [dx, dy, dz, rx, ry, rz]`` (m, rad) is a perturbation in the
    centre's frame: pose ``= perturb(centre, X)``, ``centre`` the last of
    ``previous_estimates``. Box: ``+-search_limits * optimizer.box_scale *
    box_factor``. Anchors: ``"previous"`` (zeros) and ``"predicted"`` (the
    constant-velocity prediction ``T1 @ inv(T0) @ T1`` of the seed paper, or the
    odometry displacement when ``cfg.prediction == "odometry"``; clipped into the
    box). ``motion``: the odometry
    displacement; ``motion_sigma``: ``motion_sigma_fraction * search_limits``.

    Args:
        problem: the frame's problem (its cost and prior).
        optimizer: the optimizer the task is for (its ``box_scale``).
        cfg: the tracker configuration.
        previous_estimates: ``(k, 4, 4)``, ``k`` in 1..2, oldest first.
        box_factor: extra scale of the box (> 0).
        budget: evaluations; default ``problem.max_evaluations`` else ``cfg.budget``.
        reinitialized: first tracked frame after (re)initialisation.

    Returns:
        The :class:`~optimizers.base.FrameTask`.
    """
    prev = np.asarray(previous_estimates, dtype=np.float64).reshape(-1, 4, 4)
    if len(prev) == 0:
        raise ValueError("make_frame_task needs at least one previous estimate")
    if not (math.isfinite(box_factor) and box_factor > 0):
        raise ValueError(f"box_factor must be > 0, got {box_factor!r}")
    prior: Prior = problem.prior
    centre = prev[-1].copy()
    nominal = search_limits(cfg, prior.dt_s)
    half = nominal * float(optimizer.box_scale) * float(box_factor)
    low, high = -half, half
    motion = odometry_delta(prior.speed_mps, prior.yaw_rate_rps, prior.dt_s)
    if cfg.prediction == "odometry":
        predicted = np.clip(motion, low, high)
    else:
        cv = constant_velocity_prediction(prev[-2:])
        predicted = np.clip(relative_delta(centre, cv), low, high)
    if budget is None:
        budget = problem.max_evaluations if problem.max_evaluations is not None else cfg.budget

    def cost(X: FloatArray) -> FloatArray:
        return problem.cost(perturb(centre, np.asarray(X, dtype=np.float64).reshape(-1, 6)))

    def to_pose(X: FloatArray) -> FloatArray:
        return perturb(centre, np.asarray(X, dtype=np.float64).reshape(-1, 6))

    def from_pose(T: FloatArray) -> FloatArray:
        return relative_delta(centre, np.asarray(T, dtype=np.float64).reshape(-1, 4, 4))

    return FrameTask(
        cost=cost,
        low=low,
        high=high,
        budget=int(budget),
        anchors={"previous": np.zeros(6), "predicted": predicted},
        motion=motion,
        motion_sigma=cfg.motion_sigma_fraction * nominal,
        frame=prior.frame,
        reinitialized=reinitialized,
        to_pose=to_pose,
        from_pose=from_pose,
    )

