"""The optimizer protocol: ask/tell over a box in R^d, plus a per-frame entry point.

Optimizers know nothing of poses. A tracking step hands one a :class:`FrameTask`: a
batched cost over a box in R^d (a d-vector is a small perturbation of the frame's
centre pose; :mod:`stereoloc_gym.core.geometry` ``perturb``), named anchor points (the
previous estimate, the constant-velocity prediction), the motion predicted by
odometry, and a budget of cost evaluations. The optimizer returns a
:class:`FrameResult`. Budgets are counted in evaluations; exceeding one is an error.

Two ways to implement an optimizer:

* subclass :class:`AskTellOptimizer` and write ``_ask``/``_tell`` (nevergrad's shape);
  :meth:`Optimizer.solve` then drives the loop until the budget is spent;
* or override :meth:`Optimizer.solve` directly (particle filters, multi-swarm).
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError, StereoLocError

FloatArray = NDArray[np.float64]


class OptimizerError(StereoLocError, RuntimeError):
    """An optimizer misbehaved (NaN, out of the box, over budget); names it and the frame."""


@dataclass
class FrameTask:
    """One frame's search problem as an optimizer sees it.

    Attributes:
        cost: batched objective ``(N, d) -> (N,)``; lower is better. Each row costs one
            evaluation; the task refuses batches that exceed the budget.
        low, high: ``(d,)`` search box (for poses: metres and radians).
        budget: evaluations allowed this frame.
        anchors: named ``(d,)`` points inside the box, e.g. ``"previous"`` (the last
            estimate) and ``"predicted"`` (constant-velocity prediction).
        motion: ``(d,)`` displacement since the previous frame predicted by odometry,
            in this frame's coordinates (particle filters propagate with it).
        motion_sigma: ``(d,)`` 1-sigma of the process noise per step.
        frame: frame index, for error messages.
        reinitialized: True on the first frame and after the tracker was re-initialised
            (stateful optimizers drop their state).
        to_pose, from_pose: map d-vectors to ``(N, 4, 4)`` poses and back, so that a
            stateful optimizer can carry particles across frames (``None`` for
            analytic test functions).
    """

    cost: Callable[[FloatArray], FloatArray]
    low: FloatArray
    high: FloatArray
    budget: int
    anchors: dict[str, FloatArray] = field(default_factory=dict)
    motion: FloatArray | None = None
    motion_sigma: FloatArray | None = None
    frame: int = 0
    reinitialized: bool = True
    to_pose: Callable[[FloatArray], FloatArray] | None = None
    from_pose: Callable[[FloatArray], FloatArray] | None = None

    @property
    def dim(self) -> int:
        return int(np.asarray(self.low).shape[0])

    @property
    def center(self) -> FloatArray:
        return (np.asarray(self.low) + np.asarray(self.high)) / 2.0


@dataclass(frozen=True)
class FrameResult:
    """What an optimizer returns for a frame.

    Attributes:
        x: ``(d,)`` recommended point (inside the box).
        cost: its cost.
        evaluations: cost evaluations spent.
        extra: optimizer-specific diagnostics (JSON-friendly).
    """

    x: FloatArray
    cost: float
    evaluations: int
    extra: dict[str, Any] = field(default_factory=dict)


#: The ``"predicted"`` anchors a tracking task can give (see ``Optimizer.prediction``).
PREDICTIONS: tuple[str, ...] = ("odometry", "constant_velocity")


class Optimizer(abc.ABC):
    """Base class of every registered optimizer.

    Args:
        rng: the only source of randomness.
        **params: the optimizer's parameters (see each class's ``defaults``).

    Class attributes:
        name: registry name.
        defaults: default parameters; unknown parameters are refused.
        box_scale: how much wider than the nominal per-frame motion box the tracking
            task should make the search box for this optimizer (local swarms 1-2,
            global searches wider); analytic tasks ignore it.
        library: the external library an adapter runs (``"nevergrad"``, ``"cma"``), else
            ``None``; :func:`checked_solve` reports that library's exceptions as
            :class:`OptimizerError`.
        prediction: the ``"predicted"`` anchor this optimizer asks the tracking task
            for (``"constant_velocity"`` or ``"odometry"``); ``None``: the scenario's
            ``tracker.prediction``.
    """

    name: ClassVar[str] = ""
    defaults: ClassVar[dict[str, Any]] = {}
    box_scale: ClassVar[float] = 1.0
    library: ClassVar[str | None] = None
    prediction: ClassVar[str | None] = None

    def __init__(self, rng: np.random.Generator, **params: Any) -> None:
        unknown = set(params) - set(self.defaults)
        if unknown:
            raise InvalidValueError(
                f"optimizer {self.name!r}: unknown parameter(s) {sorted(unknown)}; "
                f"known: {sorted(self.defaults)}"
            )
        self.rng = rng
        self.params: dict[str, Any] = {**self.defaults, **params}

    def reset(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Forget state carried across frames (called on re-initialisation)."""

    @abc.abstractmethod
    def solve(self, task: FrameTask) -> FrameResult:
        """Search one frame within ``task.budget`` evaluations."""


