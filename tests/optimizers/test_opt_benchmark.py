"""Cross-optimizer tests: every built-in against random search, budgets, determinism.

Every run goes through ``checked_solve`` (budget enforced, estimate evaluated and in the
box). The baseline is the best of ``budget`` uniform samples in ``[-5, 5]^6``; the
functions have their minimum 0 off-centre at ``x = 1.3``. pf and apf run a single frame
with ``reinitialized=True`` (their Gaussian prior around the box centre).
"""

from __future__ import annotations

import numpy as np
import pytest
from opt_testlib import BUILTINS, FUNCTIONS, HIGH, LOW, median_cost, median_random, solve, sphere

SEEDS = range(11)


@pytest.mark.parametrize("fn_name", list(FUNCTIONS))
@pytest.mark.parametrize("name", BUILTINS)
def test_beats_random_search_at_budget_250(name: str, fn_name: str) -> None:
    fn = FUNCTIONS[fn_name]
    ours = median_cost(name, fn, SEEDS, 250)
    baseline = median_random(fn, SEEDS, 250)
    assert ours < baseline, f"{name} on {fn_name}: median {ours:.3g} vs random {baseline:.3g}"


@pytest.mark.parametrize("fn_name", list(FUNCTIONS))
@pytest.mark.parametrize("name", ["pso", "ga", "sa"])
def test_global_searches_beat_random_search_at_budget_1000(name: str, fn_name: str) -> None:
    """The global searches keep improving with the budget (the local swarms and the
    filters, whose particle counts are fixed, are tested in their own files)."""
    fn = FUNCTIONS[fn_name]
    ours = median_cost(name, fn, SEEDS, 1000)
    baseline = median_random(fn, SEEDS, 1000)
    assert ours < baseline, f"{name} on {fn_name}: median {ours:.3g} vs random {baseline:.3g}"


@pytest.mark.parametrize("name", BUILTINS)
def test_deterministic_per_seed(name: str) -> None:
    a, b = solve(name, sphere, 5), solve(name, sphere, 5)
    assert a.x.tobytes() == b.x.tobytes() and a.cost == b.cost
    assert a.evaluations == b.evaluations
    c = solve(name, sphere, 6)
    assert c.x.tobytes() != a.x.tobytes()


@pytest.mark.parametrize("budget", [1, 2, 3, 7, 11, 249, 251])
@pytest.mark.parametrize("name", BUILTINS)
def test_budget_never_exceeded(name: str, budget: int) -> None:
    res = solve(name, sphere, 0, budget)  # checked_solve raises if exceeded
    assert 1 <= res.evaluations <= budget
    assert ((res.x >= LOW) & (res.x <= HIGH)).all()
    assert res.cost == pytest.approx(float(sphere(res.x[None, :])[0]), rel=0, abs=0)


@pytest.mark.parametrize("name", ["pso", "mpml", "spsl", "ga", "sa"])
def test_spends_the_default_budget(name: str) -> None:
    assert solve(name, sphere, 0, 250).evaluations == 250


@pytest.mark.parametrize("name", BUILTINS)
def test_optimum_on_the_box_boundary(name: str) -> None:
    """A minimiser at a corner of the box: the estimate stays inside the box."""
    res = solve(name, lambda x: np.sum((x - HIGH) ** 2, axis=1), 1, 250)
    assert ((res.x >= LOW) & (res.x <= HIGH)).all()
