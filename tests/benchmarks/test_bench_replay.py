"""Speed of one env step of urban_grid, live (render + stereo) and replayed from its log.

Run with timings: ``pytest tests/benchmarks/test_bench_replay.py --benchmark-enable``.
In the default test run each benchmark body runs once as a smoke test.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

from stereoloc_gym.envs.export import export_episode
from stereoloc_gym.envs.stereoloc import StereoLocEnv
from stereoloc_gym.recordings.native import read_native
from stereoloc_gym.sources.recorded import RecordedSource

FRAMES = 12


@pytest.fixture(scope="module", params=["sgbm", "noise_model"])
def pair(request, tmp_path_factory):
    live = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=FRAMES,
                    stereo__mode=request.param, divergence_m=1e6)  # fmt: skip
    path = export_episode(live, 0, tmp_path_factory.mktemp("replay") / "log")
    scn = live.unwrapped.scenario
    replay = StereoLocEnv(scn, source=RecordedSource(read_native(path), scn))
    yield live, replay
    live.close()
    replay.close()


@pytest.mark.parametrize("which", ["live", "replay"])
def test_bench_step_live_and_replayed(benchmark, pair, which):
    """One step (sensor data, stereo or its replay, pruning, scoring); no cost evaluation."""
    env = pair[0] if which == "live" else pair[1]
    env.reset(seed=0)
    u = env.unwrapped
    truth = u.source.true_trajectory()

    def step():
        if u._k >= FRAMES - 1:
            env.reset(seed=0)
        env.step(u.encode_pose(truth[u._k]))

    benchmark.pedantic(step, rounds=8, warmup_rounds=2)
