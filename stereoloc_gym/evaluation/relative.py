"""Relative pose errors and KITTI drift: how fast an estimate drifts from the truth.

Both functions are pure: they read ``(N, 4, 4)`` ``world_T_vehicle`` poses (metres),
never modify them, and return frozen result objects.

* :func:`relative_pose_errors` is ``evo_rpe``'s metric (TUM RGB-D's RPE): for a pair of
  frames ``(i, j)``, ``E = inv(inv(Q_i) Q_j) (inv(P_i) P_j)`` with ``Q`` the truth and
  ``P`` the estimate; the error is ``|t(E)|`` (m) and the angle of ``R(E)`` (deg).
  The pairs are chosen as evo's ``filters.filter_pairs_by_index`` (``delta`` frames)
  and ``filters.filter_pairs_by_path`` (``delta`` metres of travelled path, with the
  tolerance ``rel_delta_tol * delta`` for ``all_pairs``) choose them, on the
  estimated poses by default as ``evo_rpe`` does (``pairs_from="true"`` is its
  ``--pairs_from_reference``).
* :func:`kitti_drift` is the KITTI odometry devkit's ``calcSequenceErrors``: from
  every ``step_frames``-th first frame, for each segment length ``L``, the last frame
  is the first whose true path length from the first frame exceeds ``L``; the
  segment's error is ``E = inv(inv(P_a) P_b) (inv(Q_a) Q_b)``, ``t_err = |t(E)| / L``
  and ``r_err = angle(R(E)) / L``; both are averaged over all segments and reported
  as a percentage and in degrees per 100 m. The devkit's lengths are 100, 200, ...,
  800 m, longer than many episodes here (often 50-150 m): callers pass lengths that
  fit, e.g. ``(25, 50, 100)``; with none fitting the result is NaN with
  ``segments == 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.core.geometry import rotation_angle_deg
from stereoloc_gym.errors import InvalidValueError

__all__ = [
    "KITTI_LENGTHS_M",
    "DriftResult",
    "RelativeErrors",
    "kitti_drift",
    "relative_pose_errors",
]

#: the KITTI odometry devkit's segment lengths, metres.
KITTI_LENGTHS_M: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RelativeErrors:
    """Per-pair relative pose errors (see :func:`relative_pose_errors`).

    Attributes:
        pairs: ``(M, 2)`` int frame indices ``(i, j)`` of each pair.
        translation_m: ``(M,)`` ``|t(E)|``, metres.
        rotation_deg: ``(M,)`` angle of ``R(E)``, degrees.
        delta: the pair spacing, in ``delta_unit``.
        delta_unit: ``"frames"`` or ``"m"`` (travelled path).
        all_pairs: every start frame (True) or consecutive, non-overlapping pairs.
    """

    pairs: NDArray[np.int64]
    translation_m: FloatArray
    rotation_deg: FloatArray
    delta: float
    delta_unit: str
    all_pairs: bool

    def __len__(self) -> int:
        return len(self.pairs)


@dataclass(frozen=True)
class DriftResult:
    """KITTI odometry drift (see :func:`kitti_drift`).

    Attributes:
        translation_pct: mean of ``|t(E)| / L`` over all segments, percent (NaN if none).
        rotation_deg_per_100m: mean of ``angle(R(E)) / L``, degrees per 100 m (NaN if none).
        segments: how many segments were scored.
        lengths_m: the segment lengths asked for, metres.
        segments_per_length: how many segments of each length fitted.
    """

    translation_pct: float
    rotation_deg_per_100m: float
    segments: int
    lengths_m: tuple[float, ...]
    segments_per_length: tuple[int, ...]


def _check_pair(world_T_true: ArrayLike, world_T_est: ArrayLike) -> tuple[FloatArray, FloatArray]:
    out = []
    for name, T in (("world_T_true", world_T_true), ("world_T_est", world_T_est)):
        M = np.asarray(T, dtype=np.float64)
        if M.ndim != 3 or M.shape[1:] != (4, 4):
            raise InvalidValueError(f"{name} must have shape (N, 4, 4), got {M.shape}")
        bad = np.flatnonzero(~np.isfinite(M).all(axis=(1, 2)))
        if bad.size:
            raise InvalidValueError(f"{name}[{bad[0]}] (frame {bad[0]}) is not finite")
        out.append(M)
    if out[0].shape != out[1].shape:
        raise InvalidValueError(
            f"world_T_true and world_T_est must have the same shape, got {out[0].shape} "
            f"and {out[1].shape}"
        )
    return out[0], out[1]


def _inv(T: FloatArray) -> FloatArray:
    """Inverse of rigid ``(..., 4, 4)`` transforms: ``[R^T, -R^T t]``."""
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _steps_m(T: FloatArray) -> FloatArray:
    """``(N-1,)`` distances between consecutive positions, metres."""
    return np.linalg.norm(T[1:, :3, 3] - T[:-1, :3, 3], axis=1)


def _pairs_by_frames(n: int, delta: int, all_pairs: bool) -> NDArray[np.int64]:
    if all_pairs:
        i = np.arange(max(n - delta, 0))
        return np.stack([i, i + delta], axis=1)
    ids = np.arange(0, n, delta)
    return np.stack([ids[:-1], ids[1:]], axis=1)


def _pairs_by_path(T: FloatArray, delta: float, tol: float, all_pairs: bool) -> NDArray[np.int64]:
    n = len(T)
    pairs: list[tuple[int, int]] = []
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    steps = _steps_m(T)
    if all_pairs:
        d = np.concatenate([[0.0], np.cumsum(steps)])
        for i in range(n - 1):
            from_here = d[i + 1 :] - d[i]
            k = int(np.argmin(np.abs(from_here - delta)))
            if abs(from_here[k] - delta) <= tol:
                pairs.append((i, k + i + 1))
    else:
        ids = [0]
        path = 0.0
        for i, s in enumerate(steps.tolist(), start=1):
            path += s
            if path >= delta:
                ids.append(i)
                path = 0.0
        pairs = list(zip(ids[:-1], ids[1:], strict=True))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def relative_pose_errors(
    world_T_true: ArrayLike,
    world_T_est: ArrayLike,
    delta: float = 1,
    delta_unit: Literal["frames", "m"] = "frames",
    all_pairs: bool = False,
    *,
    rel_delta_tol: float = 0.1,
    pairs_from: Literal["est", "true"] = "est",
) -> RelativeErrors:
    """Relative pose errors of ``N`` matched poses, as ``evo_rpe`` computes them.

    Args:
        world_T_true: ``(N, 4, 4)`` true poses ``Q`` (m).
        world_T_est: ``(N, 4, 4)`` estimated poses ``P`` (m), matched frame by frame.
        delta: pair spacing: a whole number of frames, or metres of travelled path.
        delta_unit: ``"frames"`` or ``"m"``.
        all_pairs: a pair from every frame (overlapping) instead of consecutive pairs.
        rel_delta_tol: with ``"m"`` and ``all_pairs``, a pair is kept when its path
            length is within ``rel_delta_tol * delta`` of ``delta`` (evo's default 0.1).
        pairs_from: whose path picks the pairs with ``"m"``: the estimate (evo's
            default) or the truth (``evo_rpe --pairs_from_reference``).

    Returns:
        :class:`RelativeErrors`; no pairs (fewer than two poses, a delta longer than
        the trajectory) gives empty arrays.

    Raises:
        InvalidValueError: mismatched or wrong shapes, a non-finite pose, a bad delta,
            unit or ``pairs_from``.
    """
    Q, P = _check_pair(world_T_true, world_T_est)
    if delta_unit not in ("frames", "m"):
        raise InvalidValueError(f"delta_unit must be 'frames' or 'm', got {delta_unit!r}")
    if pairs_from not in ("est", "true"):
        raise InvalidValueError(f"pairs_from must be 'est' or 'true', got {pairs_from!r}")
    if not (math.isfinite(delta) and delta > 0):
        raise InvalidValueError(f"delta must be a positive number, got {delta!r}")
    if delta_unit == "frames":
        if float(delta) != int(delta):
            raise InvalidValueError(f"delta must be a whole number of frames, got {delta!r}")
        pairs = _pairs_by_frames(len(Q), int(delta), all_pairs)
    else:
        if not (math.isfinite(rel_delta_tol) and rel_delta_tol >= 0):
            raise InvalidValueError(f"rel_delta_tol must be >= 0, got {rel_delta_tol!r}")
        base = P if pairs_from == "est" else Q
        pairs = _pairs_by_path(base, float(delta), float(delta) * rel_delta_tol, all_pairs)
    i, j = pairs[:, 0], pairs[:, 1]
    Q_rel = _inv(Q[i]) @ Q[j]
    P_rel = _inv(P[i]) @ P[j]
    E = _inv(Q_rel) @ P_rel
    trans = np.linalg.norm(E[:, :3, 3], axis=1)
    rot = rotation_angle_deg(E[:, :3, :3]) if len(E) else np.zeros(0)
    for a in (pairs, trans, rot):
        a.setflags(write=False)
    return RelativeErrors(
        pairs=pairs,
        translation_m=trans,
        rotation_deg=np.asarray(rot, dtype=np.float64),
        delta=float(delta),
        delta_unit=delta_unit,
        all_pairs=bool(all_pairs),
    )


def kitti_drift(
    world_T_true: ArrayLike,
    world_T_est: ArrayLike,
    lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
    step_frames: int = 10,
) -> DriftResult:
    """The KITTI odometry devkit's drift of ``N`` matched poses.

    The path length is the truth's (as in the devkit). Our episodes are often only
    50-150 m long, shorter than the devkit's lengths (100-800 m): pass lengths that fit
    the episode, e.g. ``(25, 50, 100)``.

    Args:
        world_T_true: ``(N, 4, 4)`` true poses (m).
        world_T_est: ``(N, 4, 4)`` estimated poses (m), matched frame by frame.
        lengths_m: segment lengths, metres (each > 0).
        step_frames: spacing of the first frames (the devkit's 10, one second at 10 Hz).

    Returns:
        :class:`DriftResult`; NaN errors and ``segments == 0`` when no segment fits.

    Raises:
        InvalidValueError: mismatched or wrong shapes, a non-finite pose, a length
            that is not positive or a ``step_frames`` below 1.
    """
    Q, P = _check_pair(world_T_true, world_T_est)
    lengths = tuple(float(v) for v in lengths_m)
    if not lengths or not all(math.isfinite(v) and v > 0 for v in lengths):
        raise InvalidValueError(f"lengths_m must be positive numbers, got {lengths_m!r}")
    if int(step_frames) != step_frames or step_frames < 1:
        raise InvalidValueError(f"step_frames must be an integer >= 1, got {step_frames!r}")
    n = len(Q)
    dist = np.concatenate([[0.0], np.cumsum(_steps_m(Q))]) if n else np.zeros(0)
    first = np.arange(0, n, int(step_frames))
    L = np.asarray(lengths)
    # last frame: the first index whose path length exceeds dist[first] + L
    last = np.searchsorted(dist, dist[first][:, None] + L[None, :], side="right")
    ok = last < n
    a = np.broadcast_to(first[:, None], last.shape)[ok]
    b = last[ok]
    seg_len = np.broadcast_to(L[None, :], last.shape)[ok]
    per_length = tuple(int(c) for c in ok.sum(axis=0)) if n else tuple(0 for _ in lengths)
    if b.size == 0:
        return DriftResult(math.nan, math.nan, 0, lengths, per_length)
    dQ = _inv(Q[a]) @ Q[b]
    dP = _inv(P[a]) @ P[b]
    E = _inv(dP) @ dQ
    t_err = np.linalg.norm(E[:, :3, 3], axis=1) / seg_len
    r_err = rotation_angle_deg(E[:, :3, :3]) / seg_len
    return DriftResult(
        translation_pct=float(100.0 * np.mean(t_err)),
        rotation_deg_per_100m=float(100.0 * np.mean(r_err)),
        segments=int(b.size),
        lengths_m=lengths,
        segments_per_length=per_length,
    )
