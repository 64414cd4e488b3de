"""Umeyama alignment of an estimated trajectory onto the truth (SE(3) or Sim(3)).

The benchmark scores unaligned poses in the map frame; alignment is for trajectories
from elsewhere whose frame or scale differs (visual odometry, SLAM), as ``evo``'s
``--align`` / ``--correct_scale`` do. The same least-squares solution as evo's
``geometry.umeyama_alignment`` (Umeyama, IEEE PAMI 1991) on the positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.errors import InvalidValueError

__all__ = ["Alignment", "apply_alignment", "umeyama_alignment"]


@dataclass(frozen=True)
class Alignment:
    """``true ~= scale * rotation @ est + translation``.

    Attributes:
        rotation: ``(3, 3)`` rotation.
        translation: ``(3,)`` metres.
        scale: dimensionless (1 for SE(3)).
    """

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    scale: float


def umeyama_alignment(est_xyz: ArrayLike, true_xyz: ArrayLike, with_scale: bool) -> Alignment:
    """The similarity (or rigid) transform that best maps ``est_xyz`` onto ``true_xyz``.

    Args:
        est_xyz: ``(N, 3)`` estimated positions, metres.
        true_xyz: ``(N, 3)`` true positions, metres.
        with_scale: solve for a scale too (Sim(3)); else scale 1 (SE(3)).

    Raises:
        InvalidValueError: shapes differ, or the points are degenerate (fewer than
            two distinct directions: a straight line or a single point).
    """
    x = np.asarray(est_xyz, dtype=np.float64)
    y = np.asarray(true_xyz, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise InvalidValueError(
            f"alignment needs two (N, 3) point sets, got {x.shape} and {y.shape}"
        )
    n = len(x)
    if n == 0:
        raise InvalidValueError("alignment needs at least one matched pose")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sigma_x = float(np.sum(xc**2)) / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise InvalidValueError(
            "degenerate trajectory: the Umeyama alignment needs positions that span "
            "more than a line"
        )
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[2, 2] = -1.0
    r = u @ s @ vt
    c = float(np.trace(np.diag(d) @ s)) / sigma_x if with_scale else 1.0
    t = my - c * (r @ mx)
    return Alignment(rotation=r, translation=t, scale=c)


def apply_alignment(poses: ArrayLike, alignment: Alignment) -> NDArray[np.float64]:
    """``(N, 4, 4)`` poses mapped by ``alignment`` (a new array; positions scaled first,
    then the rigid transform applied on the left, as evo does)."""
    P = np.array(poses, dtype=np.float64)
    P[:, :3, 3] *= alignment.scale
    T = np.eye(4)
    T[:3, :3] = alignment.rotation
    T[:3, 3] = alignment.translation
    return T @ P
