"""Baseline trackers: what a car has without the map, scored like the depth trackers.

* ``dead_reckoning``: the seed paper's bootstrap from GNSS-INS, then odometry alone from
  the last known pose (the Kalman pose at the hand-over): every tracked frame moves the
  previous estimate by the odometry arc of :func:`~stereoloc_gym.tracking.task.odometry_delta`.
* ``gnss_kf``: the Kalman filter (:class:`~stereoloc_gym.tracking.kalman.PoseKalman`) fed
  every valid GNSS-INS reading and the odometry, dead reckoning (as ``dead_reckoning``)
  through outages: a car's GNSS-INS navigation without a map. (Predicting with the
  filter's own state instead drifted 5.6 m over the quick suite's 8.5 s outage on
  seed 0, against under 1 m for the odometry arc.)
* ``random`` (an optimizer, :mod:`stereoloc_gym.optimizers.random_search`): the depth
  tracker's box searched uniformly at the same budget.

Both trackers here evaluate no cost (``evaluations_per_frame`` is ``None`` in their
rows). Frame modes (bootstrap, track, reinit) follow the same
:class:`~stereoloc_gym.tracking.policy.BootstrapPolicy` as the depth trackers, so every
row is scored on the same frames.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.core.geometry import matrix_to_xyzrpy, perturb
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.localization.problem import LocalizationProblem, Prior
from stereoloc_gym.tracking.task import odometry_delta
from stereoloc_gym.tracking.tracker import FloatArray, Tracker, TrackStep

#: Tracker names that are not optimizers of the depth tracker.
BASELINE_TRACKERS = ("dead_reckoning", "gnss_kf")

#: Row names marked as baselines on the leaderboard (trackers and optimizers).
BASELINE_NAMES = frozenset({*BASELINE_TRACKERS, "random", "cma", "ng:NGOpt"})


def is_baseline(name: str) -> bool:
    """Whether a leaderboard row name is a baseline."""
    return name in BASELINE_NAMES


class _NoOptimizerTracker(Tracker):
    """A :class:`Tracker` whose tracked frames evaluate no cost."""

    counts_evaluations = False
    name = ""

    def __init__(self, cfg: TrackerConfig, rng: np.random.Generator, **params: Any) -> None:
        if params:
            raise InvalidValueError(
                f"tracker {self.name!r} takes no parameters, got {sorted(params)}"
            )
        self._start_episode(cfg)
        self.optimizer_name = self.name
        self.optimizer = None

    def _on_initialize(self, frame: int) -> None:
        pass

    def _dead_reckon(self, p: Prior) -> FloatArray:
        """The previous estimate moved by this frame's odometry arc."""
        return perturb(self._history[-1], odometry_delta(p.speed_mps, p.yaw_rate_rps, p.dt_s))


class DeadReckoningTracker(_NoOptimizerTracker):
    """``dead_reckoning``: odometry from the last known pose (module docstring)."""

    name = "dead_reckoning"

    def _track(
        self, problem: LocalizationProblem, initialize: bool, box_factor: float, budget: int | None
    ) -> TrackStep:
        p = problem.prior
        t0 = time.perf_counter()
        est = self._dead_reckon(p)
        ms = (time.perf_counter() - t0) * 1e3
        return TrackStep(p.frame, "track", est, 0, ms, None, initialize, 0)


class GnssKalmanTracker(_NoOptimizerTracker):
    """``gnss_kf``: the GNSS-INS Kalman filter on every valid reading, dead reckoning
    through outages (module docstring)."""

    name = "gnss_kf"

    def _track(
        self, problem: LocalizationProblem, initialize: bool, box_factor: float, budget: int | None
    ) -> TrackStep:
        p = problem.prior
        kf = self.kalman
        assert kf is not None  # the policy bootstraps before the first tracked frame
        t0 = time.perf_counter()
        kf.predict()
        kf.update_odometry(p.speed_mps, p.yaw_rate_rps)
        if p.gnss_valid:
            g = matrix_to_xyzrpy(p.gnss_world_T_vehicle)
            kf.update_gnss(g[:3], g[5], p.gnss_sigma_m)
            self._last_rp = (float(g[3]), float(g[4]))
            est = kf.pose(*self._last_rp)
        else:  # an outage: odometry from the last estimate, as dead_reckoning
            est = self._dead_reckon(p)
        ms = (time.perf_counter() - t0) * 1e3
        return TrackStep(p.frame, "track", est, 0, ms, None, initialize, 0)


__all__ = [
    "BASELINE_NAMES",
    "BASELINE_TRACKERS",
    "DeadReckoningTracker",
    "GnssKalmanTracker",
    "is_baseline",
]
