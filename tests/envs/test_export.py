"""Episode export: what it writes, and ``stereoloc export`` with its bad-input exits."""

from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.cli import main
from stereoloc_gym.envs.export import export_episode
from stereoloc_gym.recordings.frames import load_depth, load_image
from stereoloc_gym.recordings.native import read_native

ARGS = ["--scenario", "urban_grid", "--seed", "2", "--frames", "3",
        "--set", 'stereo.mode="noise_model"',
        "--set", "outages.intervals_s=[[0.15, 9.0]]"]  # fmt: skip


def test_export_command_writes_a_readable_log(tmp_path, capsys):
    out = tmp_path / "ep"
    assert main(["export", *ARGS, "--out", str(out), "--depth", "png"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    rec = read_native(out)
    assert len(rec) == 3 and rec.gnss.valid.tolist() == [True, True, False]
    assert rec.frames[0].depth.suffix == ".png"
    assert json.loads((out / "manifest.json").read_text())["name"] == "urban_grid-seed2"
    assert main(["export", *ARGS, "--out", str(out)]) == 2  # exists
    assert "--overwrite" in capsys.readouterr().err
    assert main(["export", *ARGS, "--out", str(out), "--overwrite"]) == 0


def test_export_bad_scenario_exits_2(tmp_path, capsys):
    assert main(["export", "--scenario", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_export_writes_the_live_episode(tmp_path, make_env):
    env = make_env(scenario="urban_grid", episode_frames=4, stereo__mode="noise_model",
                   outages__intervals_s=[[0.15, 10.0]])  # fmt: skip
    out = export_episode(env, 5, tmp_path / "ep")
    rec = read_native(out)
    u = env.unwrapped
    env.reset(seed=5)
    truth = u.source.true_trajectory()
    assert np.array_equal(rec.world_T_vehicle, truth)
    assert rec.gnss.valid.tolist() == [True, True, False, False]
    assert np.array_equal(rec.bounds_xy, u.source.world.bounds_xy)
    m = json.loads((out / "manifest.json").read_text())
    assert set(m["channels"]) == {"left", "depth", "gnss", "odometry"}  # no pair: noise model
    assert m["gnss_origin"].startswith("simulated")
    for k in range(4):
        f = u.source.frame(k)
        assert np.array_equal(load_depth(rec.frames[k].depth), f.depth_m)
        assert np.array_equal(load_image(rec.frames[k].left), f.left)
        assert rec.odometry[k, 0] == f.speed_mps
    with pytest.raises(FileExistsError):
        export_episode(env, 5, out)
    shutil.rmtree(out)


def test_export_needs_a_stereoloc_env(tmp_path):
    env = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="StereoLoc-v0"):
        export_episode(env, 0, tmp_path / "x")
