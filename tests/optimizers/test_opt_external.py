"""Tests of the nevergrad and cma adapters (optimizers.external), when installed."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from opt_testlib import FUNCTIONS, median_cost, median_random, solve, sphere

from stereoloc_gym.errors import MissingDependencyError
from stereoloc_gym.optimizers import make_optimizer

SEEDS = range(5)


@pytest.mark.parametrize("fn_name", list(FUNCTIONS))
@pytest.mark.parametrize("name", ["ng:TwoPointsDE", "ng:CMA", "cma"])
def test_adapters_beat_random_search(name: str, fn_name: str) -> None:
    pytest.importorskip("nevergrad" if name.startswith("ng:") else "cma")
    fn = FUNCTIONS[fn_name]
    assert median_cost(name, fn, SEEDS, 250) < median_random(fn, SEEDS, 250)


@pytest.mark.parametrize("budget", [1, 7, 250])
@pytest.mark.parametrize(("name", "params"), [
    ("ng:OnePlusOne", {}), ("ng:TwoPointsDE", {"num_workers": 4}), ("cma", {}),
    ("cma", {"popsize": 16}),
])  # fmt: skip
def test_adapters_spend_at_most_the_budget(name: str, params: dict, budget: int) -> None:
    pytest.importorskip("nevergrad" if name.startswith("ng:") else "cma")
    res = solve(name, sphere, 0, budget, params=params)  # checked_solve enforces it
    assert res.evaluations == budget
    assert res.cost == float(sphere(res.x[None, :])[0])


@pytest.mark.parametrize("name", ["ng:TwoPointsDE", "cma"])
def test_adapters_are_deterministic(name: str) -> None:
    pytest.importorskip("nevergrad" if name.startswith("ng:") else "cma")
    a, b, c = solve(name, sphere, 3), solve(name, sphere, 3), solve(name, sphere, 4)
    assert a.x.tobytes() == b.x.tobytes() and a.cost == b.cost
    assert a.x.tobytes() != c.x.tobytes()


def test_cma_leaves_the_global_random_state_alone() -> None:
    pytest.importorskip("cma")
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    solve("cma", sphere, 0, 50)
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_unknown_nevergrad_name() -> None:
    pytest.importorskip("nevergrad")
    with pytest.raises(ValueError, match="did you mean 'TwoPointsDE'"):
        make_optimizer("ng:twopointsde", np.random.default_rng(0))


@pytest.mark.parametrize(("name", "module"), [("ng:CMA", "nevergrad"), ("cma", "cma")])
def test_missing_package_names_the_extra(
    name: str, module: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
    with pytest.raises(ImportError, match=r"stereoloc-gym\[ng\]") as err:
        make_optimizer(name, np.random.default_rng(0))
    assert name in str(err.value)
    assert isinstance(err.value, MissingDependencyError)  # one of ours: one line in the CLI
