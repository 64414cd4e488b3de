"""Errors split along the true vehicle's axes: known offsets come back, in any heading."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.evaluation.axes import axis_errors, heading_deg, track_window


def _poses(xyzrpy: np.ndarray) -> np.ndarray:
    return np.stack([xyzrpy_to_matrix(v) for v in xyzrpy])


def test_known_offsets_in_the_vehicle_frame_at_any_heading():
    rng = np.random.default_rng(3)
    n = 40
    yaw = rng.uniform(-np.pi, np.pi, n)
    true = _poses(np.column_stack([rng.uniform(-50, 50, (n, 3)), rng.uniform(-0.02, 0.02, n),
                                   rng.uniform(-0.02, 0.02, n), yaw]))  # fmt: skip
    off = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.3, n)])
    dyaw = rng.uniform(-5, 5, n)
    est = true.copy()
    est[:, :3, 3] += np.einsum("tij,tj->ti", true[:, :3, :3], off)
    rz = _poses(np.column_stack([np.zeros((n, 5)), np.radians(dyaw)]))
    est[:, :3, :3] = rz[:, :3, :3] @ true[:, :3, :3]
    before = (est.copy(), true.copy())
    e = axis_errors(est, true)
    np.testing.assert_allclose(e.along_m, off[:, 0], atol=1e-9)
    np.testing.assert_allclose(e.cross_m, off[:, 1], atol=1e-9)
    np.testing.assert_allclose(e.up_m, off[:, 2], atol=1e-9)
    # heading of a slightly rolled/pitched pose: close to the applied yaw
    np.testing.assert_allclose(e.yaw_deg, dyaw, atol=0.01)
    np.testing.assert_array_equal(est, before[0])  # inputs untouched
    np.testing.assert_array_equal(true, before[1])
    rms = e.rms(np.arange(n) < 10)
    assert rms["along_m"] == pytest.approx(float(np.sqrt(np.mean(off[:10, 0] ** 2))))


def test_heading_wraps_across_the_half_turn():
    true = _poses(np.array([[0, 0, 0, 0, 0, np.radians(179.0)]]))
    est = _poses(np.array([[0, 0, 0, 0, 0, np.radians(-179.0)]]))
    assert heading_deg(true)[0] == pytest.approx(179.0)
    assert axis_errors(est, true).yaw_deg[0] == pytest.approx(2.0)
    assert axis_errors(true, est).yaw_deg[0] == pytest.approx(-2.0)


def test_bad_input_is_named():
    T = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(InvalidValueError, match="world_T_est has shape"):
        axis_errors(T[:2], T)
    bad = T.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(InvalidValueError, match=r"world_T_true\[1\]"):
        axis_errors(T, bad)
    with pytest.raises(InvalidValueError, match="mask has shape"):
        axis_errors(T, T).rms(np.ones(2, bool))


def test_track_window_from_the_first_tracked_frame_or_from_convergence():
    # frames 0-1 GNSS bootstrap, tracked from 2: 6 m off, converging, held, lost at 8
    tracked = np.array([0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1], bool)
    err = np.array([5.0, 6, 6, 3, 0.8, 0.4, 0.3, 0.9, 1.5, 0.2, 4])
    w = track_window(tracked, err, 1.0)
    assert (w.start_frame, w.lost_frame) == (2, 2)
    assert not w.holds.any()
    c = track_window(tracked, err, 1.0, after_convergence=True)
    assert (c.start_frame, c.lost_frame) == (4, 8)
    assert np.flatnonzero(c.holds).tolist() == [4, 5, 6, 7]
    # a bootstrap frame within the radius is not convergence: only tracked frames count
    err2 = err.copy()
    err2[:2] = 0.1
    assert track_window(tracked, err2, 1.0, after_convergence=True).start_frame == 4
    # never within the radius: no window, nothing lost
    far = track_window(tracked, err + 10, 1.0, after_convergence=True)
    assert (far.start_frame, far.lost_frame) == (None, None) and not far.holds.any()
    # held to the end
    ok = track_window(tracked, np.minimum(err, 0.5), 1.0)
    assert (ok.start_frame, ok.lost_frame) == (2, None)
    assert ok.holds.tolist() == tracked.tolist()
    with pytest.raises(InvalidValueError, match="error_m"):
        track_window(tracked, err[:-1], 1.0)
