"""MPML at 250 evaluations per frame on urban_grid: reference against fast backend.

Run with timings: ``pytest tests/benchmarks/test_bench_cost.py --benchmark-enable``;
by default each body runs once as a smoke test. The same numbers, and the scaling
tables, come from ``python -m stereoloc_gym.benchmarks.cost``.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.bench.cost_benchmark import collect_frames, main
from stereoloc_gym.optimizers import checked_solve, make_optimizer
from stereoloc_gym.tracking.task import make_frame_task


@pytest.fixture(scope="module")
def tracked():
    env, frames = collect_frames(2)
    yield env, frames
    env.close()


@pytest.mark.parametrize("backend", ["pyrender", "fast"])
def test_bench_mpml_frame(benchmark, tracked, backend):
    """One MPML search (250 evaluations) from the same history and seed per backend."""
    env, frames = tracked
    f = frames[-1]
    cfg = env.unwrapped.scenario.tracker

    def solve():
        opt = make_optimizer("mpml", np.random.default_rng([7, f.k]))
        p = f.problem.variant(backend=backend)
        return checked_solve(opt, make_frame_task(p, opt, cfg, f.history))

    benchmark.extra_info["evaluations_per_frame"] = 250
    res = benchmark.pedantic(solve, rounds=3, warmup_rounds=1)
    assert res.evaluations == 250
    assert np.isfinite(res.cost)


def test_benchmark_script_prints_its_tables(capsys):
    assert main(["--quick", "--frames", "1", "--parts", "mpml,candidates"]) == 0
    out = capsys.readouterr().out
    assert "| pyrender |" in out and "| fast |" in out
    assert "speed-up (median wall time):" in out
    assert "| 1000 |" in out
    with pytest.raises(SystemExit):
        main(["--parts", "nonsense"])


def test_tracer_table_compares_the_packet_tracer_with_embreex(capsys):
    assert main(["--quick", "--frames", "1", "--parts", "tracer"]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith(("| embreex", "| packets"))]
    assert len(rows) == 3
    assert all(ln.rstrip().endswith("| yes |") for ln in rows), rows
