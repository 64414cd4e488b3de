"""A third-party optimizer: Gaussian random search around the previous anchor."""

from __future__ import annotations

import numpy as np

from stereoloc_gym.optimizers.base import FrameResult, FrameTask, Optimizer, task_anchor


class MyTracker(Optimizer):
    """Best of ``budget`` Gaussian samples around ``anchors["previous"]``."""

    defaults = {"sigma_frac": 0.1}

    def solve(self, task: FrameTask) -> FrameResult:
        sigma = self.params["sigma_frac"] * (task.high - task.low)
        noise = self.rng.standard_normal((task.budget, task.dim))
        x = task_anchor(task, "previous") + sigma * noise
        x = np.clip(x, task.low, task.high)
        f = task.cost(x)
        i = int(np.argmin(f))
        return FrameResult(x=x[i], cost=float(f[i]), evaluations=task.budget)
