"""imm_ukf: the IMM-UKF fusion (filterpy) on synthetic drives, and the tracker on a real
urban_grid episode with a GNSS outage (slow)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.trackers.imm import (
    IMM_DEFAULTS,
    MODE_PRIOR,
    TRANSITION,
    ImmFusion,
    ImmUkfTracker,
    mode_noise,
    motion_model,
)


def _drive(n: int, outage: range, rng: np.random.Generator, vision_bias_m: float = 0.0):
    """A curved drive at 10 m/s, 10 Hz: odometry with noise, a GNSS fix with a 0.3 m
    bias and 0.15 m noise (absent in ``outage``), a vision pose with 5 cm noise."""
    fusion = ImmFusion(np.zeros(3), 0.1)
    x = np.zeros(3)
    mu, err = [], []
    gnss_bias = np.array([0.25, -0.15])
    for k in range(n):
        speed, yaw_rate = 10.0, 0.05
        x = motion_model(x, 0.1, speed, yaw_rate)
        gnss = None
        if k not in outage:
            g = x.copy()
            g[:2] += gnss_bias + rng.normal(0, 0.15, 2)
            g[2] += rng.normal(0, math.radians(0.3))
            gnss = (g, 0.15)
        v = x.copy()
        v[:2] += rng.normal(0, 0.05, 2) + vision_bias_m
        v[2] += rng.normal(0, math.radians(0.1))
        odo = (speed + rng.normal(0, 0.05), yaw_rate + rng.normal(0, 0.002))
        mu.append(fusion.step(*odo, 0.1, gnss, v)[1])
        err.append(float(np.linalg.norm(fusion.x[:2] - x[:2])))
    return np.array(mu), np.array(err)


def test_paper_constants() -> None:
    np.testing.assert_allclose(TRANSITION, [[0.98, 0.02], [0.02, 0.98]])
    np.testing.assert_allclose(MODE_PRIOR, [0.9, 0.1])
    f = ImmFusion(np.zeros(3), 0.1)
    np.testing.assert_allclose(f.mode_probabilities, [0.9, 0.1])


def test_vision_mode_rises_in_an_outage_and_falls_back_after() -> None:
    mu, err = _drive(80, range(20, 50), np.random.default_rng(0))
    assert mu[15:20].max() < 0.1  # GNSS and vision agree: the GNSS mode explains them
    assert mu[30:50].min() > 0.9  # outage: only the vision pose, which the vision mode trusts
    assert mu[60:80].max() < 0.1  # the fix is back
    assert err[30:50].max() < 0.3  # vision alone carries the estimate through the outage


def test_vision_mode_wins_when_the_fix_jumps() -> None:
    """A fix 8 m off a consistent vision pose (multipath): the vision mode explains it."""
    rng = np.random.default_rng(1)
    fusion = ImmFusion(np.zeros(3), 0.1)
    x = np.zeros(3)
    for k in range(30):
        x = motion_model(x, 0.1, 10.0, 0.0)
        g = x + (np.array([8.0, 0.0, 0.0]) if k >= 20 else 0.0) + [*rng.normal(0, 0.1, 2), 0]
        mu = fusion.step(10.0, 0.0, 0.1, (g, 0.15), x.copy())
    assert mu[1] > 0.9
    assert np.linalg.norm(fusion.x[:2] - x[:2]) < 0.5


def test_no_measurement_pulls_towards_the_middle() -> None:
    fusion = ImmFusion(np.zeros(3), 0.1)
    for _ in range(200):
        mu = fusion.step(10.0, 0.0, 0.1, None, None)
    np.testing.assert_allclose(mu, [0.5, 0.5], atol=0.02)
    # odometry alone: 200 m along x (the unscented mean sits a little short of it, the
    # expectation of cos(yaw) under the yaw uncertainty grown over 200 frames)
    np.testing.assert_allclose(fusion.x, [200.0, 0.0, 0.0], atol=0.5)


def test_mode_noise_blocks() -> None:
    p = dict(IMM_DEFAULTS)
    R0, R1 = mode_noise((0.2, 1.0), True, p)
    assert R0[0, 0] == pytest.approx(0.3**2)  # the fix's sigma, raised to the floor
    assert R0[3, 3] == pytest.approx(p["degraded_sigma_m"] ** 2)
    assert R1[0, 0] == pytest.approx(p["degraded_sigma_m"] ** 2)
    assert R1[3, 3] == pytest.approx(p["vision_sigma_m"] ** 2)
    R0, R1 = mode_noise(None, False, p)
    np.testing.assert_allclose(R0, R1)  # nothing measured: no mode is favoured
    assert R0[0, 0] == pytest.approx(p["missing_sigma_m"] ** 2)


def test_yaw_wraps_across_pi() -> None:
    fusion = ImmFusion(np.array([0.0, 0.0, math.pi - 0.01]), 0.1)
    for _ in range(10):
        fusion.step(0.0, 0.0, 0.1, None, np.array([0.0, 0.0, -math.pi + 0.05]))
    assert abs(math.remainder(fusion.x[2] - (-math.pi + 0.05), 2 * math.pi)) < 0.02


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"vision_sigma_m": 0.0}, "vision_sigma_m"),
        ({"q_pos_m": float("nan")}, "q_pos_m"),
        ({"q_pos_m": True}, "q_pos_m"),
        ({"bogus": 1.0}, "bogus"),
    ],
)
def test_bad_parameters(kwargs: dict, match: str) -> None:
    with pytest.raises(InvalidValueError, match=match):
        ImmFusion(np.zeros(3), 0.1, **kwargs)


def test_bad_state_and_measurements() -> None:
    with pytest.raises(InvalidValueError, match="x0"):
        ImmFusion(np.zeros(2), 0.1)
    f = ImmFusion(np.zeros(3), 0.1)
    with pytest.raises(InvalidValueError, match="dt"):
        f.step(1.0, 0.0, 0.0, None, None)
    with pytest.raises(InvalidValueError, match="non-finite"):
        f.step(1.0, 0.0, 0.1, None, np.array([np.nan, 0.0, 0.0]))


def test_tracker_checks_its_parameters(vision_context) -> None:
    with pytest.raises(InvalidValueError, match="gnss_sigma_floor_m"):
        ImmUkfTracker(vision_context, np.random.default_rng(0), gnss_sigma_floor_m=-1.0)
    with pytest.raises(InvalidValueError, match="unknown feature"):
        ImmUkfTracker(vision_context, np.random.default_rng(0), feature="surf")


@pytest.mark.slow
def test_episode_outage_vision_mode_rises_and_falls(play) -> None:
    """urban_grid, 40 frames, GNSS out from 1.5 s to 3 s (frames 15-29), no re-bootstrap
    when it returns (so the IMM itself sees the fix come back)."""
    recs = play(
        "imm_ukf", 0, 40,
        outages__intervals_s=[[1.5, 3.0]], tracker__reinit_on_gnss_return=False,
        stereo__mode="noise_model", clutter__moving_cars=0, clutter__pedestrians=0,
    )  # fmt: skip
    tr = {r["frame"]: r for r in recs if r["mode"] == "track"}
    p = {k: r["info"]["p_vision"] for k, r in tr.items()}
    assert max(p[k] for k in range(8, 15)) < 0.1
    assert min(p[k] for k in range(20, 30)) > 0.9
    assert max(p[k] for k in range(36, 40)) < 0.1
    assert all(tr[k]["info"]["vision_ok"] for k in range(15, 30))
    assert max(tr[k]["t_m"] for k in tr) < 1.0
