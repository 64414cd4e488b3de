"""2D ICP between two laser scans: a pure function returning a result object.

:func:`icp_2d` aligns a scan to a reference point set with point-to-line ICP: each
scan point is paired with its nearest reference point (:class:`scipy.spatial.cKDTree`),
the pair's residual is the distance along the reference's local normal (the principal
axis of the reference point's nearest neighbours, so walls slide along themselves as
they should), and each iteration solves the linearised least squares for
``(dx, dy, dyaw)`` in closed form. Pairs farther apart than ``max_pair_m`` are dropped
and of the others only the ``trim`` fraction with the smallest residuals is kept,
plus any pair within ``inlier_m`` (trimmed ICP: clutter that is in the scan but not in
the reference, and walls the reference sees but the scan does not, fall out). Where
the reference has no line structure around a point (fewer than three neighbours
within ``2 * max_pair_m``) the pair falls back to point-to-point.

The pose found maps the scan into the reference frame: ``reference ~ R(yaw) @ scan + t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]

#: Neighbours of a reference point that fit its local line.
_NORMAL_NEIGHBOURS = 5


@dataclass(frozen=True)
class Icp2dResult:
    """What :func:`icp_2d` found.

    Attributes:
        x_m, y_m, yaw_rad: the scan's pose in the reference frame (metres, radians):
            ``reference ~ R(yaw) @ scan + [x, y]``.
        rmse_m: root mean square point-to-line residual of the kept pairs, metres.
        inliers: pairs kept at the last iteration.
        iterations: iterations run.
        converged: the last update was below the tolerances (else the iteration limit
            or too few pairs stopped it).
        fit_m: ``sqrt(mean(min(d, max_pair_m) ** 2))`` over *all* scan points at the
            final pose (``d`` the point-to-line residual): a robust score comparable
            between references of the same scan (lower is better).
    """

    x_m: float
    y_m: float
    yaw_rad: float
    rmse_m: float
    inliers: int
    iterations: int
    converged: bool
    fit_m: float

    @property
    def pose(self) -> FloatArray:
        """``(3,)`` ``[x_m, y_m, yaw_rad]``."""
        return np.array([self.x_m, self.y_m, self.yaw_rad])

    def matrix(self) -> FloatArray:
        """``(3, 3)`` homogeneous 2D transform reference_T_scan."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s, self.x_m], [s, c, self.y_m], [0.0, 0.0, 1.0]])


