"""Real-coded genetic algorithm ``ga``: tournament selection, BLX-alpha/SBX, elitism.

A generational GA at the frame's budget: the initial population is uniform in the
box; each generation keeps the ``elitism`` best individuals (not re-evaluated) and
breeds ``population - elitism`` children by binary tournament selection, crossover
and Gaussian mutation. Out-of-box genes are redrawn uniformly in the box
(:func:`~stereoloc_gym.optimizers.base.resample_out_of_box`). The mutation step shrinks
geometrically with the fraction of the budget spent (non-uniform mutation), from
``mutation_frac * (high - low)`` to ``mutation_final`` times that.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.optimizers.base import (
    AskTellOptimizer,
    FloatArray,
    FrameTask,
    resample_out_of_box,
)
from stereoloc_gym.optimizers.registry import register


def blx_alpha(
    a: FloatArray, b: FloatArray, alpha: float, rng: np.random.Generator
) -> FloatArray:
    """BLX-alpha: children uniform in the parents' interval widened by ``alpha`` each side."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    span = hi - lo
    return rng.uniform(lo - alpha * span, hi + alpha * span)


def sbx(
    a: FloatArray, b: FloatArray, eta: float, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Simulated binary crossover (Deb & Agrawal) with distribution index ``eta``."""
    u = rng.random(a.shape)
    beta = np.where(u <= 0.5, (2 * u) ** (1 / (eta + 1)), (1 / (2 * (1 - u))) ** (1 / (eta + 1)))
    c1 = 0.5 * ((1 + beta) * a + (1 - beta) * b)
    c2 = 0.5 * ((1 - beta) * a + (1 + beta) * b)
    return c1, c2


@register("ga")
class GeneticAlgorithm(AskTellOptimizer):
    """Real-coded GA; see the module docstring.

    Parameters (``defaults``):
        population: 10.
        elitism: individuals carried over unchanged (1).
        tournament: tournament size (2).
        crossover: ``"blx"`` (BLX-alpha) or ``"sbx"``.
        crossover_rate: probability a pair is crossed (0.9).
        blx_alpha: 0.5.  sbx_eta: 15.
        mutation_rate: per-gene mutation probability; None = ``1 / d``.
        mutation_frac: initial mutation sigma, fraction of the box width (0.1).
        mutation_final: sigma at the end of the budget relative to the initial (0.05).
    """

    defaults: ClassVar[dict[str, Any]] = {
        "population": 10,
        "elitism": 1,
        "tournament": 2,
        "crossover": "blx",
        "crossover_rate": 0.9,
        "blx_alpha": 0.5,
        "sbx_eta": 15.0,
        "mutation_rate": None,
        "mutation_frac": 0.1,
        "mutation_final": 0.05,
    }
    box_scale: ClassVar[float] = 4.0

    def __init__(self, rng: np.random.Generator, **params: Any) -> None:
        super().__init__(rng, **params)
        if self.params["crossover"] not in ("blx", "sbx"):
            raise InvalidValueError(
                f"optimizer {self.name!r}: crossover must be 'blx' or 'sbx', "
                f"got {self.params['crossover']!r}"
            )
        if not 0 <= int(self.params["elitism"]) < int(self.params["population"]):
            raise InvalidValueError(f"optimizer {self.name!r}: need 0 <= elitism < population")

    def start(self, task: FrameTask) -> None:
        self._low, self._high = np.asarray(task.low, float), np.asarray(task.high, float)
        self._budget, self._used = task.budget, 0
        self._pop = np.empty((0, task.dim))
        self._fit = np.empty(0)

    def _select(self, k: int) -> FloatArray:
        """``k`` parents by tournament selection (lowest cost wins)."""
        size = min(int(self.params["tournament"]), len(self._fit))
        picks = self.rng.integers(0, len(self._fit), size=(k, size))
        winners = picks[np.arange(k), np.argmin(self._fit[picks], axis=1)]
        return self._pop[winners]

    def _children(self, n: int) -> FloatArray:
        p = self.params
        d = self._pop.shape[1]
        parents = self._select(2 * ((n + 1) // 2))
        a, b = parents[0::2], parents[1::2]
        if p["crossover"] == "blx":
            c1 = blx_alpha(a, b, p["blx_alpha"], self.rng)
            c2 = blx_alpha(a, b, p["blx_alpha"], self.rng)
        else:
            c1, c2 = sbx(a, b, p["sbx_eta"], self.rng)
        cross = self.rng.random((len(a), 1)) < p["crossover_rate"]
        kids = np.concatenate([np.where(cross, c1, a), np.where(cross, c2, b)])[:n]
        rate = 1.0 / d if p["mutation_rate"] is None else p["mutation_rate"]
        progress = self._used / max(1, self._budget)
        sigma = p["mutation_frac"] * (self._high - self._low) * p["mutation_final"] ** progress
        mutate = self.rng.random(kids.shape) < rate
        kids = kids + mutate * sigma * self.rng.standard_normal(kids.shape)
        return resample_out_of_box(kids, self._low, self._high, self.rng)

    def ask(self, remaining: int) -> FloatArray:
        p = self.params
        if len(self._fit) == 0:
            n = min(int(p["population"]), remaining)
            return self.rng.uniform(self._low, self._high, size=(n, len(self._low)))
        n = min(int(p["population"]) - int(p["elitism"]), remaining)
        return self._children(n)

    def tell(self, x: FloatArray, costs: FloatArray) -> None:
        self._used += len(x)
        if len(self._fit) == 0:
            self._pop, self._fit = np.array(x), np.array(costs, dtype=np.float64)
            return
        elite = np.argsort(self._fit, kind="stable")[: int(self.params["elitism"])]
        self._pop = np.concatenate([self._pop[elite], x])
        self._fit = np.concatenate([self._fit[elite], np.asarray(costs, dtype=np.float64)])
