"""Tests of the GNSS, outage and odometry models (stereoloc_gym.sensing.sensors)."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.config.schema import GnssConfig, OdometryConfig, OutageConfig
from stereoloc_gym.core.geometry import matrix_to_xyzrpy, wrap_angle, xyzrpy_to_matrix
from stereoloc_gym.sensing.frames import GnssSample
from stereoloc_gym.sensing.sensors import (
    GnssReadings,
    Odometry,
    dead_reckon,
    fix_schedule,
    outage_mask,
    points_in_polygon,
    simulate_gnss,
    simulate_odometry,
)
from stereoloc_gym.world.types import Trajectory

RATE_HZ = 10.0


def line_traj(frames: int, speed: float = 10.0, yaw: float = 0.3) -> Trajectory:
    """Straight line at constant speed and heading, 10 Hz."""
    t = np.arange(frames) / RATE_HZ
    v = np.zeros((frames, 6))
    v[:, 0] = 5.0 + speed * t * np.cos(yaw)
    v[:, 1] = -3.0 + speed * t * np.sin(yaw)
    v[:, 2] = 1.0
    v[:, 5] = yaw
    return Trajectory(t, xyzrpy_to_matrix(v), np.full(frames, speed), np.zeros(frames))


def circle_traj(frames: int, speed: float = 8.0, radius: float = 40.0) -> Trajectory:
    """Counter-clockwise circle around the origin, starting at (radius, 0), 10 Hz."""
    t = np.arange(frames) / RATE_HZ
    w = speed / radius
    a = w * t
    v = np.zeros((frames, 6))
    v[:, 0] = radius * np.cos(a)
    v[:, 1] = radius * np.sin(a)
    v[:, 5] = wrap_angle(a + np.pi / 2)
    return Trajectory(t, xyzrpy_to_matrix(v), np.full(frames, speed), np.full(frames, w))


def no_outage(n: int) -> np.ndarray:
    return np.zeros(n, dtype=bool)


# ------------------------------------------------------------------ outage mask


def test_outage_intervals_half_open() -> None:
    t = np.arange(30) / RATE_HZ
    cfg = OutageConfig(intervals_s=((0.5, 1.0), (2.0, 2.05)))
    m = outage_mask(t, np.zeros((30, 2)), cfg, {})
    expected = np.zeros(30, dtype=bool)
    expected[5:10] = True  # 0.5 <= t < 1.0
    expected[20] = True  # 2.0 <= t < 2.05
    np.testing.assert_array_equal(m, expected)


def test_outage_periodic_b5_k5() -> None:
    cfg = OutageConfig(periodic_on_frames=5, periodic_off_frames=5)
    m = outage_mask(np.arange(32) / RATE_HZ, np.zeros((32, 2)), cfg, {})
    k = np.arange(32)
    np.testing.assert_array_equal(m, (k // 5) % 2 == 1)
    assert not m[0:5].any() and m[5:10].all() and not m[10:15].any() and m[15:20].all()


def test_outage_periodic_start_frame() -> None:
    cfg = OutageConfig(periodic_on_frames=2, periodic_off_frames=3, periodic_start_frame=4)
    m = outage_mask(np.arange(16) / RATE_HZ, np.zeros((16, 2)), cfg, {})
    expected = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 1, 1, 0, 0], dtype=bool)
    np.testing.assert_array_equal(m, expected)


def test_outage_zones_and_union() -> None:
    xy = np.stack([np.arange(20.0), np.zeros(20)], axis=1)  # x = 0..19 along y = 0
    zones = {
        "tunnel": np.array([[4.5, -1.0], [8.5, -1.0], [8.5, 1.0], [4.5, 1.0]]),
        "plaza": np.array([[100.0, 100.0], [101.0, 100.0], [101.0, 101.0]]),
    }
    cfg = OutageConfig(zones=("tunnel",), intervals_s=((1.5, 1.7),))
    m = outage_mask(np.arange(20) / RATE_HZ, xy, cfg, zones)
    expected = np.zeros(20, dtype=bool)
    expected[5:9] = True
    expected[15:17] = True
    np.testing.assert_array_equal(m, expected)


def test_outage_unknown_zone_lists_known() -> None:
    zones = {"tunnel": np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])}
    with pytest.raises(ValueError, match=r"outages\.zones.*'bridge'.*tunnel"):
        outage_mask(np.zeros(1), np.zeros((1, 2)), OutageConfig(zones=("bridge",)), zones)


def test_outage_bad_inputs() -> None:
    with pytest.raises(ValueError, match="periodic"):
        outage_mask(np.arange(3.0), np.zeros((3, 2)), OutageConfig(periodic_on_frames=2), {})
    with pytest.raises(ValueError, match="positions_xy"):
        outage_mask(np.arange(3.0), np.zeros((2, 2)), OutageConfig(), {})
    with pytest.raises(ValueError, match="increasing"):
        outage_mask(np.array([0.0, 0.2, 0.1]), np.zeros((3, 2)), OutageConfig(), {})


def test_points_in_concave_polygon() -> None:
    # U shape: the notch (1.5, 1.5) is outside, the arms are inside.
    u = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float)
    pts = np.array([[0.5, 2.0], [2.5, 2.0], [1.5, 2.0], [1.5, 0.5], [4.0, 1.0], [-1.0, 0.5]])
    np.testing.assert_array_equal(
        points_in_polygon(pts, u), [True, True, False, True, False, False]
    )
    closed = np.vstack([u, u[:1]])
    np.testing.assert_array_equal(points_in_polygon(pts, closed), points_in_polygon(pts, u))


# ------------------------------------------------------------------ GNSS


def test_gnss_deterministic_and_seed_sensitive() -> None:
    traj = circle_traj(200)
    cfg = GnssConfig()
    sky = np.full(200, 0.7)
    a = simulate_gnss(traj, cfg, no_outage(200), sky, np.random.default_rng(3))
    b = simulate_gnss(traj, cfg, no_outage(200), sky, np.random.default_rng(3))
    c = simulate_gnss(traj, cfg, no_outage(200), sky, np.random.default_rng(4))
    for name in ("valid", "fix", "world_p_antenna", "rpy_rad", "sigma_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.world_p_antenna, c.world_p_antenna)
    assert not np.array_equal(a.rpy_rad, c.rpy_rad)


def test_gnss_does_not_mutate_inputs() -> None:
    traj = line_traj(50)
    before = traj.world_T_vehicle.copy()
    outage = no_outage(50)
    outage[10:20] = True
    out_before = outage.copy()
    sky = np.linspace(0.0, 1.0, 50)
    sky_before = sky.copy()
    simulate_gnss(traj, GnssConfig(), outage, sky, np.random.default_rng(0))
    assert np.array_equal(traj.world_T_vehicle, before)
    assert np.array_equal(outage, out_before)
    assert np.array_equal(sky, sky_before)


def test_gnss_white_noise_statistics() -> None:
    n = 40000
    cfg = GnssConfig(
        sigma_m=0.5,
        vertical_sigma_m=1.2,
        bias_sigma_m=0.0,
        attitude_sigma_deg=0.3,
        heading_sigma_deg=1.0,
    )
    traj = line_traj(n)
    g = simulate_gnss(traj, cfg, no_outage(n), np.ones(n), np.random.default_rng(1))
    truth = matrix_to_xyzrpy(traj.world_T_vehicle)
    err = g.world_p_antenna - truth[:, :3]
    std = err.std(axis=0)
    np.testing.assert_allclose(std, [0.5, 0.5, 1.2], rtol=0.1)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=0.03)
    att = np.degrees(wrap_angle(g.rpy_rad - truth[:, 3:]))
    np.testing.assert_allclose(att.std(axis=0), [0.3, 0.3, 1.0], rtol=0.1)
    np.testing.assert_allclose(g.sigma_m, 0.5)
    assert g.valid.all() and g.fix.all()


def test_gnss_bias_gauss_markov() -> None:
    # White noise off: the error is the bias alone.
    n, tau = 60000, 5.0  # 1200 time constants
    cfg = GnssConfig(sigma_m=0.0, vertical_sigma_m=0.0, bias_sigma_m=2.0, bias_tau_s=tau)
    traj = line_traj(n)
    g = simulate_gnss(traj, cfg, no_outage(n), np.ones(n), np.random.default_rng(7))
    b = g.world_p_antenna - traj.world_T_vehicle[:, :3, 3]
    np.testing.assert_allclose(b.std(axis=0), 2.0, rtol=0.1)
    lag = int(round(tau * RATE_HZ))
    for ax in range(3):
        x = b[:, ax] - b[:, ax].mean()
        rho = np.dot(x[:-lag], x[lag:]) / np.dot(x, x)
        assert abs(rho - np.exp(-1.0)) < 0.06, (ax, rho)
        rho1 = np.dot(x[:-1], x[1:]) / np.dot(x, x)
        assert abs(rho1 - np.exp(-1.0 / (tau * RATE_HZ))) < 0.01
    np.testing.assert_allclose(g.sigma_m, 2.0)


def test_gnss_bias_starts_stationary() -> None:
    # Over many seeds, the frame-0 bias has the stationary std.
    cfg = GnssConfig(sigma_m=0.0, vertical_sigma_m=0.0, bias_sigma_m=1.5)
    traj = line_traj(2)
    b0 = np.array(
        [
            simulate_gnss(
                traj, cfg, no_outage(2), np.ones(2), np.random.default_rng(s)
            ).world_p_antenna[0]
            - traj.world_T_vehicle[0, :3, 3]
            for s in range(1000)
        ]
    )
    np.testing.assert_allclose(b0.std(axis=0), 1.5, rtol=0.1)


def test_gnss_canyon_increases_error() -> None:
    n = 5000
    cfg = GnssConfig(canyon_gain=4.0)
    traj = line_traj(n)

    def rms(openness: float) -> float:
        g = simulate_gnss(traj, cfg, no_outage(n), np.full(n, openness), np.random.default_rng(11))
        e = g.world_p_antenna[:, :2] - traj.world_T_vehicle[:, :2, 3]
        return float(np.sqrt(np.mean(e**2)))

    open_sky, half, closed = rms(1.0), rms(0.5), rms(0.0)
    assert open_sky < half < closed
    # Same draws: the error scales exactly with 1 + gain * (1 - openness).
    assert closed == pytest.approx(5.0 * open_sky, rel=1e-9)
    assert half == pytest.approx(3.0 * open_sky, rel=1e-9)
    g = simulate_gnss(traj, cfg, no_outage(n), np.zeros(n), np.random.default_rng(0))
    np.testing.assert_allclose(g.sigma_m, 5.0 * np.hypot(cfg.sigma_m, cfg.bias_sigma_m))


def test_gnss_outage_fill_and_valid_frames_unaffected() -> None:
    n = 300
    traj = circle_traj(n)
    sky = np.linspace(0.2, 1.0, n)
    cfg = GnssConfig()
    out = outage_mask(
        traj.t_s,
        traj.world_T_vehicle[:, :2, 3],
        OutageConfig(periodic_on_frames=5, periodic_off_frames=5, intervals_s=((20.0, 25.0),)),
        {},
    )
    clean = simulate_gnss(traj, cfg, no_outage(n), sky, np.random.default_rng(5))
    lossy = simulate_gnss(traj, cfg, out, sky, np.random.default_rng(5))
    for g in (clean, lossy):
        for a in (g.world_p_antenna, g.rpy_rad, g.sigma_m):
            assert np.isfinite(a).all()
    np.testing.assert_array_equal(lossy.valid, ~out)  # 10 Hz receiver: fix every frame
    v = lossy.valid
    assert np.array_equal(lossy.world_p_antenna[v], clean.world_p_antenna[v])
    assert np.array_equal(lossy.rpy_rad[v], clean.rpy_rad[v])
    assert np.array_equal(lossy.sigma_m[v], clean.sigma_m[v])
    assert (lossy.world_p_antenna[~v] == 0).all()
    assert (lossy.rpy_rad[~v] == 0).all()
    assert (lossy.sigma_m[~v] == 0).all()
    assert not lossy.fix[out].any()


def test_gnss_low_rate_holds_last_fix() -> None:
    n = 20
    traj = line_traj(n)
    out = no_outage(n)
    out[5:8] = True
    g = simulate_gnss(traj, GnssConfig(rate_hz=2.5), out, np.ones(n), np.random.default_rng(2))
    # 10 Hz frames, 2.5 Hz receiver: fix epochs on frames 0, 4, 8, 12, 16.
    np.testing.assert_array_equal(np.flatnonzero(fix_schedule(traj.t_s, 2.5)), [0, 4, 8, 12, 16])
    np.testing.assert_array_equal(np.flatnonzero(g.fix), [0, 4, 8, 12, 16])
    expected_valid = np.ones(n, dtype=bool)
    expected_valid[5:8] = False  # out; frame 8 brings the next fix
    np.testing.assert_array_equal(g.valid, expected_valid)
    for k in (1, 2, 3):
        assert np.array_equal(g.world_p_antenna[k], g.world_p_antenna[0])
    for k in (9, 10, 11):
        assert np.array_equal(g.rpy_rad[k], g.rpy_rad[8])
    assert not np.array_equal(g.world_p_antenna[4], g.world_p_antenna[0])


def test_gnss_valid_again_only_after_new_fix() -> None:
    n = 12
    traj = line_traj(n)
    out = no_outage(n)
    out[3] = True  # frame 3 is out; next epoch at 4 (rate 2.5 Hz -> every 4 frames)
    out[4] = True  # ... which is also out, so the next fix is frame 8
    g = simulate_gnss(traj, GnssConfig(rate_hz=2.5), out, np.ones(n), np.random.default_rng(0))
    np.testing.assert_array_equal(g.valid, [1, 1, 1, 0, 0, 0, 0, 0, 1, 1, 1, 1])


def test_gnss_non_integer_rate_ratio() -> None:
    s = fix_schedule(np.arange(10) / RATE_HZ, 3.0)
    np.testing.assert_array_equal(np.flatnonzero(s), [0, 4, 7])


def test_gnss_readings_at_and_readonly() -> None:
    traj = line_traj(10)
    g = simulate_gnss(traj, GnssConfig(), no_outage(10), np.ones(10), np.random.default_rng(0))
    assert isinstance(g, GnssReadings) and len(g) == 10
    r = g.at(3)
    assert r.valid is True and r.fix is True
    assert np.array_equal(r.world_p_antenna, g.world_p_antenna[3])
    assert r.sigma_m == g.sigma_m[3]
    assert r.world_T_antenna().shape == (4, 4)
    r.world_p_antenna[0] = 1e9  # a copy
    assert g.world_p_antenna[3, 0] != 1e9
    with pytest.raises(ValueError):
        g.world_p_antenna[0, 0] = 1.0
    with pytest.raises(IndexError):
        g.at(10)


def test_gnss_bad_inputs() -> None:
    traj = line_traj(10)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="outage"):
        simulate_gnss(traj, GnssConfig(), np.zeros(10), np.ones(10), rng)
    with pytest.raises(ValueError, match=r"sky_openness\[2\]"):
        sky = np.ones(10)
        sky[2] = 1.5
        simulate_gnss(traj, GnssConfig(), no_outage(10), sky, rng)
    with pytest.raises(ValueError, match="rate_hz"):
        simulate_gnss(traj, GnssConfig(rate_hz=20.0), no_outage(10), np.ones(10), rng)
    with pytest.raises(ValueError, match="bias_tau_s"):
        simulate_gnss(traj, GnssConfig(bias_tau_s=0.0), no_outage(10), np.ones(10), rng)
    with pytest.raises(ValueError, match="sigma_m"):
        simulate_gnss(traj, GnssConfig(sigma_m=-1.0), no_outage(10), np.ones(10), rng)
    W = traj.world_T_vehicle.copy()
    W[4, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"world_T_vehicle\[4\]"):
        simulate_gnss(
            Trajectory(traj.t_s, W, traj.speed_mps, traj.yaw_rate_rps),
            GnssConfig(),
            no_outage(10),
            np.ones(10),
            rng,
        )


# ------------------------------------------------------------------ odometry


def test_odometry_bias_and_noise() -> None:
    n = 20000
    traj = circle_traj(n, speed=8.0)
    cfg = OdometryConfig(
        speed_sigma_mps=0.05, speed_scale_bias=0.02, yaw_rate_sigma_dps=0.2, yaw_rate_bias_dps=0.5
    )
    od = simulate_odometry(traj, cfg, np.random.default_rng(9))
    assert isinstance(od, Odometry) and len(od) == n
    dv = od.speed_mps - traj.speed_mps
    assert dv.mean() == pytest.approx(8.0 * 0.02, abs=0.003)
    assert dv.std() == pytest.approx(0.05, rel=0.1)
    dw = od.yaw_rate_rps - traj.yaw_rate_rps
    assert dw.mean() == pytest.approx(np.radians(0.5), abs=np.radians(0.01))
    assert dw.std() == pytest.approx(np.radians(0.2), rel=0.1)


def test_odometry_deterministic() -> None:
    traj = line_traj(100)
    a = simulate_odometry(traj, OdometryConfig(), np.random.default_rng(1))
    b = simulate_odometry(traj, OdometryConfig(), np.random.default_rng(1))
    c = simulate_odometry(traj, OdometryConfig(), np.random.default_rng(2))
    assert np.array_equal(a.speed_mps, b.speed_mps)
    assert np.array_equal(a.yaw_rate_rps, b.yaw_rate_rps)
    assert not np.array_equal(a.speed_mps, c.speed_mps)


def test_odometry_noise_free_is_exact() -> None:
    traj = line_traj(20)
    cfg = OdometryConfig(
        speed_sigma_mps=0.0, speed_scale_bias=0.0, yaw_rate_sigma_dps=0.0, yaw_rate_bias_dps=0.0
    )
    od = simulate_odometry(traj, cfg, np.random.default_rng(0))
    assert np.array_equal(od.speed_mps, traj.speed_mps)
    assert np.array_equal(od.yaw_rate_rps, traj.yaw_rate_rps)


# ------------------------------------------------------------------ dead reckoning


@pytest.mark.parametrize("make", [line_traj, circle_traj])
def test_dead_reckon_reproduces_exact_motion(make) -> None:
    traj = make(300)
    truth = matrix_to_xyzrpy(traj.world_T_vehicle)[:, [0, 1, 5]]
    od = Odometry(traj.speed_mps, traj.yaw_rate_rps)
    est = dead_reckon(truth[0], od, 1.0 / RATE_HZ)
    np.testing.assert_allclose(est[:, :2], truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(est[:, 2] - truth[:, 2]), 0.0, atol=1e-12)
    est2 = dead_reckon(truth[0], od, np.diff(traj.t_s))
    np.testing.assert_allclose(est2, est, atol=1e-9)


def test_dead_reckon_yaw_bias_drifts() -> None:
    traj = line_traj(200, yaw=0.0)
    od = Odometry(traj.speed_mps, traj.yaw_rate_rps + np.radians(1.0))
    est = dead_reckon([5.0, -3.0, 0.0], od, 0.1)
    assert est[-1, 1] > 1.0  # drifts left with a positive yaw-rate bias


def test_dead_reckon_bad_inputs() -> None:
    od = Odometry(np.ones(5), np.zeros(5))
    with pytest.raises(ValueError, match="dt"):
        dead_reckon([0.0, 0.0, 0.0], od, np.ones(3))
    with pytest.raises(ValueError, match="dt"):
        dead_reckon([0.0, 0.0, 0.0], od, 0.0)
    with pytest.raises(ValueError, match="x0"):
        dead_reckon([0.0, 0.0], od, 0.1)


def test_gnss_sample_from_arrays_takes_one_frame_of_a_series():
    """The one constructor of a frame's reading from per-frame arrays (both sources)."""
    valid = np.array([True, False])
    pos = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    rpy = np.array([[0.01, -0.02, 0.3], [0.0, 0.0, 0.0]], dtype=np.float32)
    sigma = np.array([0.5, 0.0])
    g = GnssSample.from_arrays(valid, pos, rpy, sigma, 0)
    assert g.valid is True and type(g.sigma_m) is float and g.sigma_m == 0.5
    np.testing.assert_array_equal(g.position_m, pos[0])
    assert g.rpy_rad.dtype == np.float64 and np.array_equal(g.rpy_rad, rpy[0].astype(np.float64))
    assert not np.shares_memory(g.position_m, pos) and not np.shares_memory(g.rpy_rad, rpy)
    np.testing.assert_allclose(g.world_T_vehicle, xyzrpy_to_matrix([*pos[0], *rpy[0]]), atol=1e-7)
    off = GnssSample.from_arrays(valid, pos, rpy, sigma, 1)
    assert off.valid is False and off.sigma_m == 0.0
    np.testing.assert_array_equal(off.world_T_vehicle, np.eye(4))


def test_gnss_sample_without_a_fix_follows_the_fill_rule():
    g = GnssSample.no_fix()
    assert g.valid is False and g.sigma_m == 0.0
    assert np.array_equal(g.position_m, np.zeros(3)) and np.array_equal(g.rpy_rad, np.zeros(3))
    assert np.array_equal(g.world_T_vehicle, np.eye(4))
