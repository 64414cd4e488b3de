"""Particle filters as per-frame optimizers: ``pf`` (SIR) and ``apf`` (annealed).

Both are stateful across frames. On a frame with ``reinitialized=True`` (or with no
state) the particles are drawn from a Gaussian around ``anchors["predicted"]`` (the
previous estimate moved by the frame's predicted motion; ``anchors["previous"]`` when
the task has no prediction) with ``sigma = init_sigma_frac * (high - low)`` (1/4 of
the box by default). Drawn around the previous estimate, the cloud of a tracker's
hand-over frame missed that frame's motion: in a 21 deg/s turn its estimate lagged
by up to a frame of yaw (2.4 deg on urban_grid). Otherwise the
posterior particles of the previous frame are propagated by the motion model:
``x = prev + task.motion + N(0, task.motion_sigma^2)``. When the task provides
``to_pose``/``from_pose`` the particles are carried as poses (``prev =
from_pose(stored_poses)``, i.e. expressed in the new frame's coordinates), otherwise
as d-vectors in the task's space (analytic tasks share one space across frames).
Particles are clipped into the box. The estimate is the best evaluated particle
(``estimate="map"``) or the weighted mean, which costs one reserved evaluation
(``estimate="mean"``); either way the reported cost is an evaluated one.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.optimizers.base import (
    FloatArray,
    FrameResult,
    FrameTask,
    Optimizer,
    require_budget,
    task_anchor,
)
from stereoloc_gym.optimizers.registry import register


def systematic_resample(
    weights: FloatArray, rng: np.random.Generator, n: int | None = None
) -> np.ndarray:
    """Systematic resampling: ``n`` indices drawn with one uniform offset.

    Index ``i`` appears ``floor(n w_i)`` or ``ceil(n w_i)`` times (``w`` normalised).

    Args:
        weights: ``(N,)`` non-negative weights, not all zero.
        rng: source of the single uniform offset.
        n: number of indices (default ``N``).

    Returns:
        ``(n,)`` int64 indices into ``weights``, non-decreasing.

    Raises:
        ValueError: negative, non-finite or all-zero weights.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or len(w) == 0 or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise InvalidValueError(
            "weights must be a non-empty 1-D array of finite, non-negative values"
        )
    n = len(w) if n is None else int(n)
    cum = np.cumsum(w / w.sum())
    cum[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cum, u, side="right"), len(w) - 1).astype(np.int64)


def ess_ratio(weights: FloatArray) -> float:
    """Effective sample size over the number of particles, ``(sum w)^2 / (N sum w^2)``."""
    w = np.asarray(weights, dtype=np.float64)
    return float(w.sum() ** 2 / (len(w) * np.sum(w**2)))


def mad_temperature(costs: FloatArray) -> float:
    """Adaptive likelihood temperature: the median absolute deviation of the costs.

    Falls back to the standard deviation, then to 1, when the MAD is zero.
    """
    c = np.asarray(costs, dtype=np.float64)
    t = float(np.median(np.abs(c - np.median(c))))
    if t <= 0:
        t = float(np.std(c))
    return t if t > 0 else 1.0


def anneal_beta(costs: FloatArray, alpha: float, iterations: int = 60) -> float:
    """The ``beta`` with ``ess_ratio(exp(-beta * costs)) = alpha`` (Deutscher's survival rate).

    The ratio falls monotonically from 1 at ``beta = 0``; the root is bracketed by
    doubling and found by bisection. If ``alpha`` is below the reachable minimum (ties
    at the lowest cost) the bracket's upper end is returned.

    Args:
        costs: ``(N,)`` costs of the layer's particles.
        alpha: target survival rate in ``(0, 1]``.
        iterations: bisection steps.

    Returns:
        ``beta >= 0`` in inverse cost units.
    """
    c = np.asarray(costs, dtype=np.float64)
    c = c - c.min()
    spread = float(c.max())
    if alpha >= 1.0 or spread <= 0:
        return 0.0

    def ratio(beta: float) -> float:
        return ess_ratio(np.exp(-beta * c))

    lo, hi = 0.0, 1.0 / spread
    for _ in range(200):
        if ratio(hi) <= alpha:
            break
        lo, hi = hi, 2.0 * hi
    else:
        return hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ratio(mid) > alpha:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