class AskTellOptimizer(Optimizer):
    """An optimizer written as ask/tell; :meth:`solve` runs the loop.

    Subclasses implement :meth:`start` (set up for a task), :meth:`ask` (next batch,
    ``(n, d)``, never more rows than ``remaining``) and :meth:`tell`.
    """

    @abc.abstractmethod
    def start(self, task: FrameTask) -> None:
        """Prepare a new search on ``task``."""

    @abc.abstractmethod
    def ask(self, remaining: int) -> FloatArray:
        """Next candidates, ``(n, d)`` with ``1 <= n <= remaining``."""

    @abc.abstractmethod
    def tell(self, x: FloatArray, costs: FloatArray) -> None:
        """Costs ``(n,)`` of the candidates ``x`` ``(n, d)`` last asked."""

    def recommend(self) -> tuple[FloatArray, float]:
        """Best point seen and its cost."""
        return self._best_x.copy(), float(self._best_f)

    def _record(self, x: FloatArray, costs: FloatArray) -> None:
        i = int(np.argmin(costs))
        if costs[i] < getattr(self, "_best_f", np.inf):
            self._best_f = float(costs[i])
            self._best_x = np.array(x[i], dtype=np.float64)

    def solve(self, task: FrameTask) -> FrameResult:
        self._best_f = np.inf
        self._best_x = task.center.copy()
        self.start(task)
        used = 0
        while used < task.budget:
            x = np.asarray(self.ask(task.budget - used), dtype=np.float64)
            if x.ndim != 2 or x.shape[1] != task.dim or not 1 <= len(x) <= task.budget - used:
                raise OptimizerError(
                    f"optimizer {self.name!r}, frame {task.frame}: ask() returned shape "
                    f"{x.shape}, expected (n, {task.dim}) with 1 <= n <= {task.budget - used}"
                )
            f = np.asarray(task.cost(x), dtype=np.float64)
            used += len(x)
            self._record(x, f)
            self.tell(x, f)
        bx, bf = self.recommend()
        return FrameResult(x=bx, cost=bf, evaluations=used)


