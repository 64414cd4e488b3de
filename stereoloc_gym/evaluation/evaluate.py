"""Scoring a trajectory file against a ground-truth file: APE, RPE and KITTI drift.

:func:`evaluate_trajectories` reads the two files (TUM or KITTI poses, through
:mod:`~stereoloc_gym.evaluation.trajectory_io`), matches their poses, optionally aligns
the estimate, and computes:

* **APE** (absolute pose error, ``evo_ape``): per matched pose, ``|t_est - t_true|``
  (m) and the angle of ``R_true^T R_est`` (deg), the benchmark's per-frame errors
  (:func:`stereoloc_gym.core.metrics.step_errors_batch`);
* **RPE** (relative pose error, ``evo_rpe``): :func:`~stereoloc_gym.evaluation.
  relative.relative_pose_errors` over pairs ``rpe_delta`` frames (or metres) apart;
* **KITTI drift**: :func:`~stereoloc_gym.evaluation.relative.kitti_drift`.

Frames and units: the poses are ``world_T_vehicle`` of the files as given (for the
benchmark's files, the vehicle in the map frame), metres, seconds, degrees.

Matching: TUM poses are associated by time stamp exactly as evo's
``sync.associate_trajectories`` (nearest time stamp within ``max_dt_s``, searched
from the file with fewer poses); KITTI poses by line, and the two files must have as
many lines.

Alignment: ``"none"`` by default, as the benchmark scores unaligned poses in the map
frame. ``"se3"`` / ``"sim3"`` apply evo's Umeyama alignment of the positions
(``evo_ape --align`` / ``--align --correct_scale``) to the estimate before every metric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.metrics import step_errors_batch
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.evaluation.alignment import Alignment, apply_alignment, umeyama_alignment
from stereoloc_gym.evaluation.relative import (
    KITTI_LENGTHS_M,
    DriftResult,
    RelativeErrors,
    kitti_drift,
    relative_pose_errors,
)
from stereoloc_gym.evaluation.stats import ErrorStats, error_stats
from stereoloc_gym.evaluation.trajectory_io import read_kitti, read_tum

__all__ = [
    "FORMATS",
    "ALIGNMENTS",
    "TrajectoryEvaluation",
    "associate_timestamps",
    "evaluate_poses",
    "evaluate_trajectories",
]

FORMATS = ("tum", "kitti")
ALIGNMENTS = ("none", "se3", "sim3")
FRAME = "world_T_vehicle of the files as given"


@dataclass(frozen=True)
class TrajectoryEvaluation:
    """What :func:`evaluate_trajectories` measured (metres, degrees, percent).

    Attributes:
        gt_path, est_path: the files scored ('' for :func:`evaluate_poses`).
        fmt: ``"tum"`` or ``"kitti"``.
        gt_poses, est_poses: poses in each file.
        matched: matched pose pairs (all metrics use these).
        max_dt_s: the time-stamp tolerance of the TUM association, s.
        alignment: ``"none"``, ``"se3"`` or ``"sim3"``.
        alignment_result: the transform applied to the estimate (None for ``"none"``).
        ape_translation: APE position errors, m.
        ape_rotation: APE rotation angles, deg.
        rpe: the per-pair relative errors.
        rpe_translation: RPE translation errors, m.
        rpe_rotation: RPE rotation angles, deg.
        drift: the KITTI drift.
    """

    gt_path: str
    est_path: str
    fmt: str
    gt_poses: int
    est_poses: int
    matched: int
    max_dt_s: float
    alignment: str
    alignment_result: Alignment | None
    ape_translation: ErrorStats
    ape_rotation: ErrorStats
    rpe: RelativeErrors
    rpe_translation: ErrorStats
    rpe_rotation: ErrorStats
    drift: DriftResult

    def to_dict(self) -> dict[str, Any]:
        """A flat JSON-ready dict, units in the keys (NaN stays NaN: no value)."""
        a = self.alignment_result
        out: dict[str, Any] = {
            "gt": self.gt_path,
            "est": self.est_path,
            "format": self.fmt,
            "frame": FRAME,
            "units": "m, deg, s; drift in percent and deg per 100 m",
            "alignment": self.alignment,
            "alignment_scale": 1.0 if a is None else a.scale,
            "gt_poses": self.gt_poses,
            "est_poses": self.est_poses,
            "matched_poses": self.matched,
            "max_dt_s": self.max_dt_s,
        }
        out.update(self.ape_translation.to_dict("ape_translation", "m"))
        out.update(self.ape_rotation.to_dict("ape_rotation", "deg"))
        out.update(self.rpe_translation.to_dict("rpe_translation", "m"))
        out.update(self.rpe_rotation.to_dict("rpe_rotation", "deg"))
        out.update(
            {
                "rpe_pairs": len(self.rpe),
                "rpe_delta": self.rpe.delta,
                "rpe_delta_unit": self.rpe.delta_unit,
                "drift_translation_pct": self.drift.translation_pct,
                "drift_rotation_deg_per_100m": self.drift.rotation_deg_per_100m,
                "drift_segments": self.drift.segments,
                "drift_lengths_m": list(self.drift.lengths_m),
            }
        )
        return out


def associate_timestamps(
    t_ref: NDArray[np.float64], t_est: NDArray[np.float64], max_dt_s: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Indices ``(i_ref, i_est)`` of matched time stamps, as evo's
    ``sync.associate_trajectories`` (nearest-time, no offset) finds them.

    The search starts from the series with fewer stamps (``t_est`` when equal): each
    of its stamps takes the nearest stamp of the other within ``max_dt_s`` (s).
    """
    est_longer = len(t_est) > len(t_ref)
    short, long_ = (t_ref, t_est) if est_longer else (t_est, t_ref)
    i_s, i_l = _matching_time_indices(short, long_, max_dt_s)
    return (i_s, i_l) if est_longer else (i_l, i_s)


