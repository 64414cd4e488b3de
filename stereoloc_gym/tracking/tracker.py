"""The tracking loop: Kalman bootstrap from GNSS-INS, then depth-only tracking.

Pieces, each usable alone:

* :class:`~stereoloc_gym.tracking.kalman.PoseKalman`: a constant-velocity Kalman filter
  (filterpy) over ``[x, y, z, yaw, vx, vy, vz, yaw_rate]`` fed the GNSS-INS readings
  (and odometry); it stabilises the readings during bootstrap frames.
* :class:`~stereoloc_gym.tracking.policy.BootstrapPolicy`: the seed paper's protocol,
  frame by frame (below).
* :func:`~stereoloc_gym.tracking.task.search_limits` and
  :func:`~stereoloc_gym.tracking.task.make_frame_task`: one frame's
  :class:`~stereoloc_gym.optimizers.base.FrameTask` around the previous estimate.
* :class:`Tracker` (this module): one episode's loop; :meth:`Tracker.step` takes the
  frame's :class:`~stereoloc_gym.localization.problem.LocalizationProblem` and returns a
  :class:`TrackStep`.
* :func:`~stereoloc_gym.envs.episode.run_episode`: a whole ``StereoLoc-v0`` episode with
  the tracker, summarised.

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
   ``reinitialized=True``. These frames are :attr:`Tracker.init_frames`. The
   hand-over keeps the filter's attitude: that frame's rotation search is narrowed to
   the filter's one-step prediction (its heading turned by its yaw rate; roll and
   pitch of the last INS reading) +- :data:`HANDOVER_SIGMAS` of the predicted heading
   1-sigma on each axis (inside the usual box), and its position is searched as usual.
   In the usual box (+-3 deg yaw, +-1 deg roll and pitch around the last Kalman pose)
   one frame of depth alone set the attitude, trading it against the bootstrap's
   position error (0.5-1 m of GNSS bias): the rotation error of the first tracked
   frame was about twice that of the last bootstrap frame, and more in turns.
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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.config.validation import check_tracker_config  # re-exported
from stereoloc_gym.core.geometry import (
    matrix_to_xyzrpy,
    perturb,
    wrap_angle,
)
from stereoloc_gym.localization.problem import LocalizationProblem, Prior
from stereoloc_gym.optimizers import checked_reset, checked_solve, make_optimizer
from stereoloc_gym.tracking.kalman import PoseKalman
from stereoloc_gym.tracking.policy import BootstrapPolicy, Mode
from stereoloc_gym.tracking.task import make_frame_task

FloatArray = NDArray[np.float64]

#: Half-width of the hand-over frame's rotation search, in 1-sigmas of the Kalman
#: filter's predicted heading (also taken for roll and pitch: the INS reads its
#: attitude at least as well as its heading).
HANDOVER_SIGMAS = 1.0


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
        info: what the tracker reports about the frame (whole-approach trackers:
            matches, inliers, iterations, ...); JSON-friendly values.
    """

    frame: int
    mode: Mode
    estimate: FloatArray
    evaluations: int
    search_ms: float
    cost: float | None
    reinitialized: bool
    budget: int = 0
    info: dict[str, Any] = field(default_factory=dict)


class Tracker:
    """One episode of bootstrap-then-track localization.

    Args:
        optimizer_name: registry name; ``None`` takes ``cfg.optimizer``.
        cfg: the scenario's :class:`TrackerConfig`.
        rng: the optimizer's only source of randomness (derive it from the episode seed).
        **optimizer_params: the optimizer's parameters.

    Attributes:
        counts_evaluations: the tracker spends cost evaluations (baselines that evaluate
            none set it False and their rows print "n/a", not 0).
        optimizer: the optimizer instance.
        policy: the :class:`BootstrapPolicy`.
        kalman: the :class:`PoseKalman` (created at the first frame, when ``dt`` is known).
        init_frames: frames at which the tracker was (re)initialised from the Kalman state.
        modes: the mode of every frame stepped so far.
    """

    counts_evaluations: bool = True

    def __init__(
        self,
        optimizer_name: str | None,
        cfg: TrackerConfig,
        rng: np.random.Generator,
        **optimizer_params: Any,
    ) -> None:
        self._start_episode(cfg)
        self.optimizer_name = optimizer_name or cfg.optimizer
        self.optimizer = make_optimizer(self.optimizer_name, rng, **optimizer_params)

    def _start_episode(self, cfg: TrackerConfig) -> None:
        """The episode state every tracker of this loop starts from (optimizer aside)."""
        check_tracker_config(cfg)
        self.cfg = cfg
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
            self._on_initialize(prior.frame)
            self.init_frames.append(prior.frame)
        step = self._track(problem, dec.initialize, box_factor, budget)
        self._push(step.estimate)
        return step

    def _on_initialize(self, frame: int) -> None:
        """Hook of the (re)initialisation frames: the optimizer forgets its state."""
        checked_reset(self.optimizer, frame)

    def _track(
        self, problem: LocalizationProblem, initialize: bool, box_factor: float, budget: int | None
    ) -> TrackStep:
        """One tracked frame: the optimizer searches the depth cost around the previous
        estimate (the history holds the last two estimates)."""
        prior = problem.prior
        task = make_frame_task(
            problem,
            self.optimizer,
            self.cfg,
            np.array(self._history[-2:]),
            box_factor=box_factor,
            budget=budget,
            reinitialized=initialize,
            rotation_interval=self._handover_rotation() if initialize else None,
        )
        t0 = time.perf_counter()
        res = checked_solve(self.optimizer, task)
        ms = (time.perf_counter() - t0) * 1e3
        est = perturb(self._history[-1], res.x)
        return TrackStep(
            prior.frame, "track", est.copy(), int(res.evaluations), ms, float(res.cost),
            initialize, task.budget,
        )  # fmt: skip

    def _handover_rotation(self) -> tuple[FloatArray, FloatArray] | None:
        """``(offsets, half_widths)`` ``(3,)`` rad of the hand-over frame's roll, pitch and
        yaw search around the last Kalman pose: the filter's one-step heading prediction,
        +- ``HANDOVER_SIGMAS`` predicted heading 1-sigmas (``None`` without a filter)."""
        if self.kalman is None:
            return None
        yaw_pred, sigma = self.kalman.predicted_heading()
        offset = float(wrap_angle(yaw_pred - self.kalman.state[3]))
        return np.array([0.0, 0.0, offset]), np.full(3, HANDOVER_SIGMAS * sigma)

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


__all__ = [
    "BootstrapPolicy",
    "PoseKalman",
    "TrackStep",
    "Tracker",
    "check_tracker_config",
    "make_frame_task",
]
