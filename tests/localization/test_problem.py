"""The frame's LocalizationProblem: every way to a cost value is counted and budgeted."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.localization.problem import BudgetExceededError, LocalizationProblem


@pytest.fixture(scope="module")
def env():
    """StereoLoc-v0 on urban_grid (noise-model stereo), at frame 0."""
    e = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=2,
                 stereo__mode="noise_model")  # fmt: skip
    e.reset(seed=0)
    yield e.unwrapped
    e.close()


def _poses(u, n: int) -> np.ndarray:
    T = u.source.true_trajectory()[0]
    d = np.zeros((n, 6))
    d[:, 0] = np.linspace(-0.5, 0.5, n)
    return perturb(T, d)


def test_internals_are_private_and_the_problem_cannot_be_copied(env):
    p = env.problem(max_evaluations=5)
    assert isinstance(p, LocalizationProblem)
    for name in ("renderer", "observed", "caster_factory", "map_renderer"):
        assert not hasattr(p, name), name
    with pytest.raises(TypeError):
        dataclasses.replace(p, max_evaluations=None)  # no fresh, unbudgeted copy
    for name, value in (("max_evaluations", None), ("renderer", None), ("backend", "fast")):
        with pytest.raises(AttributeError):
            setattr(p, name, value)
    assert not p.depth_m.flags.writeable and not p.mask.flags.writeable
    # the user contract stays: cost (N, 4, 4) -> (N,), evaluations, prior
    assert p.cost(_poses(env, 2)).shape == (2,) and p.evaluations == 2
    assert p.prior.frame == 0


def test_every_path_to_a_cost_value_is_counted_and_refused_past_the_budget(env):
    p = env.problem(max_evaluations=6)
    T = _poses(env, 2)
    c = p.cost(T)
    assert p.evaluations == 2 and p.remaining == 4
    z = p.virtual_depth_at_cells(T)  # what the cost compares against: one per pose
    assert z.shape == (2, len(p.cells)) and z.dtype == np.float32
    assert p.evaluations == 4
    view = p.render_virtual(T[0])
    assert view.depth_m.shape == (env.rig.height, env.rig.width)
    assert p.evaluations == 5
    depth = dataclasses.replace(p.cost_config, comparison="depth")
    v = p.variant(cost_config=depth)  # a variant spends the same budget
    assert v.cost(T[:1]).shape == (1,)
    assert p.evaluations == v.evaluations == 6 and p.remaining == 0
    refused = [
        lambda: p.cost(T[:1]),
        lambda: p.virtual_depth_at_cells(T[:1]),
        lambda: p.render_virtual(T[0]),
        lambda: v.cost(T[:1]),
        lambda: p.variant(backend="pyrender").cost(T[:1]),
    ]
    for call in refused:
        with pytest.raises(BudgetExceededError, match="frame 0: 6 \\+ 1 evaluations exceed"):
            call()
    assert p.evaluations == 6
    # the counted paths compute what the cost does: the same poses, the same numbers
    q = env.problem()
    assert np.array_equal(q.cost(T), c)
    assert q.evaluations == 2


def test_bad_requests_are_refused_before_they_are_counted(env):
    p = env.problem(max_evaluations=3)
    with pytest.raises(ValueError, match="virtual_depth_at_cells.*non-finite"):
        p.virtual_depth_at_cells(np.full((1, 4, 4), np.nan))
    with pytest.raises(ValueError, match="one pose, got 2"):
        p.render_virtual(_poses(env, 2))
    with pytest.raises(ValueError, match="unknown cost backend 'vulkan'"):
        p.variant(backend="vulkan")
    with pytest.raises(ValueError, match="unknown cost backend 'vulkan'"):
        p.virtual_depth_at_cells(_poses(env, 1), "vulkan")
    assert p.evaluations == 0


def test_the_data_a_tracker_reads_cannot_change_the_cost(env):
    p = env.problem()
    T = _poses(env, 3)
    want = p.cost(T)
    cells = p.cells
    cells[:] = 0  # a copy
    used = p.used_cells
    used[:] = False
    assert np.array_equal(p.cost(T), want)
    assert len(p.cells) == len(cells) and p.used_cells.any()
    assert p.map is env.source.map_model
