"""2D ICP: known offsets recovered on hand-made and on real urban_grid scans; inputs
untouched; bad input refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereoloc_gym.config import load_scenario
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.sensing.laser import LaserConfig
from stereoloc_gym.sensing.laser_sim import map_scanner, scan_world
from stereoloc_gym.sources.synthetic import SyntheticSource
from stereoloc_gym.trackers.icp import Icp2dResult, icp_2d


def _apply(pose: tuple[float, float, float], p: np.ndarray) -> np.ndarray:
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return p @ np.array([[c, s], [-s, c]]) + (x, y)


def _room_points(rng: np.random.Generator) -> np.ndarray:
    """Points on three walls of a 12 x 8 m room and a pillar (an unambiguous shape)."""
    t = np.linspace(0.0, 1.0, 120)
    walls = [
        np.stack([-6 + 12 * t, np.full_like(t, 4.0)], 1),
        np.stack([np.full_like(t, 6.0), -4 + 8 * t], 1),
        np.stack([-6 + 12 * t, np.full_like(t, -4.0)], 1),
        np.stack([2 + 0.5 * np.cos(2 * np.pi * t), 1 + 0.5 * np.sin(2 * np.pi * t)], 1),
    ]
    return np.concatenate(walls) + rng.normal(0, 0.005, (480, 2))


def test_recovers_a_known_offset_on_a_room() -> None:
    rng = np.random.default_rng(0)
    ref = _room_points(rng)
    truth = (0.6, -0.4, math.radians(4.0))
    # the scan seen from the offset pose: ref = R scan + t  =>  scan = R^T (ref - t)
    c, s = math.cos(truth[2]), math.sin(truth[2])
    scan = (ref - truth[:2]) @ np.array([[c, -s], [s, c]])
    res = icp_2d(ref, scan, (0.0, 0.0, 0.0))
    assert isinstance(res, Icp2dResult) and res.converged
    assert res.x_m == pytest.approx(truth[0], abs=0.01)
    assert res.y_m == pytest.approx(truth[1], abs=0.01)
    assert res.yaw_rad == pytest.approx(truth[2], abs=math.radians(0.1))
    assert res.rmse_m < 0.02
    np.testing.assert_allclose(_apply(tuple(res.pose), scan), ref, atol=0.05)
    np.testing.assert_allclose(res.matrix()[:2, 2], res.pose[:2])


def test_trimming_ignores_clutter_absent_from_the_reference() -> None:
    rng = np.random.default_rng(1)
    ref = _room_points(rng)
    truth = (-0.5, 0.3, math.radians(-3.0))
    c, s = math.cos(truth[2]), math.sin(truth[2])
    scan = (ref - truth[:2]) @ np.array([[c, -s], [s, c]])
    clutter = rng.uniform(-3, 3, (60, 2))  # pedestrians and cars in the scan only
    res = icp_2d(ref, np.concatenate([scan, clutter]), (0.0, 0.0, 0.0))
    assert res.x_m == pytest.approx(truth[0], abs=0.02)
    assert res.y_m == pytest.approx(truth[1], abs=0.02)
    assert res.yaw_rad == pytest.approx(truth[2], abs=math.radians(0.2))
    assert res.inliers < len(scan) + len(clutter)


def test_inputs_are_not_modified() -> None:
    rng = np.random.default_rng(2)
    ref = _room_points(rng)
    scan = _apply((0.2, 0.1, 0.02), ref)
    init = np.array([0.1, 0.0, 0.0])
    copies = ref.copy(), scan.copy(), init.copy()
    icp_2d(ref, scan, init)
    for a, b in zip((ref, scan, init), copies, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def urban_drive():
    source = SyntheticSource(load_scenario("urban_grid", episode_frames=60))
    source.reset(np.random.default_rng(0))
    yield source
    source.close()


def test_recovers_1m_5deg_on_real_urban_grid_scans(urban_drive) -> None:
    """The issue's done-criterion: the real (noisy, cluttered) scan of the synthetic
    world at the true pose against the map's virtual scan at a pose 1 m and 5 deg off,
    within 0.1 m and 0.5 deg, on every 5th frame of a 60-frame drive."""
    cfg = LaserConfig()
    virtual = map_scanner(urban_drive.map_model, cfg)
    a = math.radians(5.0)
    offset = np.eye(4)
    offset[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    offset[:2, 3] = [0.8, -0.6]  # 1 m
    worst_m, worst_deg = 0.0, 0.0
    for k in range(0, 60, 5):
        true_laser = urban_drive.trajectory.world_T_vehicle[k] @ cfg.vehicle_T_laser
        real = scan_world(urban_drive.world, urban_drive.actors, k, true_laser, cfg,
                          np.random.default_rng(k))  # fmt: skip
        ref = virtual.scan(true_laser @ np.linalg.inv(offset)).points_xy()
        res = icp_2d(ref, real.points_xy(), (0.0, 0.0, 0.0))
        worst_m = max(worst_m, math.hypot(res.x_m - 0.8, res.y_m + 0.6))
        worst_deg = max(worst_deg, abs(math.degrees(res.yaw_rad - a)))
    assert worst_m < 0.1
    assert worst_deg < 0.5


def test_bad_input() -> None:
    ok = _room_points(np.random.default_rng(3))
    with pytest.raises(InvalidValueError, match=r"reference_xy must be \(N, 2\)"):
        icp_2d(np.zeros((10, 3)), ok)
    with pytest.raises(InvalidValueError, match="scan_xy has non-finite"):
        bad = ok.copy()
        bad[4, 1] = np.inf
        icp_2d(ok, bad)
    with pytest.raises(InvalidValueError, match="initial"):
        icp_2d(ok, ok, (0.0, 0.0))
    with pytest.raises(InvalidValueError, match="too few points"):
        icp_2d(ok[:5], ok)
    for kw, what in [
        ({"max_iterations": 0}, "max_iterations"),
        ({"max_pair_m": 0.0}, "max_pair_m"),
        ({"trim": 0.0}, "trim"),
        ({"trim": 1.5}, "trim"),
        ({"inlier_m": -1.0}, "inlier_m"),
        ({"min_pairs": 2}, "min_pairs"),
    ]:
        with pytest.raises(InvalidValueError, match=what):
            icp_2d(ok, ok, **kw)
