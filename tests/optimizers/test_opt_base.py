"""Tests of the optimizer contract (optimizers.base): checked_solve and bound helpers.

The broken optimizers below each violate one rule; checked_solve must catch every one
with a message naming the optimizer and the frame.
"""

from __future__ import annotations

import numpy as np
import pytest
from opt_testlib import HIGH, LOW, make_task, sphere

from stereoloc_gym.optimizers import (
    AskTellOptimizer,
    FrameResult,
    FrameTask,
    Optimizer,
    OptimizerError,
    checked_solve,
    clip_reverse,
    resample_out_of_box,
)
from stereoloc_gym.optimizers.base import require_budget, task_anchor


class ReturnsNaN(Optimizer):
    name = "returns_nan"

    def solve(self, task: FrameTask) -> FrameResult:
        task.cost(task.center[None, :])
        return FrameResult(x=np.full(task.dim, np.nan), cost=0.0, evaluations=1)


class ReturnsNaNCost(Optimizer):
    name = "returns_nan_cost"

    def solve(self, task: FrameTask) -> FrameResult:
        task.cost(task.center[None, :])
        return FrameResult(x=task.center, cost=float("nan"), evaluations=1)


class OutOfBox(Optimizer):
    name = "out_of_box"

    def solve(self, task: FrameTask) -> FrameResult:
        x = task.high + 1.0
        f = task.cost(x[None, :])
        return FrameResult(x=x, cost=float(f[0]), evaluations=1)


class OverBudget(Optimizer):
    name = "over_budget"

    def solve(self, task: FrameTask) -> FrameResult:
        for _ in range(task.budget + 1):
            task.cost(task.center[None, :])
        return FrameResult(x=task.center, cost=0.0, evaluations=task.budget)


class LiesAboutEvaluations(Optimizer):
    name = "liar"

    def solve(self, task: FrameTask) -> FrameResult:
        f = task.cost(np.repeat(task.center[None, :], 3, axis=0))
        return FrameResult(x=task.center, cost=float(f[0]), evaluations=1)


class AsksTooMany(AskTellOptimizer):
    name = "asks_too_many"

    def start(self, task: FrameTask) -> None:
        self.d = task.dim

    def ask(self, remaining: int) -> np.ndarray:
        return np.zeros((remaining + 1, self.d))

    def tell(self, x: np.ndarray, costs: np.ndarray) -> None:
        pass


@pytest.mark.parametrize(
    ("cls", "what"),
    [
        (ReturnsNaN, "non-finite or malformed estimate"),
        (ReturnsNaNCost, "non-finite cost"),
        (OutOfBox, "outside the search box"),
        (OverBudget, "exceed the budget"),
        (LiesAboutEvaluations, "reported 1 evaluations but spent 3"),
        (AsksTooMany, "ask() returned shape"),
    ],
)
def test_checked_solve_catches_broken_optimizers(cls: type[Optimizer], what: str) -> None:
    task = make_task(sphere, budget=10, frame=17)
    with pytest.raises(OptimizerError) as err:
        checked_solve(cls(np.random.default_rng(0)), task)
    msg = str(err.value)
    assert what in msg
    assert repr(cls.name) in msg and "frame 17" in msg


def test_checked_solve_refuses_non_finite_candidates() -> None:
    class AsksNaN(OverBudget):
        name = "asks_nan"

        def solve(self, task: FrameTask) -> FrameResult:
            task.cost(np.full((1, task.dim), np.nan))
            raise AssertionError("unreachable")

    with pytest.raises(OptimizerError, match=r"'asks_nan', frame 3: .*non-finite"):
        checked_solve(AsksNaN(np.random.default_rng(0)), make_task(sphere, 5, frame=3))


def test_unknown_parameter_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown parameter"):
        ReturnsNaN(np.random.default_rng(0), bogus=1)


def test_clip_reverse_and_resample() -> None:
    x = np.array([[-6.0, 0.0, 6.0]])
    v = np.array([[-1.0, 1.0, 1.0]])
    lo, hi = np.full(3, -5.0), np.full(3, 5.0)
    xc, vc = clip_reverse(x, v, lo, hi)
    np.testing.assert_array_equal(xc, [[-5.0, 0.0, 5.0]])
    np.testing.assert_array_equal(vc, [[1.0, 1.0, -1.0]])
    xr = resample_out_of_box(x, lo, hi, np.random.default_rng(0))
    assert xr[0, 1] == 0.0 and (np.abs(xr) <= 5.0).all()


def test_task_anchor_and_require_budget() -> None:
    task = make_task(sphere, 0, anchors={"previous": np.full(6, 9.0)})
    np.testing.assert_array_equal(task_anchor(task, "previous"), HIGH)
    np.testing.assert_array_equal(task_anchor(task, "predicted"), (LOW + HIGH) / 2)
    with pytest.raises(OptimizerError, match="budget 0"):
        require_budget(ReturnsNaN(np.random.default_rng(0)), task)


# ------------------------------------------- exceptions of third-party optimizer code


class RaisesInSolve(Optimizer):
    """A third-party optimizer (defined outside stereoloc_gym) with a bug in solve()."""

    name = "raises_in_solve"

    def solve(self, task: FrameTask) -> FrameResult:
        task.cost(task.center[None, :])
        return {}["missing"]  # KeyError


