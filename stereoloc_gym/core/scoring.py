"""Benchmark scoring of one episode: every scheduled frame, divergence recorded, errors
capped, recall at the thresholds the field compares.

The rules (stated on the leaderboard too):

* **Every scheduled frame is scored.** An episode is played to its last scheduled frame;
  a divergence does not end it (the tracker is not told, it has no ground truth, and may
  recover). Frames the tracker could not play (it raised, or its estimate was refused)
  are *misses*: tracked frames at the cap, outside every recall threshold.
* **Headline metrics are over tracked frames** (depth-only, ``mode == "track"``, misses
  included); bootstrap and re-initialisation frames (estimates from the GNSS Kalman
  filter) are reported apart.
* **Capped errors**: a translation error enters the means, median and RMSE as
  ``min(error, divergence_m)``, so one lost episode weighs as a bounded failure rather
  than as its distance from the map. Rotation means are over the played tracked frames
  (misses have no estimate), capped at 180 degrees by construction.
* **Divergence** is judged on tracked frames only: a frame diverged when its error is
  above ``divergence_m`` (or it is a miss). ``divergences`` counts the onsets (runs of
  consecutive diverged tracked frames), ``divergences_per_km`` divides them by the true
  path length of the scheduled episode, and ``success`` means no tracked frame diverged.
* **Recall** at ``(d m, a deg)``: the share of tracked frames whose translation error is
  at most ``d`` and whose rotation error is at most ``a``.

The primary ranking metric is :data:`PRIMARY_METRIC`, recall at 0.5 m / 5 deg: it is
bounded (a lost episode cannot outweigh the others), it rewards being right rather than
being less wrong, and it needs both position and heading, the two things a map-based
tracker hands to the planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]

#: ``(translation m, rotation deg)`` pairs of the recall columns.
RECALL_THRESHOLDS: tuple[tuple[float, float], ...] = ((0.25, 2.0), (0.5, 5.0), (2.0, 10.0))


def recall_key(translation_m: float, rotation_deg: float) -> str:
    """The summary key of a recall threshold: ``recall_0.5m_5deg``."""
    return f"recall_{translation_m:g}m_{rotation_deg:g}deg"


#: The leaderboard's ranking metric (higher is better).
PRIMARY_METRIC = recall_key(0.5, 5.0)

_TRACK = "track"


@dataclass(frozen=True)
class EpisodeScore:
    """The benchmark score of one episode (see the module docstring for the rules).

    Attributes:
        frames_scheduled: frames the episode was scheduled to have.
        frames_played: frames the tracker produced an estimate for.
        frames_tracked: tracked frames, misses included.
        frames_bootstrap: bootstrap frames (the first GNSS run).
        frames_reinit: re-initialisation frames (later GNSS runs).
        frames_missed: scheduled frames without an estimate (counted as tracked).
        divergence_m: the cap and divergence threshold, metres.
        capped_mean_translation_m: mean of ``min(error, cap)`` over tracked frames, m.
        capped_median_translation_m: its median, m.
        capped_rmse_translation_m: its RMSE, m.
        mean_rotation_deg_tracked: mean rotation error of played tracked frames, deg.
        recall: share of tracked frames within each threshold, by :func:`recall_key`.
        success: no tracked frame diverged.
        first_divergence_frame: first diverged tracked frame, ``None`` if none.
        frames_diverged: tracked frames above the cap (misses included).
        divergences: onsets of divergence (runs of consecutive diverged tracked frames).
        distance_km: true path length of the scheduled episode, km.
        divergences_per_km: ``divergences / distance_km`` (NaN on a standing vehicle).
        mean_translation_m_bootstrap: mean error of bootstrap and reinit frames, m.
        stopped_at_frame: first frame the tracker could not play, ``None`` if none.
        stop_reason: why it stopped (first line of the error), ``None`` if it did not.
    """

    frames_scheduled: int
    frames_played: int
    frames_tracked: int
    frames_bootstrap: int
    frames_reinit: int
    frames_missed: int
    divergence_m: float
    capped_mean_translation_m: float
    capped_median_translation_m: float
    capped_rmse_translation_m: float
    mean_rotation_deg_tracked: float
    recall: dict[str, float] = field(default_factory=dict)
    success: bool = True
    first_divergence_frame: int | None = None
    frames_diverged: int = 0
    divergences: int = 0
    distance_km: float = 0.0
    divergences_per_km: float = math.nan
    mean_translation_m_bootstrap: float = math.nan
    stopped_at_frame: int | None = None
    stop_reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict; recall keys flattened (``recall_0.5m_5deg``), NaN -> ``None``."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if k == "recall":
                out.update({rk: _jf(rv) for rk, rv in v.items()})
            elif isinstance(v, bool) or v is None or isinstance(v, str | int):
                out[k] = v
            else:
                out[k] = _jf(v)
        return out


def _jf(v: float) -> float | None:
    f = float(v)
    return None if math.isnan(f) else f


def path_length_m(world_T_vehicle: ArrayLike) -> float:
    """Length of the polyline through the poses' positions, metres.

    Args:
        world_T_vehicle: ``(N, 4, 4)`` poses.
    """
    P = np.asarray(world_T_vehicle, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise InvalidValueError(f"world_T_vehicle must have shape (N, 4, 4), got {P.shape}")
    if len(P) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1).sum())


def score_episode(
    translation_m: ArrayLike,
    rotation_deg: ArrayLike,
    modes: ArrayLike,
    frames_scheduled: int,
    divergence_m: float,
    distance_m: float,
    *,
    first_frame: int = 0,
    stop_reason: str | None = None,
) -> EpisodeScore:
    """Score an episode's played frames, counting the unplayed rest as misses.

    Args:
        translation_m: ``(T,)`` translation errors of the played frames, metres.
        rotation_deg: ``(T,)`` rotation errors, degrees.
        modes: ``(T,)`` ``"bootstrap"`` / ``"track"`` / ``"reinit"`` of each frame.
        frames_scheduled: ``S >= T`` frames the episode was scheduled to have; frames
            ``T .. S-1`` are misses.
        divergence_m: the cap (> 0), metres.
        distance_m: true path length of the scheduled episode, metres (>= 0).
        first_frame: frame index of the first played frame.
        stop_reason: why play stopped before ``S`` (required when ``T < S``).

    Returns:
        The :class:`EpisodeScore`; inputs are not modified.
    """
    t = np.asarray(translation_m, dtype=np.float64).reshape(-1)
    r = np.asarray(rotation_deg, dtype=np.float64).reshape(-1)
    m = np.asarray(modes).reshape(-1).astype(str)
    n = len(t)
    if r.shape != (n,) or m.shape != (n,):
        raise InvalidValueError(
            f"translation_m, rotation_deg and modes need one value per frame: "
            f"{t.shape}, {r.shape}, {m.shape}"
        )
    for name, a in (("translation_m", t), ("rotation_deg", r)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InvalidValueError(f"{name} of frame {first_frame + bad[0]} is not finite")
    unknown = sorted(set(m) - {"bootstrap", "track", "reinit"})
    if unknown:
        raise InvalidValueError(f"unknown frame modes {unknown}")
    S = int(frames_scheduled)
    if S < n:
        raise InvalidValueError(f"frames_scheduled ({S}) is below the frames played ({n})")
    if not (math.isfinite(divergence_m) and divergence_m > 0):
        raise InvalidValueError(f"divergence_m must be finite and > 0, got {divergence_m!r}")
    if not (math.isfinite(distance_m) and distance_m >= 0):
        raise InvalidValueError(f"distance_m must be finite and >= 0, got {distance_m!r}")
    missed = S - n
    if missed and not stop_reason:
        raise InvalidValueError(f"{missed} frames missed: say why (stop_reason)")

    track = m == _TRACK
    tt = np.concatenate([t[track], np.full(missed, np.inf)])
    rt = np.concatenate([r[track], np.full(missed, np.inf)])
    frames_t = np.concatenate([first_frame + np.flatnonzero(track),
                               first_frame + n + np.arange(missed)])  # fmt: skip
    capped = np.minimum(tt, divergence_m)
    over = tt > divergence_m
    onsets = int(np.count_nonzero(over & ~np.concatenate([[False], over[:-1]])))
    recall = {}
    for dm, ad in RECALL_THRESHOLDS:
        ok = (tt <= dm) & (rt <= ad)
        recall[recall_key(dm, ad)] = float(ok.mean()) if ok.size else math.nan

    def stat(f: Any, a: FloatArray) -> float:
        return float(f(a)) if a.size else math.nan

    km = distance_m / 1000.0
    boot = ~track
    return EpisodeScore(
        frames_scheduled=S,
        frames_played=n,
        frames_tracked=int(len(tt)),
        frames_bootstrap=int(np.count_nonzero(m == "bootstrap")),
        frames_reinit=int(np.count_nonzero(m == "reinit")),
        frames_missed=missed,
        divergence_m=float(divergence_m),
        capped_mean_translation_m=stat(np.mean, capped),
        capped_median_translation_m=stat(np.median, capped),
        capped_rmse_translation_m=stat(lambda a: np.sqrt(np.mean(a * a)), capped),
        mean_rotation_deg_tracked=stat(np.mean, r[track]),
        recall=recall,
        success=not bool(over.any()),
        first_divergence_frame=int(frames_t[np.argmax(over)]) if over.any() else None,
        frames_diverged=int(np.count_nonzero(over)),
        divergences=onsets,
        distance_km=km,
        divergences_per_km=onsets / km if km > 0 else math.nan,
        mean_translation_m_bootstrap=stat(np.mean, t[boot]),
        stopped_at_frame=first_frame + n if missed else None,
        stop_reason=stop_reason if missed else None,
    )


__all__ = [
    "PRIMARY_METRIC",
    "RECALL_THRESHOLDS",
    "EpisodeScore",
    "path_length_m",
    "recall_key",
    "score_episode",
]
