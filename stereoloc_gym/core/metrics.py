"""Localization error metrics: per-frame errors and per-episode summaries.

Per frame (:func:`step_errors`, :func:`step_errors_batch`):

* ``translation_m``: Euclidean distance between the estimated and true positions.
* ``rotation_deg``: angle of the relative rotation ``R_true^T R_est``, degrees.
* ``feature_space``: the paper's metric, the Euclidean norm of the difference of the
  7-dim vectors ``[e_x, e_y, e_z, theta, t_x, t_y, t_z]`` of the two poses (see
  :func:`stereoloc_gym.core.geometry.matrix_to_feature7`), mixing a unit axis, radians
  and metres.

  The axis-angle pair is not unique: ``(e, theta)``, ``(-e, -theta)`` and their
  ``2 pi`` shifts are the same rotation. Taken literally, two nearly equal
  rotations can get vectors far apart: a yaw of ``+0.01`` vs ``-0.01`` rad gives
  axes ``+z`` vs ``-z`` (a jump of 2), and so do yaws of ``+179`` vs ``-179`` degrees
  (a vehicle heading west). **Choice:** the estimate keeps its canonical vector
  (``theta`` in ``[0, pi]``) and is compared with the *nearest* equivalent vector of
  the truth, ``(s e, s theta + 2 pi n)`` for ``s`` in ``{+1, -1}`` and ``n`` in
  ``{-1, 0, 1}``. This removes the spurious jumps; for identical poses the value is 0,
  and for rotations about a common axis it reduces to ``|dtheta|`` combined with the
  translation difference. For a zero rotation the axis is ``+z``
  (``matrix_to_feature7``'s convention), so the metric still depends on the axis of
  tiny non-planar rotations; prefer ``translation_m`` and ``rotation_deg`` for
  conclusions.

Per episode (:func:`summarize`): means, RMSE, median, maximum, share under 0.5 m, and
the same split into frames with and without GNSS, plus divergence detection.

All functions are pure and validate their inputs: mismatched shapes or non-finite /
non-rigid poses raise :class:`ValueError` naming the frame index.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.core.geometry import matrix_to_feature7, rotation_angle_deg
from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]

__all__ = [
    "EpisodeSummary",
    "StepErrors",
    "StepErrorsBatch",
    "feature_space_distance",
    "step_errors",
    "step_errors_batch",
    "summarize",
]

# How far a pose's rotation block may be from orthonormal (max |R^T R - I|).
_RIGID_TOL = 1e-3


@dataclass(frozen=True)
class StepErrors:
    """Errors of one frame's estimate.

    Attributes:
        translation_m: position error, metres.
        rotation_deg: rotation error (angle of ``R_true^T R_est``), degrees.
        feature_space: the paper's 7-dim feature-space distance (mixed units; see the
            module docstring for the handling of the axis-angle ambiguity).
    """

    translation_m: float
    rotation_deg: float
    feature_space: float


@dataclass(frozen=True)
class StepErrorsBatch:
    """Errors of ``T`` frames (read-only arrays).

    Attributes:
        translation_m: ``(T,) float64`` metres.
        rotation_deg: ``(T,) float64`` degrees.
        feature_space: ``(T,) float64`` mixed units.
    """

    translation_m: FloatArray
    rotation_deg: FloatArray
    feature_space: FloatArray

    def __len__(self) -> int:
        return len(self.translation_m)

    def at(self, k: int) -> StepErrors:
        """The errors of frame ``k`` as a :class:`StepErrors`."""
        return StepErrors(
            translation_m=float(self.translation_m[k]),
            rotation_deg=float(self.rotation_deg[k]),
            feature_space=float(self.feature_space[k]),
        )


def _check_poses(T: ArrayLike, name: str) -> FloatArray:
    M = np.asarray(T, dtype=np.float64)
    if M.ndim != 3 or M.shape[1:] != (4, 4):
        raise InvalidValueError(f"{name} must have shape (T, 4, 4), got {M.shape}")
    bad = np.flatnonzero(~np.isfinite(M).all(axis=(1, 2)))
    if bad.size:
        raise InvalidValueError(f"{name}[{bad[0]}] (frame {bad[0]}) is not finite")
    R = M[:, :3, :3]
    ortho = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    bottom = np.abs(M[:, 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    det = np.linalg.det(R)
    bad = np.flatnonzero((ortho > _RIGID_TOL) | (bottom > _RIGID_TOL) | (det <= 0.0))
    if bad.size:
        k = bad[0]
        raise InvalidValueError(
            f"{name}[{k}] (frame {k}) is not a rigid transform "
            f"(max |R^T R - I| = {ortho[k]:.3g}, det R = {det[k]:.3g}, "
            f"bottom row {M[k, 3].tolist()})"
        )
    return M


def check_poses(T: ArrayLike, name: str) -> FloatArray:
    """``T`` as ``(T, 4, 4) float64`` rigid transforms (a copy where ``T`` is not one).

    Raises:
        InvalidValueError: a wrong shape, or a frame not finite or not rigid, naming
            ``name`` and the frame.
    """
    return _check_poses(T, name)


def feature_space_distance(f_est: ArrayLike, f_true: ArrayLike) -> FloatArray:
    """Distance between 7-dim feature vectors, up to the axis-angle ambiguity.

    The estimate's vector is used as given; the truth's is replaced by the nearest
    of its equivalent representations ``(s e, s theta + 2 pi n, t)``,
    ``s`` in ``{+1, -1}``, ``n`` in ``{-1, 0, 1}``.

    Args:
        f_est: ``(7,)`` or ``(T, 7)`` estimate vectors.
        f_true: same shape, true vectors.

    Returns:
        ``()`` or ``(T,)`` float64 distances.
    """
    a = np.asarray(f_est, dtype=np.float64)
    b = np.asarray(f_true, dtype=np.float64)
    if a.shape != b.shape or a.shape[-1:] != (7,):
        raise InvalidValueError(
            f"feature vectors must both be (..., 7), got {a.shape} and {b.shape}"
        )
    dt2 = np.sum((a[..., 4:7] - b[..., 4:7]) ** 2, axis=-1)
    best = np.full(dt2.shape, np.inf)
    for s in (1.0, -1.0):
        de2 = np.sum((a[..., 0:3] - s * b[..., 0:3]) ** 2, axis=-1)
        for n in (-1, 0, 1):
            dth = a[..., 3] - (s * b[..., 3] + 2.0 * np.pi * n)
            best = np.minimum(best, de2 + dth * dth)
    return np.sqrt(best + dt2)


def step_errors_batch(world_T_est: ArrayLike, world_T_true: ArrayLike) -> StepErrorsBatch:
    """Errors of ``T`` estimated poses against the truth.

    Args:
        world_T_est: ``(T, 4, 4)`` estimated vehicle poses.
        world_T_true: ``(T, 4, 4)`` true vehicle poses.

    Returns:
        The per-frame :class:`StepErrorsBatch`.

    Raises:
        ValueError: on mismatched shapes, or a non-finite or non-rigid pose (the
            message names the frame index).
    """
    E = _check_poses(world_T_est, "world_T_est")
    G = _check_poses(world_T_true, "world_T_true")
    if E.shape != G.shape:
        raise InvalidValueError(
            f"world_T_est and world_T_true must have the same shape, got {E.shape} and {G.shape}"
        )
    trans = np.linalg.norm(E[:, :3, 3] - G[:, :3, 3], axis=1)
    if len(E):
        rot = rotation_angle_deg(np.swapaxes(G[:, :3, :3], 1, 2) @ E[:, :3, :3])
        feat = feature_space_distance(matrix_to_feature7(E), matrix_to_feature7(G))
    else:
        rot = np.zeros(0)
        feat = np.zeros(0)
    out = []
    for a in (trans, rot, feat):
        a = np.array(a, dtype=np.float64)
        a.setflags(write=False)
        out.append(a)
    return StepErrorsBatch(translation_m=out[0], rotation_deg=out[1], feature_space=out[2])


def step_errors(world_T_est: ArrayLike, world_T_true: ArrayLike) -> StepErrors:
    """Errors of one estimated pose against the truth.

    Args:
        world_T_est: ``(4, 4)`` estimated vehicle pose.
        world_T_true: ``(4, 4)`` true vehicle pose.

    Returns:
        :class:`StepErrors` (metres, degrees, feature-space units).

    Raises:
        ValueError: on wrong shapes or a non-finite or non-rigid pose.
    """
    E = np.asarray(world_T_est, dtype=np.float64)
    G = np.asarray(world_T_true, dtype=np.float64)
    for name, M in (("world_T_est", E), ("world_T_true", G)):
        if M.shape != (4, 4):
            raise InvalidValueError(f"{name} must have shape (4, 4), got {M.shape}")
    return step_errors_batch(E[None], G[None]).at(0)


# ------------------------------------------------------------------------ summary


def _stats(trans: FloatArray, rot: FloatArray) -> dict[str, float]:
    if trans.size == 0:
        nan = math.nan
        return {
            "mean_translation_m": nan,
            "rmse_translation_m": nan,
            "median_translation_m": nan,
            "max_translation_m": nan,
            "share_under_0_5m": nan,
            "mean_rotation_deg": nan,
            "rmse_rotation_deg": nan,
        }
    return {
        "mean_translation_m": float(np.mean(trans)),
        "rmse_translation_m": float(np.sqrt(np.mean(trans * trans))),
        "median_translation_m": float(np.median(trans)),
        "max_translation_m": float(np.max(trans)),
        "share_under_0_5m": float(np.mean(trans < 0.5)),
        "mean_rotation_deg": float(np.mean(rot)),
        "rmse_rotation_deg": float(np.sqrt(np.mean(rot * rot))),
    }


@dataclass(frozen=True)
class EpisodeSummary:
    """Statistics of one episode's per-frame errors.

    Statistics are over all frames, including those after a divergence. The
    ``_gnss`` / ``_outage`` fields repeat the translation and rotation statistics over
    the frames with a valid GNSS reading and over those without; they are NaN when
    there are no such frames (``to_dict`` writes ``None``). ``share_under_0_5m`` is the
    fraction (0..1) of frames with a translation error strictly below 0.5 m.

    Attributes:
        frames: number of frames ``T``.
        frames_gnss: frames with valid GNSS.
        frames_outage: frames without.
        diverged: True when some translation error exceeds the divergence threshold.
        divergence_frame: first such frame, -1 if none.
        divergence_m: the threshold used, metres.
    """

    frames: int
    mean_translation_m: float
    rmse_translation_m: float
    median_translation_m: float
    max_translation_m: float
    share_under_0_5m: float
    mean_rotation_deg: float
    rmse_rotation_deg: float
    mean_feature_space: float
    diverged: bool
    divergence_frame: int
    divergence_m: float
    frames_gnss: int
    mean_translation_m_gnss: float
    rmse_translation_m_gnss: float
    median_translation_m_gnss: float
    max_translation_m_gnss: float
    share_under_0_5m_gnss: float
    mean_rotation_deg_gnss: float
    rmse_rotation_deg_gnss: float
    frames_outage: int
    mean_translation_m_outage: float
    rmse_translation_m_outage: float
    median_translation_m_outage: float
    max_translation_m_outage: float
    share_under_0_5m_outage: float
    mean_rotation_deg_outage: float
    rmse_rotation_deg_outage: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict: plain ``int``/``float``/``bool``; NaN becomes ``None``."""
        out: dict[str, Any] = {}
        for k, v in asdict(self).items():
            if isinstance(v, bool | np.bool_):
                out[k] = bool(v)
            elif isinstance(v, int | np.integer):
                out[k] = int(v)
            else:
                f = float(v)
                out[k] = None if math.isnan(f) else f
        return out


