"""StereoLoc-v0 with real rendering and real SGBM: API conformance, determinism, scoring."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from stereoloc_gym.config.paths import scenario_names
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.envs.frame_view import FrameView

SHIPPED = ["urban_grid", "urban_canyon", "tunnel", "dynamic_traffic", "missing_gps"]


@pytest.mark.parametrize("scenario", SHIPPED)
def test_check_env_passes_without_warnings(make_env, scenario):
    assert scenario in scenario_names()
    env = make_env(scenario=scenario, episode_frames=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_make_vec_sync(make_env):
    envs = gym.make_vec(
        "stereoloc_gym:StereoLoc-v0",
        num_envs=2,
        vectorization_mode="sync",
        scenario="urban_grid",
        episode_frames=4,
        stereo__mode="noise_model",
    )
    try:
        obs, info = envs.reset(seed=3)
        assert obs["depth_m"].shape[0] == 2
        assert not np.array_equal(obs["depth_m"][0], obs["depth_m"][1])  # seeds 3 and 4
        actions = np.zeros((2, 6))
        obs, reward, term, trunc, info = envs.step(actions)
        assert reward.shape == (2,)
        assert np.all(reward < 0)
    finally:
        envs.close()


def _rollout(env, seed: int, steps: int):
    """Run `steps` steps with the GNSS reading as the estimate; return everything seen."""
    obs, info = env.reset(seed=seed)
    u = env.unwrapped
    out = [obs]
    rewards, infos = [], []
    for _ in range(steps):
        g = u.problem().prior
        est = (
            g.gnss_world_T_vehicle
            if g.gnss_valid
            else (g.previous_estimates[-1] if len(g.previous_estimates) else np.eye(4))
        )
        obs, r, term, trunc, info = env.step(u.encode_pose(est))
        out.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return out, rewards, infos


def _flatten(obs) -> list[np.ndarray]:
    if isinstance(obs, dict):
        return [a for k in sorted(obs) for a in _flatten(obs[k])]
    return [np.asarray(obs)]


def test_same_seed_same_episode_bit_for_bit(make_env):
    kw = dict(scenario="missing_gps", episode_frames=8, images=True)
    a = _rollout(make_env(**kw), 11, 7)
    b = _rollout(make_env(**kw), 11, 7)
    for oa, ob in zip(a[0], b[0], strict=True):
        for xa, xb in zip(_flatten(oa), _flatten(ob), strict=True):
            assert xa.dtype == xb.dtype and np.array_equal(xa, xb)
    assert a[1] == b[1]
    assert [i["errors"] for i in a[2]] == [i["errors"] for i in b[2]]
    c = _rollout(make_env(**kw), 12, 7)
    assert not np.array_equal(a[0][0]["gnss"]["position_m"], c[0][0]["gnss"]["position_m"])
    assert not np.array_equal(a[0][0]["depth_m"], c[0][0]["depth_m"])


def test_observation_never_contains_ground_truth(make_env):
    env = make_env(scenario="urban_grid", episode_frames=4, images=True)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"depth_m", "mask", "gnss", "odometry", "t_s", "left", "right"}
    assert set(info) == {"frame", "t_s", "gnss_valid"}
    assert env.observation_space.contains(obs)


def test_outage_frames_filled_inside_space_and_flagged(make_env):
    # GNSS lost from 0.3 s to 0.7 s: frames 3, 4, 5, 6 at 10 Hz
    env = make_env(
        scenario="urban_grid",
        episode_frames=10,
        outages={"intervals_s": [[0.3, 0.7]]},
        stereo__mode="noise_model",
        divergence_m=1e6,
    )
    obs, info = env.reset(seed=5)
    assert info["gnss_valid"] and info["frame"] == 0
    flags = []
    for k in range(10):
        assert env.observation_space.contains(obs)
        assert np.isfinite(obs["gnss"]["position_m"]).all()
        assert obs["gnss"]["valid"] == (k not in (3, 4, 5, 6))
        obs, r, term, trunc, info = env.step(env.unwrapped.encode_pose(np.eye(4)))
        assert info["frame"] == k  # step info describes the frame just scored
        flags.append(info["gnss_valid"])
    assert flags == [True, True, True, False, False, False, False, True, True, True]
    assert trunc and not term


def test_info_errors_and_reward(make_env):
    env = make_env(
        scenario="urban_grid", episode_frames=4, stereo__mode="noise_model", divergence_m=1e6
    )
    env.reset(seed=1)
    u = env.unwrapped
    truth = u.source.true_trajectory()
    est = perturb(truth[0], [0.3, 0.4, 0.0, 0.0, 0.0, np.radians(2.0)])
    _, reward, term, trunc, info = env.step(u.encode_pose(est))
    e = info["errors"]
    assert set(e) == {"translation_m", "rotation_deg", "feature_space"}
    assert e["translation_m"] == pytest.approx(0.5, abs=1e-6)
    assert e["rotation_deg"] == pytest.approx(2.0, abs=1e-6)
    assert reward == pytest.approx(-0.5, abs=1e-6)
    assert not term and not trunc


def test_divergence_terminates(make_env):
    env = make_env(
        scenario="urban_grid", episode_frames=4, stereo__mode="noise_model", divergence_m=3.0
    )
    env.reset(seed=1)
    truth = env.unwrapped.source.true_trajectory()
    _, _, term, trunc, _ = env.step(
        env.unwrapped.encode_pose(perturb(truth[0], [4, 0, 0, 0, 0, 0]))
    )
    assert term and not trunc


def test_encode_decode_round_trip(make_env):
    env = make_env(scenario="urban_grid", episode_frames=3, stereo__mode="noise_model")
    env.reset(seed=0)
    u = env.unwrapped
    T = u.source.true_trajectory()[1]
    assert np.allclose(u.decode_action(u.encode_pose(T)), T, atol=1e-9)
    with pytest.raises(ValueError, match="action"):
        u.decode_action(np.full(6, np.nan))


def test_rgb_array_render(make_env):
    env = make_env(scenario="urban_grid", episode_frames=3, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.unwrapped.encode_pose(env.unwrapped.problem().prior.gnss_world_T_vehicle))
    img = env.render()
    rig = env.unwrapped.rig
    assert img.dtype == np.uint8 and img.shape == (3 * rig.height, rig.width + 3 * rig.height, 3)
    assert img.std() > 20


def test_frame_snapshot_is_what_render_draws(make_env):
    env = make_env(scenario="urban_grid", episode_frames=3, render_mode="rgb_array")
    u = env.unwrapped
    with pytest.raises(RuntimeError, match="before reset"):
        u.frame_snapshot()
    env.reset(seed=0)
    truth = u.source.true_trajectory()
    _, _, _, _, info = env.step(u.encode_pose(truth[0]))
    snap = u.frame_snapshot()
    H, W = u.rig.height, u.rig.width
    assert snap.frame == 1 and snap.left is not None and snap.left.shape == (H, W, 3)
    assert snap.stereo_depth_m.shape == snap.stereo_keep.shape == (H, W)
    assert snap.estimates_xy.shape == (1, 2)
    assert np.allclose(snap.estimates_xy[0], truth[0][:2, 3], atol=1e-6)
    assert snap.translation_error_m == info["errors"]["translation_m"]
    assert snap.rotation_error_deg == info["errors"]["rotation_deg"]
    assert np.array_equal(snap.true_track_xy, truth[:, :2, 3])
    assert np.array_equal(snap.track_gnss_valid, u.source.gnss_valid())
    assert snap.gnss_fixes_xy.shape == (int(u.source.gnss_valid()[:2].sum()), 2)
    assert snap.virtual_depth_m is not None and (snap.virtual_depth_m > 0).any()
    # the picture is the snapshot's, drawn by any view
    assert np.array_equal(env.render(), FrameView().draw(snap))
    with pytest.raises(ValueError, match="stereo_keep"):
        dataclasses.replace(snap, stereo_keep=snap.stereo_keep[:-1])
    with pytest.raises(ValueError, match="track_gnss_valid"):
        dataclasses.replace(snap, track_gnss_valid=snap.track_gnss_valid[:-1])


def test_unknown_backend_and_render_mode_are_refused():
    with pytest.raises(ValueError, match="backend"):
        gym.make("stereoloc_gym:StereoLoc-v0", backend="vulkan")
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("stereoloc_gym:StereoLoc-v0", render_mode="ansi")
