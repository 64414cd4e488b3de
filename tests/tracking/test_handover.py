"""The bootstrap-to-tracking hand-over keeps the Kalman filter's attitude: the first
tracked frame's rotation search is the filter's prediction +- its heading uncertainty."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.tracking.kalman import PoseKalman
from stereoloc_gym.tracking.task import narrow_rotation, offset_task
from stereoloc_gym.tracking.tracker import HANDOVER_SIGMAS, Tracker


def test_predicted_heading_is_one_filter_step_and_leaves_the_filter_alone():
    kf = PoseKalman(0.1, heading_sigma_rad=math.radians(1.0))
    kf.reset(np.zeros(3), math.pi - 0.01, 0.5, np.array([10.0, 0, 0]), math.radians(20.0))
    before, cov = kf.state, kf.covariance
    yaw, sigma = kf.predicted_heading()
    assert yaw == pytest.approx(math.pi - 0.01 + math.radians(2.0) - 2 * math.pi)  # wrapped
    assert np.array_equal(kf.state, before) and np.array_equal(kf.covariance, cov)
    kf.predict()
    assert kf.state[3] == pytest.approx(yaw)
    assert math.sqrt(kf.covariance[3, 3]) == pytest.approx(sigma)


def test_narrow_rotation_keeps_the_intervals_inside_the_box_and_the_anchors_inside_them():
    half = [1.0, 0.5, 0.5, 0.02, 0.02, 0.05]
    task = offset_task(lambda X: np.zeros(len(X)), half, 10, predicted=[0.0] * 6)
    narrow_rotation(task, [0.0, 0.0, 0.03], [0.01, 0.01, 0.01])
    assert np.allclose(task.low[3:], [-0.01, -0.01, 0.02])
    assert np.allclose(task.high[3:], [0.01, 0.01, 0.04])
    assert np.array_equal(task.low[:3], -np.array(half[:3]))  # the position keeps its box
    assert task.anchors["previous"][5] == pytest.approx(0.02)  # clipped into the interval
    narrow_rotation(task, [0.0, 0.0, 1.0], [0.5, 0.5, 0.5])  # beyond the box: stays inside
    assert (task.low <= task.high).all() and task.high[5] <= 0.04 + 1e-12
    with pytest.raises(InvalidValueError, match="half-widths must be >= 0"):
        narrow_rotation(task, [0.0, 0.0, 0.0], [0.1, 0.1, -1.0])
    with pytest.raises(InvalidValueError, match="rotation interval"):
        narrow_rotation(task, [0.0, 0.0], [0.1, 0.1])


FRAMES = 100
#: urban_grid routes whose first turn (|yaw rate| ~ 20 deg/s) lies in frames 50-110.
SEEDS = (0, 1, 3)
KW = dict(
    scenario="urban_grid",
    episode_frames=FRAMES,
    # the hand-over is the tracker's: the noise-model depth and the Embree cost keep the
    # real map, rig and tracker and make a 100-frame episode cheap
    stereo__mode="noise_model",
    cost__backend="fast",
    # the paper's 5-on / 5-off GNSS: a hand-over every 10 frames, several inside a turn
    outages={"periodic_on_frames": 5, "periodic_off_frames": 5},
)


def _handovers(optimizer: str | None, seed: int) -> list[tuple[float, float, float]]:
    """``(true yaw rate deg/s, rotation error of the last bootstrap frame, of the first
    tracked frame)`` at every hand-over of an episode."""
    env = gym.make("stereoloc_gym:StereoLoc-v0", **KW)
    try:
        res = run_episode(env, optimizer=optimizer, seed=seed)
        yaw_rate = np.degrees(env.unwrapped.source.trajectory.yaw_rate_rps)
    finally:
        env.close()
    r = res.records
    return [
        (float(yaw_rate[r[i].frame]), r[i - 1].rotation_deg, r[i].rotation_deg)
        for i in range(1, len(r))
        if r[i].reinitialized and r[i - 1].mode != "track"
    ]


def test_the_handover_rotation_search_is_the_kalman_prediction_within_its_sigma():
    cfg = TrackerConfig(bootstrap_frames=3)
    tr = Tracker("mpml", cfg, np.random.default_rng(0))
    kf = tr.kalman = PoseKalman(0.1)
    rate = math.radians(20.0)
    kf.reset(np.zeros(3), 0.3, 0.5, np.array([8.0, 0, 0]), rate)
    for k in range(1, 5):  # a bootstrap run in a 20 deg/s turn, exact readings
        kf.predict()
        kf.update_gnss(kf.state[:3], 0.3 + rate * 0.1 * k, 0.5)
        kf.update_odometry(8.0, rate)
    offset, half = tr._handover_rotation()
    _, sigma = kf.predicted_heading()
    assert offset[:2].tolist() == [0.0, 0.0]  # roll and pitch: the last INS reading
    assert offset[2] == pytest.approx(rate * 0.1, abs=1e-4)  # one frame of the turn
    assert half == pytest.approx(np.full(3, HANDOVER_SIGMAS * sigma))
    assert half[2] < math.radians(cfg.max_yaw_rate_dps) * 0.1  # narrower than the box


@pytest.mark.slow  # 6 episodes of 100 frames (noise-model depth, Embree cost): ~6 min
@pytest.mark.parametrize("optimizer", [None, "pf"], ids=["default", "pf"])
def test_the_first_tracked_frame_keeps_the_bootstrap_rotation_accuracy(optimizer):
    rows = [h for seed in SEEDS for h in _handovers(optimizer, seed)]
    turns = [h for h in rows if abs(h[0]) > 5.0]
    assert len(turns) >= 6, f"only {len(turns)} hand-overs in a turn"
    for sample in (rows, turns):
        boot = np.mean([h[1] for h in sample])
        first = np.mean([h[2] for h in sample])
        assert first <= 1.5 * boot, (
            f"{optimizer or 'default'}: first tracked frame {first:.2f} deg against "
            f"{boot:.2f} deg on the last bootstrap frame ({len(sample)} hand-overs)"
        )
