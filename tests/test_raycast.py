"""The fast backend (Embree ray casting) against the pyrender reference."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import spearmanr

from stereoloc_gym.geometry import perturb
from stereoloc_gym.raycast import FastBackendError, RayCaster
from stereoloc_gym.render import MapModel


@pytest.fixture(scope="module")
def frame():
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=30, divergence_m=1e6
    )
    env.reset(seed=4)
    u = env.unwrapped
    truth = u.source.true_trajectory()
    problems = []
    for k in range(30):
        if k % 10 == 5:
            problems.append((u.problem(), truth[k]))
        env.step(u.encode_pose(truth[k]))
    yield u, problems
    env.close()


def _candidates(T, n, seed):
    rng = np.random.default_rng(seed)
    d = np.concatenate([rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.02, (n, 3))], axis=1)
    return perturb(T, d)


def test_fast_depth_equals_reference_at_sampled_cells(frame):
    """Within 1 cm or 0.5 % of the depth for >= 99 % of sampled cells over many poses."""
    _, problems = frame
    agree, total = 0, 0
    for p, T in problems:
        C = _candidates(T, 40, 1)
        a = p.virtual_depth_at_cells(C, "pyrender")
        b = p.virtual_depth_at_cells(C, "fast")
        ok = np.abs(a - b) <= np.maximum(0.01, 0.005 * a)
        agree += int(ok.sum())
        total += ok.size
    assert agree / total >= 0.99, agree / total


def test_fast_cost_ranks_candidates_like_reference(frame):
    _, problems = frame
    p, T = problems[0]
    C = _candidates(T, 200, 2)
    ref = dataclasses.replace(p, backend="pyrender", _evaluations=0).cost(C)
    fast = dataclasses.replace(p, backend="fast", _evaluations=0).cost(C)
    assert spearmanr(ref, fast).statistic >= 0.99
    assert np.abs(ref - fast).max() < 0.02  # pixels of disparity residual


def test_point_maps_are_refused_by_the_fast_backend(frame):
    u, _ = frame
    pts = MapModel(kind="points", points_m=np.zeros((10, 3), np.float32))
    with pytest.raises(FastBackendError, match="points"):
        RayCaster(pts, u.map_renderer.small_rig)


def test_backend_is_selectable_per_call_and_validated():
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario="urban_grid",
        episode_frames=3,
        backend="fast",
        stereo__mode="noise_model",
    )
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert u.problem().backend == "fast"
        T = u.source.true_trajectory()[0]
        assert u.problem().cost(T[None]).shape == (1,)
    finally:
        env.close()
    with pytest.raises(ValueError, match="backend"):
        gym.make("stereoloc_gym:StereoLoc-v0", backend="vulkan")


def test_thread_count_does_not_change_results(frame):
    u, problems = frame
    p, T = problems[1]
    cams = _candidates(T, 30, 3) @ u.rig.vehicle_T_camera
    one = RayCaster(u.source.map_model, u.map_renderer.small_rig, threads=1)
    two = RayCaster(u.source.map_model, u.map_renderer.small_rig, threads=2)
    a = one.depth_at_cells(cams, p.observed.cells)
    b = two.depth_at_cells(cams, p.observed.cells)
    assert np.array_equal(a, b)
