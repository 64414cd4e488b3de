"""Adapters to external optimizer libraries: ``ng:<Name>`` (nevergrad) and ``cma``.

Both need the optional extra: ``pip install 'stereoloc-gym[ng]'``. They run as the
per-frame search at the frame's budget, never exceeding it, and report the best
*evaluated* candidate (a library's own recommendation, e.g. CMA's mean, is never
evaluated extra). Seeds are drawn from the optimizer's generator, so a seed gives
bit-identical results.

* ``ng:<Name>``: any optimizer of ``nevergrad.optimizers.registry`` (``ng:TwoPointsDE``,
  ``ng:CMA``, ``ng:NGOpt``...) on ``ng.p.Array(init=centre, lower=low, upper=high)``
  (nevergrad then sets the mutation scale to a sixth of the box width).
* ``cma``: CMA-ES of the ``cma`` package in the box normalised to the unit cube, with
  its ``bounds`` handling; the last generation is truncated to the budget left (its
  candidates are evaluated but not told). ``cma`` samples from numpy's global random
  state: the adapter seeds it and restores it afterwards.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.errors import MissingDependencyError
from stereoloc_gym.optimizers.base import (
    FloatArray,
    FrameResult,
    FrameTask,
    Optimizer,
    require_budget,
)
from stereoloc_gym.optimizers.registry import (
    UnknownOptimizerError,
    register,
    register_prefix,
)

_EXTRA_HINT = "install the optional extra: pip install 'stereoloc-gym[ng]'"


def _import(module: str, who: str) -> Any:
    try:
        return __import__(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"optimizer {who!r} needs the {module!r} package; {_EXTRA_HINT}"
        ) from exc


def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(1, 2**31 - 1))


class _Best:
    """Best evaluated candidate."""

    def __init__(self, dim: int) -> None:
        self.x, self.f = np.zeros(dim), np.inf

    def add(self, x: FloatArray, f: FloatArray) -> None:
        i = int(np.argmin(f))
        if f[i] < self.f:
            self.x, self.f = np.array(x[i], dtype=np.float64), float(f[i])


class NevergradOptimizer(Optimizer):
    """A nevergrad optimizer as a per-frame search; built by ``make_optimizer("ng:<Name>")``.

    Args:
        ng_name: name in ``nevergrad.optimizers.registry``.
        rng: seeds the parametrization's ``random_state`` once per frame.

    Parameters (``defaults``):
        num_workers: candidates asked (and evaluated as one batch) at a time (1).
    """

    defaults: ClassVar[dict[str, Any]] = {"num_workers": 1}
    library: ClassVar[str | None] = "nevergrad"

    def __init__(self, ng_name: str, rng: np.random.Generator, **params: Any) -> None:
        self.name = f"ng:{ng_name}"  # type: ignore[misc]
        super().__init__(rng, **params)
        self._ng = _import("nevergrad", self.name)
        if ng_name not in self._ng.optimizers.registry:
            close = sorted(n for n in self._ng.optimizers.registry if n.lower() == ng_name.lower())
            raise UnknownOptimizerError(
                f"unknown nevergrad optimizer {ng_name!r} in {self.name!r}"
                + (f"; did you mean {close[0]!r}?" if close else "")
                + " (see nevergrad.optimizers.registry)"
            )
        self.ng_name = ng_name

    def solve(self, task: FrameTask) -> FrameResult:
        require_budget(self, task)
        ng = self._ng
        low, high = np.asarray(task.low, float), np.asarray(task.high, float)
        workers = max(1, int(self.params["num_workers"]))
        param = ng.p.Array(init=np.asarray(task.center, float), lower=low, upper=high)
        param.random_state = np.random.RandomState(_seed(self.rng))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            opt = ng.optimizers.registry[self.ng_name](
                parametrization=param, budget=task.budget, num_workers=workers
            )
            best, used = _Best(task.dim), 0
            while used < task.budget:
                cands = [opt.ask() for _ in range(min(workers, task.budget - used))]
                x = np.clip(np.array([c.value for c in cands], dtype=np.float64), low, high)
                f = np.asarray(task.cost(x), dtype=np.float64)
                used += len(x)
                best.add(x, f)
                for c, fi in zip(cands, f, strict=True):
                    opt.tell(c, float(fi))
        return FrameResult(x=best.x, cost=best.f, evaluations=used)


@register("cma")
class CMAES(Optimizer):
    """CMA-ES (``cma`` package) in the unit-normalised box; see the module docstring.

    Parameters (``defaults``):
        popsize: population; None = cma's default ``4 + 3 ln d`` (9 for d = 6).
        sigma0: initial step in the unit-normalised box (0.25).
    """

    defaults: ClassVar[dict[str, Any]] = {"popsize": None, "sigma0": 0.25}
    box_scale: ClassVar[float] = 4.0
    library: ClassVar[str | None] = "cma"

    def __init__(self, rng: np.random.Generator, **params: Any) -> None:
        super().__init__(rng, **params)
        self._cma = _import("cma", self.name or "cma")

    def solve(self, task: FrameTask) -> FrameResult:
        require_budget(self, task)
        low, high = np.asarray(task.low, float), np.asarray(task.high, float)
        width = high - low
        opts: dict[str, Any] = {
            "bounds": [0.0, 1.0],
            "seed": _seed(self.rng),
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
            "maxfevals": task.budget,
            "tolfun": 0,
            "tolx": 0,
            "tolfunhist": 0,
            "tolstagnation": int(1e9),
        }
        if self.params["popsize"] is not None:
            opts["popsize"] = int(self.params["popsize"])
        saved = np.random.get_state()  # noqa: NPY002 - cma uses the global state
        best, used = _Best(task.dim), 0
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                es = self._cma.CMAEvolutionStrategy(
                    list((np.asarray(task.center) - low) / width), self.params["sigma0"], opts
                )
                while used < task.budget:
                    u = np.asarray(es.ask(), dtype=np.float64)
                    take = min(len(u), task.budget - used)
                    x = np.clip(low + width * u[:take], low, high)
                    f = np.asarray(task.cost(x), dtype=np.float64)
                    used += take
                    best.add(x, f)
                    if take < len(u):
                        break
                    es.tell(list(u), list(f))
        finally:
            np.random.set_state(saved)  # noqa: NPY002
        return FrameResult(x=best.x, cost=best.f, evaluations=used)


register_prefix("ng", NevergradOptimizer)
