"""Tests of the optimizer registry (optimizers.registry): names, lookups, plugins."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from opt_testlib import BUILTINS, OPTIMUM, make_task, sphere

from stereoloc_gym.optimizers import (
    FrameResult,
    FrameTask,
    Optimizer,
    OptimizerError,
    PluginLoadError,
    UnknownOptimizerError,
    available,
    checked_solve,
    make_optimizer,
    refresh_plugins,
    register,
)
from stereoloc_gym.optimizers import registry as reg


class _Dummy(Optimizer):
    def solve(self, task: FrameTask) -> FrameResult:
        f = task.cost(task.center[None, :])
        return FrameResult(x=task.center, cost=float(f[0]), evaluations=1)


@pytest.fixture
def scratch_name():
    """A registry name removed again after the test."""
    name = "test_scratch_opt"
    yield name
    reg.unregister(name)


def test_builtins_are_available() -> None:
    names = available()
    assert set(BUILTINS) | {"cma"} <= set(names)
    assert names == sorted(names)
    assert "ng" in reg.prefixes()
    for name in BUILTINS:
        opt = make_optimizer(name, np.random.default_rng(0))
        assert isinstance(opt, Optimizer) and opt.name == name
        assert isinstance(opt.box_scale, float)


def test_register_decorator_and_duplicates(scratch_name: str) -> None:
    @register(scratch_name)
    class Mine(_Dummy):
        defaults = {"k": 1}

    assert Mine.name == scratch_name and scratch_name in available()
    opt = make_optimizer(scratch_name, np.random.default_rng(0), k=2)
    assert isinstance(opt, Mine) and opt.params == {"k": 2}
    with pytest.raises(ValueError, match="duplicate") as err:
        register(scratch_name, _Dummy)
    assert "Mine" in str(err.value) and "_Dummy" in str(err.value)  # names both
    with pytest.raises(ValueError, match="duplicate"):
        register("pso", _Dummy)


def test_register_factory(scratch_name: str) -> None:
    register(scratch_name, lambda rng, **p: _Dummy(rng, **p))
    assert make_optimizer(scratch_name, np.random.default_rng(0)).name == scratch_name


@pytest.mark.parametrize("bad", ["PSO", "1pso", "my-opt", "", "a b", "ng:TwoPointsDE", 3])
def test_malformed_names_are_refused(bad: object) -> None:
    with pytest.raises(ValueError):
        register(bad, _Dummy)  # type: ignore[arg-type]


def test_unknown_name_lists_available() -> None:
    with pytest.raises(UnknownOptimizerError) as err:
        make_optimizer("no_such_opt", np.random.default_rng(0))
    assert isinstance(err.value, KeyError) and isinstance(err.value, ValueError)
    msg = str(err.value)
    assert "no_such_opt" in msg and all(n in msg for n in BUILTINS) and "ng:<Name>" in msg


def test_rng_must_be_a_generator() -> None:
    with pytest.raises(TypeError, match="Generator"):
        make_optimizer("pso", 0)  # type: ignore[arg-type]


@pytest.fixture
def fake_plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A hand-written dist-info with good and broken entry points on ``sys.path``."""
    dist = tmp_path / "fake_plugins-0.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-plugins\nVersion: 0.3\n")
    (dist / "entry_points.txt").write_text(
        textwrap.dedent(
            """\
            [stereoloc_gym.optimizers]
            fake_good = fake_plugin_mod:Good
            fake_missing_module = no_such_module_xyz:Thing
            fake_not_an_optimizer = json:JSONDecoder
            Bad-Name = fake_plugin_mod:Good
            pso = fake_plugin_mod:Good
            """
        )
    )
    (tmp_path / "fake_plugin_mod.py").write_text(
        "from stereoloc_gym.optimizers.base import FrameResult, Optimizer\n"
        "class Good(Optimizer):\n"
        "    def solve(self, task):\n"
        "        f = task.cost(task.center[None, :])\n"
        "        return FrameResult(x=task.center, cost=float(f[0]), evaluations=1)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    refresh_plugins()
    yield tmp_path
    refresh_plugins()
    sys.modules.pop("fake_plugin_mod", None)


def test_entry_point_plugins_and_broken_ones(fake_plugins: Path) -> None:
    with pytest.warns(UserWarning) as caught:
        names = available()
    warned = " ".join(str(w.message) for w in caught)
    assert "Bad-Name" in warned and "malformed" in warned
    assert "'pso'" in warned and "duplicate" in warned  # cannot shadow a built-in
    assert {"fake_good", "fake_missing_module", "fake_not_an_optimizer"} <= set(names)
    assert "Bad-Name" not in names
    assert make_optimizer("pso", np.random.default_rng(0)).__class__.__name__ == "PSO"

    opt = make_optimizer("fake_good", np.random.default_rng(0))
    assert opt.name == "fake_good"
    assert checked_solve(opt, make_task(sphere, 3)).evaluations == 1
    for name, why in [
        ("fake_missing_module", "ModuleNotFoundError"),
        ("fake_not_an_optimizer", "not an Optimizer subclass"),
    ]:
        with pytest.raises(PluginLoadError) as err:
            make_optimizer(name, np.random.default_rng(0))
        msg = str(err.value)
        assert name in msg and "'fake-plugins' 0.3" in msg and why in msg
    assert isinstance(make_optimizer("ga", np.random.default_rng(0)), Optimizer)  # still fine


def test_pip_installed_plugin(installed_plugin: Path) -> None:
    """The tests/optimizers/plugin_pkg package, pip-installed into a scratch --target."""
    assert {"my_tracker", "broken_tracker"} <= set(available())
    rng = np.random.default_rng(0)
    opt = make_optimizer("my_tracker", rng, sigma_frac=0.05)
    task = make_task(sphere, 100, anchors={"previous": OPTIMUM + 0.1})
    res = checked_solve(opt, task)
    assert res.evaluations == 100 and res.cost < 0.5  # uniform random: ~7
    with pytest.raises(PluginLoadError, match=r"broken_tracker.*'my-tracker' 0\.1\.0"):
        make_optimizer("broken_tracker", rng)


def test_a_foreign_factory_that_raises_is_named(scratch_name: str) -> None:
    def factory(rng: np.random.Generator, **params: object) -> Optimizer:
        raise RuntimeError("no licence server")

    register(scratch_name, factory)
    with pytest.raises(OptimizerError) as err:
        make_optimizer(scratch_name, np.random.default_rng(0))
    msg = str(err.value)
    assert f"optimizer {scratch_name!r} (" in msg and "factory" in msg
    assert "could not be built: RuntimeError: no licence server" in msg
    assert isinstance(err.value.__cause__, RuntimeError)
    with pytest.raises(ValueError, match="unknown parameter"):  # built-ins: unchanged
        make_optimizer("pso", np.random.default_rng(0), swarm=3)


def test_unknown_family_member_is_an_unknown_optimizer() -> None:
    pytest.importorskip("nevergrad")
    with pytest.raises(UnknownOptimizerError, match="unknown nevergrad optimizer 'NoSuchOpt'"):
        make_optimizer("ng:NoSuchOpt", np.random.default_rng(0))
