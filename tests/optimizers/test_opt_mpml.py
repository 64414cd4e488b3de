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


def test_paper_variant_swarms_start_uniform_in_their_own_local_boxes() -> None:
    """mpml_paper: each swarm's particles (initial and moved) stay inside its anchor
    +- the frame's half-widths, clipped to the frame's box; the first iteration is
    uniform there, not clustered at the anchor."""
    from stereoloc_gym.optimizers.mpml import MPMLPaper

    assert MPMLPaper.defaults["init"] == "uniform" and MPMLPaper.defaults["local_boxes"]
    low, high = OPTIMUM - 1.0, OPTIMUM + 1.0
    prev, pred = OPTIMUM - 0.8, OPTIMUM + 0.6
    seen: list[np.ndarray] = []

    def cost(x: np.ndarray) -> np.ndarray:
        seen.append(np.array(x))
        return sphere(x)

    task = FrameTask(cost=cost, low=low, high=high, budget=250,
                     anchors={"previous": prev, "predicted": pred})  # fmt: skip
    res = checked_solve(make_optimizer("mpml_paper", np.random.default_rng(3)), task)
    assert res.evaluations == 250 and res.extra["iterations"] == 50
    batches = np.stack(seen)  # (50, 5, d): 3 particles of swarm 1, then 2 of swarm 2
    for rows, a in ((slice(0, 3), prev), (slice(3, 5), pred)):
        lo, hi = np.maximum(low, a - 1.0), np.minimum(high, a + 1.0)
        pts = batches[:, rows].reshape(-1, DIM)
        assert (pts >= lo - 1e-12).all() and (pts <= hi + 1e-12).all()
    first = batches[0, 3:5]  # swarm 2's initial particles: spread over its box
    assert np.abs(first - pred).max() > 0.3  # our mpml starts within ~0.1 (sigma_frac)


def test_paper_variant_reaches_the_local_target() -> None:
    """Sphere, local setting, budget 250: median over 11 seeds below 0.4 (observed 0.20,
    mpml 0.014: starting uniform in the whole local box costs accuracy here)."""
    assert _local_median("mpml_paper", sphere) < 0.4


def test_paper_variant_leaves_mpml_unchanged() -> None:
    """The options mpml_paper adds are off in mpml: its draws are those of before they
    existed (this value was computed with the code before them)."""
    res = checked_solve(make_optimizer("mpml", np.random.default_rng(0)), _local_task(sphere, 0))
    assert res.cost == 0.03294757035107758