def _matching_time_indices(
    s1: NDArray[np.float64], s2: NDArray[np.float64], max_diff: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    empty = np.zeros(0, dtype=np.int64)
    if len(s1) == 0 or len(s2) == 0:
        return empty, empty
    if not np.all(np.diff(s2) >= 0):  # evo's linear search for unsorted stamps
        best = np.array([int(np.argmin(np.abs(s2 - s))) for s in s1], dtype=np.int64)
        ok = np.abs(s2[best] - s1) <= max_diff
        return np.flatnonzero(ok).astype(np.int64), best[ok]
    inside = (s1 >= s2[0] - max_diff) & (s1 <= s2[-1] + max_diff)
    idx = np.minimum(np.searchsorted(s2, s1, side="right"), len(s2) - 1)
    diff_ub = s2[idx] - s1
    diff_lb = np.where(idx > 0, s1 - s2[np.maximum(idx - 1, 0)], np.inf)
    take_ub = (diff_ub <= max_diff) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_diff) & (diff_lb <= diff_ub)
    ok = inside & (take_ub | take_lb)
    best = np.where(take_ub, idx, idx - 1)
    return np.flatnonzero(ok).astype(np.int64), best[ok].astype(np.int64)


def _read(path: str | Path, fmt: str) -> tuple[NDArray[np.float64] | None, NDArray[np.float64]]:
    if fmt == "tum":
        tr = read_tum(path)
        return tr.t_s, tr.poses()
    return None, read_kitti(path)


def evaluate_poses(
    world_T_true: NDArray[np.float64],
    world_T_est: NDArray[np.float64],
    *,
    align: Literal["none", "se3", "sim3"] = "none",
    rpe_delta: float = 1,
    rpe_unit: Literal["frames", "m"] = "frames",
    drift_lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
    drift_step_frames: int = 10,
    fmt: str = "",
    gt_path: str = "",
    est_path: str = "",
    gt_poses: int | None = None,
    est_poses: int | None = None,
    max_dt_s: float = math.nan,
) -> TrajectoryEvaluation:
    """APE, RPE and drift of ``(N, 4, 4)`` poses already matched frame by frame.

    The keyword arguments after ``drift_step_frames`` only label the result.

    Raises:
        InvalidValueError: no poses, mismatched shapes, a non-rigid pose, an unknown
            ``align``, a degenerate trajectory for an alignment, or bad RPE / drift
            arguments.
    """
    if align not in ALIGNMENTS:
        raise InvalidValueError(f"align must be one of {ALIGNMENTS}, got {align!r}")
    Q = np.asarray(world_T_true, dtype=np.float64)
    P = np.asarray(world_T_est, dtype=np.float64)
    if len(Q) == 0 or len(P) == 0:
        raise InvalidValueError("nothing to evaluate: no matched poses")
    result = None
    if align != "none":
        result = umeyama_alignment(P[:, :3, 3], Q[:, :3, 3], with_scale=align == "sim3")
        P = apply_alignment(P, result)
    ape = step_errors_batch(P, Q)
    rpe = relative_pose_errors(Q, P, delta=rpe_delta, delta_unit=rpe_unit)
    drift = kitti_drift(Q, P, lengths_m=drift_lengths_m, step_frames=drift_step_frames)
    return TrajectoryEvaluation(
        gt_path=gt_path,
        est_path=est_path,
        fmt=fmt,
        gt_poses=len(Q) if gt_poses is None else gt_poses,
        est_poses=len(P) if est_poses is None else est_poses,
        matched=len(Q),
        max_dt_s=max_dt_s,
        alignment=align,
        alignment_result=result,
        ape_translation=error_stats(ape.translation_m),
        ape_rotation=error_stats(ape.rotation_deg),
        rpe=rpe,
        rpe_translation=error_stats(rpe.translation_m),
        rpe_rotation=error_stats(rpe.rotation_deg),
        drift=drift,
    )