class _ParticleOptimizer(Optimizer):
    """State handling shared by the particle filters (see the module docstring)."""

    def __init__(self, rng: np.random.Generator, **params: Any) -> None:
        super().__init__(rng, **params)
        if self.params["estimate"] not in ("map", "mean"):
            raise InvalidValueError(
                f"optimizer {self.name!r}: estimate must be 'map' or 'mean', "
                f"got {self.params['estimate']!r}"
            )
        if self.params["motion_model"] not in ("odometry", "random_walk"):
            raise InvalidValueError(
                f"optimizer {self.name!r}: motion_model must be 'odometry' or "
                f"'random_walk', got {self.params['motion_model']!r}"
            )
        self._state: FloatArray | None = None
        self._state_is_pose = False

    def reset(self) -> None:
        self._state = None

    def _prior(self, task: FrameTask, n: int) -> FloatArray:
        """``(n, d)`` particles for this frame, inside the box."""
        low, high = np.asarray(task.low, float), np.asarray(task.high, float)
        uses_pose = task.to_pose is not None and task.from_pose is not None
        if task.reinitialized or self._state is None or self._state_is_pose != uses_pose:
            self.reset()
            sigma = self.params["init_sigma_frac"] * (high - low)
            x = task_anchor(task, "predicted", "previous")
            x = x + sigma * self.rng.standard_normal((n, task.dim))
            return np.clip(x, low, high)
        if uses_pose:
            base = np.asarray(task.from_pose(self._state), dtype=np.float64)  # type: ignore[misc]
        else:
            base = self._state
        if len(base) != n:
            base = base[systematic_resample(np.ones(len(base)), self.rng, n)]
        no_motion = task.motion is None or self.params["motion_model"] == "random_walk"
        motion = np.zeros(task.dim) if no_motion else np.asarray(task.motion, float)
        if task.motion_sigma is None:
            sigma = self.params["noise_frac"] * (high - low)
        else:
            sigma = np.asarray(task.motion_sigma, float)
        x = base + motion + sigma * self.rng.standard_normal((n, task.dim))
        return np.clip(x, low, high)

    def _store(self, task: FrameTask, x: FloatArray) -> None:
        if task.to_pose is not None and task.from_pose is not None:
            self._state = np.array(task.to_pose(x), dtype=np.float64)
            self._state_is_pose = True
        else:
            self._state = np.array(x, dtype=np.float64)
            self._state_is_pose = False

    def _reserve(self) -> int:
        return 1 if self.params["estimate"] == "mean" else 0

    def _mean_estimate(
        self, task: FrameTask, x: FloatArray, w: FloatArray
    ) -> tuple[FloatArray, float]:
        xm = np.clip(np.average(x, axis=0, weights=w), task.low, task.high)
        return xm, float(np.asarray(task.cost(xm[None, :]), dtype=np.float64)[0])


@register("pf")
class ParticleFilter(_ParticleOptimizer):
    """Sequential importance resampling filter; one evaluation per particle per frame.

    Likelihood ``w = exp(-(cost - min cost) / T)`` with ``T = temperature`` or, when
    ``temperature`` is None, ``temperature_scale`` times the median absolute deviation
    of the frame's costs (:func:`mad_temperature`: scale-free, so the cost's units do
    not matter; 0.3 keeps a few tens of effective particles out of 250).
    Systematic resampling after every frame. With a budget below ``particles`` the
    filter runs ``budget`` particles (one fewer with ``estimate="mean"``).

    Parameters (``defaults``):
        particles: 250.
        temperature: None (adaptive) or a positive number in cost units.
        temperature_scale: factor on the adaptive temperature (0.3).
        estimate: ``"map"`` (best particle) or ``"mean"`` (weighted mean, +1 evaluation).
        init_sigma_frac: initial spread, fraction of the box width (0.25).
        noise_frac: process noise (fraction of the box width) used when the task gives
            no ``motion_sigma`` (0.05).
        motion_model: ``"odometry"`` (particles moved by the frame's odometry, then
            noise) or ``"random_walk"`` (noise only: the ablation that takes away the
            odometry the swarms of MPML do not get).
    """

    defaults: ClassVar[dict[str, Any]] = {
        "particles": 250,
        "temperature": None,
        "temperature_scale": 0.3,
        "estimate": "map",
        "init_sigma_frac": 0.25,
        "noise_frac": 0.05,
        "motion_model": "odometry",
    }

    def solve(self, task: FrameTask) -> FrameResult:
        reserve = self._reserve()
        require_budget(self, task, 1 + reserve)
        n = min(int(self.params["particles"]), task.budget - reserve)
        x = self._prior(task, n)
        f = np.asarray(task.cost(x), dtype=np.float64)
        t = self.params["temperature"] or self.params["temperature_scale"] * mad_temperature(f)
        w = np.exp(-(f - f.min()) / t)
        i = int(np.argmin(f))
        if reserve:
            bx, bf = self._mean_estimate(task, x, w)
        else:
            bx, bf = x[i].copy(), float(f[i])
        self._store(task, x[systematic_resample(w, self.rng)])
        return FrameResult(
            x=bx,
            cost=bf,
            evaluations=n + reserve,
            extra={"particles": n, "temperature": float(t), "ess_ratio": ess_ratio(w)},
        )


