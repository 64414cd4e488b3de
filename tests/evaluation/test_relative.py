"""Relative pose errors and KITTI drift on cases with answers computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from drive_testlib import add_noise, make_drive
from scipy.spatial.transform import Rotation

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.evaluation.relative import kitti_drift, relative_pose_errors


def straight(n: int, step_m: float = 1.0) -> np.ndarray:
    """``n`` poses along +x, ``step_m`` apart, heading +x."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = step_m * np.arange(n)
    return T


def yawed(T: np.ndarray, rate_deg: float) -> np.ndarray:
    """``T`` with the heading turned by ``rate_deg`` more each frame (positions kept)."""
    out = T.copy()
    yaw = np.radians(rate_deg * np.arange(len(T)))[:, None]
    out[:, :3, :3] = Rotation.from_euler("z", yaw).as_matrix() @ T[:, :3, :3]
    return out


def test_scale_drift_gives_the_expected_percent():
    # the truth moves 1 m a frame; the estimate 1.02 m (2 % too far)
    true, est = straight(201), straight(201, 1.02)
    d = kitti_drift(true, est, lengths_m=(50,), step_frames=10)
    # a 50 m segment ends at the first frame *beyond* 50 m: 51 frames, 51 m of truth,
    # 52.02 m of estimate; the devkit divides the 1.02 m error by the nominal 50 m
    assert d.translation_pct == pytest.approx(100 * 1.02 / 50, abs=1e-9)
    assert d.rotation_deg_per_100m == pytest.approx(0.0, abs=1e-9)
    # first frames 0, 10, ..., 140 fit (frame + 51 <= 200)
    assert d.segments == 15 and d.segments_per_length == (15,)
    assert d.lengths_m == (50.0,)


def test_several_lengths_average_over_all_segments():
    true, est = straight(201), straight(201, 1.02)
    d = kitti_drift(true, est, lengths_m=(50, 100), step_frames=10)
    # 100 m: 101 frames, error 2.02 m / 100 m; first frames 0..90 -> 10 segments
    assert d.segments_per_length == (15, 10)
    expected = (15 * 1.02 / 50 + 10 * 2.02 / 100) / 25 * 100
    assert d.translation_pct == pytest.approx(expected, abs=1e-9)


def test_heading_drift_gives_the_expected_deg_per_100m():
    true = straight(201)
    est = yawed(true, 0.01)  # 0.01 deg more heading each frame
    d = kitti_drift(true, est, lengths_m=(50,), step_frames=10)
    # 51 frames a segment: 0.51 deg over a nominal 50 m
    assert d.rotation_deg_per_100m == pytest.approx(0.51 / 50 * 100, abs=1e-9)


def test_no_segment_fits_gives_nan():
    d = kitti_drift(straight(101), straight(101, 1.1))  # 100 m < the devkit's 100..800 m
    assert d.segments == 0 and math.isnan(d.translation_pct)
    assert math.isnan(d.rotation_deg_per_100m)
    assert d.segments_per_length == (0,) * 8


def test_rpe_of_a_scale_drift_per_frame_and_per_metre():
    true, est = straight(50), straight(50, 1.02)
    r = relative_pose_errors(true, est)
    np.testing.assert_array_equal(r.pairs, np.stack([np.arange(49), np.arange(1, 50)], 1))
    np.testing.assert_allclose(r.translation_m, 0.02, atol=1e-12)
    np.testing.assert_allclose(r.rotation_deg, 0.0, atol=1e-12)
    # consecutive pairs 5 frames apart, and every start frame with all_pairs
    assert r.delta == 1.0 and r.delta_unit == "frames"
    assert relative_pose_errors(true, est, 5).pairs[:3].tolist() == [[0, 5], [5, 10], [10, 15]]
    ap = relative_pose_errors(true, est, 5, all_pairs=True)
    assert len(ap) == 45 and ap.pairs[:2].tolist() == [[0, 5], [1, 6]]
    np.testing.assert_allclose(ap.translation_m, 0.1, atol=1e-12)
    # 10 m of the estimate's path (evo's default): 1.02 m a frame -> 10 frames (10.2 m)
    m = relative_pose_errors(true, est, 10, "m")
    assert m.pairs[:2].tolist() == [[0, 10], [10, 20]]
    np.testing.assert_allclose(m.translation_m, 0.2, atol=1e-12)
    # the truth's path: 10 frames are exactly 10 m
    t = relative_pose_errors(true, est, 10, "m", pairs_from="true")
    assert t.pairs[:2].tolist() == [[0, 10], [10, 20]]
    # all pairs: the nearest path length to 10 m within 1 m (10 % of delta); from frame
    # 40 only 9 frames (9.18 m) remain, still within; from 41, 8.16 m is not
    a = relative_pose_errors(true, est, 10, "m", all_pairs=True)
    assert len(a) == 41 and a.pairs[-2:].tolist() == [[39, 49], [40, 49]]


