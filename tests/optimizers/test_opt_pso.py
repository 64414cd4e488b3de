"""Tests of the global-best PSO (optimizers.pso)."""

from __future__ import annotations

import numpy as np
import pytest
from opt_testlib import SEEDS_TARGET, make_task, median_cost, solve, sphere

from stereoloc_gym.optimizers import make_optimizer
from stereoloc_gym.optimizers.pso import PSO, Swarm


def test_reaches_target_on_sphere() -> None:
    """Sphere in [-5, 5]^6 (minimum 0 at 1.3): median over 11 seeds below 0.1 at budget
    250 and below 0.01 at budget 1000 (observed: about 0.02 and 1e-5)."""
    assert median_cost("pso", sphere, SEEDS_TARGET, 250) < 0.1
    assert median_cost("pso", sphere, SEEDS_TARGET, 1000) < 0.01


def test_inertia_decreases_linearly() -> None:
    opt = make_optimizer("pso", np.random.default_rng(0))
    assert isinstance(opt, PSO)
    opt.start(make_task(sphere, 250))
    ws = [opt.inertia(k) for k in range(1, 50)]
    assert ws[0] == pytest.approx(0.9) and ws[-1] == pytest.approx(0.4)
    assert np.allclose(np.diff(ws), np.diff(ws)[0])


def test_partial_last_iteration_and_params() -> None:
    res = solve("pso", sphere, 0, 253, params={"particles": 10, "w_max": 0.7})
    assert res.evaluations == 253
    with pytest.raises(ValueError, match="unknown parameter"):
        make_optimizer("pso", np.random.default_rng(0), swarm=3)


def test_swarm_bounds_and_bests() -> None:
    lo, hi = np.zeros(2), np.ones(2)
    x = np.array([[0.5, 0.5], [0.9, 0.1]])
    s = Swarm(x, np.zeros_like(x), lo, hi, np.full(2, 10.0))
    s.update(np.array([2.0, 1.0]), np.arange(2))
    assert s.gbest_f == 1.0 and np.array_equal(s.gbest_x, x[1])
    rng = np.random.default_rng(0)
    for _ in range(20):
        moved = s.move(1.5, 2.0, 2.0, rng, np.arange(2))
        assert ((moved >= lo) & (moved <= hi)).all()
    assert PSO.box_scale == 4.0
