"""Scenario files: shipped ones load; malformed ones fail naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.paths import scenario_names
from stereoloc_gym.config.schema import ScenarioError

SHIPPED = {"urban_grid", "urban_canyon", "tunnel", "dynamic_traffic", "missing_gps"}


def test_shipped_scenarios_load():
    assert SHIPPED <= set(scenario_names())
    for name in SHIPPED:
        s = load_scenario(name)
        assert s.name == name
        assert Path(s.source_file).is_file()


def test_default_scenario_is_about_1km_at_10hz():
    s = load_scenario("urban_grid")
    assert s.rate_hz == 10.0
    assert s.route.length_m == pytest.approx(1000.0)
    assert s.episode_frames / s.rate_hz * s.route.cruise_speed_mps >= 900


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def test_unknown_key_names_file_and_key(tmp_path):
    p = _write(tmp_path, 'name = "x"\n[rig]\nwidht = 320\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert str(p) in msg and "rig.widht" in msg and "width" in msg


def test_unknown_top_level_section(tmp_path):
    p = _write(tmp_path, 'name = "x"\n[lidar]\nrange = 3\n')
    with pytest.raises(ScenarioError, match=r"unknown key 'lidar'"):
        load_scenario(p)


@pytest.mark.parametrize(
    ("text", "key", "expected"),
    [
        ('name = "x"\nepisode_frames = "many"\n', "episode_frames", "expected int"),
        ('name = "x"\n[gnss]\nsigma_m = "1"\n', "gnss.sigma_m", "expected float"),
        ('name = "x"\n[stereo]\nmode = "bm"\n', "stereo.mode", "one of 'sgbm', 'noise_model'"),
        ('name = "x"\n[stereo]\nprune = 1\n', "stereo.prune", "expected bool"),
        ('name = "x"\n[outages]\nintervals_s = [[1.0]]\n', "outages.intervals_s[0]", "2 values"),
        ('name = "x"\nrig = 3\n', "rig", "a table"),
    ],
)
def test_wrong_type_names_file_key_and_expectation(tmp_path, text, key, expected):
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and expected in msg


def test_missing_mesh_file_names_file_and_key(tmp_path):
    p = _write(tmp_path, 'name = "x"\n[world]\nkind = "mesh"\nmesh_file = "nowhere.glb"\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert str(p) in msg and "world.mesh_file" in msg and "nowhere.glb" in msg


def test_semantic_check_names_key(tmp_path):
    p = _write(tmp_path, 'name = "x"\n[outages]\nintervals_s = [[5.0, 2.0]]\n')
    with pytest.raises(ScenarioError, match=r"outages.intervals_s\[0\]"):
        load_scenario(p)


def test_invalid_toml_names_file(tmp_path):
    p = _write(tmp_path, "name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)


def test_unknown_scenario_name_lists_shipped():
    with pytest.raises(ScenarioError, match="urban_grid"):
        load_scenario("no_such_scenario")


def test_overrides_nested_and_flat_are_validated():
    s = load_scenario(
        "urban_grid", episode_frames=12, rig={"width": 320}, stereo__mode="noise_model"
    )
    assert (s.episode_frames, s.rig.width, s.stereo.mode) == (12, 320, "noise_model")
    assert s.rig.height == 0  # untouched keys keep the file's values
    with pytest.raises(ScenarioError, match=r"with overrides.*rig.widht"):
        load_scenario("urban_grid", rig__widht=320)
    with pytest.raises(ScenarioError, match="episode_frames"):
        load_scenario("urban_grid", episode_frames=2.5)


def test_scenario_is_frozen():
    s = load_scenario("urban_grid")
    with pytest.raises(AttributeError):
        s.rate_hz = 1.0  # type: ignore[misc]