class RaisesInTell(AskTellOptimizer):
    name = "raises_in_tell"

    def start(self, task: FrameTask) -> None:
        self.task = task

    def ask(self, remaining: int) -> np.ndarray:
        return self.task.center[None, :]

    def tell(self, x: np.ndarray, costs: np.ndarray) -> None:
        raise ZeroDivisionError("tell went wrong")


class CallsCost(Optimizer):
    name = "calls_cost"

    def solve(self, task: FrameTask) -> FrameResult:
        f = task.cost(task.center[None, :])
        return FrameResult(x=task.center, cost=float(f[0]), evaluations=1)


def test_foreign_exceptions_become_optimizer_errors() -> None:
    with pytest.raises(OptimizerError) as err:
        checked_solve(RaisesInSolve(np.random.default_rng(0)), make_task(sphere, 5, frame=7))
    msg = str(err.value)
    assert msg.startswith("optimizer 'raises_in_solve' (")
    assert "RaisesInSolve), frame 7: solve() raised KeyError: 'missing'" in msg
    assert isinstance(err.value.__cause__, KeyError)  # kept for --debug

    with pytest.raises(OptimizerError, match=r"frame 2: tell\(\) raised ZeroDivisionError: tell"):
        checked_solve(RaisesInTell(np.random.default_rng(0)), make_task(sphere, 5, frame=2))


def test_the_costs_own_errors_pass_through() -> None:
    """A failure of the cost is not the optimizer's: it keeps its type (and traceback)."""

    def broken_cost(x: np.ndarray) -> np.ndarray:
        raise FloatingPointError("renderer fell over")

    with pytest.raises(FloatingPointError, match="renderer fell over"):
        checked_solve(CallsCost(np.random.default_rng(0)), make_task(broken_cost, 5))

class WidensBoxInPlace(Optimizer):
    """Widens the box it was handed, in place, then returns a point 4x the true box."""

    name = "widens_in_place"

    def solve(self, task: FrameTask) -> FrameResult:
        task.low *= 5
        task.high *= 5
        x = 0.8 * task.high  # 4x the true half-width: inside the widened box only
        f = task.cost(x[None, :])
        return FrameResult(x=x, cost=float(f[0]), evaluations=1)


class WidensBoxByRebinding(WidensBoxInPlace):
    """Replaces the task's box arrays with wider ones."""

    name = "widens_by_rebinding"

    def solve(self, task: FrameTask) -> FrameResult:
        task.low = task.low * 5
        task.high = task.high * 5
        x = 0.8 * task.high
        f = task.cost(x[None, :])
        return FrameResult(x=x, cost=float(f[0]), evaluations=1)


@pytest.mark.parametrize("cls", [WidensBoxInPlace, WidensBoxByRebinding])
def test_widening_the_box_does_not_let_an_outside_estimate_through(cls: type[Optimizer]) -> None:
    anchors = {"previous": np.zeros(6), "predicted": np.full(6, 0.5)}
    task = make_task(sphere, budget=10, frame=4, anchors=anchors)
    before = {"low": task.low.copy(), "high": task.high.copy(), "predicted": np.full(6, 0.5)}
    with pytest.raises(OptimizerError, match=rf"{cls.name!r}, frame 4: .*outside the search box"):
        checked_solve(cls(np.random.default_rng(0)), task)
    # the caller's task is untouched: its arrays never reached the optimizer
    np.testing.assert_array_equal(task.low, before["low"])
    np.testing.assert_array_equal(task.high, before["high"])
    np.testing.assert_array_equal(task.anchors["predicted"], before["predicted"])


def test_the_optimizer_gets_copies_of_the_task_arrays() -> None:
    seen: dict[str, np.ndarray] = {}

    class Records(Optimizer):
        name = "records"

        def solve(self, task: FrameTask) -> FrameResult:
            seen.update(low=task.low, high=task.high, motion=task.motion, **task.anchors)
            f = task.cost(task.center[None, :])
            return FrameResult(x=task.center, cost=float(f[0]), evaluations=1)

    task = make_task(sphere, budget=3, anchors={"predicted": np.ones(6)}, motion=np.ones(6))
    res = checked_solve(Records(np.random.default_rng(0)), task)
    assert res.evaluations == 1
    for key, mine in (("low", task.low), ("high", task.high), ("motion", task.motion),
                      ("predicted", task.anchors["predicted"])):  # fmt: skip
        np.testing.assert_array_equal(seen[key], mine)
        assert not np.shares_memory(seen[key], mine), key


class RaisesInReset(Optimizer):
    """A third-party optimizer whose reset() (called when the tracker re-initialises)
    fails."""

    name = "raises_in_reset"

    def reset(self) -> None:
        raise ValueError("reset went wrong")

    def solve(self, task: FrameTask) -> FrameResult:  # pragma: no cover - never reached
        raise AssertionError


def test_a_third_party_reset_failure_names_the_optimizer_and_frame():
    from stereoloc_gym.optimizers import checked_reset, make_optimizer

    with pytest.raises(OptimizerError) as err:
        checked_reset(RaisesInReset(np.random.default_rng(0)), frame=15)
    msg = str(err.value)
    assert "'raises_in_reset'" in msg and "RaisesInReset), frame 15: reset() raised" in msg
    assert isinstance(err.value.__cause__, ValueError)
    checked_reset(make_optimizer("pso", np.random.default_rng(0)), frame=15)  # built-in: fine
