"""The fast point backend against the reference on the real KITTI clip's map.

Real files (scenarios/data: KITTI odometry 06, its SGBM self-map), real pyrender on
EGL/Mesa as the reference, the real tracked frames' observations for the cost.
Measured with ``python -m stereoloc_gym.bench.cost_benchmark --scenario kitti06_clip
--parts agreement --frames 16`` (15 tracked frames, 250 candidates each): 99.45 % of
the cells within 1 cm / 0.5 %, Spearman of the cost 0.99971 (median), 0.99955 (min).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from stereoloc_gym.bench.cost_agreement import (
    agreement,
    problem_backends,
    within_share,
)
from stereoloc_gym.bench.cost_benchmark import collect_frames, main
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.fast.pointcast import PointCaster


@pytest.fixture(scope="module")
def clip():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no times.txt.*")
        env, frames = collect_frames(3, scenario="kitti06_clip")
    yield env, frames
    env.close()


def test_within_share_counts_the_tolerance_both_ways():
    ref = np.array([[0.0, 1.0, 10.0, 10.0, 100.0]], np.float32)
    fast = np.array([[0.0, 1.009, 10.049, 10.051, 99.6]], np.float32)
    assert within_share(ref, fast) == pytest.approx(4 / 5)  # all but 10.051
    with pytest.raises(InvalidValueError, match="shape"):
        within_share(ref, fast[:, :4])


@pytest.mark.slow  # the real clip's SGBM, its map and the pyrender reference: ~2 min on CPU
def test_point_backend_follows_the_reference_on_the_real_clip(clip):
    """3 tracked real frames, 60 candidates each: >= 99 % of cells within 1 cm / 0.5 %
    and Spearman >= 0.998 on every frame (measured: 99.40 %, Spearman min 0.99861,
    median 0.99900; the frames follow the tracker's own history, so they move with it)."""
    env, frames = clip
    u = env.unwrapped
    assert u.scenario.cost.backend == "fast"  # the log scenarios' default
    assert u.source.map_model.kind == "points"
    assert isinstance(u.ray_caster, PointCaster)
    rng = np.random.default_rng(5)
    poses = [
        perturb(f.history[-1], np.concatenate([rng.normal(0, 0.3, (60, 3)),
                                               rng.normal(0, 0.01, (60, 3))], axis=1))
        for f in frames
    ]  # fmt: skip
    backends = [problem_backends(f.problem) for f in frames]
    total = agreement("kitti06_clip", backends, poses)
    assert total.frames == 3 and total.pairs == 3 * 60 * len(frames[0].problem.cells)
    assert total.covered > 0.4  # the self-map does cover the view
    assert total.within >= 0.99, total
    assert total.spearman_min >= 0.998, total
    # the candidates do differ: a ranking of near-equal costs would prove nothing
    cost = backends[0].cost_ref(poses[0])
    assert np.ptp(cost) > 0.1


def test_mesh_parts_refuse_a_point_map(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--scenario", "kitti06_clip", "--parts", "maps", "--frames", "1"])
    assert exc.value.code == 2
    assert "need a mesh map" in capsys.readouterr().err
