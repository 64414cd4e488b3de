"""StereoLocTrack-v0: API conformance, determinism, misbehaving and plug-in optimizers."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from stereoloc_gym._registration import ENV_IDS
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.envs.track import StereoLocTrackEnv
from stereoloc_gym.optimizers import FrameResult, FrameTask, Optimizer, OptimizerError, register
from stereoloc_gym.optimizers import registry as reg

TRACK = "stereoloc_gym:StereoLocTrack-v0"
FAST = dict(scenario="urban_grid", stereo__mode="noise_model", tracker__budget=10)
GNSS_OFF = {"outages": {"intervals_s": [[0.5, 100.0]]}}
PLUGIN_PKG = Path(__file__).parents[1] / "optimizers" / "plugin_pkg"


def test_registered():
    assert ENV_IDS["StereoLocTrack-v0"] == "stereoloc_gym.envs.track:StereoLocTrackEnv"
    assert "StereoLocTrack-v0" in gym.registry


def test_check_env_passes_without_warnings(make_env):
    env = make_env(TRACK, episode_frames=6, **FAST)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def _rollout(env, seed, action=(0.5, 1.0)):
    obs, info = env.reset(seed=seed)
    infos, obss = [], [obs]
    while True:
        obs, r, term, trunc, info = env.step(np.array(action))
        assert env.observation_space.contains(obs)
        infos.append(info)
        obss.append(obs)
        if term or trunc:
            return obss, infos


def test_same_seed_same_result_and_equals_run_episode(make_env):
    kw = dict(episode_frames=8, **FAST, **GNSS_OFF)
    a_obs, a = _rollout(make_env(TRACK, optimizer="pf", **kw), 3)
    b_obs, b = _rollout(make_env(TRACK, optimizer="pf", **kw), 3)
    ea, eb = np.array([i["estimate"] for i in a]), np.array([i["estimate"] for i in b])
    assert np.array_equal(ea, eb)
    assert [i["errors"] for i in a] == [i["errors"] for i in b]
    for oa, ob in zip(a_obs, b_obs, strict=True):
        assert np.array_equal(oa["estimate"], ob["estimate"]) and oa["mode"] == ob["mode"]
    assert [i["mode"] for i in a] == ["bootstrap"] * 5 + ["track"] * 3
    assert [i["reinitialized"] for i in a] == [False] * 5 + [True, False, False]
    assert [i["evaluations"] for i in a] == [0] * 5 + [10] * 3
    assert a_obs[0]["mode"] == 0 and a_obs[1]["mode"] == 1 and a_obs[-1]["mode"] == 2
    ref = run_episode(scenario="urban_grid", optimizer="pf", seed=3, episode_frames=8,
                      stereo__mode="noise_model", tracker__budget=10, **GNSS_OFF)  # fmt: skip
    assert np.array_equal(ref.estimates, ea)  # the env composes the same loop
    assert not ref.summary.diverged
    _, c = _rollout(make_env(TRACK, optimizer="pf", **kw), 4)
    assert not np.array_equal(ea, np.array([i["estimate"] for i in c]))


def test_action_scales_box_and_budget(make_env):
    env = make_env(TRACK, episode_frames=7, **FAST, **GNSS_OFF)
    u = env.unwrapped
    assert u.decode_action(np.array([0.5, 1.0])) == (1.0, 10)
    assert u.decode_action(np.array([0.0, 0.0])) == (0.25, 5)
    assert u.decode_action(np.array([1.0, 0.7])) == (4.0, 7)
    with pytest.raises(ValueError, match="action"):
        u.decode_action(np.array([np.nan, 0.5]))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.0, 0.0]))  # bootstrap: ignored
    _, _, _, _, info = env.step(np.array([1.0, 0.6]))
    assert info["mode"] == "track" and info["budget"] == 6 and info["evaluations"] <= 6
    assert info["search_ms"] > 0 and np.isfinite(info["cost"])


class _Bad(Optimizer):
    """Misbehaves on purpose: ``how`` in {"nan", "out", "over", "widen"} ("widen": makes
    its box 5x wider in place and returns a point at 4x the true box)."""

    defaults = {"how": "nan"}

    def solve(self, task: FrameTask) -> FrameResult:
        how = self.params["how"]
        if how == "over":
            task.cost(np.zeros((task.budget + 1, task.dim)))
        if how == "widen":
            task.low *= 5
            task.high *= 5
        f = task.cost(np.zeros((1, task.dim)))
        if how == "nan":
            x = np.full(task.dim, np.nan)
        else:
            x = task.high * (0.8 if how == "widen" else 2.0)
        return FrameResult(x=x, cost=float(f[0]), evaluations=1)


@pytest.fixture
def bad_optimizer():
    name = "test_bad_tracker"
    register(name, _Bad)
    yield name
    reg.unregister(name)


@pytest.mark.parametrize(
    "how, why",
    [("nan", "non-finite"), ("out", "outside the search box"), ("over", "exceed"),
     ("widen", "outside the search box")],
)  # fmt: skip
def test_misbehaving_optimizer_fails_naming_it_and_the_frame(make_env, bad_optimizer, how, why):
    env = make_env(TRACK, optimizer=bad_optimizer, optimizer_params={"how": how},
                   episode_frames=7, **FAST, **GNSS_OFF)  # fmt: skip
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.5, 1.0]))
    with pytest.raises(OptimizerError, match=rf"'{bad_optimizer}', frame 5: .*{why}"):
        env.step(np.array([0.5, 1.0]))


@pytest.mark.parametrize("env_id", ["stereoloc_gym:StereoLoc-v0", TRACK])
@pytest.mark.parametrize(
    "scenario_backend, arg, used",
    [("fast", None, "fast"), ("fast", "pyrender", "pyrender"), ("pyrender", None, "pyrender")],
)
def test_backend_is_the_argument_else_the_scenarios(make_env, env_id, scenario_backend, arg,
                                                    used):  # fmt: skip
    """Both envs: ``backend=`` wins, else the scenario's ``cost.backend``; the frame's
    problem computes its cost with that backend (bit-equal to it, unlike the other)."""
    kw = {} if arg is None else {"backend": arg}
    env = make_env(env_id, episode_frames=2, cost__backend=scenario_backend, **FAST, **kw)
    env.reset(seed=0)
    u = env.unwrapped
    inner = u.inner if isinstance(u, StereoLocTrackEnv) else u
    assert u.cost_backend == used
    p = inner.problem(max_evaluations=10)  # what StereoLocTrack-v0's step hands the tracker
    assert p.backend == used
    T = perturb(p.prior.gnss_world_T_vehicle, np.array([[0.3, 0.1, 0.0, 0.0, 0.0, 0.01]]))
    got = p.cost(T)
    by = {b: p.variant(backend=b).cost(T) for b in ("pyrender", "fast")}
    assert not np.array_equal(by["pyrender"], by["fast"])  # the backends are told apart
    assert np.array_equal(got, by[used])
    assert p.evaluations == 3


def test_unknown_backend_is_refused_by_both_envs():
    for env_id in ("stereoloc_gym:StereoLoc-v0", TRACK):
        with pytest.raises(ValueError, match="unknown backend 'vulkan'"):
            gym.make(env_id, backend="vulkan", **FAST)


def test_unknown_optimizer_or_parameter_fails_at_make():
    with pytest.raises(ValueError, match="no_such_opt"):
        gym.make(TRACK, optimizer="no_such_opt", episode_frames=4, **FAST)
    with pytest.raises(ValueError, match="unknown parameter"):
        gym.make(TRACK, optimizer="mpml", optimizer_params={"bogus": 1}, episode_frames=4, **FAST)


def test_pip_installed_plugin_tracks(installed_plugin, make_env):
    """tests/optimizers/plugin_pkg pip-installed into a scratch --target, used by name."""
    env = make_env(TRACK, scenario="urban_grid", optimizer="my_tracker", episode_frames=8,
                   stereo__mode="noise_model", tracker__budget=10, **GNSS_OFF)  # fmt: skip
    _, infos = _rollout(env, 0)
    assert [i["mode"] for i in infos] == ["bootstrap"] * 5 + ["track"] * 3
    assert all(i["evaluations"] == 10 for i in infos[5:])
    assert all(np.isfinite(i["errors"]["translation_m"]) for i in infos)


def test_render_delegates(make_env):
    env = make_env(TRACK, episode_frames=3, render_mode="rgb_array", **FAST)
    env.reset(seed=0)
    env.step(np.array([0.5, 1.0]))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3
