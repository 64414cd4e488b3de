"""The tracker registry and protocol: names, services, plugins, and the env and CLI
running a whole-approach tracker by name."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import stereoloc_gym  # noqa: F401
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.errors import InvalidValueError, ServiceUnavailableError
from stereoloc_gym.optimizers.registry import UnknownOptimizerError
from stereoloc_gym.trackers import (
    TrackOutput,
    UnknownTrackerError,
    WholeTracker,
    available_trackers,
    make_tracker,
    register_tracker,
    unregister_tracker,
)
from stereoloc_gym.trackers import registry as reg

PLUGIN_PKG = Path(__file__).parent / "plugin_pkg"
FRAMES = 9  # 5 bootstrap frames, then 4 tracked


class LateralSweep(WholeTracker):
    """Odometry prediction, then the depth cost over three lateral offsets."""

    name = "lateral_sweep"
    requires = frozenset({"images", "virtual_view"})
    defaults = {"step_m": 0.3}
    counts_evaluations = True

    def reset(self, context):
        self.resets = getattr(self, "resets", 0) + 1
        self.view_shape = context.services.virtual_view(np.eye(4)).color.shape

    def track(self, problem, initialize):
        pred = self.odometry_prediction(problem)
        s = self.params["step_m"]
        cands = np.array([perturb(pred, [0, d, 0, 0, 0, 0]) for d in (-s, 0.0, s)])
        best = int(np.argmin(problem.cost(cands)))
        return TrackOutput(
            cands[best], {"best": best, "image_mean": float(problem.left_image.mean())}
        )


class NeedsLaser(WholeTracker):
    name = "needs_laser"
    requires = frozenset({"laser"})

    def track(self, problem, initialize):
        return TrackOutput(self.odometry_prediction(problem))


@pytest.fixture
def registered():
    register_tracker("lateral_sweep", LateralSweep)
    register_tracker("needs_laser", NeedsLaser)
    yield
    unregister_tracker("lateral_sweep")
    unregister_tracker("needs_laser")


def test_names_are_checked() -> None:
    assert {"dead_reckoning", "gnss_kf"} <= set(available_trackers())
    with pytest.raises(InvalidValueError, match="malformed tracker name"):
        register_tracker("Bad-Name", LateralSweep)
    with pytest.raises(InvalidValueError, match="is an optimizer's name"):
        register_tracker("mpml", LateralSweep)
    with pytest.raises(InvalidValueError, match="duplicate tracker name 'dead_reckoning'"):
        register_tracker("dead_reckoning", LateralSweep)
    with pytest.raises(UnknownTrackerError, match="unknown tracker 'nope'.*dead_reckoning.*mpml"):
        reg.check_tracker_name("nope")
    assert issubclass(UnknownTrackerError, UnknownOptimizerError)


@pytest.mark.slow
def test_whole_tracker_runs_by_name_through_the_env_and_run_episode(registered) -> None:
    env = gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid",
                   tracker="lateral_sweep", tracker_params={"step_m": 0.2},
                   episode_frames=FRAMES)  # fmt: skip
    try:
        env.reset(seed=3)
        infos = [env.step(np.array([0.5, 1.0]))[4] for _ in range(FRAMES)]
    finally:
        env.close()
    tracked = [i for i in infos if i["mode"] == "track"]
    assert len(tracked) == FRAMES - 5
    assert all(i["evaluations"] == 3 and i["tracker_info"]["best"] in (0, 1, 2) for i in tracked)
    assert all(i["tracker_info"]["image_mean"] > 0 for i in tracked)
    res = run_episode(scenario="urban_grid", tracker="lateral_sweep", seed=3,
                      tracker_params={"step_m": 0.2}, episode_frames=FRAMES)  # fmt: skip
    assert res.optimizer == "lateral_sweep" and res.counts_evaluations
    errs = [r.translation_m for r in res.records]
    assert errs == [i["errors"]["translation_m"] for i in infos]  # same seed, same run
    assert res.evaluations_per_frame == 3.0


def test_a_missing_service_fails_at_construction(registered) -> None:
    msg = r"'needs_laser' needs the 'laser'.*'kitti06_clip'"
    with pytest.raises(ServiceUnavailableError, match=msg):  # a real log has no laser
        gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="kitti06_clip", tracker="needs_laser")
    with pytest.raises(InvalidValueError, match=r"'lateral_sweep': unknown parameters \['size'\]"):
        gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid",
                 tracker="lateral_sweep", tracker_params={"size": 1})  # fmt: skip
    with pytest.raises(InvalidValueError, match="not both"):
        run_episode(scenario="urban_grid", tracker="dead_reckoning", optimizer="pf")


def test_optimizer_names_are_the_depth_tracker() -> None:
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=FRAMES)
    try:
        env.reset(seed=0)
        ctx = env.unwrapped.tracker_context()
        t = make_tracker("pf", ctx, np.random.default_rng(0))
        assert t.optimizer_name == "pf" and t.optimizer.name == "pf"
        assert type(make_tracker("dead_reckoning", ctx, np.random.default_rng(0))).__name__ == (
            "DeadReckoningTracker"
        )
    finally:
        env.close()


@pytest.fixture
def installed_tracker_plugin(tmp_path, monkeypatch):
    """``tests/trackers/plugin_pkg`` pip-installed into a scratch ``--target``."""
    import setuptools

    major, minor = (int(p) for p in setuptools.__version__.split(".")[:2])
    if (major, minor) < (70, 1) and importlib.util.find_spec("wheel") is None:
        pytest.skip("building the plugin needs the 'wheel' package (or setuptools >= 70.1)")
    src = tmp_path / "src"
    shutil.copytree(PLUGIN_PKG, src)
    target = tmp_path / "site"
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
           "--no-index", "-q", "--target", str(target), str(src)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        pytest.fail(f"pip install of the plugin failed:\n{proc.stdout}\n{proc.stderr}")
    monkeypatch.syspath_prepend(str(target))
    reg.refresh_plugins()
    yield target
    monkeypatch.undo()
    reg.refresh_plugins()
    sys.modules.pop("my_whole_tracker", None)


@pytest.mark.slow
def test_an_installed_plugin_runs_by_name_in_gym_make_and_the_cli(installed_tracker_plugin) -> None:
    assert {"odometry_cost", "broken_whole"} <= set(available_trackers())
    env = gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid",
                   tracker="odometry_cost", episode_frames=FRAMES)  # fmt: skip
    try:
        env.reset(seed=1)
        infos = [env.step(np.array([0.5, 1.0]))[4] for _ in range(FRAMES)]
    finally:
        env.close()
    assert [i["evaluations"] for i in infos if i["mode"] == "track"] == [5] * (FRAMES - 5)
    with pytest.raises(reg.TrackerPluginError, match=r"broken_whole.*'my-whole-tracker' 0\.2\.0"):
        gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid", tracker="broken_whole")
    env_vars = {**os.environ, "PYTHONPATH": str(installed_tracker_plugin)}
    out = subprocess.run(
        [sys.executable, "-m", "stereoloc_gym.cli", "episode", "--scenario", "urban_grid",
         "--tracker", "odometry_cost", "--frames", str(FRAMES), "--seed", "1", "--json"],
        capture_output=True, text=True, timeout=600, env=env_vars,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["optimizer"] == "odometry_cost" and d["evaluations_per_frame"] == 5.0
    assert d["mean_translation_m"] == pytest.approx(
        np.mean([i["errors"]["translation_m"] for i in infos]), abs=1e-12
    )


def test_a_tracker_mapping_is_still_the_scenario_override() -> None:
    """``tracker={...}`` keeps meaning the scenario's [tracker] section (an override)."""
    env = gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid",
                   tracker={"budget": 17}, optimizer="pf")  # fmt: skip
    try:
        assert env.unwrapped.tracker_config.budget == 17
        assert env.unwrapped.optimizer_name == "pf"
    finally:
        env.close()