def _points(a: object, name: str) -> FloatArray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidValueError(f"icp_2d: {name} must be (N, 2) points, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InvalidValueError(f"icp_2d: {name} has non-finite points")
    return p


def _normals(
    ref: FloatArray, tree: cKDTree, radius_m: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``(M, 2)`` unit normals of the reference's local lines and ``(M,)`` which have one."""
    k = min(_NORMAL_NEIGHBOURS, len(ref))
    d, idx = tree.query(ref, k=k)
    d = d.reshape(len(ref), k)
    idx = idx.reshape(len(ref), k)
    near = d <= radius_m
    ok = near.sum(axis=1) >= 3
    nb = ref[idx]  # (M, k, 2)
    w = near[..., None].astype(np.float64)
    cnt = np.maximum(w.sum(axis=1), 1.0)
    mean = (nb * w).sum(axis=1) / cnt
    c = (nb - mean[:, None]) * w
    sxx = (c[..., 0] ** 2).sum(axis=1)
    syy = (c[..., 1] ** 2).sum(axis=1)
    sxy = (c[..., 0] * c[..., 1]).sum(axis=1)
    # direction of the principal axis; the normal is perpendicular to it
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    n = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    return n, ok


def icp_2d(
    reference_xy: FloatArray,
    scan_xy: FloatArray,
    initial: FloatArray = (0.0, 0.0, 0.0),
    *,
    max_iterations: int = 40,
    max_pair_m: float = 2.0,
    trim: float = 0.8,
    inlier_m: float = 0.25,
    tolerance_m: float = 1e-4,
    tolerance_rad: float = 1e-5,
    min_pairs: int = 10,
) -> Icp2dResult:
    """Align ``scan_xy`` to ``reference_xy`` by trimmed point-to-line ICP.

    Args:
        reference_xy: ``(M, 2)`` reference points, metres (e.g. the virtual scan).
        scan_xy: ``(N, 2)`` points to align, metres (e.g. the real scan).
        initial: ``(3,)`` ``[x_m, y_m, yaw_rad]`` starting pose of the scan in the
            reference frame.
        max_iterations: iteration limit (>= 1).
        max_pair_m: pairs farther apart (point to point) are dropped, metres; it bounds
            the initial error ICP can recover.
        trim: fraction in ``(0, 1]`` of the remaining pairs kept, smallest residuals first.
        inlier_m: pairs with a residual below this are kept whatever ``trim`` says, metres
            (once near the optimum the few points that fix a degenerate direction, the
            far wall of a street seen down its length, are not trimmed away).
        tolerance_m, tolerance_rad: converged when an update moves less than both.
        min_pairs: fewer kept pairs than this stops the iteration (not converged).

    Returns:
        The :class:`Icp2dResult`. The inputs are not modified.

    Raises:
        InvalidValueError: malformed points or parameters, or fewer than ``min_pairs``
            points in either set.
    """
    ref = _points(reference_xy, "reference_xy")
    scan = _points(scan_xy, "scan_xy")
    x0 = np.asarray(initial, dtype=np.float64).reshape(-1)
    if x0.shape != (3,) or not np.isfinite(x0).all():
        raise InvalidValueError(f"icp_2d: initial must be a finite [x, y, yaw], got {initial!r}")
    if int(max_iterations) < 1:
        raise InvalidValueError(f"icp_2d: max_iterations must be >= 1, got {max_iterations!r}")
    if not (math.isfinite(max_pair_m) and max_pair_m > 0):
        raise InvalidValueError(f"icp_2d: max_pair_m must be > 0, got {max_pair_m!r}")
    if not (0.0 < trim <= 1.0):
        raise InvalidValueError(f"icp_2d: trim must be in (0, 1], got {trim!r}")
    if not (math.isfinite(inlier_m) and inlier_m >= 0):
        raise InvalidValueError(f"icp_2d: inlier_m must be >= 0, got {inlier_m!r}")
    if int(min_pairs) < 3:
        raise InvalidValueError(f"icp_2d: min_pairs must be >= 3, got {min_pairs!r}")
    if len(ref) < min_pairs or len(scan) < min_pairs:
        raise InvalidValueError(
            f"icp_2d: too few points (reference {len(ref)}, scan {len(scan)}; need "
            f">= {min_pairs} each)"
        )
    tree = cKDTree(ref)
    normals, has_line = _normals(ref, tree, 2.0 * max_pair_m)

    x, y, yaw = (float(v) for v in x0)
    converged = False
    iterations = 0
    keep = np.zeros(0, dtype=np.int64)
    res = np.zeros(0)
    for it in range(1, int(max_iterations) + 1):
        iterations = it
        c, s = math.cos(yaw), math.sin(yaw)
        p = scan @ np.array([[c, s], [-s, c]]) + (x, y)
        d, j = tree.query(p, distance_upper_bound=max_pair_m)
        pair = np.isfinite(d)
        if pair.sum() < min_pairs:
            break
        si = np.flatnonzero(pair)
        ri = j[pair]
        q = ref[ri]
        line = has_line[ri]
        n = normals[ri]
        e = p[si] - q
        r_line = np.einsum("ij,ij->i", e, n)
        r_abs = np.where(line, np.abs(r_line), np.linalg.norm(e, axis=1))
        n_keep = max(min_pairs, int(math.ceil(trim * len(si))))
        order = np.argsort(r_abs, kind="stable")
        n_keep = max(n_keep, int(np.searchsorted(r_abs[order], inlier_m, side="right")))
        order = order[:n_keep]
        keep = si[order]
        res = r_abs[order]
        # rows of the linearised system: point-to-line (1 row) or point-to-point (2 rows)
        ps, es, ns, ls = p[keep], e[order], n[order], line[order]
        # d p / d (dx, dy, dyaw) about the current pose, rotating about the origin
        dp_dyaw = np.stack([-ps[:, 1], ps[:, 0]], axis=1)
        A_line = np.stack([ns[:, 0], ns[:, 1], np.einsum("ij,ij->i", ns, dp_dyaw)], axis=1)
        b_line = -np.einsum("ij,ij->i", es, ns)
        pt = ~ls
        A = [A_line[ls]]
        b = [b_line[ls]]
        if pt.any():
            A += [
                np.stack([np.ones(pt.sum()), np.zeros(pt.sum()), dp_dyaw[pt, 0]], axis=1),
                np.stack([np.zeros(pt.sum()), np.ones(pt.sum()), dp_dyaw[pt, 1]], axis=1),
            ]
            b += [-es[pt, 0], -es[pt, 1]]
        AA = np.concatenate(A)
        bb = np.concatenate(b)
        H = AA.T @ AA + 1e-9 * np.eye(3)
        delta = np.linalg.solve(H, AA.T @ bb)
        # apply: rotate the scan about the origin by dyaw, then translate
        cd, sd = math.cos(delta[2]), math.sin(delta[2])
        x, y = cd * x - sd * y + delta[0], sd * x + cd * y + delta[1]
        yaw = math.atan2(math.sin(yaw + delta[2]), math.cos(yaw + delta[2]))
        if math.hypot(delta[0], delta[1]) < tolerance_m and abs(delta[2]) < tolerance_rad:
            converged = True
            break

    # final residuals at the final pose
    c, s = math.cos(yaw), math.sin(yaw)
    p = scan @ np.array([[c, s], [-s, c]]) + (x, y)
    d, j = tree.query(p)
    e = p - ref[j]
    r_final = np.where(has_line[j], np.abs(np.einsum("ij,ij->i", e, normals[j])), d)
    fit = float(np.sqrt(np.mean(np.minimum(r_final, max_pair_m) ** 2)))
    rmse = float(np.sqrt(np.mean(res**2))) if len(res) else float("inf")
    return Icp2dResult(
        x_m=float(x),
        y_m=float(y),
        yaw_rad=float(yaw),
        rmse_m=rmse,
        inliers=int(len(keep)),
        iterations=int(iterations),
        converged=converged,
        fit_m=fit,
    )


__all__ = ["Icp2dResult", "icp_2d"]
