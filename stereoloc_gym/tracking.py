"""The tracking loop: Kalman bootstrap from GNSS-INS, then depth-only tracking.

Pieces, each usable alone:

* :class:`PoseKalman`: a constant-velocity Kalman filter (filterpy) over
  ``[x, y, z, yaw, vx, vy, vz, yaw_rate]`` fed the GNSS-INS readings (and odometry);
  it stabilises the readings during bootstrap frames.
* :class:`BootstrapPolicy`: the seed paper's protocol, frame by frame (below).
* :func:`search_limits` and :func:`make_frame_task`: one frame's
  :class:`~optimizers.base.FrameTask` around the previous estimate.
* :class:`Tracker`: one episode's loop; :meth:`Tracker.step` takes the frame's
  :class:`~stereoloc_gym.problem.LocalizationProblem` and returns a :class:`TrackStep`.
* :func:`run_episode`: a whole ``StereoLoc-v0`` episode with the tracker, summarised.

**Protocol** (:class:`BootstrapPolicy`, ``b = bootstrap_frames``):

1. Frames ``0 .. b-1`` are *bootstrap* frames: the estimate is the Kalman state, the
   filter is fed the GNSS-INS readings; no cost is evaluated. GNSS must be valid at
   frame 0, else :class:`BootstrapError` (there is nothing to start from; no silent
   fallback).
2. The first frame after a bootstrap run is tracked, and is where the tracker is
   (re)initialised from the Kalman state: previous estimates become the last Kalman
   pose ``T1`` and ``T0``, that pose moved back one frame by the Kalman velocity and
   yaw rate, so the constant-velocity prediction ``T1 @ inv(T0) @ T1`` carries the
   filter's motion; the optimizer is ``reset()`` and the task has
   ``reinitialized=True``. These frames are :attr:`Tracker.init_frames`.
3. *Track* frames: the optimizer searches the depth cost around the previous estimate;
   GNSS is ignored even while it stays valid.
4. With ``reinit_on_gnss_return`` (default), each valid GNSS frame that follows an
   invalid one starts a *reinit* run of ``b`` frames (a fresh Kalman filter, estimates
   from it), then back to 2. On ``missing_gps`` (GNSS 5 frames on, 5 off) this gives
   bootstrap 0-4, track 5-9 (initialised at 5), reinit 10-14, track 15-19
   (initialised at 15), ...
5. A run cut short by an outage (fewer than ``b`` valid frames) still initialises the
   tracker from the Kalman state as it stands at the first outage frame.

Roll and pitch are not filtered: bootstrap poses take them from the INS reading
(0.3 deg class, far below what the filter could add). Budgets are evaluations; wall
time (``time.perf_counter``) is reported only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from optimizers import FrameTask, Optimizer, checked_solve, make_optimizer
from stereoloc_gym.geometry import (
    invert,
    matrix_to_xyzrpy,
    perturb,
    relative_delta,
    wrap_angle,
    xyzrpy_to_matrix,
)
from stereoloc_gym.metrics import EpisodeSummary, StepErrorsBatch, summarize
from stereoloc_gym.problem import LocalizationProblem, Prior
from stereoloc_gym.scenario import TrackerConfig

FloatArray = NDArray[np.float64]
Mode = Literal["bootstrap", "track", "reinit"]
MODES: tuple[Mode, ...] = ("bootstrap", "track", "reinit")


class BootstrapError(RuntimeError):
    """The tracker cannot bootstrap: no GNSS-INS reading at the episode's first frame."""


def check_tracker_config(cfg: TrackerConfig) -> None:
    """Semantic checks of a :class:`TrackerConfig`; raises ``ValueError`` naming the key."""
    positive = (
        "budget", "bootstrap_frames", "max_speed_mps", "max_yaw_rate_dps",
        "max_roll_pitch_deg", "kalman_accel_sigma_mps2", "kalman_yaw_accel_sigma_dps2",
        "kalman_heading_sigma_deg",
    )  # fmt: skip
    for key in positive:
        v = getattr(cfg, key)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"tracker.{key} must be > 0, got {v!r}")
    for key in ("lateral_fraction", "min_lateral_m", "motion_sigma_fraction"):
        v = getattr(cfg, key)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"tracker.{key} must be >= 0, got {v!r}")


