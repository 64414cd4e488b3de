"""The loss analyses read a real bench run: errors along and across the road from its
trajectory files, and the depth cost at the frame a tracker lost the track, replayed
from the run's cache, equal to the cost of the live episode at that frame."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.bench.results import read_results, read_steps, read_tum, trajectory_files
from stereoloc_gym.bench.runner import run_suite
from stereoloc_gym.evaluation.axes import axis_errors
from stereoloc_gym.leaderboard.axes import axis_table, main, run_table
from stereoloc_gym.leaderboard.lost_frames import ALONG_M, lost_frames, lost_table

SUITE = """
name = "tiny_lost"
description = "test"
seeds = [1]
optimizers = ["mpml", "pf"]

[overrides]
episode_frames = 8
divergence_m = 1000.0
stereo__mode = "noise_model"
cost.backend = "fast"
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


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lost")
    suite = tmp / "tiny_lost.toml"
    suite.write_text(SUITE)
    out = tmp / "out"
    run_suite(suite, out, workers=1, progress=False)
    return out


@pytest.mark.slow  # a bench run of real episodes
def test_axis_table_is_the_trajectories_split_along_the_road(run):
    rows = read_results(run)
    steps = read_steps(run)
    t = axis_table(run, ["g"], lost_m=1000.0)  # nothing lost: every tracked frame held
    got = {r[1]: r for r in t.rows}
    assert set(got) == {"mpml", "pf"}
    for r in rows:
        f = trajectory_files(run, r["cell_id"])
        e = axis_errors(read_tum(f.est_tum).poses(), read_tum(f.gt_tum).poses())
        track = np.array([s["mode"] == "track" for s in steps[r["cell_id"]]])
        assert track.sum() == 5
        row = got[r["optimizer"]]
        assert row[3] == "5" and row[9] == "0 of 1"
        assert row[4] == f"{np.sqrt(np.mean(e.along_m[track] ** 2)):.3f}"
        assert row[5] == f"{np.sqrt(np.mean(e.cross_m[track] ** 2)):.3f}"
    # held from convergence: within 1000 m from the first tracked frame, the same rows
    # with the converged runs and their frame
    c = axis_table(run, ["g"], lost_m=1000.0, after_convergence=True)
    assert c.header[3:5] == ["converged", "median frame converged"]
    for r in c.rows:
        assert r[3:5] == ["1 of 1", "3"]
        assert r[:3] + r[5:] == got[r[1]]


@pytest.mark.slow
def test_per_run_table_is_each_runs_track_window(run, capsys):
    """Per run: the first tracked frame within the radius, the first beyond it after
    that, and the capped mean error from convergence on, from its steps."""
    steps = read_steps(run)
    rows = {(r["optimizer"], str(r["seed"])): r for r in read_results(run)}
    t = run_table(run, ["g"], lost_m=1000.0)
    assert t.header[4:] == ["converged frame", "lost frame", "frames held",
                            "mean m from converged"]  # fmt: skip
    assert sorted(r[2] for r in t.rows) == ["mpml", "pf"]
    for row in t.rows:
        r = rows[(row[2], row[3])]
        recs = steps[r["cell_id"]]
        err = np.array([s["translation_m"] for s in recs])
        track = np.array([s["mode"] == "track" for s in recs])
        cap = r["summary"]["divergence_m"]
        assert row[4:7] == ["3", "—", "5"]  # tracked from frame 3, all within 1000 m
        assert row[7] == f"{np.mean(np.minimum(err[track], cap)):.3f}"
    # a radius the runs cross: converged at the first tracked frame within it, lost at
    # the first one beyond it after that
    lost_m = float(np.median([s["translation_m"] for v in steps.values() for s in v
                              if s["mode"] == "track"]))  # fmt: skip
    for row in run_table(run, ["g"], lost_m=lost_m).rows:
        recs = steps[rows[(row[2], row[3])]["cell_id"]]
        err = np.array([s["translation_m"] for s in recs])
        track = np.array([s["mode"] == "track" for s in recs])
        within = np.flatnonzero(track & (err <= lost_m))
        if not within.size:
            assert row[4:7] == ["—", "—", "0"]
            continue
        beyond = np.flatnonzero(track & (err > lost_m))
        beyond = beyond[beyond > within[0]]
        assert row[4] == str(within[0])
        assert row[5] == (str(beyond[0]) if beyond.size else "—")
    assert main([str(run), "--group", "g", "--per-run"]) == 0
    assert "mean m from converged" in capsys.readouterr().out


@pytest.mark.slow
def test_cost_at_the_lost_frame_is_the_live_episodes(run):
    frames = lost_frames(run, ["g"], lost_m=0.0)  # the first tracked frame counts as lost
    assert {lf.method for lf in frames} == {"mpml", "pf"}
    rows = {r["cell_id"]: r for r in read_results(run)}
    for lf in frames:
        assert lf.frame == 3
        r = rows[lf.cell_id]
        f = trajectory_files(run, lf.cell_id)
        est, gt = read_tum(f.est_tum).poses(), read_tum(f.gt_tum).poses()
        env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=r["scenario"], **r["overrides"])
        try:
            u = env.unwrapped
            u.reset(seed=r["seed"])
            for k in range(lf.frame):
                u.step(u.encode_pose(est[k]))
            live = u.problem().cost(np.stack([gt[lf.frame], est[lf.frame]]))
        finally:
            env.close()
        # the replayed frame is the live one, bit for bit
        assert (lf.cost_true, lf.cost_est) == (float(live[0]), float(live[1]))
        assert lf.along_cost[int(np.flatnonzero(ALONG_M == 0.0)[0])] == lf.cost_true
        assert lf.prefers_estimate == (lf.cost_est < lf.cost_true)
    t = lost_table(frames)
    assert [r[2] for r in t.rows] == ["1", "1"]
    assert lost_frames(run, ["g"], lost_m=1e6) == []
    # no tracked frame is within 0 m: nothing converged, so nothing was lost after it
    assert lost_frames(run, ["g"], lost_m=0.0, after_convergence=True) == []
