"""The ``delft`` scenario: our rig in the real Delft city model (CityJSON), through
``gymnasium.make`` and ``tracking.run_episode``; and point-cloud map files in scenarios."""

from __future__ import annotations

import shutil
import tomllib
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.schema import ScenarioError
from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.maps.pointcloud_io import write_point_cloud
from stereoloc_gym.optimizers import registry
from stereoloc_gym.sources.scene import build_map
from stereoloc_gym.sources.synthetic import SyntheticSource

#: GNSS lost after the 5 bootstrap frames, for the rest of a short episode.
GNSS_OFF_AFTER_BOOTSTRAP = {"outages": {"intervals_s": [[0.5, 100.0]]}}
SCENARIOS = Path(__file__).parents[2] / "scenarios"
#: the registry's optimizers that ship with the project (plugins aside)
BUILTINS = [
    n
    for n in registry.available()
    if registry.get_factory(n).__module__.startswith("stereoloc_gym.optimizers.")
]


def test_the_builtin_optimizers_are_found():
    """The slow test below is parametrized over BUILTINS: an empty list would skip it."""
    assert {"pso", "mpml", "spsl", "pf", "apf", "ga", "sa"} <= set(BUILTINS)


@pytest.fixture(autouse=True)
def _quiet_degenerate_triangles():
    with warnings.catch_warnings():  # the Delft file holds 4 zero-area triangles
        warnings.filterwarnings("ignore", message=".*degenerate surface")
        yield


def test_scenario_loads_with_a_city_model_world():
    s = load_scenario("delft")
    assert s.world.kind == "cityjson" and s.map.kind == "mesh"
    assert Path(s.source_file).parent.joinpath(s.world.cityjson_file).is_file()
    assert s.outages.intervals_s == ((20.0, 40.0),)
    with pytest.raises(ScenarioError, match="world.cityjson_file"):
        load_scenario("delft", world__cityjson_file="data/cityjson/missing.city.json")


def test_env_renders_the_model_and_the_route_follows_the_roads():
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="delft", episode_frames=3, images=True)
    try:
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        assert u.source.world.metadata["epsg"] == 7415
        z = u.source.true_trajectory()[:, 2, 3]
        assert np.all((z > 1.0) & (z < 4.0))  # antenna 1.7 m above NAP road heights
        # textured surfaces: SGBM matches most of what is in range, and matches it well
        # (measured at frame 0: 76 % of the pixels 1-40 m away, 0.7 % median error)
        zt = u.source.frame(0).true_depth_m
        d = obs["depth_m"]
        near = (zt > 1.0) & (zt < 40.0)
        assert near.mean() > 0.3 and (d[near] > 0).mean() > 0.6
        ok = near & (d > 0)
        assert np.median(np.abs(d[ok] - zt[ok]) / zt[ok]) < 0.03
    finally:
        env.close()


def test_cost_is_lowest_at_the_truth():
    """Measured over 30 frames (every 10th of 300): the truth beats all six offsets
    (+-0.5 m forward/left, +-2 deg yaw) on 30 of 30 frames; here the first 5 frames."""
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="delft", episode_frames=5, cost={"backend": "fast"}
    )
    offsets = [
        [0.5, 0, 0, 0, 0, 0],
        [-0.5, 0, 0, 0, 0, 0],
        [0, 0.5, 0, 0, 0, 0],
        [0, -0.5, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, np.radians(2)],
        [0, 0, 0, 0, 0, -np.radians(2)],
    ]
    try:
        env.reset(seed=0)
        u = env.unwrapped
        truth = u.source.true_trajectory()
        wins = 0
        for k in range(5):
            c = u.problem().cost(
                np.stack([truth[k]] + [truth[k] @ xyzrpy_to_matrix(o) for o in offsets])
            )
            wins += int(np.all(c[1:] > c[0]))
            env.step(u.encode_pose(truth[k]))
    finally:
        env.close()
    assert wins >= 4


def test_mpml_tracks_ten_frames_in_delft():
    """5 frames of Kalman bootstrap, then 10 on depth alone (seed 0). Measured: 0.44 m
    mean tracked error, 0.75 deg; seeds 0-3: 0.44, 0.80, 0.61, 2.01 m (0.75-1.28 deg)."""
    res = run_episode(
        scenario="delft",
        optimizer="mpml",
        seed=0,
        episode_frames=15,
        cost={"backend": "fast"},
        **GNSS_OFF_AFTER_BOOTSTRAP,
    )
    d = res.to_json_dict()
    assert res.init_frames == [5] and d["frames_tracked"] == 10 and not d["diverged"]
    assert d["evaluations_per_frame"] <= 250
    assert d["mean_translation_m_tracked"] < 1.0
    assert d["mean_rotation_deg_tracked"] < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("optimizer", BUILTINS)
def test_every_builtin_optimizer_runs_in_delft(optimizer):
    res = run_episode(
        scenario="delft",
        optimizer=optimizer,
        seed=0,
        episode_frames=9,
        cost={"backend": "fast"},
        **GNSS_OFF_AFTER_BOOTSTRAP,
    )
    d = res.to_json_dict()
    print(
        f"\n{optimizer}: {d['mean_translation_m_tracked']:.2f} m, "
        f"{d['mean_rotation_deg_tracked']:.2f} deg, diverged {d['diverged']}"
    )
    assert d["frames_tracked"] == 4 and d["evaluations_per_frame"] <= 250
    assert np.isfinite(d["mean_translation_m_tracked"])


def _file_map_scenario(tmp_path: Path, points: np.ndarray, offset: list[float]) -> Path:
    table = tomllib.loads((SCENARIOS / "delft.toml").read_text())
    shutil.copytree(SCENARIOS / "data", tmp_path / "data")
    write_point_cloud(tmp_path / "map.laz", points)
    text = (
        (SCENARIOS / "delft.toml")
        .read_text()
        .replace(
            '[map]\nkind = "mesh"', f'[map]\nkind = "file"\nfile = "map.laz"\noffset_m = {offset}'
        )
    )
    assert table["map"] == {"kind": "mesh"} and 'kind = "file"' in text
    path = tmp_path / "delft_points.toml"
    path.write_text(text)
    return path


def test_point_cloud_file_map(tmp_path):
    """A LAZ map in georeferenced coordinates, moved into the world by ``map.offset_m``."""
    rng = np.random.default_rng(3)
    local = rng.uniform([-200, -100, 0], [200, 100, 10], (5000, 3))
    origin = [84879.0, 447587.0, 0.0]
    path = _file_map_scenario(tmp_path, local + origin, [-o for o in origin])
    s = load_scenario(path)
    src = SyntheticSource(s)
    try:
        assert src.map_model.kind == "points"
        np.testing.assert_allclose(src.map_model.points_m, local, atol=2e-3)
        again = build_map(
            s.world, s.map, str(tmp_path / s.world.cityjson_file), str(tmp_path / "map.laz")
        )
        assert again is src.map_model  # cached like the other maps
    finally:
        src.close()
    (tmp_path / "map.laz").unlink()
    with pytest.raises(ScenarioError, match=r"map\.file: file .*map\.laz.* does not exist"):
        load_scenario(path)