def evaluate_trajectories(
    gt_path: str | Path,
    est_path: str | Path,
    fmt: Literal["tum", "kitti"] = "tum",
    max_dt_s: float = 0.01,
    align: Literal["none", "se3", "sim3"] = "none",
    rpe_delta: float = 1,
    rpe_unit: Literal["frames", "m"] = "frames",
    drift_lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
    drift_step_frames: int = 10,
) -> TrajectoryEvaluation:
    """Score the trajectory file ``est_path`` against ``gt_path`` (see the module doc).

    Args:
        gt_path: ground-truth file.
        est_path: estimated trajectory file, same format.
        fmt: ``"tum"`` (matched by time stamp) or ``"kitti"`` (matched by line).
        max_dt_s: TUM association tolerance, seconds (evo's ``--t_max_diff``).
        align: ``"none"`` (default: poses scored as given), ``"se3"`` or ``"sim3"``.
        rpe_delta: RPE pair spacing, in ``rpe_unit``.
        rpe_unit: ``"frames"`` or ``"m"``.
        drift_lengths_m: KITTI drift segment lengths, metres (the devkit's 100-800 m by
            default; pass shorter ones for short episodes).
        drift_step_frames: KITTI drift first-frame spacing.

    Returns:
        :class:`TrajectoryEvaluation` (``to_dict()`` for JSON).

    Raises:
        MissingFileError: a file does not exist.
        TrajectoryFileError: a malformed line (file and line named).
        InvalidValueError: an unknown format, no matching poses, KITTI files of
            different lengths (both named), or a bad argument.
    """
    if fmt not in FORMATS:
        raise InvalidValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    if not (math.isfinite(max_dt_s) and max_dt_s >= 0):
        raise InvalidValueError(f"max_dt_s must be >= 0 seconds, got {max_dt_s!r}")
    t_gt, Q = _read(gt_path, fmt)
    t_est, P = _read(est_path, fmt)
    for path, T in ((gt_path, Q), (est_path, P)):
        if len(T) == 0:
            raise InvalidValueError(f"{path}: no poses")
    if t_gt is not None and t_est is not None:
        i_gt, i_est = associate_timestamps(t_gt, t_est, max_dt_s)
        if len(i_gt) == 0:
            raise InvalidValueError(
                f"no time stamps of {est_path} ({t_est[0]:.6f}..{t_est[-1]:.6f} s) match "
                f"those of {gt_path} ({t_gt[0]:.6f}..{t_gt[-1]:.6f} s) within {max_dt_s} s"
            )
        Qm, Pm = Q[i_gt], P[i_est]
    else:
        if len(Q) != len(P):
            raise InvalidValueError(
                f"KITTI poses are matched by line: {gt_path} has {len(Q)} poses, "
                f"{est_path} has {len(P)}"
            )
        Qm, Pm = Q, P
    return evaluate_poses(
        Qm,
        Pm,
        align=align,
        rpe_delta=rpe_delta,
        rpe_unit=rpe_unit,
        drift_lengths_m=drift_lengths_m,
        drift_step_frames=drift_step_frames,
        fmt=fmt,
        gt_path=str(gt_path),
        est_path=str(est_path),
        gt_poses=len(Q),
        est_poses=len(P),
        max_dt_s=float(max_dt_s) if fmt == "tum" else math.nan,
    )
