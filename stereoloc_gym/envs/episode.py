"""The episode runner: a tracker through a registered env to its end, one result."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from stereoloc_gym.core.metrics import EpisodeSummary, StepErrorsBatch, summarize
from stereoloc_gym.core.scoring import EpisodeScore, path_length_m, score_episode
from stereoloc_gym.errors import InvalidTypeError, InvalidValueError, StateError, StereoLocError
from stereoloc_gym.trackers.registry import make_tracker
from stereoloc_gym.tracking.policy import BootstrapError, Mode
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
        terminated: the env signalled divergence (``terminated``) at some frame; the
            runner scores past it.
        score: the benchmark score (:mod:`stereoloc_gym.core.scoring`): every scheduled
            frame, capped errors, recall, divergences.
        drift: KITTI-style drift of the tracked frames (``drift_translation_pct``,
            ``drift_rotation_deg_per_100m``, ``drift_segments``).
        counts_evaluations: the tracker counts cost evaluations (baselines that evaluate
            no cost report ``evaluations_per_frame = None``).
        terminated_at: the first frame the env signalled divergence, ``None`` if none.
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
    score: EpisodeScore | None = None
    drift: dict[str, Any] = field(default_factory=dict)
    counts_evaluations: bool = True
    terminated_at: int | None = None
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
            "terminated_at": self.terminated_at,
            **(self.score.to_dict() if self.score is not None else {}),
            **self.drift,
        }
        if self.score is not None:
            # `diverged` is judged on tracked frames (the benchmark's rule)
            out["diverged"] = not self.score.success
            fd = self.score.first_divergence_frame
            out["divergence_frame"] = -1 if fd is None else int(fd)
        if not self.counts_evaluations:
            out["evaluations_per_frame"] = None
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
    tracker_errors: str = "miss",
    tracker: str | Mapping[str, Any] | None = None,
    tracker_params: dict[str, Any] | None = None,
    **overrides: Any,
) -> EpisodeResult:
    """Run one ``StereoLoc-v0`` episode with the :class:`Tracker`.

    Args:
        env: an env id (made with ``scenario`` and ``overrides``, closed afterwards) or
            a ``StereoLoc-v0`` env (then ``scenario``/``overrides`` are not used and
            must be left at their defaults).
        scenario: scenario name or path.
        optimizer: registry name, or a baseline tracker (``"dead_reckoning"``,
            ``"gnss_kf"``: :mod:`stereoloc_gym.tracking.baselines`); ``None`` takes the
            scenario's ``tracker.optimizer``.
        seed: episode seed; the optimizer's Generator is spawned from ``env.np_random``.
        optimizer_params: the optimizer's parameters.
        tracker: a whole-approach tracker or baseline by name
            (:func:`~stereoloc_gym.trackers.registry.available_trackers`: ``citygps``,
            ``dead_reckoning``, a plugin, ...) instead of ``optimizer``; an optimizer
            name here is the depth tracker with it. A mapping is the scenario override
            of the ``[tracker]`` section (``tracker={"budget": 50}``), as before.
        tracker_params: the tracker's parameters (with ``tracker``).
        tracker_errors: ``"miss"`` (the benchmark's rule): a tracker that raises a
            :class:`~stereoloc_gym.errors.StereoLocError` stops, its remaining frames
            are misses and ``stop_reason`` says why; ``"raise"``: the error propagates
            (``stereoloc episode`` uses it, so a plugin's bug is shown, not scored).
        **overrides: scenario overrides (``episode_frames=35``, ``tracker__budget=50``).

    Returns:
        The :class:`EpisodeResult`. Every scheduled frame is played: a divergence (the
        env's ``terminated``) does not end the episode. If the tracker raises a
        :class:`~stereoloc_gym.errors.StereoLocError` (other than a bootstrap error) or
        its estimate leaves the env's pose box, play stops and the remaining frames are
        scored as misses (:mod:`stereoloc_gym.core.scoring`).
    """
    from stereoloc_gym.envs.stereoloc import StereoLocEnv

    if tracker_errors not in ("miss", "raise"):
        raise InvalidValueError(f"tracker_errors must be 'miss' or 'raise', got {tracker_errors!r}")
    if isinstance(tracker, Mapping):  # the scenario's [tracker] section as an override
        overrides["tracker"] = tracker
        tracker = None
    if tracker is not None and optimizer is not None:
        raise InvalidValueError(
            f"give a tracker ({tracker!r}) or an optimizer ({optimizer!r}), not both"
        )
    if tracker_params and tracker is None:
        raise InvalidValueError("tracker_params need tracker=NAME")
    if optimizer_params and tracker is not None:
        raise InvalidValueError("optimizer_params go with optimizer=NAME; use tracker_params")
    name = tracker if tracker is not None else optimizer
    params = dict((tracker_params if tracker is not None else optimizer_params) or {})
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
        rng = u.np_random.spawn(1)[0]
        trk = make_tracker(name, u.tracker_context(), rng, **params)
        scheduled = int(u.source.num_frames)
        records: list[StepRecord] = []
        estimates: list[FloatArray] = []
        terminated_at: int | None = None
        stop_reason: str | None = None
        for k in range(scheduled):
            try:
                ts = trk.step(u.problem(max_evaluations=cfg.budget))
            except BootstrapError:
                raise
            except StereoLocError as exc:
                if tracker_errors == "raise":
                    raise
                stop_reason = f"frame {k}: the tracker raised {type(exc).__name__}: {exc}"
                break
            if not u.pose_in_box(ts.estimate):
                stop_reason = (
                    f"frame {k}: the estimate left the map's pose box "
                    f"(centre {np.round(u.pose_box_centre_m, 1).tolist()} m, half-size "
                    f"{np.round(u.pose_box_half_m, 1).tolist()} m)"
                )
                break
            _, _, term, _, info = env.step(u.encode_pose(ts.estimate))
            if term and terminated_at is None:
                terminated_at = k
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
        if not records:
            raise StateError(f"{u.scenario.name} seed {seed}: no frame played ({stop_reason})")
        truth = u.source.true_trajectory()
        return summarize_records(
            records, np.array(estimates), u.scenario.name, trk, seed,
            u.scenario.divergence_m, terminated_at is not None,
            frames_scheduled=scheduled, world_T_true=truth, stop_reason=stop_reason,
            terminated_at=terminated_at,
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
    *,
    frames_scheduled: int | None = None,
    world_T_true: FloatArray | None = None,
    stop_reason: str | None = None,
    terminated_at: int | None = None,
) -> EpisodeResult:
    """Build an :class:`EpisodeResult` from per-frame records.

    Args:
        records: the played frames, in order.
        estimates: ``(T, 4, 4)`` their estimates.
        scenario: scenario name.
        tracker: the episode's tracker.
        seed: episode seed.
        divergence_m: the cap and divergence threshold, metres.
        terminated: the env signalled divergence at some frame.
        frames_scheduled: frames the episode was scheduled to have (default: played).
        world_T_true: ``(S, 4, 4)`` true poses of the scheduled frames (path length and
            drift); default: no distance, no drift.
        stop_reason: why play stopped before the last scheduled frame.
        terminated_at: first frame the env signalled divergence.
    """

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
    sched = len(records) if frames_scheduled is None else int(frames_scheduled)
    truth = None if world_T_true is None else np.asarray(world_T_true, dtype=np.float64)
    score = score_episode(
        [r.translation_m for r in records], [r.rotation_deg for r in records],
        [r.mode for r in records], sched, divergence_m,
        path_length_m(truth[:sched]) if truth is not None else 0.0,
        first_frame=records[0].frame, stop_reason=stop_reason,
    )  # fmt: skip
    evals = [r.evaluations for r in tracked]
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
        evaluations_per_frame=float(np.mean(evals)) if tracked else 0.0,
        terminated=terminated,
        score=score,
        drift=_drift(records, estimates, truth),
        counts_evaluations=bool(getattr(tracker, "counts_evaluations", True)),
        terminated_at=terminated_at,
    )


#: Segment lengths of the episode drift, metres (KITTI's are 100-800 m; the benchmark's
#: episodes are 50-300 m long, so shorter segments, said in the leaderboard's text).
DRIFT_LENGTHS_M = (25.0, 50.0, 100.0)


def _drift(
    records: list[StepRecord], estimates: FloatArray, truth: FloatArray | None
) -> dict[str, float | None]:
    """KITTI-style drift over the tracked frames' stretch (% and deg / 100 m)."""
    out: dict[str, float | None] = {
        "drift_translation_pct": None,
        "drift_rotation_deg_per_100m": None,
        "drift_segments": 0,
    }
    track = [i for i, r in enumerate(records) if r.mode == "track"]
    if truth is None or len(track) < 2:
        return out
    from stereoloc_gym.evaluation.relative import kitti_drift

    frames = [records[i].frame for i in track]
    d = kitti_drift(truth[frames], estimates[track], lengths_m=DRIFT_LENGTHS_M, step_frames=1)
    if d.segments:
        out = {"drift_translation_pct": float(d.translation_pct),
               "drift_rotation_deg_per_100m": float(d.rotation_deg_per_100m),
               "drift_segments": int(d.segments)}  # fmt: skip
    return out