# --------------------------------------------------------------------------- Kalman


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
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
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
            raise ValueError(f"GNSS sigma_m must be > 0, got {sigma_m!r}")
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
            raise RuntimeError("PoseKalman used before reset()")


# --------------------------------------------------------------------------- policy


@dataclass(frozen=True)
class PolicyDecision:
    """What :class:`BootstrapPolicy` decides for one frame.

    Attributes:
        mode: ``"bootstrap"`` (first run), ``"reinit"`` (a later run) or ``"track"``.
        new_run: this frame starts a bootstrap run (the Kalman filter starts afresh).
        initialize: a tracked frame on which the tracker is (re)initialised from the
            Kalman state of the previous frame.
    """

    mode: Mode
    new_run: bool = False
    initialize: bool = False


class BootstrapPolicy:
    """Frame-by-frame bootstrap / track / reinit decisions (see the module docstring).

    Args:
        bootstrap_frames: ``b >= 1``.
        reinit_on_gnss_return: start a reinit run when GNSS returns after an outage.
    """

    def __init__(self, bootstrap_frames: int, reinit_on_gnss_return: bool = True) -> None:
        if int(bootstrap_frames) < 1:
            raise ValueError(f"bootstrap_frames must be >= 1, got {bootstrap_frames!r}")
        self.bootstrap_frames = int(bootstrap_frames)
        self.reinit_on_gnss_return = bool(reinit_on_gnss_return)
        self._started = False
        self._runs = 0  # bootstrap runs started
        self._in_run = 0  # frames done in the current run (0: not in a run)
        self._pending = False  # a run ended; the next tracked frame initialises
        self._prev_valid = False

    def decide(self, frame: int, gnss_valid: bool) -> PolicyDecision:
        """Decide the mode of ``frame`` (frames must come in order, once each).

        Raises:
            BootstrapError: GNSS invalid at the first frame.
        """
        if not self._started and not gnss_valid:
            raise BootstrapError(
                f"frame {frame}: no valid GNSS-INS reading at the start of the episode; the "
                f"tracker bootstraps from {self.bootstrap_frames} GNSS frames (tracker."
                "bootstrap_frames). Use an outage script that leaves GNSS at the start."
            )
        returned = gnss_valid and not self._prev_valid and self.reinit_on_gnss_return
        continuing = 0 < self._in_run < self.bootstrap_frames
        self._prev_valid = bool(gnss_valid)
        if gnss_valid and (not self._started or continuing or returned):
            new_run = not continuing
            if new_run:
                self._runs += 1
            self._started = True
            self._in_run = 1 if new_run else self._in_run + 1
            self._pending = True
            return PolicyDecision("bootstrap" if self._runs == 1 else "reinit", new_run=new_run)
        self._in_run = 0
        init, self._pending = self._pending, False
        return PolicyDecision("track", initialize=init)


# --------------------------------------------------------------------------- tasks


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


# --------------------------------------------------------------------------- tracker


@dataclass(frozen=True)
class TrackStep:
    """The tracker's output for one frame.

    Attributes:
        frame: frame index.
        mode: ``"bootstrap"``, ``"track"`` or ``"reinit"``.
        estimate: ``(4, 4)`` pose estimate ``world_T_vehicle``.
        evaluations: cost evaluations spent (0 on bootstrap/reinit frames).
        search_ms: wall time of the optimizer's search, ms (0 when none ran).
        cost: cost of the estimate, ``None`` on bootstrap/reinit frames.
        reinitialized: the tracker was (re)initialised from the Kalman state here.
        budget: the frame's evaluation budget (0 on bootstrap/reinit frames).
    """

    frame: int
    mode: Mode
    estimate: FloatArray
    evaluations: int
    search_ms: float
    cost: float | None
    reinitialized: bool
    budget: int = 0


