"""Replaying exported episodes: bit-for-bit observations, identical tracking, log scenarios."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.schema import LogConfig, OutageConfig, ScenarioError
from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.envs.export import export_episode
from stereoloc_gym.envs.stereoloc import StereoLocEnv
from stereoloc_gym.recordings.native import read_native
from stereoloc_gym.sources.recorded import RecordedSource, clip_recording, trajectory_from_poses

#: 12 frames: 5 of GNSS to bootstrap, then depth-only tracking.
LIVE = {
    "episode_frames": 12,
    "outages__intervals_s": [[0.45, 100.0]],
    "tracker__budget": 80,
}
SEED = 4


def _obs_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], dict):
            _obs_equal(a[key], b[key])
        else:
            x, y = np.asarray(a[key]), np.asarray(b[key])
            assert x.dtype == y.dtype and np.array_equal(x, y), key


@pytest.fixture(scope="module", params=["noise_model", "sgbm"])
def exported(request, tmp_path_factory):
    """(live env, replay env, log path) of one exported urban_grid episode."""
    live = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", images=True,
                    stereo__mode=request.param, **LIVE)  # fmt: skip
    path = export_episode(live, SEED, tmp_path_factory.mktemp(request.param) / "log")
    scn = live.unwrapped.scenario
    replay = StereoLocEnv(scn, images=True, source=RecordedSource(read_native(path), scn))
    yield live, replay, path
    live.close()
    replay.close()


def test_replayed_observations_equal_live_bit_for_bit(exported):
    live, replay, path = exported
    o1, i1 = live.reset(seed=SEED)
    o2, i2 = replay.reset(seed=SEED)
    assert i1 == i2
    u = live.unwrapped
    for _ in range(u.source.num_frames):
        _obs_equal(o1, o2)
        a = u.encode_pose(u._frame.world_T_vehicle_true @ xyzrpy_to_matrix([0.3, 0, 0, 0, 0, 0]))
        o1, r1, t1, tr1, i1 = live.step(a)
        o2, r2, t2, tr2, i2 = replay.step(a)
        assert (r1, t1, tr1) == (r2, t2, tr2)
        assert i1["errors"] == i2["errors"] and i1["gnss_valid"] == i2["gnss_valid"]
    assert tr1
    m = (path / "manifest.json").read_text()
    sgbm = u.scenario.stereo.mode == "sgbm"
    assert ('"disparity"' in m) == sgbm and ('"right"' in m) == sgbm


def test_replayed_tracking_equals_live_exactly(exported):
    live, replay, _ = exported
    a = run_episode(live, optimizer="mpml", seed=SEED)
    b = run_episode(replay, optimizer="mpml", seed=SEED)
    assert [r.mode for r in a.records][4:6] == ["bootstrap", "track"]
    for key in ("translation_m", "rotation_deg", "feature_space", "evaluations", "cost"):
        assert [getattr(r, key) for r in a.records] == [getattr(r, key) for r in b.records], key
    assert np.array_equal(a.estimates, b.estimates)
    assert a.summary.mean_translation_m < 3.0  # it tracks (the replay is not vacuous)


def test_outages_apply_on_top_of_recorded_gnss(exported):
    live, _, path = exported
    scn = live.unwrapped.scenario
    rec = read_native(path)
    extra = dataclasses.replace(scn, outages=OutageConfig(intervals_s=((0.15, 0.25),)))
    src = RecordedSource(rec, extra)
    src.reset(np.random.default_rng(0))
    valid = rec.gnss.valid.copy()
    valid[[2]] = False  # t = 0.2 s
    assert np.array_equal(src.gnss_valid(), valid)
    assert np.array_equal(src.frame(1).gnss.position_m, rec.gnss.position_m[1])
    assert not src.frame(2).gnss.position_m.any()  # fill rule


def test_simulated_gnss_and_odometry_from_the_ground_truth(exported):
    live, _, path = exported
    scn = live.unwrapped.scenario
    rec = dataclasses.replace(read_native(path), odometry=None)
    sim = dataclasses.replace(scn, log=LogConfig(gnss="simulate"))
    a, b = RecordedSource(rec, sim), RecordedSource(rec, sim)
    a.reset(np.random.default_rng(1))
    b.reset(np.random.default_rng(1))
    fa, fb = a.frame(3), b.frame(3)
    assert np.array_equal(fa.gnss.position_m, fb.gnss.position_m)  # from the episode rng
    assert not np.array_equal(fa.gnss.position_m, rec.gnss.position_m[3])  # not the recorded
    assert np.linalg.norm(fa.gnss.position_m - rec.world_T_vehicle[3, :3, 3]) < 3.0
    assert np.array_equal(a.gnss_valid(), rec.gnss.valid)  # same outage script
    truth_speed = np.linalg.norm(np.diff(rec.world_T_vehicle[:, :2, 3], axis=0), axis=1) * 10
    assert abs(fa.speed_mps - truth_speed[2:4].mean()) < 0.5
    b.reset(np.random.default_rng(2))
    assert not np.array_equal(b.frame(3).gnss.position_m, fa.gnss.position_m)


def test_episode_longer_than_the_log_is_an_error(exported):
    live, _, path = exported
    scn = dataclasses.replace(live.unwrapped.scenario, episode_frames=13)
    with pytest.raises(ScenarioError, match="episode_frames = 13 asks for more frames"):
        RecordedSource(read_native(path), scn)


# --------------------------------------------------------------------------- log scenarios


def _log_scenario(tmp_path: Path, log: Path, extra: str = "", **top: str) -> Path:
    rel = Path("..") / log.parent.name / log.name
    body = {
        "name": '"replayed"',
        "episode_frames": "12",
        **top,
    }
    text = "\n".join(f"{k} = {v}" for k, v in body.items())
    text += f'\n[world]\nkind = "log"\n[log]\nformat = "native"\npath = "{rel}"\n'
    text += (
        '[map]\nkind = "stereo"\nvoxel_m = 0.5\nmapping_stride = 3\n'
        "[cost]\npoint_size_px = 2.0\n[tracker]\nbudget = 60\n"
    )
    p = tmp_path / "scn" / "replayed.toml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(text + extra)
    return p


def test_native_log_scenario_runs_through_make(tmp_path):
    live = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid",
                    stereo__mode="noise_model", **LIVE)  # fmt: skip
    log = export_episode(live, SEED, tmp_path / "logs" / "ep")
    live.close()
    scn = _log_scenario(tmp_path, log)
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn))
    try:
        u = env.unwrapped
        assert isinstance(u.source, RecordedSource)
        pts = u.source.map_model.points_m
        assert u.source.map_model.kind == "points" and len(pts) > 1000
        truth = read_native(log).world_T_vehicle
        # the self-map lies around the recorded drive
        assert np.linalg.norm(pts[:, :2].mean(0) - truth[:, :2, 3].mean(0)) < 60
        obs, info = env.reset(seed=0)
        assert obs["gnss"]["valid"] == 1
        res = run_episode(env, optimizer="mpml", seed=0)
        assert len(res.records) == 12
        assert res.records[5].mode == "track"
        # the map is cached per scenario: a second env reuses it
        env2 = gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn), episode_frames=6)
        assert env2.unwrapped.source.map_model is u.source.map_model
        env2.close()
        with pytest.raises(ScenarioError, match="episode_frames = 13 asks for more"):
            gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn), episode_frames=13)
        env3 = gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn), episode_frames=0,
                        log__first_frame=2)  # fmt: skip
        assert env3.unwrapped.source.num_frames == 10  # 0: every frame of the clip
        env3.close()
        with pytest.raises(ScenarioError, match="log.first_frame = 12 is outside"):
            gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn), log__first_frame=12)
    finally:
        env.close()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"map__kind": "mesh"}, "map.kind: a log world has no mesh"),
        ({"log__path": "nowhere"}, "log.path: directory .*nowhere.* does not exist"),
        ({"log__path": ""}, "log.path: required"),
        ({"log__poses_file": "none.txt"}, "log.poses_file: file .*none.txt.* does not exist"),
        ({"map__voxel_m": 0.0}, "map.voxel_m: must be > 0"),
        ({"map__mapping_stride": 0}, "map.mapping_stride: must be >= 1"),
        ({"log__gnss": "maybe"}, "log.gnss: expected one of 'recorded', 'simulate'"),
        ({"log__format": "rosbag"}, "log.format: expected one of"),
    ],
)
def test_log_scenario_validation_names_the_key(tmp_path, overrides, message):
    from stereoloc_gym.config.loading import load_scenario

    log = tmp_path / "logs" / "ep"
    log.mkdir(parents=True)
    scn = _log_scenario(tmp_path, log)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(scn, **overrides)


def test_log_maps_need_a_log_world():
    from stereoloc_gym.config.loading import load_scenario

    with pytest.raises(ScenarioError, match="episode_frames: must be >= 2"):
        load_scenario("urban_grid", episode_frames=0)  # 0 means "all" only for logs

    with pytest.raises(ScenarioError, match="map.kind: .stereo. maps are built from a log"):
        load_scenario("urban_grid", map__kind="stereo")


# --------------------------------------------------------------------------- helpers


def test_trajectory_from_poses_on_a_circle():
    t = np.arange(50) * 0.1
    r, w = 20.0, 0.2  # m, rad/s: 4 m/s
    yaw = w * t
    poses = np.array(
        [xyzrpy_to_matrix([r * np.sin(a), r - r * np.cos(a), 0, 0, 0, a]) for a in yaw]
    )
    before = poses.copy()
    tr = trajectory_from_poses(t, poses)
    assert np.array_equal(poses, before)
    assert np.allclose(tr.speed_mps[1:-1], r * w, rtol=2e-3)
    assert np.allclose(tr.yaw_rate_rps, w, rtol=1e-9)


def test_clip_recording(exported):
    _, _, path = exported
    rec = read_native(path)
    c = clip_recording(rec, 3, 4)
    assert len(c) == 4 and c.t_s[0] == 0.0 and np.isclose(c.t_s[1], 0.1)
    assert np.array_equal(c.world_T_vehicle, rec.world_T_vehicle[3:7])
    assert np.array_equal(c.gnss.valid, rec.gnss.valid[3:7])
    assert c.frames[0].frame_id == "000003"
    assert clip_recording(rec, 0, 0) is rec
    with pytest.raises(ValueError, match="log.num_frames = 10 from log.first_frame = 3"):
        clip_recording(rec, 3, 10)
