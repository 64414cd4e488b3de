"""kitti06_clip: 21 real KITTI frames through gymnasium.make, MPML tracking, the bench runner.

Real rectified pairs of KITTI odometry sequence 06, real SGBM, a stereo self-map from
the same frames, the real ground truth. Measured (seed 0): MPML, mean translation
error 1.08 m over the first 10 frames (5 GNSS bootstrap + 5 depth-only, max 2.17 m),
0.63 m over all 21 (16 depth-only, max 1.43 m; seeds 1 and 2: 1.19 m, 0.37 m); over
all 21 frames PF reaches 0.38 m and PSO diverges (> 10 m at frame 10).
"""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from stereoloc_gym.bench.runner import run_suite
from stereoloc_gym.bench.suites import expand_cells, load_suite
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.sources.recorded import RecordedSource

ID = "stereoloc_gym:StereoLoc-v0"


@pytest.fixture(autouse=True)
def _no_times_warning():
    with warnings.catch_warnings():
        # the shipped clip has no times.txt: the reader warns that it times at 10 Hz
        warnings.filterwarnings("ignore", message=".*no times.txt.*")
        yield


def test_make_and_check_env():
    env = gym.make(ID, scenario="kitti06_clip")
    try:
        u = env.unwrapped
        assert isinstance(u.source, RecordedSource)
        assert u.source.num_frames == 21 and (u.rig.width, u.rig.height) == (1226, 370)
        assert u.source.map_model.kind == "points" and len(u.source.map_model.points_m) > 10000
        assert "self-map" in u.scenario.description
        check_env(u)
        obs, info = env.reset(seed=0)
        assert obs["depth_m"].shape == (370, 1226)
        assert obs["mask"].mean() > 0.2  # SGBM finds depth on most of the real image
    finally:
        env.close()


def test_mpml_tracks_against_the_real_ground_truth():
    res = run_episode(ID, scenario="kitti06_clip", optimizer="mpml", seed=0, episode_frames=10)
    modes = [r.mode for r in res.records]
    assert modes == ["bootstrap"] * 5 + ["track"] * 5
    assert not res.terminated
    assert res.summary.mean_translation_m < 1.6  # measured 1.08 m
    assert max(r.translation_m for r in res.records) < 3.0  # measured 2.17 m


@pytest.mark.slow
def test_mpml_whole_clip():
    """MPML over all 21 frames on the scenario's own (fast) backend, seeds 0-2: one seed
    decides nothing on a chaotic tracker, so the median over the three is bounded.

    Measured (the real leaderboard, seeds 0-4): mean 1.58, 0.97, 0.36, 1.33, 0.58 m; on
    the pyrender reference seed 0 gave 2.77 m after the hand-over change (0.63 m before).
    """
    means = []
    for seed in (0, 1, 2):
        res = run_episode(ID, scenario="kitti06_clip", optimizer="mpml", seed=seed)
        assert len(res.records) == 21 and not res.terminated
        means.append(res.summary.mean_translation_m)
    assert float(np.median(means)) < 1.2, means  # measured 0.97 m (1.58, 0.97, 0.36)


def test_real_suite_lists_kitti06_cells():
    cells = expand_cells(load_suite("real"))
    got = {(c.scenario, c.optimizer, c.seed) for c in cells}
    seeds = range(5)
    kitti = {(k, o, s) for k in ("kitti06_clip", "kitti01_turn")
             for o in ("mpml", "pf", "pso", "citymodel_vision", "imm_ukf", "dead_reckoning")
             for s in seeds}  # fmt: skip
    builtin = ("pso", "mpml", "spsl", "pf", "apf", "ga", "sa", "citygps",
               "citymodel_vision", "citymodel_laser", "imm_ukf", "dead_reckoning")  # fmt: skip
    delft = {("delft", o, s) for o in builtin for s in seeds}
    assert got == kitti | delft


def test_bench_runner_runs_kitti06(tmp_path):
    suite = tmp_path / "real_short.toml"
    suite.write_text(
        'name = "real_short"\nseeds = [0]\noptimizers = ["mpml", "pf", "pso"]\n'
        "[overrides]\nepisode_frames = 7\ntracker.budget = 40\n"
        '[[groups]]\nname = "kitti06"\ntable = "real"\nscenario = "kitti06_clip"\n'
    )
    out = run_suite(suite, tmp_path / "out", progress=False)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 3
    errs = {}
    for row in rows:
        assert row["status"] == "ok", row.get("error")
        assert row["summary"]["frames"] == 7
        assert row["map"] == {"kind": "stereo", "self_map": True}  # labelled on the board
        errs[row["optimizer"]] = row["summary"]["mean_translation_m"]
    assert all(np.isfinite(e) for e in errs.values())
    # 5 bootstrap + 2 tracked frames at 40 evaluations: measured mpml 0.62 m, pf 0.58 m,
    # pso 3.40 m (PSO drifts on this clip, see the module docstring)
    assert errs["mpml"] < 1.2 and errs["pf"] < 1.2


@pytest.mark.slow
def test_bench_runner_real_suite_kitti06_group(tmp_path):
    ids = [c.cell_id for c in expand_cells(load_suite("real")) if c.scenario == "kitti06_clip"]
    out = run_suite("real", tmp_path / "out", progress=False, cells=ids)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 30 and all(r["status"] == "ok" for r in rows)
