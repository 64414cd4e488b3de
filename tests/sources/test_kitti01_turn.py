"""kitti01_turn: a real turn, localized on the odd frames against a map of the even ones.

The clip is frames 0-50 of KITTI odometry sequence 01 (real rectified pairs, real
ground truth; a right turn of ~98 deg). ``log.frame_step = 2, log.frame_phase = 1``
replays the odd frames at 5 Hz; ``map.kind = "stereo_other_frames"`` builds the map
from the SGBM depth of the even ones, so no localized frame is part of its map.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.paths import resolve_log_path, resolve_log_poses_file
from stereoloc_gym.config.schema import Scenario, ScenarioError
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.sources.log_maps import map_info, stereo_mapping_pass
from stereoloc_gym.sources.recorded import (
    clip_recording,
    load_log,
    log_map,
    log_rate_hz,
    scenario_recording,
    split_frames,
    take_frames,
)

ID = "stereoloc_gym:StereoLoc-v0"


@pytest.fixture(autouse=True)
def _no_times_warning():
    with warnings.catch_warnings():
        # the shipped clip has no times.txt: the reader warns that it times at 10 Hz
        warnings.filterwarnings("ignore", message=".*no times.txt.*")
        yield


def _full_log(s: Scenario) -> Recording:
    """All 51 frames of the shipped log, at its own 10 Hz."""
    return load_log(s.log.format, str(resolve_log_path(s)), str(resolve_log_poses_file(s)), 10.0)


def _yaw_deg(world_T_vehicle: np.ndarray) -> np.ndarray:
    fwd = world_T_vehicle[:, :3, 0]
    return np.degrees(np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0])))


def test_the_episode_replays_the_odd_frames_of_a_real_turn():
    s = load_scenario("kitti01_turn")
    assert log_rate_hz(s) == 10.0  # the log's own rate: the episode's 5 Hz times 2
    rec = scenario_recording(s)
    assert [f.frame_id for f in rec.frames] == [f"{k:06d}" for k in range(1, 51, 2)]
    np.testing.assert_allclose(rec.t_s, 0.2 * np.arange(25), atol=1e-9)
    assert (rec.rig.width, rec.rig.height) == (1241, 376)
    turn = _yaw_deg(rec.world_T_vehicle)
    assert turn[-1] - turn[0] < -80.0  # a right turn (yaw about z up decreases)
    travelled = np.linalg.norm(np.diff(rec.world_T_vehicle[:, :3, 3], axis=0), axis=1).sum()
    assert 40.0 < travelled < 55.0


def test_split_frames_and_take_frames_on_the_real_log():
    s = load_scenario("kitti01_turn")
    full = _full_log(s)
    clip = clip_recording(full, 0, 7)
    odd, even = split_frames(clip, 2, 1)
    assert [f.frame_id for f in odd.frames] == ["000001", "000003", "000005"]
    assert [f.frame_id for f in even.frames] == ["000000", "000002", "000004", "000006"]
    np.testing.assert_array_equal(odd.world_T_vehicle, clip.world_T_vehicle[[1, 3, 5]])
    assert odd.t_s[0] == 0.0 and even.t_s[0] == 0.0
    same, also = split_frames(clip, 1, 0)
    assert same is clip and also is clip
    with pytest.raises(InvalidValueError, match="frame_phase = 2"):
        split_frames(clip, 2, 2)
    with pytest.raises(InvalidValueError, match="not increasing"):
        take_frames(clip, np.array([3, 1]))
    with pytest.raises(InvalidValueError, match="not increasing"):
        take_frames(clip, np.array([0, 7]))


def test_the_map_is_built_from_the_frames_the_episode_does_not_replay():
    """Frames 0-4: the episode plays 1 and 3; the map is the even frames' stereo, and the
    self-map of the same scenario (``map.kind = "stereo"``) is the odd frames' own."""
    s = load_scenario("kitti01_turn", log={"num_frames": 5})
    rec = scenario_recording(s)
    assert [f.frame_id for f in rec.frames] == ["000001", "000003"]
    full = clip_recording(_full_log(s), 0, 5)
    kw = dict(voxel_m=s.map.voxel_m, stride=1, max_range_m=s.map.max_range_m,
              min_views=s.map.mapping_min_views)  # fmt: skip
    other = log_map(s).points_m
    want = stereo_mapping_pass(take_frames(full, np.array([0, 2, 4])), s.stereo, **kw)
    np.testing.assert_array_equal(other, want)
    assert len(other) > 5000
    own = log_map(load_scenario("kitti01_turn", log={"num_frames": 5}, map={"kind": "stereo"}))
    np.testing.assert_array_equal(
        own.points_m, stereo_mapping_pass(take_frames(full, np.array([1, 3])), s.stereo, **kw)
    )
    assert len(own.points_m) != len(other) or not np.array_equal(own.points_m, other)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"log": {"frame_step": 1, "frame_phase": 0}}, "map.kind"),
        ({"log": {"frame_phase": 2}}, "log.frame_phase"),
        ({"world": {"kind": "procedural"}, "episode_frames": 10}, "map.kind"),
    ],
)
def test_bad_frame_split_names_the_key(overrides, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario("kitti01_turn", **overrides)


def test_map_info_marks_only_self_maps():
    info = {n: map_info(load_scenario(n).world.kind, load_scenario(n).map.kind)
            for n in ("kitti01_turn", "kitti06_clip", "urban_grid")}  # fmt: skip
    assert info["kitti01_turn"] == {"kind": "stereo_other_frames", "self_map": False}
    assert info["kitti06_clip"] == {"kind": "stereo", "self_map": True}
    assert info["urban_grid"]["self_map"] is False


@pytest.mark.slow
def test_pf_tracks_the_whole_turn_against_the_even_frames_map():
    res = run_episode(ID, scenario="kitti01_turn", optimizer="pf", seed=0)
    assert len(res.records) == 25 and not res.terminated
    assert [r.mode for r in res.records[:6]] == ["bootstrap"] * 5 + ["track"]
    # measured (seed 0, fast backend): mean 1.33 m over the 25 frames, max 2.20 m (seeds
    # 0-4 of the real leaderboard: mean 0.66-3.59 m, max 1.46-7.02 m); dead reckoning on
    # the same odometry: 0.62 m (the open road constrains height, roll and pitch, hardly
    # yaw or the along-track position)
    assert res.summary.mean_translation_m < 4.0
    assert max(r.translation_m for r in res.records) < 10.0  # never past divergence_m
