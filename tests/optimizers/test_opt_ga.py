"""Tests of the real-coded genetic algorithm (optimizers.ga)."""

from __future__ import annotations

import numpy as np
import pytest
from opt_testlib import FUNCTIONS, SEEDS_TARGET, median_cost, median_random, solve, sphere

from stereoloc_gym.optimizers import make_optimizer
from stereoloc_gym.optimizers.ga import blx_alpha, sbx


def test_reaches_target_on_sphere() -> None:
    """Sphere in [-5, 5]^6 (minimum 0 at 1.3): median over 11 seeds below 1.5 at budget
    250 and below 0.05 at budget 1000 (observed: about 0.6 and 1e-3)."""
    assert median_cost("ga", sphere, SEEDS_TARGET, 250) < 1.5
    assert median_cost("ga", sphere, SEEDS_TARGET, 1000) < 0.05


@pytest.mark.parametrize("fn_name", list(FUNCTIONS))
def test_sbx_variant_beats_random(fn_name: str) -> None:
    fn = FUNCTIONS[fn_name]
    ours = median_cost("ga", fn, SEEDS_TARGET, 250, params={"crossover": "sbx"})
    assert ours < median_random(fn, SEEDS_TARGET, 250)


def test_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="crossover"):
        make_optimizer("ga", np.random.default_rng(0), crossover="one_point")
    with pytest.raises(ValueError, match="elitism"):
        make_optimizer("ga", np.random.default_rng(0), population=2, elitism=2)
    assert solve("ga", sphere, 0, 250, params={"population": 20, "elitism": 2}).evaluations == 250


def test_crossovers() -> None:
    rng = np.random.default_rng(0)
    a, b = np.zeros((1000, 2)), np.ones((1000, 2))
    c = blx_alpha(a, b, 0.5, rng)
    assert c.min() >= -0.5 and c.max() <= 1.5 and c.min() < -0.4 and c.max() > 1.4
    c1, c2 = sbx(a, b, 15.0, rng)
    np.testing.assert_allclose(c1 + c2, a + b)  # SBX preserves the parents' mean
