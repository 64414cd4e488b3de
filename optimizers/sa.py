"""Simulated annealing ``sa``: Gaussian proposals, geometric cooling, Metropolis.

The search opens with ``n_init`` evaluations: the ``"previous"`` anchor (the box
centre if absent) and uniform samples in the box. ``T0`` is the standard deviation
of their costs, and the chain starts at the best of them. Each step proposes
``batch`` Gaussian moves from the current point (the best of the batch competes),
accepted with probability ``min(1, exp(-(f' - f) / T))``. The temperature falls
geometrically, ``T_k = T0 * cooling**k``; by default ``cooling`` is chosen so that
``T`` reaches ``t_final * T0`` when the budget is spent. The step size starts at
``step_frac * (high - low)`` and adapts every ``adapt_every`` steps towards an
acceptance rate between 0.2 and 0.4. Out-of-box coordinates are redrawn uniformly.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.optimizers.base import (
    AskTellOptimizer,
    FloatArray,
    FrameTask,
    resample_out_of_box,
    task_anchor,
)
from stereoloc_gym.optimizers.registry import register


@register("sa")
class SimulatedAnnealing(AskTellOptimizer):
    """Simulated annealing; see the module docstring.

    Parameters (``defaults``):
        n_init: opening evaluations that set ``T0`` and the start (10).
        batch: proposals per step (1).
        step_frac: initial proposal sigma, fraction of the box width (0.1).
        cooling: geometric factor per step; None = reach ``t_final`` at the budget.
        t_final: final temperature relative to ``T0`` when ``cooling`` is None (1e-3).
        adapt_every: steps between step-size adaptations (10; 0 disables).
    """

    defaults: ClassVar[dict[str, Any]] = {
        "n_init": 10,
        "batch": 1,
        "step_frac": 0.1,
        "cooling": None,
        "t_final": 1e-3,
        "adapt_every": 10,
    }
    box_scale: ClassVar[float] = 4.0

    def start(self, task: FrameTask) -> None:
        p = self.params
        self._low, self._high = np.asarray(task.low, float), np.asarray(task.high, float)
        self._anchor = task_anchor(task, "previous")
        self._n_init = max(1, min(int(p["n_init"]), task.budget))
        steps = max(1, -(-(task.budget - self._n_init) // max(1, int(p["batch"]))))
        self._cooling = p["cooling"] or float(p["t_final"]) ** (1.0 / steps)
        self._sigma = p["step_frac"] * (self._high - self._low)
        self._x: FloatArray | None = None
        self._f = np.inf
        self._t = 1.0
        self._steps = self._accepted = 0

    def ask(self, remaining: int) -> FloatArray:
        if self._x is None:
            n = min(self._n_init, remaining)
            u = self.rng.uniform(self._low, self._high, size=(n - 1, len(self._low)))
            return np.concatenate([self._anchor[None, :], u])
        n = min(max(1, int(self.params["batch"])), remaining)
        x = self._x + self._sigma * self.rng.standard_normal((n, len(self._low)))
        return resample_out_of_box(x, self._low, self._high, self.rng)

    def tell(self, x: FloatArray, costs: FloatArray) -> None:
        f = np.asarray(costs, dtype=np.float64)
        i = int(np.argmin(f))
        if self._x is None:
            self._x, self._f = x[i].copy(), float(f[i])
            spread = float(np.std(f))
            self._t = spread if spread > 0 else max(1.0, abs(self._f))
            return
        delta = float(f[i]) - self._f
        if delta <= 0 or self.rng.random() < np.exp(-delta / self._t):
            self._x, self._f = x[i].copy(), float(f[i])
            self._accepted += 1
        self._steps += 1
        self._t *= self._cooling
        every = int(self.params["adapt_every"])
        if every and self._steps % every == 0:
            rate = self._accepted / every
            width = self._high - self._low
            if rate > 0.4:
                self._sigma = np.minimum(self._sigma * 1.5, 0.5 * width)
            elif rate < 0.2:
                self._sigma = np.maximum(self._sigma / 1.5, 1e-9 * width)
            self._accepted = 0
