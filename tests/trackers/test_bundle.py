"""City GPS bundle adjustment: GNSS-INS priors, the 2 px pruning, the pose refinement."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.core.geometry import (
    invert,
    matrix_to_xyzrpy,
    perturb,
    relative_delta,
    xyzrpy_to_matrix,
)
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.trackers.bundle import bundle_adjust, point_errors, refine_pose
from stereoloc_gym.trackers.landmarks import Tracks, stereo_project

PARAMS = {"attitude_sigma_deg": 0.5, "huber_px": 2.0, "max_iterations": 30, "prune_px": 2.0,
          "max_rounds": 5}  # fmt: skip


def _observe(T, X, rig, rng, noise_px=0.3):
    """Stereo observations of landmarks ``X`` from poses ``T`` (in the image, 2-60 m)."""
    frames, lms, uvd = [], [], []
    for k, Tk in enumerate(T):
        c_T_w = invert(Tk @ rig.vehicle_T_camera)
        Pc = X @ c_T_w[:3, :3].T + c_T_w[:3, 3]
        z = Pc[:, 2]
        p = stereo_project(np.column_stack([Pc[:, :2], np.maximum(z, 1e-3)]), rig)
        ok = (z > 2) & (z < 60) & (p[:, 0] > 0) & (p[:, 0] < rig.width)
        ok &= (p[:, 1] > 0) & (p[:, 1] < rig.height)
        idx = np.flatnonzero(ok)
        frames.append(np.full(len(idx), k))
        lms.append(idx)
        uvd.append(p[idx] + rng.normal(0.0, noise_px, (len(idx), 3)))
    f, lm, uvd = np.concatenate(frames), np.concatenate(lms), np.concatenate(uvd)
    seen = np.bincount(lm, minlength=len(X)) >= 2
    keep = seen[lm]
    ids, new = np.unique(lm[keep], return_inverse=True)
    tr = Tracks(f[keep], new.astype(np.intp), uvd[keep], np.zeros((keep.sum(), 0)), "patch",
                len(T))  # fmt: skip
    return tr, X[ids]


def _gnss(T, rng, bias=(0.3, -0.2, 0.1), white=0.15):
    x = matrix_to_xyzrpy(T)
    x[:, :3] += np.asarray(bias) + rng.normal(0.0, white, (len(T), 3))
    x[:, 3:] += np.radians(rng.normal(0.0, [0.2, 0.2, 0.5], (len(T), 3)))
    return xyzrpy_to_matrix(x)


def test_bundle_adjustment_prunes_inconsistent_landmarks_to_under_2px(rig, street):
    rng = np.random.default_rng(0)
    T, X = street(rng)
    tr, X_true = _observe(T, X, rig, rng)
    # 25 landmarks whose observations disagree (a mismatch in the tracks): 6 px apart
    bad = rng.choice(tr.n_landmarks, 25, replace=False)
    uvd = tr.uvd.copy()
    hit = np.isin(tr.landmark, bad)
    uvd[hit, :2] += rng.choice([-6.0, 6.0], (hit.sum(), 2))
    tr = Tracks(tr.frame, tr.landmark, uvd, tr.descriptors, tr.kind, tr.n_frames)
    g = _gnss(T, rng)
    res = bundle_adjust(tr, g, np.full(len(T), 0.35), rig, PARAMS)

    _, err = point_errors(res.world_T_vehicle, res.points, res.tracks, rig)
    assert err.max() <= 2.0  # the done-criterion: every landmark under 2 px
    np.testing.assert_allclose(err, res.error_px)
    assert res.rounds >= 2 and res.pruned >= 20  # pruned, then solved again
    assert res.pruned <= 25 + 0.03 * tr.n_landmarks  # the good ones stay
    # the visual constraints fix the poses relative to each other, far below the GNSS
    # white noise of 0.15 m; the absolute frame keeps the GNSS bias
    rel_true = np.diff(T[:, :3, 3], axis=0)
    rel_est = np.diff(res.world_T_vehicle[:, :3, 3], axis=0)
    rel_gnss = np.diff(g[:, :3, 3], axis=0)
    assert np.abs(rel_est - rel_true).max() < 0.05 < np.abs(rel_gnss - rel_true).max()
    offset = (res.world_T_vehicle[:, :3, 3] - T[:, :3, 3]).mean(axis=0)
    np.testing.assert_allclose(offset, [0.3, -0.2, 0.1], atol=0.15)


def test_bundle_adjustment_checks_the_poses_against_the_tracks(rig, street):
    rng = np.random.default_rng(1)
    T, X = street(rng, n_poses=5)
    tr, _ = _observe(T, X, rig, rng)
    with pytest.raises(InvalidValueError, match="GNSS poses of shape"):
        bundle_adjust(tr, T[:4], np.full(4, 0.3), rig, PARAMS)


def test_refine_pose_recovers_the_pose_through_outliers(rig, street):
    rng = np.random.default_rng(2)
    T, X = street(rng, n_poses=3, n_points=300)
    truth = T[1]
    c_T_w = invert(truth @ rig.vehicle_T_camera)
    Pc = X @ c_T_w[:3, :3].T + c_T_w[:3, 3]
    ok = (Pc[:, 2] > 2) & (Pc[:, 2] < 60)
    uvd = stereo_project(Pc[ok], rig) + rng.normal(0.0, 0.2, (ok.sum(), 3))
    out = rng.random(len(uvd)) < 0.2  # a fifth of the matches are wrong
    uvd[out] += rng.uniform(-40, 40, (out.sum(), 3)) * [1, 1, 0.2]
    start = perturb(truth, [0.4, -0.3, 0.1, 0.01, -0.01, 0.02])
    pose, e = refine_pose(start, X[ok], uvd, rig)
    d = relative_delta(truth, pose)
    assert np.linalg.norm(d[:3]) < 0.05 and np.degrees(np.linalg.norm(d[3:])) < 0.2
    assert np.median(e[~out]) < 0.6 and np.median(e[out]) > 5.0