def test_rpe_of_a_heading_drift():
    true = straight(30)
    est = yawed(true, 0.5)
    r = relative_pose_errors(true, est, 2)
    np.testing.assert_allclose(r.rotation_deg, 1.0, atol=1e-9)


def test_rpe_ignores_the_world_frame():
    rng = np.random.default_rng(11)
    true = make_drive(rng, 60)
    est = add_noise(rng, true, 0.1, 0.01)
    base = relative_pose_errors(true, est, 3)
    G = np.eye(4)
    G[:3, :3] = Rotation.from_euler("xyz", [0.1, -0.2, 1.0]).as_matrix()
    G[:3, 3] = [100.0, -50.0, 3.0]
    moved = relative_pose_errors(G @ true, G @ est, 3)
    np.testing.assert_allclose(moved.translation_m, base.translation_m, atol=1e-9)
    np.testing.assert_allclose(moved.rotation_deg, base.rotation_deg, atol=1e-9)
    # an estimate that is the truth in another world frame has no relative error
    shifted = relative_pose_errors(true, G @ true, 3)
    np.testing.assert_allclose(shifted.translation_m, 0.0, atol=1e-9)
    np.testing.assert_allclose(shifted.rotation_deg, 0.0, atol=1e-6)


def test_inputs_are_not_modified():
    rng = np.random.default_rng(5)
    true = make_drive(rng, 80)
    est = add_noise(rng, true, 0.2, 0.02)
    copies = true.copy(), est.copy()
    for a in (true, est):
        a.setflags(write=False)  # an in-place write would raise
    relative_pose_errors(true, est, 4, all_pairs=True)
    relative_pose_errors(true, est, 7.5, "m")
    kitti_drift(true, est, lengths_m=(10, 20))
    np.testing.assert_array_equal(true, copies[0])
    np.testing.assert_array_equal(est, copies[1])


def test_too_short_gives_no_pairs():
    r = relative_pose_errors(straight(1), straight(1))
    assert len(r) == 0 and r.translation_m.shape == (0,)
    assert len(relative_pose_errors(straight(5), straight(5), 10)) == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"delta": 1.5}, "whole number of frames"),
        ({"delta": 0}, "positive"),
        ({"delta_unit": "s"}, "delta_unit"),
        ({"pairs_from": "gt"}, "pairs_from"),
    ],
)
def test_rpe_bad_arguments(kwargs, match):
    with pytest.raises(InvalidValueError, match=match):
        relative_pose_errors(straight(5), straight(5), **kwargs)


def test_bad_shapes_are_named():
    with pytest.raises(InvalidValueError, match="same shape"):
        relative_pose_errors(straight(5), straight(6))
    bad = straight(5)
    bad[3, 1, 3] = np.inf
    with pytest.raises(InvalidValueError, match=r"world_T_est\[3\] \(frame 3\)"):
        kitti_drift(straight(5), bad)
    with pytest.raises(InvalidValueError, match="lengths_m"):
        kitti_drift(straight(5), straight(5), lengths_m=(0,))
    with pytest.raises(InvalidValueError, match="step_frames"):
        kitti_drift(straight(5), straight(5), step_frames=0)
