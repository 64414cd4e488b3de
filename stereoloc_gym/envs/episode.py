"""The episode runner: a tracker through a registered env to its end, one result."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from stereoloc_gym.core.metrics import EpisodeSummary, StepErrorsBatch, summarize
from stereoloc_gym.errors import InvalidTypeError, InvalidValueError
from stereoloc_gym.tracking.policy import Mode
from stereoloc_gym.tracking.tracker import FloatArray, Tracker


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
        summary: :func:`~stereoloc_gym.core.metrics.summarize` over all frames.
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
    from stereoloc_gym.envs.stereoloc import StereoLocEnv

    own = isinstance(env, str)
    if own:
        env = gym.make(env, scenario=scenario, **overrides)
    elif overrides:
        raise InvalidValueError("scenario overrides need an env id, not an env instance")
    assert isinstance(env, gym.Env)
    try:
        u = env.unwrapped
        if not isinstance(u, StereoLocEnv):
            raise InvalidTypeError(f"run_episode drives StereoLoc-v0 envs, got {type(u).__name__}")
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

