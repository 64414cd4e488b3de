"""Speed of one env step and one cost evaluation at the default resolution.

Run with timings: ``pytest tests/benchmarks --benchmark-enable``. In the default test
run (``--benchmark-disable``) each benchmark body runs once as a smoke test.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.core.geometry import perturb


@pytest.fixture(scope="module", params=["sgbm", "noise_model"])
def env(request):
    e = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario="urban_grid",
        episode_frames=1000,
        stereo__mode=request.param,
        divergence_m=1e6,
    )
    e.reset(seed=0)
    yield e
    e.close()


def test_bench_env_step(benchmark, env):
    """One step: render the stereo pair, match (SGBM) or noise model, prune, score."""
    u = env.unwrapped
    truth = u.source.true_trajectory()

    def step():
        k = min(u._k, len(truth) - 1)
        env.step(u.encode_pose(truth[k]))

    benchmark.pedantic(step, rounds=20, warmup_rounds=2)


@pytest.mark.parametrize("backend", ["pyrender", "fast"])
@pytest.mark.parametrize("batch", [1, 25, 250])
def test_bench_cost_evaluation(benchmark, env, batch, backend):
    """Cost of ``batch`` candidate poses at the sampled cells of the 1/4-resolution grid:
    rasterised per candidate (pyrender, the reference) or ray cast (fast)."""
    u = env.unwrapped
    p = u.problem().variant(backend=backend)
    T = u.source.true_trajectory()[u._k]
    rng = np.random.default_rng(0)
    cands = perturb(T, rng.normal(0, 0.1, (batch, 6)))
    benchmark.extra_info["evaluations_per_call"] = batch
    rounds = 3 if batch == 250 else 10
    out = benchmark.pedantic(p.cost, args=(cands,), rounds=rounds, warmup_rounds=1)
    assert out.shape == (batch,)