def summarize(
    errors: StepErrorsBatch, gnss_valid: ArrayLike, divergence_m: float
) -> EpisodeSummary:
    """Summarize an episode's per-frame errors.

    Args:
        errors: ``T >= 1`` frames of errors from :func:`step_errors_batch`.
        gnss_valid: ``(T,) bool``, True where the frame had a valid GNSS reading.
        divergence_m: translation error (metres, > 0) above which the tracker counts
            as diverged.

    Returns:
        The :class:`EpisodeSummary`.

    Raises:
        ValueError: on an empty episode, mismatched lengths, non-finite errors (naming
            the frame) or a non-positive threshold.
    """
    trans = np.asarray(errors.translation_m, dtype=np.float64)
    rot = np.asarray(errors.rotation_deg, dtype=np.float64)
    feat = np.asarray(errors.feature_space, dtype=np.float64)
    n = len(trans)
    if n == 0:
        raise InvalidValueError("cannot summarize an episode with no frames")
    for name, a in (("translation_m", trans), ("rotation_deg", rot), ("feature_space", feat)):
        if a.shape != (n,):
            raise InvalidValueError(f"errors.{name} must have shape ({n},), got {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InvalidValueError(f"errors.{name}[{bad[0]}] (frame {bad[0]}) is not finite")
    valid = np.asarray(gnss_valid)
    if valid.shape != (n,) or valid.dtype != np.bool_:
        raise InvalidValueError(
            f"gnss_valid must be a ({n},) bool array, got {valid.dtype} {valid.shape}"
        )
    if not (math.isfinite(divergence_m) and divergence_m > 0):
        raise InvalidValueError(f"divergence_m must be finite and > 0, got {divergence_m!r}")

    over = np.flatnonzero(trans > divergence_m)
    all_stats = _stats(trans, rot)
    g = _stats(trans[valid], rot[valid])
    o = _stats(trans[~valid], rot[~valid])
    return EpisodeSummary(
        frames=n,
        **all_stats,
        mean_feature_space=float(np.mean(feat)),
        diverged=bool(over.size > 0),
        divergence_frame=int(over[0]) if over.size else -1,
        divergence_m=float(divergence_m),
        frames_gnss=int(np.count_nonzero(valid)),
        **{f"{k}_gnss": v for k, v in g.items()},
        frames_outage=int(np.count_nonzero(~valid)),
        **{f"{k}_outage": v for k, v in o.items()},
    )
