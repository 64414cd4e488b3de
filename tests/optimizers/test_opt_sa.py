"""Tests of simulated annealing (optimizers.sa)."""

from __future__ import annotations

import numpy as np
from opt_testlib import HIGH, LOW, OPTIMUM, SEEDS_TARGET, make_task, median_cost, solve, sphere

from stereoloc_gym.optimizers import checked_solve, make_optimizer


def test_reaches_target_on_sphere() -> None:
    """Sphere in [-5, 5]^6 (minimum 0 at 1.3): median over 11 seeds below 0.5 at budget
    250 and below 0.05 at budget 1000 (observed: about 0.1 and 0.02)."""
    assert median_cost("sa", sphere, SEEDS_TARGET, 250) < 0.5
    assert median_cost("sa", sphere, SEEDS_TARGET, 1000) < 0.05


def test_starts_from_the_previous_anchor() -> None:
    """The first evaluation is the previous anchor: with a budget of 1 it is the answer."""
    task = make_task(sphere, 1, anchors={"previous": OPTIMUM})
    res = checked_solve(make_optimizer("sa", np.random.default_rng(0)), task)
    assert res.cost == 0.0 and np.array_equal(res.x, OPTIMUM)


def test_batches_and_fixed_cooling() -> None:
    for params in ({"batch": 4}, {"cooling": 0.95}, {"adapt_every": 0, "n_init": 1}):
        res = solve("sa", sphere, 0, 250, params=params)
        assert res.evaluations == 250 and ((res.x >= LOW) & (res.x <= HIGH)).all()
