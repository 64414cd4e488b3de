"""Particle swarm optimisation: the swarm core and the global-best ``pso``.

:class:`Swarm` holds one swarm's state and implements the canonical update

.. math:: v \\leftarrow w v + c_1 r_1 (p - x) + c_2 r_2 (g - x), \\quad x \\leftarrow x + v

with velocity clamping and reflective bounds (:func:`~stereoloc_gym.optimizers.base.clip_reverse`).
The local-swarm trackers (``mpml``, ``spsl``, :mod:`stereoloc_gym.optimizers.mpml`) reuse it.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.optimizers.base import AskTellOptimizer, FloatArray, FrameTask, clip_reverse
from stereoloc_gym.optimizers.registry import register


class Swarm:
    """Positions, velocities, personal bests and the global best of one swarm.

    Args:
        x: ``(n, d)`` initial positions (inside the box).
        v: ``(n, d)`` initial velocities.
        low, high: ``(d,)`` box.
        v_max: ``(d,)`` velocity clamp (absolute value per coordinate).
    """

    def __init__(
        self, x: FloatArray, v: FloatArray, low: FloatArray, high: FloatArray, v_max: FloatArray
    ) -> None:
        self.x = np.array(x, dtype=np.float64)
        self.v = np.clip(np.array(v, dtype=np.float64), -v_max, v_max)
        self.low, self.high, self.v_max = low, high, v_max
        self.pbest_x = self.x.copy()
        self.pbest_f = np.full(len(self.x), np.inf)
        self.gbest_x = self.x[0].copy()
        self.gbest_f = np.inf

    @property
    def size(self) -> int:
        return len(self.x)

    def move(
        self, w: float, c1: float, c2: float, rng: np.random.Generator, idx: np.ndarray
    ) -> FloatArray:
        """Update velocities and positions of particles ``idx``; returns their new positions."""
        r1 = rng.random((len(idx), self.x.shape[1]))
        r2 = rng.random((len(idx), self.x.shape[1]))
        x, v = self.x[idx], self.v[idx]
        v = w * v + c1 * r1 * (self.pbest_x[idx] - x) + c2 * r2 * (self.gbest_x - x)
        v = np.clip(v, -self.v_max, self.v_max)
        x, v = clip_reverse(x + v, v, self.low, self.high)
        self.x[idx], self.v[idx] = x, v
        return x.copy()

    def update(self, f: FloatArray, idx: np.ndarray) -> None:
        """Record costs ``f`` of particles ``idx`` at their current positions."""
        better = f < self.pbest_f[idx]
        self.pbest_f[idx[better]] = f[better]
        self.pbest_x[idx[better]] = self.x[idx[better]]
        i = int(np.argmin(self.pbest_f))
        if self.pbest_f[i] < self.gbest_f:
            self.gbest_f = float(self.pbest_f[i])
            self.gbest_x = self.pbest_x[i].copy()


def uniform_velocities(
    rng: np.random.Generator, n: int, low: FloatArray, high: FloatArray, frac: float
) -> FloatArray:
    """Velocities drawn uniformly in ``+-(high - low) * frac``."""
    span = (high - low) * frac
    return rng.uniform(-span, span, size=(n, len(low)))


@register("pso")
class PSO(AskTellOptimizer):
    """Global-best PSO with linearly decreasing inertia over the whole box.

    ``C = budget // particles`` iterations (the first evaluates the initial swarm);
    the inertia falls linearly from ``w_max`` to ``w_min`` over the ``C - 1`` velocity
    updates. A budget that is not a multiple of the swarm size is spent by a last,
    partial iteration that moves only the first particles.

    Parameters (``defaults``):
        particles: swarm size (5).
        c1, c2: cognitive and social acceleration (2, 2).
        w_max, w_min: inertia at the first and the last update (0.9, 0.4).
        v_init_frac: initial velocities uniform in ``+-(high - low) * v_init_frac`` (0.1).
        v_max_frac: velocity clamp ``(high - low) * v_max_frac`` (0.2).

    ``box_scale = 4``: a global search; the tracking task may give it a box four times
    the nominal per-frame motion box.
    """

    defaults: ClassVar[dict[str, Any]] = {
        "particles": 5,
        "c1": 2.0,
        "c2": 2.0,
        "w_max": 0.9,
        "w_min": 0.4,
        "v_init_frac": 0.1,
        "v_max_frac": 0.2,
    }
    box_scale: ClassVar[float] = 4.0

    def start(self, task: FrameTask) -> None:
        p = self.params
        low, high = np.asarray(task.low, float), np.asarray(task.high, float)
        n = int(p["particles"])
        if n < 1:
            raise InvalidValueError(f"optimizer {self.name!r}: particles must be >= 1, got {n}")
        self._iterations = max(1, task.budget // n)
        self._k = 0
        x = self.rng.uniform(low, high, size=(n, task.dim))
        v = uniform_velocities(self.rng, n, low, high, p["v_init_frac"])
        self.swarm = Swarm(x, v, low, high, (high - low) * p["v_max_frac"])
        self._idx = np.arange(0)

    def inertia(self, k: int) -> float:
        """Inertia of the ``k``-th iteration (``k >= 1``: the ``k``-th velocity update)."""
        p = self.params
        frac = min(1.0, (k - 1) / max(1, self._iterations - 2))
        return float(p["w_max"] - (p["w_max"] - p["w_min"]) * frac)

    def ask(self, remaining: int) -> FloatArray:
        self._idx = np.arange(min(self.swarm.size, remaining))
        if self._k == 0:
            return self.swarm.x[self._idx].copy()
        p = self.params
        return self.swarm.move(self.inertia(self._k), p["c1"], p["c2"], self.rng, self._idx)

    def tell(self, x: FloatArray, costs: FloatArray) -> None:
        self.swarm.update(np.asarray(costs, dtype=np.float64), self._idx)
        self._k += 1
