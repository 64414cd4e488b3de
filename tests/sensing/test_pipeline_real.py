"""A short urban_grid episode end to end: real pyrender rendering, real SGBM, real cost."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.render.renderer import dynamic_label_mask


@pytest.fixture(scope="module")
def episode():
    """Six frames of urban_grid with SGBM; the GNSS outage covers frames 2 and 3."""
    import gymnasium as gym

    env = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario="urban_grid",
        episode_frames=6,
        outages={"intervals_s": [[0.2, 0.4]]},
        divergence_m=1e6,
    )
    obs, info = env.reset(seed=2)
    u = env.unwrapped
    frames = []
    for k in range(6):
        f = u.source.frame(k, labels=True)
        problem = u.problem()
        truth = u.source.true_trajectory()[k]
        next_obs, _, _, _, step_info = env.step(u.encode_pose(truth))
        frames.append((obs, step_info, f, problem))  # step_info describes frame k
        obs = next_obs
    yield env, frames
    env.close()


def test_stereo_depth_agrees_with_rendered_depth(episode):
    """SGBM against the renderer's exact depth.

    Bound: with disparity error delta_d, depth error is Z^2 delta_d / (fx B). SGBM on
    textured surfaces is good to well under half a pixel (median), so the median
    disparity error must be < 0.5 px and, within 20 m (fx B = 193 px m), the median
    relative depth error < 20 m * 0.5 px / 193 px m = 5.2 %.
    """
    env, frames = episode
    rig = env.unwrapped.rig
    fb = rig.fx * rig.baseline_m
    for obs, _, f, _ in frames:
        z_true = f.true_depth_m
        z = obs["depth_m"]
        ok = (z > 0) & (z_true > 0) & ~dynamic_label_mask(f.labels)
        assert ok.mean() > 0.5, "SGBM should give depth on most of a textured street"
        d_err = np.abs(fb / z[ok] - fb / z_true[ok])
        assert np.median(d_err) < 0.5
        near = ok & (z_true < 20.0)
        rel = np.abs(z[near] - z_true[near]) / z_true[near]
        assert np.median(rel) < 0.052


def test_gnss_flagged_invalid_exactly_in_outage(episode):
    _, frames = episode
    assert [bool(o["gnss"]["valid"]) for o, _, _, _ in frames] == [
        True,
        True,
        False,
        False,
        True,
        True,
    ]
    assert [i["gnss_valid"] for _, i, _, _ in frames] == [True, True, False, False, True, True]


@pytest.mark.parametrize(
    "delta",
    [
        [0.5, 0, 0, 0, 0, 0],
        [-0.5, 0, 0, 0, 0, 0],
        [0, 0.5, 0, 0, 0, 0],
        [0, -0.5, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, np.radians(2.0)],
        [0, 0, 0, 0, 0, -np.radians(2.0)],
        [0, 0, 0, 0, np.radians(2.0), 0],
    ],
)
def test_cost_lowest_at_true_pose(episode, delta):
    env, frames = episode
    truth = env.unwrapped.source.true_trajectory()
    for k, (_, _, _, problem) in enumerate(frames):
        T = truth[k]
        c = problem.cost(np.stack([T, perturb(T, delta)]))
        assert c[0] < c[1], f"frame {k}: cost at truth {c[0]:.3f} >= {c[1]:.3f} at {delta}"


def test_problem_counts_evaluations_and_refuses_bad_poses(episode):
    from stereoloc_gym.localization.problem import BudgetExceededError

    env, frames = episode
    problem = env.unwrapped.problem(max_evaluations=3)
    T = env.unwrapped.source.true_trajectory()[-1]
    problem.cost(np.stack([T, T]))
    assert problem.evaluations == 2
    with pytest.raises(BudgetExceededError, match="frame 5"):
        problem.cost(np.stack([T, T]))
    with pytest.raises(ValueError, match="non-finite"):
        problem.cost(np.full((1, 4, 4), np.nan))
    with pytest.raises(ValueError, match="shape"):
        problem.cost(np.eye(3))
    view = problem.render_virtual(T)
    assert view.color.shape == (env.unwrapped.rig.height, env.unwrapped.rig.width, 3)
    assert (view.depth_m > 0).mean() > 0.5
