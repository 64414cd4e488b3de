"""City GPS mapping, second half: bundle adjustment with GNSS-INS priors, pruning.

The bundle adjustment solves for every vehicle pose and every landmark (world metres)
at once, on

* the stereo reprojection error of each observation, ``(u, v, disparity)`` in pixels
  (1 px sigma), under a Huber loss of ``huber_px`` on the residual's norm;
* a GNSS-INS prior on each pose: position with the receiver's reported horizontal
  1-sigma (twice that vertically), attitude with ``attitude_sigma_deg``.

The solver is sparse Levenberg-Marquardt written for the problem's structure: the
analytic Jacobian (an observation touches one pose and one landmark), poses updated on
the manifold (``T @ exp(delta)``), Marquardt damping, the Huber loss by reweighting,
and each step's normal equations reduced to the poses by the Schur complement of the
3 x 3 landmark blocks, solved by a sparse factorisation. scipy's ``least_squares``
(``method="trf"``, ``tr_solver="lsmr"``, a sparse ``jac_sparsity``) was tried first and
measured on a 40-frame ``urban_grid`` mapping drive (4342 observations, 1459
landmarks): without priors it took 17 s (``x_scale="jac"``) to 74 s (not converged in
50 evaluations); with the GNSS priors and the Huber loss it stopped on ``xtol``
without moving; this solver takes 1.6 s there (two rounds, 33 iterations). gtsam
would add a compiled dependency for a solver of the same kind.

A landmark's *back-projection error* is the mean over its observations of the norm of
the ``(u, v, disparity)`` residual, pixels. After a solve, landmarks over ``prune_px``
(2 px, the paper's threshold) are removed and the problem is solved again, until none
is over.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation

from stereoloc_gym.core.geometry import invert, perturb
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.trackers.landmarks import Tracks, initial_points, stereo_project

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass
class BundleResult:
    """A pruned bundle adjustment.

    Attributes:
        world_T_vehicle: ``(N, 4, 4)`` adjusted vehicle poses.
        points: ``(M, 3)`` adjusted landmarks, world metres (the kept ones).
        tracks: the kept observations, landmark ids renumbered to ``points``.
        error_px: ``(M,)`` each landmark's mean back-projection error, pixels.
        rounds: solves run.
        pruned: landmarks removed by pruning.
        iterations: Levenberg-Marquardt iterations, all solves together.
        solve_s: seconds spent.
        cost_history: final robust cost of each solve.
    """

    world_T_vehicle: FloatArray
    points: FloatArray
    tracks: Tracks
    error_px: FloatArray
    rounds: int
    pruned: int
    iterations: int
    solve_s: float
    cost_history: list[float] = field(default_factory=list)


def _skew(v: FloatArray) -> FloatArray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _observations(T: FloatArray, X: FloatArray, tr: Tracks, rig: StereoRig):
    """Residuals ``(K, 3)`` and, at ``delta = 0``, the Jacobians ``(K, 3, 6)`` (pose)
    and ``(K, 3, 3)`` (landmark)."""
    c_T_v = invert(rig.vehicle_T_camera)
    R_cv, t_cv = c_T_v[:3, :3], c_T_v[:3, 3]
    v_T_w = invert(T)
    R_vw = v_T_w[tr.frame, :3, :3]
    Y = np.einsum("kij,kj->ki", R_vw, X[tr.landmark]) + v_T_w[tr.frame, :3, 3]
    Pc = Y @ R_cv.T + t_cv
    z = np.maximum(Pc[:, 2], 1e-3)
    r = stereo_project(np.column_stack([Pc[:, :2], z]), rig) - tr.uvd
    fx, fy, fb = rig.fx, rig.fy, rig.fx * rig.baseline_m
    Jp = np.zeros((len(z), 3, 3))
    Jp[:, 0, 0] = fx / z
    Jp[:, 0, 2] = -fx * Pc[:, 0] / z**2
    Jp[:, 1, 1] = fy / z
    Jp[:, 1, 2] = -fy * Pc[:, 1] / z**2
    Jp[:, 2, 2] = -fb / z**2
    JR = Jp @ R_cv  # d(uvd)/d(Y)
    # Y(delta) = exp(-delta) Y: dY/dt = -I, dY/dw = [Y]x
    J_pose = np.concatenate([-JR, JR @ _skew(Y)], axis=2)
    J_lm = JR @ R_vw
    return r, J_pose, J_lm


def _priors(T: FloatArray, g_T: FloatArray, pos_sig: FloatArray, att_sig: float):
    rp = (T[:, :3, 3] - g_T[:, :3, 3]) / pos_sig
    D = np.swapaxes(g_T[:, :3, :3], 1, 2) @ T[:, :3, :3]
    ra = Rotation.from_matrix(D).as_rotvec() / att_sig
    n = len(T)
    J = np.zeros((n, 6, 6))
    J[:, :3, :3] = T[:, :3, :3] / pos_sig[:, :, None]
    J[:, 3:, 3:] = np.eye(3) / att_sig
    return np.concatenate([rp, ra], axis=1), J


def _huber(e: FloatArray, k: float) -> tuple[FloatArray, FloatArray]:
    """Robust cost per residual norm and the IRLS weight."""
    rho = np.where(e <= k, e * e, 2.0 * k * e - k * k)
    w = np.where(e <= k, 1.0, k / np.maximum(e, 1e-12))
    return rho, w


def _cost(T, X, tr, rig, g_T, pos_sig, att_sig, k) -> float:
    r, _, _ = _observations(T, X, tr, rig)
    rp, _ = _priors(T, g_T, pos_sig, att_sig)
    return float(0.5 * (_huber(np.linalg.norm(r, axis=1), k)[0].sum() + (rp * rp).sum()))


def _segment_sum(index: IntArray, values: FloatArray, n: int) -> FloatArray:
    """``(n, ...)`` sums of ``values`` (``(K, ...)``) grouped by ``index`` (``(K,)``)."""
    k = len(index)
    S = csr_matrix((np.ones(k), (index, np.arange(k))), shape=(n, k))
    return np.asarray(S @ values.reshape(k, -1)).reshape((n,) + values.shape[1:])


def _lm_step(T, X, tr, rig, g_T, pos_sig, att_sig, k, lam):
    n, m = len(T), len(X)
    r, Jc, Jl = _observations(T, X, tr, rig)
    _, w = _huber(np.linalg.norm(r, axis=1), k)
    rp, Jpr = _priors(T, g_T, pos_sig, att_sig)
    wJc = Jc * w[:, None, None]
    wJl = Jl * w[:, None, None]
    Hpp = _segment_sum(tr.frame, np.swapaxes(wJc, 1, 2) @ Jc, n)
    Hpp += np.swapaxes(Jpr, 1, 2) @ Jpr
    gp = _segment_sum(tr.frame, np.einsum("kji,kj->ki", wJc, r), n)
    gp += np.einsum("nji,nj->ni", Jpr, rp)
    Hll = _segment_sum(tr.landmark, np.swapaxes(wJl, 1, 2) @ Jl, m)
    gl = _segment_sum(tr.landmark, np.einsum("kji,kj->ki", wJl, r), m)
    Hpl = np.swapaxes(wJc, 1, 2) @ Jl  # (K, 6, 3)
    # Marquardt damping
    ip, il = np.arange(6), np.arange(3)
    Hpp[:, ip, ip] *= 1.0 + lam
    Hll[:, il, il] *= 1.0 + lam
    Hll[:, il, il] += 1e-9
    Hll_inv = np.linalg.inv(Hll)
    # Schur complement on the landmarks: S = Hpp - W Hll^-1 W^T
    rows = (6 * tr.frame[:, None] + ip[None, :])[:, :, None].repeat(3, 2)
    cols = (3 * tr.landmark[:, None] + il[None, :])[:, None, :].repeat(6, 1)
    W = coo_matrix((Hpl.ravel(), (rows.ravel(), cols.ravel())), (6 * n, 3 * m)).tocsr()
    blocks = np.arange(n)
    bi = (6 * blocks[:, None, None] + ip[None, :, None]).repeat(6, 2)
    bj = (6 * blocks[:, None, None] + ip[None, None, :]).repeat(6, 1)
    Hpp_s = coo_matrix((Hpp.ravel(), (bi.ravel(), bj.ravel())), (6 * n, 6 * n)).tocsr()
    li = (3 * np.arange(m)[:, None, None] + il[None, :, None]).repeat(3, 2)
    lj = (3 * np.arange(m)[:, None, None] + il[None, None, :]).repeat(3, 1)
    Binv = coo_matrix((Hll_inv.ravel(), (li.ravel(), lj.ravel())), (3 * m, 3 * m)).tocsr()
    WB = W @ Binv
    S = (Hpp_s - WB @ W.T).tocsc()
    b = gp.ravel() - WB @ gl.ravel()
    dp = -spsolve(S, b)
    dl = -(Hll_inv @ (gl + (W.T @ dp).reshape(m, 3))[:, :, None])[:, :, 0]
    return perturb(T, dp.reshape(n, 6)), X + dl


def solve(
    T0: FloatArray,
    X0: FloatArray,
    tr: Tracks,
    rig: StereoRig,
    gnss_T: FloatArray,
    gnss_sigma_m: FloatArray,
    params: dict[str, Any],
) -> tuple[FloatArray, FloatArray, float, int]:
    """One Levenberg-Marquardt solve (module docstring).

    Returns:
        ``(world_T_vehicle (N, 4, 4), points (M, 3), robust cost, iterations)``.
    """
    sig = np.maximum(np.asarray(gnss_sigma_m, dtype=np.float64), 0.05)
    pos_sig = np.column_stack([sig, sig, 2.0 * sig])
    att = float(np.radians(params["attitude_sigma_deg"]))
    k = float(params["huber_px"])
    T, X = np.array(T0, dtype=np.float64), np.array(X0, dtype=np.float64)
    cost = _cost(T, X, tr, rig, gnss_T, pos_sig, att, k)
    lam = 1e-4
    it = 0
    for it in range(1, params["max_iterations"] + 1):  # noqa: B007
        T1, X1 = _lm_step(T, X, tr, rig, gnss_T, pos_sig, att, k, lam)
        c1 = _cost(T1, X1, tr, rig, gnss_T, pos_sig, att, k)
        if c1 < cost:
            done = cost - c1 < 1e-7 * cost
            T, X, cost, lam = T1, X1, c1, max(lam / 3.0, 1e-9)
            if done:
                break
        else:
            lam *= 8.0
            if lam > 1e6:
                break
    return T, X, cost, it


def refine_pose(
    world_T_vehicle: FloatArray,
    points: FloatArray,
    uvd: FloatArray,
    rig: StereoRig,
    *,
    huber_px: float = 1.0,
    max_iterations: int = 20,
) -> tuple[FloatArray, FloatArray]:
    """One vehicle pose from landmarks and their stereo measurements: robust
    Levenberg-Marquardt (Huber loss by reweighting) on the ``(u, v, disparity)``
    reprojection error, the pose updated on the manifold.

    Args:
        world_T_vehicle: ``(4, 4)`` starting pose.
        points: ``(K, 3)`` landmarks, world metres.
        uvd: ``(K, 3)`` their measured ``(u, v, disparity)``, pixels.
        rig: the stereo rig (``vehicle_T_camera`` mounts the camera).
        huber_px: the Huber loss's threshold on a residual's norm, pixels.
        max_iterations: most iterations.

    Returns:
        ``(pose (4, 4), residual norms (K,) px)``.
    """
    k = len(points)
    tr = Tracks(np.zeros(k, dtype=np.intp), np.arange(k, dtype=np.intp),
                np.asarray(uvd, dtype=np.float64), np.zeros((k, 0)), "patch", 1)  # fmt: skip
    T = np.asarray(world_T_vehicle, dtype=np.float64)[None].copy()
    X = np.asarray(points, dtype=np.float64)

    def cost(T_):
        r = _observations(T_, X, tr, rig)[0]
        return float(_huber(np.linalg.norm(r, axis=1), huber_px)[0].sum())

    c = cost(T)
    lam = 1e-3
    for _ in range(max_iterations):
        r, J, _ = _observations(T, X, tr, rig)
        _, w = _huber(np.linalg.norm(r, axis=1), huber_px)
        wJ = J * w[:, None, None]
        H = np.einsum("kri,krj->ij", wJ, J)
        g = np.einsum("kri,kr->i", wJ, r)
        H[np.arange(6), np.arange(6)] *= 1.0 + lam
        step = -np.linalg.solve(H + 1e-9 * np.eye(6), g)
        T1 = perturb(T[0], step)[None]
        c1 = cost(T1)
        if c1 < c:
            done = c - c1 < 1e-9 * max(c, 1e-12) or np.linalg.norm(step) < 1e-7
            T, c, lam = T1, c1, max(lam / 3.0, 1e-9)
            if done:
                break
        else:
            lam *= 8.0
            if lam > 1e6:
                break
    r = _observations(T, X, tr, rig)[0]
    return T[0], np.linalg.norm(r, axis=1)


def point_errors(
    world_T_vehicle: FloatArray, points: FloatArray, tr: Tracks, rig: StereoRig
) -> tuple[FloatArray, FloatArray]:
    """Back-projection errors: ``(per observation (K,), per landmark mean (M,))``,
    norms of the ``(u, v, disparity)`` residual, pixels."""
    r, _, _ = _observations(world_T_vehicle, points, tr, rig)
    e = np.linalg.norm(r, axis=1)
    per = np.bincount(tr.landmark, e, minlength=len(points))
    cnt = np.bincount(tr.landmark, minlength=len(points))
    return e, per / np.maximum(cnt, 1)


def select_landmarks(tr: Tracks, keep: NDArray[np.bool_]) -> tuple[Tracks, IntArray]:
    """The observations of the landmarks where ``keep`` (``(M,)``), renumbered.

    Returns:
        ``(tracks, kept landmark ids)``.
    """
    obs = keep[tr.landmark]
    ids, new = np.unique(tr.landmark[obs], return_inverse=True)
    out = Tracks(tr.frame[obs], new.astype(np.intp), tr.uvd[obs], tr.descriptors[obs],
                 tr.kind, tr.n_frames)  # fmt: skip
    return out, ids


def bundle_adjust(
    tracks: Tracks,
    gnss_world_T_vehicle: FloatArray,
    gnss_sigma_m: FloatArray,
    rig: StereoRig,
    params: dict[str, Any],
) -> BundleResult:
    """Bundle adjustment with GNSS-INS priors, pruned (module docstring).

    Args:
        tracks: the drive's landmark observations.
        gnss_world_T_vehicle: ``(N, 4, 4)`` GNSS-INS poses of the frames (the priors
            and the starting poses).
        gnss_sigma_m: ``(N,)`` reported horizontal 1-sigma of each fix, metres.
        rig: the stereo rig.
        params: ``attitude_sigma_deg``, ``huber_px``, ``max_iterations``,
            ``prune_px``, ``max_rounds``.

    Returns:
        The :class:`BundleResult`: every kept landmark's error is at most ``prune_px``.
    """
    t0 = time.perf_counter()
    g = np.asarray(gnss_world_T_vehicle, dtype=np.float64)
    if g.shape != (tracks.n_frames, 4, 4):
        raise InvalidValueError(
            f"bundle_adjust: GNSS poses of shape {g.shape} for {tracks.n_frames} frames"
        )
    tr = tracks
    T, X = g.copy(), initial_points(g, tr, rig)
    m0 = len(X)
    costs: list[float] = []
    iters = 0
    err = np.zeros(len(X))
    rounds = 0
    limit = float(params["prune_px"])
    while rounds < params["max_rounds"] and len(X):
        rounds += 1
        T, X, cost, it = solve(T, X, tr, rig, g, gnss_sigma_m, params)
        iters += it
        costs.append(cost)
        _, err = point_errors(T, X, tr, rig)
        bad = err > limit
        if not bad.any():
            break
        tr, ids = select_landmarks(tr, ~bad)
        X, err = X[ids], err[ids]
    # after the last round's pruning the kept landmarks' errors are as computed (the
    # poses and their points did not move), so every one is at most the limit
    return BundleResult(T, X, tr, err, rounds, m0 - len(X), iters, time.perf_counter() - t0,
                        costs)  # fmt: skip


__all__ = [
    "BundleResult",
    "bundle_adjust",
    "point_errors",
    "refine_pose",
    "select_landmarks",
    "solve",
]
