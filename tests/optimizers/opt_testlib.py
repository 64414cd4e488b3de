"""Shared helpers of the optimizer tests: batched analytic 6-D functions and tasks.

Imported by the ``test_opt_*`` files (pytest puts this directory on ``sys.path``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from stereoloc_gym.optimizers import FrameResult, FrameTask, checked_solve, make_optimizer

DIM = 6
LOW = np.full(DIM, -5.0)
HIGH = np.full(DIM, 5.0)
OPTIMUM = np.full(DIM, 1.3)
"""Every function's minimiser (off-centre), where it is 0."""

BUILTINS = ["pso", "mpml", "spsl", "pf", "apf", "ga", "sa"]
SEEDS_TARGET = range(11)
"""Seeds of the target tests (medians over them)."""


def sphere(x: np.ndarray) -> np.ndarray:
    """``sum((x - 1.3)^2)``."""
    return np.sum((np.asarray(x) - OPTIMUM) ** 2, axis=1)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    """Rosenbrock in ``z = x - 0.3`` (minimum 0 at ``x = 1.3``)."""
    z = np.asarray(x) - OPTIMUM + 1.0
    return np.sum(100.0 * (z[:, 1:] - z[:, :-1] ** 2) ** 2 + (1.0 - z[:, :-1]) ** 2, axis=1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    """Rastrigin in ``z = x - 1.3`` (minimum 0 at ``x = 1.3``)."""
    z = np.asarray(x) - OPTIMUM
    return 10.0 * DIM + np.sum(z**2 - 10.0 * np.cos(2.0 * np.pi * z), axis=1)


FUNCTIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sphere": sphere,
    "rosenbrock": rosenbrock,
    "rastrigin": rastrigin,
}


def make_task(fn: Callable[[np.ndarray], np.ndarray], budget: int = 250, **kw) -> FrameTask:
    """A single-frame task on the ``[-5, 5]^6`` box."""
    return FrameTask(cost=fn, low=LOW.copy(), high=HIGH.copy(), budget=budget, **kw)


def solve(name: str, fn, seed: int, budget: int = 250, params=None, **kw) -> FrameResult:
    """Build ``name`` with ``default_rng(seed)`` and run one checked frame."""
    opt = make_optimizer(name, np.random.default_rng(seed), **(params or {}))
    return checked_solve(opt, make_task(fn, budget, **kw))


def random_search(fn, seed: int, budget: int = 250) -> float:
    """Best of ``budget`` uniform samples in the box (the baseline)."""
    x = np.random.default_rng(seed).uniform(LOW, HIGH, size=(budget, DIM))
    return float(np.min(fn(x)))


def median_cost(name: str, fn, seeds, budget: int = 250, **kw) -> float:
    """Median over ``seeds`` of the final cost."""
    return float(np.median([solve(name, fn, s, budget, **kw).cost for s in seeds]))


def median_random(fn, seeds, budget: int = 250) -> float:
    """Median over ``seeds`` of the random-search baseline."""
    return float(np.median([random_search(fn, 1000 + s, budget) for s in seeds]))
