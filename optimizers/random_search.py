"""``random``: uniform random search of the frame's box at the full budget, a baseline.

Every evaluation is a point drawn uniformly in the task's box (one batch of the whole
budget); the best is returned. It shows what the box and the budget alone give: an
optimizer that does not beat it at the same budget has learned nothing from the cost.
"""

from __future__ import annotations

import numpy as np

from stereoloc_gym.optimizers.base import FrameResult, FrameTask, Optimizer
from stereoloc_gym.optimizers.registry import register


@register("random")
class RandomSearch(Optimizer):
    """Uniform random search of the box (see the module docstring).

    Parameters: ``include_prediction`` (default ``True``): the first point is the
    task's ``"predicted"`` anchor, so the search is never worse than dead reckoning's
    guess; ``False`` draws every point.
    """

    name = "random"
    defaults = {"include_prediction": True}
    box_scale = 1.0

    def solve(self, task: FrameTask) -> FrameResult:
        n = int(task.budget)
        low, high = np.asarray(task.low, dtype=np.float64), np.asarray(task.high, dtype=np.float64)
        if n <= 0:
            x = task.anchors.get("predicted", task.center)
            return FrameResult(np.array(x, dtype=np.float64), float("nan"), 0)
        X = low + (high - low) * self.rng.random((n, task.dim))
        if self.params["include_prediction"] and "predicted" in task.anchors:
            X[0] = task.anchors["predicted"]
        f = np.asarray(task.cost(X), dtype=np.float64)
        k = int(np.argmin(f))
        return FrameResult(X[k].copy(), float(f[k]), n)