def clip_reverse(
    x: FloatArray, v: FloatArray, low: FloatArray, high: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """PSO bound handling: clamp to the box and reverse the velocity components that hit it."""
    out = (x < low) | (x > high)
    return np.clip(x, low, high), np.where(out, -v, v)


def resample_out_of_box(
    x: FloatArray, low: FloatArray, high: FloatArray, rng: np.random.Generator
) -> FloatArray:
    """GA/SA bound handling: coordinates outside the box are redrawn uniformly inside it."""
    out = (x < low) | (x > high)
    if not out.any():
        return x
    fresh = rng.uniform(np.broadcast_to(low, x.shape), np.broadcast_to(high, x.shape))
    return np.where(out, fresh, x)


def _is_foreign(optimizer: Optimizer) -> bool:
    """True for optimizers whose code is not stereoloc-gym's: plugins, classes registered
    by the user, and the adapters that run an external library (``library`` set)."""
    if type(optimizer).library is not None:
        return True
    return not type(optimizer).__module__.startswith("stereoloc_gym.")


_PROTOCOL = frozenset({"solve", "start", "ask", "tell", "recommend"})
"""Methods of the optimizer protocol, for naming the one an exception came from."""


def _failing_method(optimizer: Optimizer, exc: BaseException) -> str:
    """``"ask()"``, ``"tell()"``, ... : the innermost method of ``optimizer`` that ``exc``
    went through (``"solve()"`` when none is found)."""
    name = "solve"
    tb = exc.__traceback__
    while tb is not None:
        frame = tb.tb_frame
        if frame.f_code.co_name in _PROTOCOL and frame.f_locals.get("self") is optimizer:
            name = frame.f_code.co_name
        tb = tb.tb_next
    return f"{name}()"


def _foreign_error(optimizer: Optimizer, frame: int, where: str, exc: Exception) -> OptimizerError:
    """The :class:`OptimizerError` that stands for ``exc``, raised in a third-party
    optimizer's ``where`` (``"tell()"``, ``"nevergrad"``, ...) at ``frame``."""
    cls = type(optimizer)
    return OptimizerError(
        f"optimizer {optimizer.name!r} ({cls.__module__}.{cls.__qualname__}), frame "
        f"{frame}: {where} raised {type(exc).__name__}: {exc}"
    )


def _copy(a: Any) -> Any:
    """A copy of an array that shares no memory with it (``None`` stays ``None``)."""
    return None if a is None else np.array(a, copy=True)


def checked_solve(optimizer: Optimizer, task: FrameTask) -> FrameResult:
    """Run ``optimizer.solve(task)`` with the budget enforced and the result checked.

    The optimizer gets a copy of the task: its arrays (``low``, ``high``, the
    anchors, ``motion``, ``motion_sigma``) are copies, and its cost is wrapped so
    that a batch exceeding the budget raises before it is evaluated. The result must
    be finite, inside the box as it was handed over (checked against a snapshot of
    the caller's box that the optimizer never sees: widening ``task.low`` /
    ``task.high`` in place or rebinding them does not widen it), and report the
    evaluations actually spent.

    An exception raised inside a third-party optimizer's ``solve`` (or the ``ask``/``tell``
    it drives), or inside the library an adapter runs (nevergrad, cma), comes out as
    :class:`OptimizerError` naming the optimizer, its class and the frame, with the
    original as ``__cause__``. Errors raised by the task's cost, errors of
    stereoloc-gym's own (:class:`~stereoloc_gym.errors.StereoLocError`) and exceptions
    of the built-in optimizers (bugs) pass through unchanged.

    Args:
        optimizer: the optimizer.
        task: the frame's task (not modified; its arrays never reach the optimizer).

    Returns:
        The optimizer's :class:`FrameResult`.

    Raises:
        OptimizerError: naming the optimizer and the frame.
    """
    who = f"optimizer {optimizer.name!r}, frame {task.frame}"
    dim = task.dim
    box_low = np.array(task.low, dtype=np.float64)
    box_high = np.array(task.high, dtype=np.float64)
    budget = int(task.budget)
    spent = 0
    inner = task.cost
    cost_failure: BaseException | None = None

    def counted(x: FloatArray) -> FloatArray:
        nonlocal spent, cost_failure
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != dim:
            raise OptimizerError(f"{who}: cost() called with shape {x.shape}, expected (n, {dim})")
        if spent + len(x) > budget:
            raise OptimizerError(
                f"{who}: {spent} + {len(x)} evaluations exceed the budget of {budget}"
            )
        if not np.isfinite(x).all():
            raise OptimizerError(f"{who}: cost() called with non-finite candidates")
        spent += len(x)
        try:
            return np.asarray(inner(x), dtype=np.float64)
        except BaseException as exc:  # the cost's own failure is not the optimizer's
            cost_failure = exc
            raise

    wrapped = FrameTask(
        **{
            **task.__dict__,
            "cost": counted,
            "low": _copy(task.low),
            "high": _copy(task.high),
            "anchors": {k: _copy(v) for k, v in task.anchors.items()},
            "motion": _copy(task.motion),
            "motion_sigma": _copy(task.motion_sigma),
        }
    )
    try:
        res = optimizer.solve(wrapped)
    except StereoLocError:
        raise
    except Exception as exc:
        if exc is cost_failure or not _is_foreign(optimizer):
            raise
        where = type(optimizer).library or _failing_method(optimizer, exc)
        raise _foreign_error(optimizer, task.frame, where, exc) from exc
    x = np.asarray(res.x, dtype=np.float64)
    if x.shape != (dim,) or not np.isfinite(x).all():
        raise OptimizerError(f"{who}: returned a non-finite or malformed estimate {res.x!r}")
    if not np.isfinite(res.cost):
        raise OptimizerError(f"{who}: returned a non-finite cost {res.cost!r}")
    tol = 1e-9 * np.maximum(1.0, np.abs(box_high - box_low))
    if ((x < box_low - tol) | (x > box_high + tol)).any():
        raise OptimizerError(
            f"{who}: returned an estimate outside the search box: {x} (box {box_low} .. "
            f"{box_high})"
        )
    if res.evaluations != spent:
        raise OptimizerError(
            f"{who}: reported {res.evaluations} evaluations but spent {spent}"
        )
    return res


def checked_reset(optimizer: Optimizer, frame: int) -> None:
    """Call ``optimizer.reset()`` (a tracker re-initialised at ``frame``).

    As in :func:`checked_solve`, an exception raised inside a third-party optimizer
    comes out as :class:`OptimizerError` naming it, its class and the frame, with the
    original as ``__cause__``; the built-in optimizers' exceptions pass through.

    Raises:
        OptimizerError: naming the optimizer and the frame.
    """
    try:
        optimizer.reset()
    except StereoLocError:
        raise
    except Exception as exc:
        if not _is_foreign(optimizer):
            raise
        raise _foreign_error(optimizer, frame, "reset()", exc) from exc


def task_anchor(task: FrameTask, *keys: str) -> FloatArray:
    """The first of ``task.anchors[key]`` present (clipped into the box), else the centre."""
    for key in keys:
        if key in task.anchors and task.anchors[key] is not None:
            a = np.asarray(task.anchors[key], dtype=np.float64)
            return np.clip(a, task.low, task.high)
    return np.asarray(task.center, dtype=np.float64).copy()


def require_budget(optimizer: Optimizer, task: FrameTask, minimum: int = 1) -> None:
    """Refuse a frame whose budget cannot buy an evaluated estimate.

    Raises:
        OptimizerError: naming the optimizer and the frame.
    """
    if task.budget < minimum:
        raise OptimizerError(
            f"optimizer {optimizer.name!r}, frame {task.frame}: budget {task.budget} "
            f"is below the minimum of {minimum} evaluation(s)"
        )