@register("apf")
class AnnealedParticleFilter(_ParticleOptimizer):
    """Annealed particle filter (Deutscher et al.): ``layers`` of weight-resample-diffuse.

    Each layer evaluates the particles, weights them with ``w = exp(-beta_m cost)``
    where ``beta_m`` is found by bisection so that the effective-sample-size ratio is
    the survival rate ``alpha`` (:func:`anneal_beta`), resamples, and (except after the
    last layer) diffuses with ``sigma_m = diffusion * shrink**m * std(particles)``
    (floored at ``1e-3`` of the box width). The last layer's resampled set is the
    posterior carried to the next frame. ``particles * layers`` evaluations a frame
    (125 x 2 = 250 by default); smaller budgets shrink the particle count.

    Parameters (``defaults``):
        particles: 125.
        layers: 2.
        alpha: survival rate per layer (0.5).
        diffusion: diffusion relative to the resampled particles' spread (0.5).
        shrink: diffusion factor per further layer (0.5).
        estimate, init_sigma_frac, noise_frac, motion_model: as for
            :class:`ParticleFilter`.
    """

    defaults: ClassVar[dict[str, Any]] = {
        "particles": 125,
        "layers": 2,
        "alpha": 0.5,
        "diffusion": 0.5,
        "shrink": 0.5,
        "estimate": "map",
        "init_sigma_frac": 0.25,
        "noise_frac": 0.05,
        "motion_model": "odometry",
    }

    def solve(self, task: FrameTask) -> FrameResult:
        p = self.params
        reserve = self._reserve()
        require_budget(self, task, 1 + reserve)
        layers = max(1, int(p["layers"]))
        n = min(int(p["particles"]), (task.budget - reserve) // layers)
        if n < 1:
            layers, n = 1, task.budget - reserve
        low, high = np.asarray(task.low, float), np.asarray(task.high, float)
        floor = 1e-3 * (high - low)
        x = self._prior(task, n)
        best_x, best_f = x[0].copy(), np.inf
        betas: list[float] = []
        for m in range(layers):
            f = np.asarray(task.cost(x), dtype=np.float64)
            i = int(np.argmin(f))
            if f[i] < best_f:
                best_x, best_f = x[i].copy(), float(f[i])
            beta = anneal_beta(f, p["alpha"])
            betas.append(beta)
            w = np.exp(-beta * (f - f.min()))
            if m == layers - 1:
                break
            xr = x[systematic_resample(w, self.rng)]
            sigma = np.maximum(xr.std(axis=0), floor) * p["diffusion"] * p["shrink"] ** m
            x = np.clip(xr + sigma * self.rng.standard_normal(xr.shape), low, high)
        if reserve:
            bx, bf = self._mean_estimate(task, x, w)
        else:
            bx, bf = best_x, best_f
        self._store(task, x[systematic_resample(w, self.rng)])
        return FrameResult(
            x=bx,
            cost=bf,
            evaluations=n * layers + reserve,
            extra={"particles": n, "layers": layers, "betas": betas},
        )
