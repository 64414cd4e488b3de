"""Tests of the local-swarm trackers mpml and spsl (optimizers.mpml).

Local setting, as in tracking: the box is the optimum +-1 (the inter-frame motion
box); the previous anchor is off by up to 0.3 and the prediction by up to 0.1 per
coordinate.
"""

from __future__ import annotations

import numpy as np
import pytest
from opt_testlib import DIM, FUNCTIONS, OPTIMUM, SEEDS_TARGET, sphere

from stereoloc_gym.optimizers import FrameTask, checked_solve, make_optimizer
from stereoloc_gym.optimizers.mpml import MPML, SPSL, gaussian_swarm


def _local_task(fn, seed: int, budget: int = 250, **kw) -> FrameTask:
    r = np.random.default_rng(100 + seed)
    anchors = {
        "previous": OPTIMUM + r.uniform(-0.3, 0.3, DIM),
        "predicted": OPTIMUM + r.uniform(-0.1, 0.1, DIM),
    }
    return FrameTask(
        cost=fn, low=OPTIMUM - 1.0, high=OPTIMUM + 1.0, budget=budget, anchors=anchors, **kw
    )


def _local_median(name: str, fn, budget: int = 250) -> float:
    costs = []
    for s in SEEDS_TARGET:
        opt = make_optimizer(name, np.random.default_rng(s))
        costs.append(checked_solve(opt, _local_task(fn, s, budget)).cost)
    return float(np.median(costs))


@pytest.mark.parametrize(("name", "target"), [("mpml", 0.15), ("spsl", 0.05)])
def test_local_search_reaches_target(name: str, target: float) -> None:
    """Sphere, local setting, budget 250: median over 11 seeds below the target
    (observed: mpml ~0.08, spsl ~0.02; the previous anchor alone costs ~0.18)."""
    assert _local_median(name, sphere) < target


@pytest.mark.parametrize("fn_name", list(FUNCTIONS))
@pytest.mark.parametrize("name", ["mpml", "spsl"])
def test_local_search_beats_random_in_the_local_box(name: str, fn_name: str) -> None:
    fn = FUNCTIONS[fn_name]
    rand = np.median(
        [
            np.min(fn(np.random.default_rng(50 + s).uniform(OPTIMUM - 1, OPTIMUM + 1, (250, DIM))))
            for s in SEEDS_TARGET
        ]
    )
    assert _local_median(name, fn) < rand


def test_swarms_start_at_their_anchors() -> None:
    """With a budget of one iteration only the initial particles are evaluated."""
    far = OPTIMUM - 0.9
    task = FrameTask(
        cost=sphere,
        low=OPTIMUM - 1.0,
        high=OPTIMUM + 1.0,
        budget=5,
        anchors={"previous": far, "predicted": OPTIMUM},
    )
    res = checked_solve(make_optimizer("mpml", np.random.default_rng(0), sigma_frac=0.01), task)
    assert res.extra["winner"] == 1 and res.extra["iterations"] == 1
    assert np.abs(res.x - OPTIMUM).max() < 0.05
    assert res.extra["swarm_best"][0] > 4.0


def test_iterations_and_box_scale() -> None:
    res = checked_solve(make_optimizer("mpml", np.random.default_rng(0)), _local_task(sphere, 0))
    assert res.extra["iterations"] == 50 and res.evaluations == 250
    res = checked_solve(
        make_optimizer("spsl", np.random.default_rng(0)), _local_task(sphere, 0, 254)
    )
    assert res.evaluations == 250  # a remainder below one iteration is left unspent
    assert (MPML.box_scale, SPSL.box_scale) == (1.0, 2.0)


def test_gaussian_swarm_is_clipped() -> None:
    lo, hi = np.zeros(3), np.ones(3)
    x = gaussian_swarm(np.random.default_rng(0), np.full(3, 0.95), 100, lo, hi, 1.0)
    assert x.shape == (100, 3) and ((x >= lo) & (x <= hi)).all()
