"""The road plane under the car and the pose seated on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.trackers.road import fit_road_plane, seat_on_road


def _slope_points(rng: np.random.Generator, gx: float, gy: float, z0: float) -> np.ndarray:
    xy = rng.uniform(-3, 3, (200, 2)) + (10.0, -4.0)
    z = z0 + gx * (xy[:, 0] - 10.0) + gy * (xy[:, 1] + 4.0)
    return np.column_stack([xy, z])


def test_fit_recovers_a_sloped_road_despite_a_kerb() -> None:
    rng = np.random.default_rng(0)
    pts = _slope_points(rng, 0.05, -0.02, 1.25)
    kerb = pts[:30].copy()
    kerb[:, 2] += 0.15  # the sidewalk, raised, at the edge of the window
    plane = fit_road_plane(np.concatenate([pts, kerb]), np.array([10.0, -4.0]), radius_m=5.0)
    assert plane is not None
    assert plane.z0_m == pytest.approx(1.25, abs=1e-9)
    np.testing.assert_allclose(plane.gradient, [0.05, -0.02], atol=1e-9)
    assert plane.inliers == 200 and plane.rms_m < 1e-9
    assert plane.normal @ [0, 0, 1] == pytest.approx(1 / math.sqrt(1 + 0.05**2 + 0.02**2))


def test_fit_without_a_road_returns_none() -> None:
    far = np.array([[100.0, 100.0, 0.0]] * 50)
    assert fit_road_plane(far, np.zeros(2)) is None
    line = np.column_stack([np.linspace(-2, 2, 50), np.zeros(50), np.zeros(50)])
    assert fit_road_plane(line, np.zeros(2)) is None  # spans no plane


def test_seat_keeps_xy_and_heading_and_sits_on_the_road() -> None:
    rng = np.random.default_rng(1)
    plane = fit_road_plane(_slope_points(rng, 0.0, 0.0, 0.3), np.array([10.0, -4.0]))
    assert plane is not None
    T = xyzrpy_to_matrix([10.5, -4.2, 3.0, math.radians(2.0), math.radians(-1.5), 0.7])
    before = T.copy()
    S = seat_on_road(T, plane, 1.7)
    np.testing.assert_array_equal(T, before)
    np.testing.assert_allclose(S[:2, 3], [10.5, -4.2])
    assert S[2, 3] == pytest.approx(2.0)
    np.testing.assert_allclose(S[:3, 2], [0, 0, 1], atol=1e-12)  # level on a flat road
    heading = math.atan2(S[1, 0], S[0, 0])
    assert heading == pytest.approx(0.7, abs=1e-3)
    np.testing.assert_allclose(S[:3, :3] @ S[:3, :3].T, np.eye(3), atol=1e-12)


def test_seat_without_roll_follows_the_slope_along_the_heading_only() -> None:
    plane = fit_road_plane(_slope_points(np.random.default_rng(3), 0.05, 0.03, 0.0), [10, -4])
    assert plane is not None
    T = xyzrpy_to_matrix([10.0, -4.0, 5.0, 0.0, 0.0, 0.0])  # heading along +x
    level = seat_on_road(T, plane, 1.7, roll=False)
    assert level[2, 1] == pytest.approx(0.0, abs=1e-12)  # y axis horizontal: no roll
    assert level[2, 0] / math.hypot(level[0, 0], level[1, 0]) == pytest.approx(0.05)
    tilted = seat_on_road(T, plane, 1.7)
    np.testing.assert_allclose(tilted[:3, 2], plane.normal, atol=1e-12)
    assert level[2, 3] == tilted[2, 3] == pytest.approx(1.7)


def test_bad_input() -> None:
    with pytest.raises(InvalidValueError, match=r"points_m must be finite \(N, 3\)"):
        fit_road_plane(np.zeros((5, 2)), np.zeros(2))
    with pytest.raises(InvalidValueError, match="centre_xy"):
        fit_road_plane(np.zeros((5, 3)), np.zeros(3))
    with pytest.raises(InvalidValueError, match="radius_m"):
        fit_road_plane(np.zeros((5, 3)), np.zeros(2), radius_m=0.0)
    plane = fit_road_plane(_slope_points(np.random.default_rng(2), 0, 0, 0), np.array([10, -4]))
    assert plane is not None
    with pytest.raises(InvalidValueError, match="finite"):
        seat_on_road(np.eye(3), plane, 1.7)
    with pytest.raises(InvalidValueError, match="ride_height_m"):
        seat_on_road(np.eye(4), plane, math.nan)


def test_a_wall_or_a_step_is_not_a_road() -> None:
    """A downward laser hits the vertical face of a step between two road levels (as at
    Delft's canal bridges): a fit steeper than max_grade is no road."""
    rng = np.random.default_rng(2)
    wall = np.column_stack([rng.uniform(8, 12, 100), np.full(100, -4.0) + rng.normal(0, 1e-3, 100),
                            rng.uniform(0.0, 1.2, 100)])  # fmt: skip
    assert fit_road_plane(wall, np.array([10.0, -4.0])) is None
    steep = _slope_points(rng, 0.35, 0.0, 1.0)
    assert fit_road_plane(steep, np.array([10.0, -4.0])) is None
    assert fit_road_plane(steep, np.array([10.0, -4.0]), max_grade=0.4) is not None
    ok = fit_road_plane(_slope_points(rng, 0.2, 0.1, 1.0), np.array([10.0, -4.0]))
    assert ok is not None and ok.gradient == pytest.approx([0.2, 0.1], abs=1e-9)
    with pytest.raises(InvalidValueError, match="max_grade"):
        fit_road_plane(steep, np.array([10.0, -4.0]), max_grade=0.0)
