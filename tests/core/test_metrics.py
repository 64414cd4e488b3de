"""Tests of the localization error metrics (stereoloc_gym.core.metrics)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereoloc_gym.core.geometry import matrix_to_feature7, perturb, xyzrpy_to_matrix
from stereoloc_gym.core.metrics import (
    EpisodeSummary,
    StepErrors,
    StepErrorsBatch,
    feature_space_distance,
    step_errors,
    step_errors_batch,
    summarize,
)


def pose(x=0.0, y=0.0, z=0.0, roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0) -> np.ndarray:
    return xyzrpy_to_matrix(
        [x, y, z, math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg)]
    )


def errors(trans) -> StepErrorsBatch:
    trans = np.asarray(trans, dtype=float)
    return StepErrorsBatch(trans, 2.0 * trans, 3.0 * trans)


# ------------------------------------------------------------------ step errors


def test_pure_translation() -> None:
    e = step_errors(pose(x=1.0), pose())
    assert isinstance(e, StepErrors)
    assert e.translation_m == pytest.approx(1.0)
    assert e.rotation_deg == pytest.approx(0.0, abs=1e-12)
    assert e.feature_space == pytest.approx(1.0)  # only t_x differs


def test_translation_3d() -> None:
    e = step_errors(pose(x=11.0, y=-2.0, z=3.0, yaw_deg=30), pose(x=10.0, y=0.0, z=1.0, yaw_deg=30))
    assert e.translation_m == pytest.approx(3.0)
    assert e.rotation_deg == pytest.approx(0.0, abs=1e-6)
    assert e.feature_space == pytest.approx(3.0)


def test_yaw_90() -> None:
    e = step_errors(pose(yaw_deg=90.0), pose())
    assert e.translation_m == 0.0
    assert e.rotation_deg == pytest.approx(90.0)
    # [0, 0, 1, pi/2, 0, 0, 0] vs [0, 0, 1, 0, 0, 0, 0]
    assert e.feature_space == pytest.approx(math.pi / 2)


def test_roll_90_feature_space_by_hand() -> None:
    e = step_errors(pose(x=2.0, roll_deg=90.0), pose())
    assert e.rotation_deg == pytest.approx(90.0)
    # [1, 0, 0, pi/2, 2, 0, 0] vs [0, 0, 1, 0, 0, 0, 0]: 1 + 1 + (pi/2)^2 + 4
    assert e.feature_space == pytest.approx(math.sqrt(6.0 + (math.pi / 2) ** 2))


def test_rotation_error_is_relative() -> None:
    # 10 deg yaw error on top of a rolled, pitched truth.
    truth = pose(5.0, 6.0, 1.0, roll_deg=3.0, pitch_deg=-2.0, yaw_deg=120.0)
    est = perturb(truth, [0.0, 0.0, 0.0, 0.0, 0.0, math.radians(10.0)])
    e = step_errors(est, truth)
    assert e.rotation_deg == pytest.approx(10.0, abs=1e-9)
    assert e.translation_m == pytest.approx(0.0, abs=1e-12)


def test_identical_poses_zero() -> None:
    for T in (pose(), pose(1, 2, 3, 10, 20, 30), pose(yaw_deg=180.0)):
        e = step_errors(T, T)
        assert e.translation_m == 0.0
        assert e.rotation_deg == pytest.approx(0.0, abs=1e-6)
        assert e.feature_space == pytest.approx(0.0, abs=1e-7)


def test_feature_space_sign_ambiguity_near_zero() -> None:
    # +0.5 deg vs -0.5 deg yaw: axes +z vs -z; the distance is the 1 deg, not ~2.
    e = step_errors(pose(yaw_deg=0.5), pose(yaw_deg=-0.5))
    assert e.feature_space == pytest.approx(math.radians(1.0), rel=1e-9)
    assert e.rotation_deg == pytest.approx(1.0)


def test_feature_space_ambiguity_near_180() -> None:
    # Heading west: +179 deg vs -179 deg are 2 deg apart.
    e = step_errors(pose(yaw_deg=179.0), pose(yaw_deg=-179.0))
    assert e.rotation_deg == pytest.approx(2.0)
    assert e.feature_space == pytest.approx(math.radians(2.0), rel=1e-9)


def test_feature_space_distance_direct() -> None:
    a = np.array([0.0, 0.0, 1.0, 0.1, 1.0, 2.0, 3.0])
    b = np.array([0.0, 0.0, -1.0, 0.1, 1.0, 2.0, 4.0])  # flipped axis, same angle
    # nearest of b's equivalents: (0, 0, 1, -0.1): dtheta 0.2, dt_z 1
    assert float(feature_space_distance(a, b)) == pytest.approx(math.hypot(0.2, 1.0))
    with pytest.raises(ValueError):
        feature_space_distance(a, b[:6])


def test_batch_matches_one_by_one() -> None:
    rng = np.random.default_rng(0)
    n = 200
    v_true = np.column_stack(
        [
            rng.uniform(-100, 100, (n, 3)),
            rng.uniform(-0.1, 0.1, (n, 2)),
            rng.uniform(-math.pi, math.pi, n),
        ]
    )
    truth = xyzrpy_to_matrix(v_true)
    delta = np.column_stack([rng.normal(0, 1.0, (n, 3)), rng.normal(0, 0.05, (n, 3))])
    est = np.stack([perturb(truth[k], delta[k]) for k in range(n)])
    batch = step_errors_batch(est, truth)
    assert len(batch) == n
    for k in range(n):
        one = step_errors(est[k], truth[k])
        assert batch.at(k) == one
        # independent reference for the frame
        rot_ref = np.degrees(Rotation.from_matrix(truth[k, :3, :3].T @ est[k, :3, :3]).magnitude())
        assert one.rotation_deg == pytest.approx(rot_ref, rel=1e-9, abs=1e-9)
        assert (
            one.feature_space
            <= np.linalg.norm(matrix_to_feature7(est[k]) - matrix_to_feature7(truth[k])) + 1e-12
        )
        np.testing.assert_allclose(
            [batch.translation_m[k], batch.rotation_deg[k], batch.feature_space[k]],
            [one.translation_m, one.rotation_deg, one.feature_space],
            rtol=1e-12,
            atol=1e-12,
        )
    np.testing.assert_allclose(batch.translation_m, np.linalg.norm(delta[:, :3], axis=1))
    np.testing.assert_allclose(
        batch.rotation_deg, np.degrees(np.linalg.norm(delta[:, 3:], axis=1)), rtol=1e-9
    )


def test_step_errors_deterministic_and_pure() -> None:
    est = np.stack([pose(1, 0, 0, yaw_deg=5), pose(0, 2, 0, yaw_deg=-5)])
    truth = np.stack([pose(), pose()])
    e0, t0 = est.copy(), truth.copy()
    a = step_errors_batch(est, truth)
    b = step_errors_batch(est, truth)
    assert np.array_equal(est, e0) and np.array_equal(truth, t0)
    for name in ("translation_m", "rotation_deg", "feature_space"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    with pytest.raises(ValueError):
        a.translation_m[0] = 0.0


def test_bad_poses_name_the_frame() -> None:
    truth = np.stack([pose()] * 5)
    est = truth.copy()
    est[3, 1, 3] = np.nan
    with pytest.raises(ValueError, match=r"world_T_est\[3\].*frame 3.*not finite"):
        step_errors_batch(est, truth)
    est = truth.copy()
    est[2, :3, :3] *= 2.0
    with pytest.raises(ValueError, match=r"world_T_est\[2\].*rigid"):
        step_errors_batch(est, truth)
    tr = truth.copy()
    tr[4, 3, 3] = np.inf
    with pytest.raises(ValueError, match=r"world_T_true\[4\]"):
        step_errors_batch(truth, tr)
    with pytest.raises(ValueError, match="same shape"):
        step_errors_batch(truth[:4], truth)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        step_errors(np.eye(3), np.eye(4))
    with pytest.raises(ValueError, match="rigid"):
        step_errors(np.diag([1.0, 1.0, -1.0, 1.0]), np.eye(4))  # a reflection


# ------------------------------------------------------------------ summaries


def test_summary_overall_stats() -> None:
    trans = np.array([0.1, 0.2, 0.3, 0.6, 1.8])
    s = summarize(errors(trans), np.ones(5, dtype=bool), divergence_m=10.0)
    assert isinstance(s, EpisodeSummary)
    assert s.frames == 5
    assert s.mean_translation_m == pytest.approx(0.6)
    assert s.rmse_translation_m == pytest.approx(math.sqrt(np.mean(trans**2)))
    assert s.median_translation_m == pytest.approx(0.3)
    assert s.max_translation_m == pytest.approx(1.8)
    assert s.share_under_0_5m == pytest.approx(0.6)
    assert s.mean_rotation_deg == pytest.approx(1.2)
    assert s.rmse_rotation_deg == pytest.approx(2.0 * s.rmse_translation_m)
    assert s.mean_feature_space == pytest.approx(1.8)
    assert not s.diverged and s.divergence_frame == -1


def test_summary_gnss_split() -> None:
    trans = np.array([0.1, 0.3, 2.0, 4.0, 0.2])
    valid = np.array([True, True, False, False, True])
    s = summarize(errors(trans), valid, divergence_m=10.0)
    assert s.frames_gnss == 3 and s.frames_outage == 2
    assert s.mean_translation_m_gnss == pytest.approx(0.2)
    assert s.mean_translation_m_outage == pytest.approx(3.0)
    assert s.rmse_translation_m_outage == pytest.approx(math.sqrt(10.0))
    assert s.median_translation_m_gnss == pytest.approx(0.2)
    assert s.max_translation_m_outage == pytest.approx(4.0)
    assert s.share_under_0_5m_gnss == 1.0 and s.share_under_0_5m_outage == 0.0
    assert s.mean_rotation_deg_outage == pytest.approx(6.0)
    assert s.rmse_rotation_deg_gnss == pytest.approx(2.0 * s.rmse_translation_m_gnss)


def test_summary_empty_split_is_nan_and_none_in_dict() -> None:
    s = summarize(errors([0.1, 0.2]), np.ones(2, dtype=bool), divergence_m=1.0)
    assert s.frames_outage == 0
    assert math.isnan(s.mean_translation_m_outage)
    assert math.isnan(s.rmse_rotation_deg_outage)
    d = s.to_dict()
    assert d["mean_translation_m_outage"] is None
    assert d["mean_translation_m_gnss"] == pytest.approx(0.15)
    assert d["diverged"] is False and d["divergence_frame"] == -1
    assert isinstance(d["frames"], int)
    json.dumps(d, allow_nan=False)
    assert set(d) == {f.name for f in dataclasses.fields(EpisodeSummary)}


def test_summary_divergence() -> None:
    trans = np.array([0.5, 3.0, 10.0, 12.0, 11.0, 2.0])
    s = summarize(errors(trans), np.ones(6, dtype=bool), divergence_m=10.0)
    assert s.diverged and s.divergence_frame == 3  # strictly above the threshold
    assert s.divergence_m == 10.0
    s2 = summarize(errors(trans), np.ones(6, dtype=bool), divergence_m=12.0)
    assert not s2.diverged and s2.divergence_frame == -1


def test_summary_bad_inputs() -> None:
    with pytest.raises(ValueError, match="no frames"):
        summarize(errors([]), np.zeros(0, dtype=bool), 1.0)
    with pytest.raises(ValueError, match="gnss_valid"):
        summarize(errors([0.1, 0.2]), np.ones(3, dtype=bool), 1.0)
    with pytest.raises(ValueError, match="divergence_m"):
        summarize(errors([0.1]), np.ones(1, dtype=bool), 0.0)
    with pytest.raises(ValueError, match=r"translation_m\[1\].*frame 1"):
        summarize(errors([0.1, np.nan]), np.ones(2, dtype=bool), 1.0)


def test_end_to_end_from_poses() -> None:
    truth = np.stack([pose(x=float(k)) for k in range(4)])
    est = np.stack([pose(x=float(k) + 0.25 * k) for k in range(4)])
    s = summarize(step_errors_batch(est, truth), np.array([1, 1, 0, 0], bool), 0.6)
    assert s.mean_translation_m == pytest.approx(0.375)
    assert s.mean_translation_m_gnss == pytest.approx(0.125)
    assert s.divergence_frame == 3
