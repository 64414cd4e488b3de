"""Local-swarm trackers: ``mpml`` (two independent local swarms) and ``spsl`` (one).

After John et al. (multi-swarm PSO for vehicle localization): each swarm is seeded
from a diagonal Gaussian around an anchor of the frame (the previous estimate, the
constant-velocity prediction) and runs PSO with a small constant inertia inside the
frame's search box. Swarms exchange no information; the best global best wins.

All swarms are evaluated together, one batch per iteration, so a batched (GPU) cost
sees ``sum(sizes)`` rows a call. ``C = budget // sum(sizes)`` iterations, the first
evaluating the initial particles (50 iterations of 5 particles at the default budget
of 250); a remainder of the budget smaller than one iteration is left unspent.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.optimizers.base import (
    PREDICTIONS,
    FloatArray,
    FrameResult,
    FrameTask,
    Optimizer,
    OptimizerError,
    require_budget,
)
from stereoloc_gym.optimizers.base import task_anchor as _anchor
from stereoloc_gym.optimizers.pso import Swarm, uniform_velocities
from stereoloc_gym.optimizers.registry import register


def gaussian_swarm(
    rng: np.random.Generator,
    anchor: FloatArray,
    n: int,
    low: FloatArray,
    high: FloatArray,
    sigma_frac: float,
) -> FloatArray:
    """``n`` points from ``N(anchor, diag(sigma_frac * (high - low) / 2)^2)``, clipped."""
    sigma = sigma_frac * (high - low) / 2.0
    return np.clip(anchor + sigma * rng.standard_normal((n, len(low))), low, high)


def _fit_sizes(sizes: list[int], budget: int) -> list[int]:
    """Shrink swarm sizes (in order) so that one iteration fits the budget."""
    out, left = [], budget
    for s in sizes:
        out.append(min(s, left))
        left -= out[-1]
    return out


def run_local_swarms(
    opt: Optimizer, task: FrameTask, anchors: list[FloatArray], sizes: list[int]
) -> FrameResult:
    """Run independent constant-inertia PSO swarms around ``anchors``; the best wins.

    Each swarm searches the task's box, or, with ``params["local_boxes"]``, its own
    local box: its anchor +- the task's half-widths, inside the task's box. Its initial
    particles are Gaussian around the anchor (``params["init"] = "gaussian"``, spread
    ``sigma_frac``) or uniform in its box (``"uniform"``).

    Args:
        opt: the optimizer (its ``params``: ``inertia``, ``c1``, ``c2``, ``sigma_frac``,
            ``v_init_frac``, ``v_max_frac``, optionally ``init`` and ``local_boxes``;
            its ``rng``).
        task: the frame.
        anchors: one ``(d,)`` anchor per swarm.
        sizes: particles per swarm.

    Returns:
        The winning swarm's global best (an evaluated point) and the evaluations spent.
    """
    require_budget(opt, task)
    p, rng = opt.params, opt.rng
    low, high = np.asarray(task.low, float), np.asarray(task.high, float)
    sizes = _fit_sizes([int(s) for s in sizes], task.budget)
    pairs = [(a, s) for a, s in zip(anchors, sizes, strict=True) if s > 0]
    v_max = (high - low) * p["v_max_frac"]
    init, local = p.get("init", "gaussian"), bool(p.get("local_boxes", False))
    if init not in ("gaussian", "uniform"):
        raise OptimizerError(f"optimizer {opt.name!r}: init must be 'gaussian' or 'uniform'")
    half = (high - low) / 2.0
    swarms = []
    for a, s in pairs:
        lo, hi = (np.maximum(low, a - half), np.minimum(high, a + half)) if local else (low, high)
        if init == "uniform":
            x0 = rng.uniform(lo, hi, size=(s, len(lo)))
        else:
            x0 = gaussian_swarm(rng, a, s, lo, hi, p["sigma_frac"])
        swarms.append(
            Swarm(x0, uniform_velocities(rng, s, low, high, p["v_init_frac"]), lo, hi, v_max)
        )
    total = sum(s.size for s in swarms)
    iterations = task.budget // total
    used = 0
    for k in range(iterations):
        if k == 0:
            xs = [s.x.copy() for s in swarms]
        else:
            xs = [s.move(p["inertia"], p["c1"], p["c2"], rng, np.arange(s.size)) for s in swarms]
        f = np.asarray(task.cost(np.concatenate(xs)), dtype=np.float64)
        used += total
        start = 0
        for s in swarms:
            s.update(f[start : start + s.size], np.arange(s.size))
            start += s.size
    best = [s.gbest_f for s in swarms]
    win = int(np.argmin(best))
    return FrameResult(
        x=swarms[win].gbest_x.copy(),
        cost=float(swarms[win].gbest_f),
        evaluations=used,
        extra={"winner": win, "swarm_best": [float(b) for b in best], "iterations": iterations},
    )


_LOCAL_DEFAULTS: dict[str, Any] = {
    "inertia": 0.1,
    "c1": 2.0,
    "c2": 2.0,
    "sigma_frac": 0.1,
    "v_init_frac": 0.1,
    "v_max_frac": 0.25,
}


@register("mpml")
class MPML(Optimizer):
    """Multi-swarm local PSO: one swarm at the previous estimate, one at the prediction.

    Swarm 1 (``particles_previous``) starts around ``anchors["previous"]`` (default:
    the box centre), swarm 2 (``particles_predicted``) around ``anchors["predicted"]``
    (default: the previous anchor). Initial particles are Gaussian with
    ``sigma = sigma_frac * (high - low) / 2`` (clipped into the box).

    Parameters (``defaults``):
        particles_previous, particles_predicted: swarm sizes (3, 2).
        inertia: constant inertia A (0.1).
        c1, c2: accelerations (2, 2).
        sigma_frac: initial spread, fraction of the box half-width (0.1: the anchors
            are good to centimetres with odometry; 0.3 spread the 5 particles over
            +-0.6 m along the street and the estimate jittered by up to 1.3 m).
        v_init_frac, v_max_frac: initial-velocity range and clamp, fractions of the
            box width (0.1, 0.25).

    ``box_scale = 1``: searches the nominal per-frame motion box.
    """

    defaults: ClassVar[dict[str, Any]] = {
        "particles_previous": 3,
        "particles_predicted": 2,
        **_LOCAL_DEFAULTS,
    }
    box_scale: ClassVar[float] = 1.0

    def solve(self, task: FrameTask) -> FrameResult:
        prev = _anchor(task, "previous")
        pred = _anchor(task, "predicted", "previous")
        sizes = [self.params["particles_previous"], self.params["particles_predicted"]]
        return run_local_swarms(self, task, [prev, pred], sizes)


@register("mpml_paper")
class MPMLPaper(MPML):
    """MPML with the seed paper's parameters as written, beside our :class:`MPML`.

    Two swarms (3 particles at the previous estimate, 2 at the prediction), constant
    inertia A = 0.1, c1 = c2 = 2, C = budget / 5 iterations (50 at 250 evaluations);
    each swarm searches its own local limits, its anchor +- the frame's half-widths
    (the maximum inter-frame motion; inside the frame's box), and starts uniformly
    inside them; the prediction anchor is the paper's constant-velocity
    ``x(t-1) + (x(t-1) - x(t-2))`` (parameter ``prediction``, whatever the scenario's
    ``tracker.prediction``; ``"odometry"`` measures that deviation alone). Our
    :class:`MPML` instead starts both swarms Gaussian around their anchors
    (``sigma_frac`` 0.1) in the one frame box, with the scenario's prediction (odometry
    by default). The paper gives no velocity initialisation or clamp, so
    ``v_init_frac`` and ``v_max_frac`` are ours (0.1, 0.25).
    """

    defaults: ClassVar[dict[str, Any]] = {
        **MPML.defaults,
        "init": "uniform",
        "local_boxes": True,
        "prediction": "constant_velocity",
    }

    def __init__(self, rng: np.random.Generator, **params: Any) -> None:
        super().__init__(rng, **params)
        if self.params["prediction"] not in PREDICTIONS:
            raise OptimizerError(
                f"optimizer {self.name!r}: prediction must be one of {PREDICTIONS}, "
                f"got {self.params['prediction']!r}"
            )

    @property  # type: ignore[override]
    def prediction(self) -> str:  # the paper's anchor unless a cell asks for odometry
        """The ``"predicted"`` anchor asked of the tracking task (parameter ``prediction``)."""
        return str(self.params["prediction"])


@register("spsl")
class SPSL(Optimizer):
    """Single local PSO swarm around the previous estimate, in a wider box.

    Parameters (``defaults``): ``particles`` (5) and those of :class:`MPML` (inertia
    0.1, c1 = c2 = 2, sigma_frac 0.1, v_init_frac 0.1, v_max_frac 0.25).

    ``box_scale = 2``: with a single swarm and no prediction anchor it needs a search
    box twice the nominal per-frame motion box.
    """

    defaults: ClassVar[dict[str, Any]] = {"particles": 5, **_LOCAL_DEFAULTS}
    box_scale: ClassVar[float] = 2.0

    def solve(self, task: FrameTask) -> FrameResult:
        return run_local_swarms(self, task, [_anchor(task, "previous")], [self.params["particles"]])
