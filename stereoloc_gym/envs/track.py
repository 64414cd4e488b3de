"""``StereoLocTrack-v0``: the env runs the tracker; the agent tunes its search per frame.

Each step runs the :mod:`stereoloc_gym.tracking` loop on one frame of an inner
:class:`~stereoloc_gym.envs.stereoloc.StereoLocEnv` (bootstrap from GNSS-INS through the Kalman
filter, then the optimizer on the depth cost) and scores the estimate there::

    env = gymnasium.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid",
                         optimizer="mpml", tracker__budget=100)
    env = gymnasium.make("stereoloc_gym:StereoLocTrack-v0", tracker="citymodel_laser")

``tracker=NAME`` runs a whole-approach tracker or a baseline
(:mod:`stereoloc_gym.trackers`) instead of the depth tracker; ``optimizer=O`` (or
``tracker=O``) is the depth tracker with optimizer ``O``. A whole-approach tracker has
no search box: the action is ignored, and its budget is its own.

**Action** ``Box(0, 1, (2,))``: ``a[0]`` scales the search box log-linearly,
``4 ** (2 a0 - 1)`` (0 -> 0.25x, 0.5 -> 1x, 1 -> 4x of ``search_limits * box_scale``);
``a[1]`` is the share of the budget, ``max(min(5, budget), round(a1 * budget))``
evaluations. The action is ignored on bootstrap/reinit frames (no search runs).
``[0.5, 1.0]`` is the plain tracker, bit-identical to
:func:`~stereoloc_gym.envs.episode.run_episode` with the same seed.

**Observation**: StereoLoc-v0's plus ``estimate`` (the tracker's latest estimate,
normalised like StereoLoc-v0's action, zeros after ``reset``) and ``mode`` (of the
frame just processed: 0 none (after ``reset``), 1 bootstrap, 2 track, 3 reinit).

**Info** after ``step``: StereoLoc-v0's (``frame``, ``t_s``, ``gnss_valid``,
``errors``, ``estimate``) plus ``mode``, ``evaluations``, ``budget``, ``search_ms``
(wall time, reported only), ``cost`` (``None`` when no search ran), ``reinitialized``.

**Reward**: minus the translation error (m), minus ``budget_penalty_m`` times the
share of the budget spent. Termination and truncation: StereoLoc-v0's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from stereoloc_gym.config.schema import Scenario
from stereoloc_gym.envs.stereoloc import StereoLocEnv
from stereoloc_gym.errors import InvalidValueError, StateError
from stereoloc_gym.sources.protocol import EpisodeSource
from stereoloc_gym.trackers.registry import check_tracker, make_tracker
from stereoloc_gym.tracking.policy import MODES
from stereoloc_gym.tracking.tracker import Tracker, check_tracker_config

#: observation code of each mode; 0 is "none" (after ``reset``).
MODE_CODES = {"none": 0, **{m: i + 1 for i, m in enumerate(MODES)}}
MIN_EVALUATIONS = 5


class StereoLocTrackEnv(gym.Env):
    """The tracking loop as an environment (see the module docstring).

    Args:
        scenario: a shipped scenario name, a path or a :class:`Scenario`.
        optimizer: registry name; ``None`` takes the scenario's ``tracker.optimizer``.
        optimizer_params: the optimizer's parameters (not in the scenario schema).
        tracker: a tracker by name (:func:`~stereoloc_gym.trackers.registry.available_trackers`)
            instead of ``optimizer``; it fails here if it needs a service the scenario
            cannot give. A mapping is the scenario override of the ``[tracker]`` section
            (``tracker={"budget": 50}``), as before.
        tracker_params: the tracker's parameters.
        backend: virtual depth backend of the cost, ``"pyrender"`` or ``"fast"``;
            ``None`` takes the scenario's ``cost.backend``, exactly as
            :class:`StereoLocEnv` (one rule:
            :func:`~stereoloc_gym.localization.problem.resolve_backend`).
        render_mode, images, source: as for :class:`StereoLocEnv`.
        budget_penalty_m: reward penalty (m) for spending the whole budget.
        **overrides: scenario overrides (``episode_frames=6``, ``tracker__budget=50``).

    Attributes:
        inner: the :class:`StereoLocEnv` that makes the frames and scores them.
        cost_backend: the backend the frames' problems use (``"pyrender"``/``"fast"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario = "urban_grid",
        optimizer: str | None = None,
        optimizer_params: dict[str, Any] | None = None,
        backend: str | None = None,
        render_mode: str | None = None,
        images: bool = False,
        source: EpisodeSource | None = None,
        budget_penalty_m: float = 0.0,
        tracker: str | Mapping[str, Any] | None = None,
        tracker_params: dict[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        if isinstance(tracker, Mapping):  # the [tracker] section as a scenario override
            overrides["tracker"] = tracker
            tracker = None
        if tracker is not None and optimizer is not None:
            raise InvalidValueError(
                f"give a tracker ({tracker!r}) or an optimizer ({optimizer!r}), not both"
            )
        self.inner = StereoLocEnv(
            scenario, backend=backend, render_mode=render_mode, images=images,
            source=source, **overrides,
        )  # fmt: skip
        self.render_mode = self.inner.render_mode
        self.scenario = self.inner.scenario
        self.cost_backend = self.inner.cost_backend
        self.tracker_config = self.scenario.tracker
        check_tracker_config(self.tracker_config)
        self.optimizer_name = tracker or optimizer or self.tracker_config.optimizer
        self.optimizer_params = dict((tracker_params if tracker else optimizer_params) or {})
        self.budget_penalty_m = float(budget_penalty_m)
        # fail fast on an unknown name or parameter, or a service the scenario lacks
        check_tracker(self.optimizer_name, self.inner.tracker_context(), **self.optimizer_params)
        self.observation_space = spaces.Dict(
            {
                **self.inner.observation_space.spaces,
                "estimate": spaces.Box(-1.0, 1.0, (6,), np.float64),
                "mode": spaces.Discrete(len(MODE_CODES)),
            }
        )
        self.action_space = spaces.Box(0.0, 1.0, (2,), np.float64)
        self.tracker: Any = None

    # ------------------------------------------------------------------ action
    def decode_action(self, action: NDArray[np.float64]) -> tuple[float, int]:
        """``(box_factor, budget)`` of a normalised action (see the module docstring)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise InvalidValueError(f"action must be 2 finite values in [0, 1], got {action!r}")
        a = np.clip(a, 0.0, 1.0)
        full = self.tracker_config.budget
        budget = max(min(MIN_EVALUATIONS, full), int(round(float(a[1]) * full)))
        return float(4.0 ** (2.0 * float(a[0]) - 1.0)), budget

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self.inner.reset(seed=seed, options=options)
        rng = self.inner.np_random.spawn(1)[0]  # as run_episode: same seed, same tracker
        self.tracker = make_tracker(
            self.optimizer_name, self.inner.tracker_context(), rng, **self.optimizer_params
        )
        return self._observation(obs, None, "none"), info

    def step(
        self, action: NDArray[np.float64]
    ) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self.tracker is None:
            raise StateError("step() called before reset()")
        box_factor, budget = self.decode_action(action)
        problem = self.inner.problem(max_evaluations=budget)
        if isinstance(self.tracker, Tracker) and type(self.tracker).step is Tracker.step:
            ts = self.tracker.step(problem, box_factor=box_factor, budget=budget)
        else:  # a plugin with step(problem) only
            ts = self.tracker.step(problem)
        obs, reward, term, trunc, info = self.inner.step(self.inner.encode_pose(ts.estimate))
        if ts.budget:
            reward -= self.budget_penalty_m * ts.evaluations / self.tracker_config.budget
        info.update(
            mode=ts.mode,
            evaluations=ts.evaluations,
            budget=ts.budget,
            search_ms=ts.search_ms,
            cost=ts.cost,
            reinitialized=ts.reinitialized,
            tracker_info=dict(getattr(ts, "info", {}) or {}),
        )
        return self._observation(obs, ts.estimate, ts.mode), float(reward), term, trunc, info

    def _observation(
        self, inner_obs: dict[str, Any], estimate: NDArray[np.float64] | None, mode: str
    ) -> dict[str, Any]:
        est = np.zeros(6) if estimate is None else self.inner.encode_pose(estimate)
        return {**inner_obs, "estimate": est, "mode": MODE_CODES[mode]}

    # ------------------------------------------------------------------ render
    def render(self) -> NDArray[np.uint8] | None:
        return self.inner.render()

    def close(self) -> None:
        self.inner.close()