class Tracker:
    """One episode of bootstrap-then-track localization.

    Args:
        optimizer_name: registry name; ``None`` takes ``cfg.optimizer``.
        cfg: the scenario's :class:`TrackerConfig`.
        rng: the optimizer's only source of randomness (derive it from the episode seed).
        **optimizer_params: the optimizer's parameters.

    Attributes:
        optimizer: the optimizer instance.
        policy: the :class:`BootstrapPolicy`.
        kalman: the :class:`PoseKalman` (created at the first frame, when ``dt`` is known).
        init_frames: frames at which the tracker was (re)initialised from the Kalman state.
        modes: the mode of every frame stepped so far.
    """

    def __init__(
        self,
        optimizer_name: str | None,
        cfg: TrackerConfig,
        rng: np.random.Generator,
        **optimizer_params: Any,
    ) -> None:
        check_tracker_config(cfg)
        self.cfg = cfg
        self.optimizer_name = optimizer_name or cfg.optimizer
        self.optimizer = make_optimizer(self.optimizer_name, rng, **optimizer_params)
        self.policy = BootstrapPolicy(cfg.bootstrap_frames, cfg.reinit_on_gnss_return)
        self.kalman: PoseKalman | None = None
        self.init_frames: list[int] = []
        self.modes: list[Mode] = []
        self._history: list[FloatArray] = []
        self._last_rp = (0.0, 0.0)

    @property
    def estimate(self) -> FloatArray | None:
        """The latest ``(4, 4)`` estimate, ``None`` before the first step."""
        return self._history[-1].copy() if self._history else None

    def step(
        self, problem: LocalizationProblem, *, box_factor: float = 1.0, budget: int | None = None
    ) -> TrackStep:
        """Estimate the pose of the problem's frame.

        Args:
            problem: the frame's problem (frames in order, once each).
            box_factor: scale of the search box on tracked frames.
            budget: evaluations of a tracked frame; default ``problem.max_evaluations``
                else ``cfg.budget``.

        Raises:
            BootstrapError: no GNSS at the first frame.
            OptimizerError: the optimizer misbehaved (names it and the frame).
        """
        prior = problem.prior
        dec = self.policy.decide(prior.frame, prior.gnss_valid)
        self.modes.append(dec.mode)
        if dec.mode != "track":
            est = self._bootstrap(prior, dec.new_run)
            self._push(est)
            return TrackStep(prior.frame, dec.mode, est.copy(), 0, 0.0, None, False)
        if dec.initialize:
            assert self.kalman is not None
            rp = self._last_rp
            self._history = [self.kalman.pose_one_step_back(*rp), self.kalman.pose(*rp)]
            self.optimizer.reset()
            self.init_frames.append(prior.frame)
        task = make_frame_task(
            problem,
            self.optimizer,
            self.cfg,
            np.array(self._history[-2:]),
            box_factor=box_factor,
            budget=budget,
            reinitialized=dec.initialize,
        )
        t0 = time.perf_counter()
        res = checked_solve(self.optimizer, task)
        ms = (time.perf_counter() - t0) * 1e3
        est = perturb(self._history[-1], res.x)
        self._push(est)
        return TrackStep(
            prior.frame, "track", est.copy(), int(res.evaluations), ms, float(res.cost),
            dec.initialize, task.budget,
        )  # fmt: skip

    def _bootstrap(self, prior: Prior, new_run: bool) -> FloatArray:
        cfg = self.cfg
        g = matrix_to_xyzrpy(prior.gnss_world_T_vehicle)
        if self.kalman is None:
            self.kalman = PoseKalman(
                prior.dt_s,
                cfg.kalman_accel_sigma_mps2,
                math.radians(cfg.kalman_yaw_accel_sigma_dps2),
                math.radians(cfg.kalman_heading_sigma_deg),
            )
        kf = self.kalman
        if new_run:
            if cfg.kalman_use_odometry:
                v = prior.speed_mps * np.array([math.cos(g[5]), math.sin(g[5]), 0.0])
                kf.reset(g[:3], g[5], prior.gnss_sigma_m, v, prior.yaw_rate_rps, 1.0)
            else:
                kf.reset(g[:3], g[5], prior.gnss_sigma_m, velocity_sigma_mps=cfg.max_speed_mps)
        else:
            kf.predict()
            kf.update_gnss(g[:3], g[5], prior.gnss_sigma_m)
            if cfg.kalman_use_odometry:
                kf.update_odometry(prior.speed_mps, prior.yaw_rate_rps)
        self._last_rp = (float(g[3]), float(g[4]))
        return kf.pose(*self._last_rp)

    def _push(self, est: FloatArray) -> None:
        self._history = [*self._history[-1:], est]


