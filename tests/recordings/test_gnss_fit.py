"""GNSS noise fit: recovery of known parameters on seeded synthetic errors; real KITTI fixes."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import pytest

from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.recordings import RecordingError
from stereoloc_gym.recordings.gnss_fit import autocovariance, fit_gnss_noise, main, rigid_align
from stereoloc_gym.recordings.kitti_files import read_kitti_gps
from stereoloc_gym.recordings.kitti_odometry import kitti_sequence_antenna_track

DATA = Path(str(importlib.resources.files("stereoloc_gym.scenarios") / "data"))
GPS = DATA / "kitti_gps" / "KittiGps_converted.txt"
POSES00 = DATA / "kitti_odometry" / "poses" / "00.txt"


def _track(duration_s: float, rate_hz: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    xyz = np.stack(
        [
            300.0 * np.sin(2 * np.pi * t / 400.0),
            200.0 * np.sin(2 * np.pi * t / 250.0 + 0.3),
            3.0 * np.sin(2 * np.pi * t / 500.0),
        ],
        axis=1,
    )
    return t, xyz


def _gm_errors(rng, n, dt, sigma, bias_sigma, tau, vertical_sigma):
    """White + first-order Gauss-Markov errors, discretised as simulate_gnss does."""
    white = rng.normal(size=(n, 3)) * [sigma, sigma, vertical_sigma]
    innov = rng.normal(size=(n, 3))
    phi = np.exp(-dt / tau)
    b = np.zeros((n, 3))
    b[0] = bias_sigma * innov[0]
    for k in range(1, n):
        b[k] = phi * b[k - 1] + np.sqrt(1 - phi**2) * bias_sigma * innov[k]
    return white + b


FIX_T_GT = xyzrpy_to_matrix([512.0, -88.0, 3.0, np.radians(0.4), np.radians(-0.3), 0.7])


def _fixes(gt_t, gt_xyz, fix_t, offset_s, errors, scale=1.0):
    truth = np.stack([np.interp(fix_t - offset_s, gt_t, gt_xyz[:, i]) for i in range(3)], axis=1)
    return scale * truth @ FIX_T_GT[:3, :3].T + FIX_T_GT[:3, 3] + errors


def test_recovers_known_parameters_from_seeded_errors():
    rng = np.random.default_rng(20240605)
    gt_t, gt_xyz = _track(4000.0)
    n = 3900
    fix_t = 50_000.0 + np.arange(n, dtype=np.float64)
    offset = 50_000.0 - 3.4  # the first fix is at ground-truth time 3.4 s
    err = _gm_errors(rng, n, 1.0, sigma=0.3, bias_sigma=0.5, tau=20.0, vertical_sigma=0.4)
    fix_xyz = _fixes(gt_t, gt_xyz, fix_t, offset, err)
    jumps = rng.choice(n, size=5, replace=False)
    fix_xyz[jumps, :2] += 40.0  # multipath outliers
    before = (fix_t.copy(), fix_xyz.copy(), gt_t.copy(), gt_xyz.copy())

    fit = fit_gnss_noise(fix_t, fix_xyz, gt_t, gt_xyz, max_offset_s=10.0)

    for a, b in zip(before, (fix_t, fix_xyz, gt_t, gt_xyz), strict=True):
        np.testing.assert_array_equal(a, b)  # pure: inputs untouched
    assert fit.time_offset_s == pytest.approx(offset, abs=0.02)
    assert fit.clock_scale == 1.0 and fit.scale == pytest.approx(1.0)
    np.testing.assert_allclose(fit.fix_T_gt[:3, :3], FIX_T_GT[:3, :3], atol=2e-4)
    assert fit.n_outliers == 5 and fit.n_fixes == n
    assert fit.rate_hz == pytest.approx(1.0)
    assert fit.sigma_m == pytest.approx(0.3, rel=0.15)
    assert fit.bias_sigma_m == pytest.approx(0.5, rel=0.15)
    assert fit.bias_tau_s == pytest.approx(20.0, rel=0.25)
    assert fit.vertical_sigma_m == pytest.approx(0.4, rel=0.15)
    toml = fit.toml()
    assert toml.startswith("[gnss]") and f"bias_tau_s = {fit.bias_tau_s:.1f}" in toml


def test_recovers_clock_rate_and_map_scale():
    rng = np.random.default_rng(7)
    gt_t, gt_xyz = _track(700.0)
    true_period = 0.10365  # KITTI's camera runs slower than its nominal 10 Hz
    nominal_t = gt_t * (0.1 / true_period)  # what a reader assuming 10 Hz gets
    n = 650
    fix_t = 1_000.0 + np.arange(n, dtype=np.float64)
    err = _gm_errors(rng, n, 1.0, sigma=0.05, bias_sigma=0.05, tau=10.0, vertical_sigma=0.05)
    fix_xyz = _fixes(gt_t, gt_xyz, fix_t, 1_000.0 - 2.0, err, scale=0.998)
    fit = fit_gnss_noise(
        fix_t,
        fix_xyz,
        nominal_t,
        gt_xyz,
        max_offset_s=5.0,
        clock_scale_range=(1.0, 1.08),
        with_scale=True,
    )
    assert 0.1 * fit.clock_scale == pytest.approx(true_period, abs=2e-5)
    assert fit.scale == pytest.approx(0.998, abs=1e-5)
    assert fit.horizontal_rms_m < 0.1
    rigid = fit_gnss_noise(
        fix_t, fix_xyz, nominal_t, gt_xyz, max_offset_s=5.0, clock_scale_range=(1.03, 1.04)
    )
    assert rigid.horizontal_rms_m > 2 * fit.horizontal_rms_m  # 0.2 % scale left in


def test_autocovariance_of_white_noise_and_rigid_align():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.9, 1.1, size=5000))
    e = rng.normal(scale=0.5, size=(5000, 2))
    lags, cov, counts = autocovariance(t, e, 1.0, 5.0)
    np.testing.assert_allclose(lags, [0, 1, 2, 3, 4, 5])
    assert cov[0] == pytest.approx(0.25, rel=0.05)
    assert np.all(np.abs(cov[1:]) < 0.02) and counts[0] == 5000
    src = rng.normal(size=(50, 3))
    T = rigid_align(src, src @ FIX_T_GT[:3, :3].T + FIX_T_GT[:3, 3])
    np.testing.assert_allclose(T, FIX_T_GT, atol=1e-10)


def test_bad_inputs():
    t, xyz = _track(100.0)
    with pytest.raises(ValueError, match="at least 10 fixes"):
        fit_gnss_noise(t[:5], xyz[:5], t, xyz)
    bad = xyz.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="gt times or positions are not finite"):
        fit_gnss_noise(t[::10], xyz[::10], t, bad)
    with pytest.raises(ValueError, match="no time offset"):
        # 1000 s of fixes cannot overlap 80 % with 100 s of ground truth
        fit_gnss_noise(np.arange(1000.0), np.zeros((1000, 3)), t, xyz, max_offset_s=1.0)


def test_read_kitti_gps_names_file_and_line(tmp_path):
    fix_t, fix_xyz = read_kitti_gps(GPS)
    assert fix_t.shape == (470,) and fix_xyz.shape == (470, 3)
    assert fix_t[0] == pytest.approx(46534.478375790000428)
    bad = tmp_path / "gps.txt"
    lines = GPS.read_text().splitlines()
    lines[3] = "46538.38,8.07,15.6"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match=rf"{bad}, line 4: expected 4 finite numbers"):
        read_kitti_gps(bad)


def test_real_kitti_fixes_give_plausible_numbers():
    fix_t, fix_xyz = read_kitti_gps(GPS)
    gt_t, gt_xyz = kitti_sequence_antenna_track(POSES00)
    assert gt_t.shape == (4541,)
    fit = fit_gnss_noise(fix_t, fix_xyz, gt_t, gt_xyz, clock_scale_range=(1.03, 1.04))
    assert fit.n_fixes >= 460
    # the camera's real frame period (KITTI's times.txt: about 0.1036 s per frame)
    assert 0.1 * fit.clock_scale == pytest.approx(0.1036, abs=5e-4)
    # the first fix comes within a second of the first frame
    assert abs(fit.time_offset_s - fix_t[0]) < 1.0
    values = [fit.sigma_m, fit.bias_sigma_m, fit.bias_tau_s, fit.vertical_sigma_m]
    assert np.all(np.isfinite(values)) and min(values) >= 0.0
    assert 0.01 < fit.horizontal_rms_m < 2.0
    assert fit.bias_sigma_m <= fit.horizontal_rms_m + 1e-9
    assert 1.0 < fit.bias_tau_s < 500.0


def test_cli_prints_table_and_toml(capsys):
    assert main(["--clock-scale", "1.035", "1.038", "--max-offset-s", "3"]) == 0
    out = capsys.readouterr().out
    assert "KittiGps_metadata.txt is empty" in out
    assert "rigid" in out and "similarity" in out and "bias_tau_s (Gauss-Markov)" in out
    assert out.count("[gnss]") == 2 and "sigma_m = " in out and "canyon_gain = 0.0" in out
