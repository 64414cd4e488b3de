"""Every bench cell writes its trajectories as TUM and as KITTI poses (with times),
the same poses, which ``stereoloc eval`` scores as the bench did."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.bench.results import (
    read_kitti,
    read_results,
    read_steps,
    read_times,
    read_tum,
    trajectory_files,
)
from stereoloc_gym.bench.runner import run_suite
from stereoloc_gym.evaluation.evaluate import evaluate_trajectories

#: one seed, two optimizers, 8 frames of noise-model stereo in a small city.
SUITE = """
name = "tiny_traj"
description = "test"
seeds = [0]
optimizers = ["pso", "mpml"]

[overrides]
episode_frames = 8
divergence_m = 1000.0
stereo__mode = "noise_model"
tracker.bootstrap_frames = 3
tracker.budget = 20
world.city.blocks_x = 2
world.city.blocks_y = 2
clutter.moving_cars = 0
clutter.pedestrians = 0

[[groups]]
name = "g"
scenario = "urban_grid"
"""


@pytest.mark.slow  # a bench run of real episodes
def test_every_cell_writes_kitti_files_that_match_its_tum_files(tmp_path):
    suite = tmp_path / "tiny_traj.toml"
    suite.write_text(SUITE)
    out = tmp_path / "out"
    run_suite(suite, out, workers=1, progress=False)
    rows = read_results(out)
    steps = read_steps(out)
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        f = trajectory_files(out, r["cell_id"])
        est_tum, gt_tum = read_tum(f.est_tum), read_tum(f.gt_tum)
        est_k, gt_k = read_kitti(f.est_kitti), read_kitti(f.gt_kitti)
        assert len(est_k) == len(gt_k) == 8
        np.testing.assert_allclose(est_k, est_tum.poses(), atol=1e-6)
        np.testing.assert_allclose(gt_k, gt_tum.poses(), atol=1e-6)
        np.testing.assert_allclose(read_times(f.times), gt_tum.t_s, atol=1e-9)
        # the KITTI files score as the bench scored the cell, frame by frame
        ev = evaluate_trajectories(f.gt_kitti, f.est_kitti, fmt="kitti")
        per_frame = [rec["translation_m"] for rec in steps[r["cell_id"]]]
        assert abs(ev.ape_translation.mean - float(np.mean(per_frame))) < 1e-8
        assert abs(ev.ape_translation.max - max(per_frame)) < 1e-8