# --------------------------------------------------------------------------- episodes


@dataclass(frozen=True)
class StepRecord:
    """One frame of an episode run (JSON-friendly scalars)."""

    frame: int
    t_s: float
    mode: Mode
    gnss_valid: bool
    translation_m: float
    rotation_deg: float
    feature_space: float
    evaluations: int
    search_ms: float
    cost: float | None
    reinitialized: bool


def _json_float(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass
class EpisodeResult:
    """A tracked episode: per-frame records, estimates and summaries.

    Attributes:
        scenario: scenario name.
        optimizer: optimizer name.
        seed: episode seed.
        records: one :class:`StepRecord` per scored frame.
        estimates: ``(T, 4, 4)`` the scored estimates.
        summary: :func:`~stereoloc_gym.metrics.summarize` over all frames.
        summary_tracked: the same over the tracked frames only (``None`` if none).
        init_frames: frames where the tracker was (re)initialised from the Kalman state.
        ms_per_frame: mean search wall time over tracked frames, ms (0 if none).
        evaluations_per_frame: mean evaluations over tracked frames (0 if none).
        terminated: the env stopped the episode on divergence.
    """

    scenario: str
    optimizer: str
    seed: int
    records: list[StepRecord]
    estimates: FloatArray
    summary: EpisodeSummary
    summary_tracked: EpisodeSummary | None
    init_frames: list[int]
    ms_per_frame: float
    evaluations_per_frame: float
    terminated: bool
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json_dict(self, records: bool = False) -> dict[str, Any]:
        """One JSON-friendly dict: the summary keys (``mean_translation_m``, ...), the
        tracked-frame statistics with the suffix ``_tracked``, ``ms_per_frame``,
        ``evaluations_per_frame``, ``init_frames``; with ``records`` every frame too."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "optimizer": self.optimizer,
            "seed": self.seed,
            **self.summary.to_dict(),
            "frames_tracked": sum(r.mode == "track" for r in self.records),
            "ms_per_frame": float(self.ms_per_frame),
            "evaluations_per_frame": float(self.evaluations_per_frame),
            "init_frames": list(self.init_frames),
            "terminated": bool(self.terminated),
        }
        keys = ("mean_translation_m", "rmse_translation_m", "median_translation_m",
                "max_translation_m", "mean_rotation_deg", "rmse_rotation_deg")  # fmt: skip
        t = self.summary_tracked.to_dict() if self.summary_tracked is not None else {}
        for k in keys:
            out[f"{k}_tracked"] = t.get(k)
        if records:
            out["records"] = [
                {**r.__dict__, "cost": _json_float(r.cost), "search_ms": float(r.search_ms)}
                for r in self.records
            ]
        return out


def run_episode(
    env: str | gym.Env = "stereoloc_gym:StereoLoc-v0",
    scenario: str = "urban_grid",
    optimizer: str | None = None,
    seed: int = 0,
    *,
    optimizer_params: dict[str, Any] | None = None,
    **overrides: Any,
) -> EpisodeResult:
    """Run one ``StereoLoc-v0`` episode with the :class:`Tracker`.

    Args:
        env: an env id (made with ``scenario`` and ``overrides``, closed afterwards) or
            a ``StereoLoc-v0`` env (then ``scenario``/``overrides`` are not used and
            must be left at their defaults).
        scenario: scenario name or path.
        optimizer: registry name; ``None`` takes the scenario's ``tracker.optimizer``.
        seed: episode seed; the optimizer's Generator is spawned from ``env.np_random``.
        optimizer_params: the optimizer's parameters.
        **overrides: scenario overrides (``episode_frames=35``, ``tracker__budget=50``).

    Returns:
        The :class:`EpisodeResult`; the episode ends at the last frame or on divergence.
    """
    from stereoloc_gym.env import StereoLocEnv

    own = isinstance(env, str)
    if own:
        env = gym.make(env, scenario=scenario, **overrides)
    elif overrides:
        raise ValueError("scenario overrides need an env id, not an env instance")
    assert isinstance(env, gym.Env)
    try:
        u = env.unwrapped
        if not isinstance(u, StereoLocEnv):
            raise TypeError(f"run_episode drives StereoLoc-v0 envs, got {type(u).__name__}")
        env.reset(seed=seed)
        cfg = u.scenario.tracker
        tracker = Tracker(optimizer, cfg, u.np_random.spawn(1)[0], **(optimizer_params or {}))
        records: list[StepRecord] = []
        estimates: list[FloatArray] = []
        terminated = False
        while True:
            ts = tracker.step(u.problem(max_evaluations=cfg.budget))
            _, _, term, trunc, info = env.step(u.encode_pose(ts.estimate))
            e = info["errors"]
            records.append(
                StepRecord(
                    frame=int(info["frame"]),
                    t_s=float(info["t_s"]),
                    mode=ts.mode,
                    gnss_valid=bool(info["gnss_valid"]),
                    translation_m=e["translation_m"],
                    rotation_deg=e["rotation_deg"],
                    feature_space=e["feature_space"],
                    evaluations=ts.evaluations,
                    search_ms=ts.search_ms,
                    cost=ts.cost,
                    reinitialized=ts.reinitialized,
                )  # fmt: skip
            )
            estimates.append(np.asarray(info["estimate"], dtype=np.float64))
            if term or trunc:
                terminated = bool(term)
                break
        return summarize_records(
            records, np.array(estimates), u.scenario.name, tracker, seed,
            u.scenario.divergence_m, terminated,
        )  # fmt: skip
    finally:
        if own:
            env.close()


def summarize_records(
    records: list[StepRecord],
    estimates: FloatArray,
    scenario: str,
    tracker: Tracker,
    seed: int,
    divergence_m: float,
    terminated: bool,
) -> EpisodeResult:
    """Build an :class:`EpisodeResult` from per-frame records."""

    def batch(rs: list[StepRecord]) -> StepErrorsBatch:
        return StepErrorsBatch(
            translation_m=np.array([r.translation_m for r in rs]),
            rotation_deg=np.array([r.rotation_deg for r in rs]),
            feature_space=np.array([r.feature_space for r in rs]),
        )

    valid = np.array([r.gnss_valid for r in records], dtype=bool)
    summary = summarize(batch(records), valid, divergence_m)
    tracked = [r for r in records if r.mode == "track"]
    summary_tracked = None
    if tracked:
        tv = np.array([r.gnss_valid for r in tracked], dtype=bool)
        summary_tracked = summarize(batch(tracked), tv, divergence_m)
    return EpisodeResult(
        scenario=scenario,
        optimizer=tracker.optimizer_name,
        seed=seed,
        records=records,
        estimates=estimates,
        summary=summary,
        summary_tracked=summary_tracked,
        init_frames=list(tracker.init_frames),
        ms_per_frame=float(np.mean([r.search_ms for r in tracked])) if tracked else 0.0,
        evaluations_per_frame=float(np.mean([r.evaluations for r in tracked])) if tracked else 0.0,
        terminated=terminated,
    )


__all__ = [
    "MODES",
    "BootstrapError",
    "BootstrapPolicy",
    "EpisodeResult",
    "PolicyDecision",
    "PoseKalman",
    "StepRecord",
    "TrackStep",
    "Tracker",
    "check_tracker_config",
    "constant_velocity_prediction",
    "make_frame_task",
    "odometry_delta",
    "run_episode",
    "search_limits",
    "summarize_records",
]
