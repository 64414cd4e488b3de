"""Scenario files: shipped ones load; malformed ones fail naming the file and the key."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.paths import scenario_names
from stereoloc_gym.config.schema import Scenario, ScenarioError, TrackerConfig, field_range
from stereoloc_gym.config.validation import check_ranges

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


# --------------------------------------------------------------------------- numeric ranges


def _leaf_type(tp: Any) -> Any:
    """The number type of a field (``int``/``float``), through tuples; else ``tp``."""
    if typing.get_origin(tp) is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        leaves = {_leaf_type(a) for a in args}
        assert len(leaves) == 1, f"mixed tuple {tp}"
        return leaves.pop()
    return tp


def _numeric_fields(cls: type, prefix: str = "") -> list[tuple[str, dataclasses.Field, Any]]:
    """``(dotted key, field, annotation)`` of every numeric key of the schema, recursively."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        dotted = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(tp):
            out += _numeric_fields(tp, dotted)
        elif _leaf_type(tp) in (int, float):
            out.append((dotted, f, tp))
    return out


NUMERIC = _numeric_fields(Scenario)


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


def _sample(tp: Any) -> Any:
    """A value of annotation ``tp`` (numbers are 1)."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_sample(args[0])]
        return [_sample(a) for a in args]
    return tp(1)


def _with_first_number(tp: Any, template: Any, value: Any) -> Any:
    """``template`` (of annotation ``tp``) with its first number replaced by ``value``."""
    if typing.get_origin(tp) is not tuple:
        return value
    args = typing.get_args(tp)
    items = list(template) or _sample(tp)
    first = args[0]
    items[0] = _with_first_number(first, items[0], value)
    return items


def _bad_values(f: dataclasses.Field, number: type) -> list[tuple[str, Any]]:
    """NaN, +-inf and, from the field's schema range, one value past each bound."""
    r = field_range(f)
    assert r is not None
    out: list[tuple[str, Any]] = [("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf)]
    if r.ge is not None:
        out.append(("below", number(r.ge - 1)))
    if r.gt is not None:
        out.append(("below", number(r.gt)))
    if r.le is not None:
        out.append(("above", number(r.le + 1)))
    if r.lt is not None:
        out.append(("above", number(r.lt)))
    return out


CASES = [
    pytest.param(key, tp, value, id=f"{key}={label}")
    for key, f, tp in NUMERIC
    for label, value in _bad_values(f, _leaf_type(tp))
]


def test_every_numeric_key_has_a_range_and_its_default_is_in_it():
    assert len(NUMERIC) > 80  # the schema walk found the tables
    missing = [key for key, f, _ in NUMERIC if field_range(f) is None]
    assert missing == []
    for key, f, _ in NUMERIC:
        for v in _flatten(_default(f)):
            assert field_range(f).problem(v) is None, (key, v)
    check_ranges(Scenario(name="defaults"))  # the same through the checker
    # the tracker's former checks are ranges now
    tr = {key: field_range(f) for key, f, _ in NUMERIC if key.startswith("tracker.")}
    assert tr["tracker.budget"].ge == 1 and tr["tracker.bootstrap_frames"].ge == 1
    assert tr["tracker.max_speed_mps"].gt == 0 and tr["tracker.lateral_fraction"].ge == 0


def _flatten(v: Any) -> list[Any]:
    return [x for e in v for x in _flatten(e)] if isinstance(v, tuple | list) else [v]


@pytest.mark.parametrize(("key", "tp", "value"), CASES)
def test_numeric_key_rejects_non_finite_and_out_of_range(key, tp, value):
    f = next(f for k, f, _ in NUMERIC if k == key)
    override = {key.replace(".", "__"): _with_first_number(tp, _default(f), value)}
    with pytest.raises(ScenarioError) as ei:
        load_scenario("urban_grid", **override)
    msg = str(ei.value)
    assert re.search(rf"(?<![\w.]){re.escape(key)}(\[\d+\])*: ", msg), msg
    assert "urban_grid.toml" in msg


def test_reported_failures_now_fail_at_load():
    """The values that used to fail late or change results silently."""
    cases = [
        ({"rate_hz": math.nan}, "rate_hz: must be finite and > 0, got nan"),
        ({"route__cruise_speed_mps": math.nan}, "route.cruise_speed_mps: must be finite"),
        ({"cost__truncation_px": math.nan}, "cost.truncation_px: must be finite"),
        ({"cost__truncation_px": -2}, "cost.truncation_px: must be > 0, got -2.0"),
        ({"route__turn_probability": math.nan},
         r"route.turn_probability: must be finite and in \[0, 1\]"),
        ({"route__turn_probability": 1.5}, r"route.turn_probability: must be in \[0, 1\], got 1.5"),
        ({"outages__intervals_s": [[1.0, math.inf]]},
         r"outages.intervals_s\[0\]\[1\]: must be finite"),
    ]  # fmt: skip
    for override, message in cases:
        with pytest.raises(ScenarioError, match=message):
            load_scenario("urban_grid", **override)


def test_cross_key_checks_still_apply():
    with pytest.raises(ScenarioError, match=r"world.city.building_height_m: expected min <= max"):
        load_scenario("urban_grid", world__city__building_height_m=[30.0, 8.0])
    with pytest.raises(ScenarioError, match=r"world.city.buildings_per_side: expected min <= max"):
        load_scenario("urban_grid", world__city__buildings_per_side=[5, 2])
    with pytest.raises(ScenarioError, match="stereo.num_disparities: must be a positive multiple"):
        load_scenario("urban_grid", stereo__num_disparities=40)
    with pytest.raises(ScenarioError, match=r"gnss.rate_hz: must be in \(0, rate_hz = 10.0\]"):
        load_scenario("urban_grid", gnss__rate_hz=20.0)


# --------------------------------------------------------------------------- tracker checks


def test_tracker_checks_happen_at_load():
    with pytest.raises(ScenarioError, match=r"grid.toml: tracker.budget: must be >= 1, got 0"):
        load_scenario("urban_grid", tracker__budget=0)
    with pytest.raises(ScenarioError, match="tracker.max_speed_mps: must be finite and > 0"):
        load_scenario("urban_grid", tracker={"max_speed_mps": math.nan})
    with pytest.raises(ScenarioError, match="tracker.lateral_fraction: must be >= 0"):
        load_scenario("urban_grid", tracker__lateral_fraction=-0.1)
    # a TrackerConfig built in code is checked by the same ranges (the Track env and
    # the Tracker call it; a ScenarioError is a ValueError)
    from stereoloc_gym.tracking import check_tracker_config

    check_tracker_config(TrackerConfig())
    with pytest.raises(ScenarioError, match=r"tracker.bootstrap_frames: must be >= 1, got 0"):
        check_tracker_config(TrackerConfig(bootstrap_frames=0))


def test_track_env_rejects_a_bad_tracker_key_before_building_anything():
    import gymnasium as gym

    with pytest.raises(ScenarioError, match="tracker.budget: must be >= 1"):
        gym.make("stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid", tracker__budget=0)


# --------------------------------------------------------------------------- suites


SUITE = """name = "s"
seeds = [0]
optimizers = ["pso"]
[overrides]
episode_frames = 8
[[groups]]
name = "fine"
scenario = "urban_grid"
[[groups]]
name = "badtrk"
scenario = "urban_grid"
[groups.overrides]
"""


@pytest.mark.parametrize("line", ["tracker.budget = 0", "tracker__budget = 0"])
def test_suite_with_a_bad_tracker_override_fails_when_loaded(tmp_path, line):
    from stereoloc_gym.bench.suites import SuiteError, load_suite

    p = tmp_path / "s.toml"
    p.write_text(SUITE + line + "\n")
    with pytest.raises(SuiteError) as ei:
        load_suite(p)
    msg = str(ei.value)
    assert str(p) in msg and "groups[1]" in msg and "'badtrk'" in msg
    assert "tracker.budget: must be >= 1, got 0" in msg


def test_suite_top_level_overrides_are_checked(tmp_path):
    from stereoloc_gym.bench.suites import SuiteError, load_suite

    p = tmp_path / "s.toml"
    p.write_text(SUITE.replace("episode_frames = 8", "cost.truncation_px = nan"))
    with pytest.raises(SuiteError, match=r"s.toml: overrides: cost.truncation_px: must be finite"):
        load_suite(p)
    p.write_text(SUITE + "tracker.budgett = 3\n")
    with pytest.raises(SuiteError, match=r"'badtrk'.*unknown key 'tracker.budgett'"):
        load_suite(p)
    p.write_text(SUITE + "rig__ = 3\n")
    with pytest.raises(SuiteError, match=r"s.toml: override 'groups\[1\].overrides.rig__'"):
        load_suite(p)


def test_bench_cli_refuses_the_suite_before_any_cell_runs(tmp_path, capsys):
    from stereoloc_gym.cli import main

    p = tmp_path / "s.toml"
    p.write_text(SUITE + "tracker.budget = 0\n")
    out = tmp_path / "out"
    assert main(["bench", "--suite", str(p), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "tracker.budget" in err and str(p) in err
    assert not out.exists()


def test_suite_and_keyword_overrides_nest_and_merge_alike(tmp_path):
    from stereoloc_gym.bench.suites import load_suite

    p = tmp_path / "s.toml"
    p.write_text(SUITE + 'rig__width = 320\nrig.height = 96\nstereo = { mode = "noise_model" }\n')
    (cell,) = [c for c in load_suite(p).cells() if c.group == "badtrk"]
    assert cell.overrides == {
        "episode_frames": 8, "rig": {"width": 320, "height": 96}, "stereo": {"mode": "noise_model"},
    }  # fmt: skip
    a = load_scenario("urban_grid", **cell.overrides)
    b = load_scenario("urban_grid", episode_frames=8, rig__width=320, rig={"height": 96},
                      stereo__mode="noise_model")  # fmt: skip
    assert a == b and (a.rig.width, a.rig.height) == (320, 96)
    with pytest.raises(ScenarioError, match=r"override 'rig__': empty key part"):
        load_scenario("urban_grid", rig__=3)
    with pytest.raises(ScenarioError, match=r"override 'rig' conflicts"):
        load_scenario("urban_grid", rig__width=320, rig=3)


# --------------------------------------------------------------------------- shipped files


REPO = Path(__file__).resolve().parents[2]


def test_every_shipped_scenario_and_suite_loads():
    from stereoloc_gym.bench.suites import check_suite, load_suite, suite_names

    files = sorted(p.stem for p in (REPO / "scenarios").glob("*.toml"))
    assert files and files == scenario_names()
    for name in files:
        assert load_scenario(name).name == name
    suites = sorted(p.stem for p in (REPO / "scenarios" / "suites").glob("*.toml"))
    assert suites and suites == suite_names()
    for name in suites:
        assert check_suite(load_suite(name)) == [], name


# --------------------------------------------------------------------------- paths


def test_one_resolver_for_files_named_by_a_scenario(tmp_path, monkeypatch):
    from stereoloc_gym.config.paths import resolve_relative

    sub = tmp_path / "sub"
    sub.mkdir()
    scn = sub / "s.toml"
    scn.write_text('name = "s"\n[rig]\ncalibration_file = "calib/c.json"\n')
    monkeypatch.chdir(tmp_path)  # relative to the scenario file, not the working directory
    with pytest.raises(ScenarioError) as ei:
        load_scenario(scn)
    assert str(sub / "calib" / "c.json") in str(ei.value)
    s = load_scenario("urban_grid")
    assert resolve_relative(s, "d/x.ply") == Path(s.source_file).parent / "d" / "x.ply"
    assert resolve_relative(s, "/abs/x.ply") == Path("/abs/x.ply")
    assert resolve_relative(scn, "x.toml") == sub / "x.toml"
    assert resolve_relative(Scenario(name="in code"), "x.ply") == Path("x.ply")


# --------------------------------------------------------------------------- calibration file


PITCHED = (1.0, 0.0, -0.1, 0.0, 1.0, 0.0)  # m, deg


def _calib(tmp_path: Path, name: str, matrix: Any, xyzrpy: Any = PITCHED) -> str:
    from stereoloc_gym.core.rig import CALIBRATION_FORMAT

    data = {"format": CALIBRATION_FORMAT, "vehicle_T_camera_xyzrpy": list(xyzrpy)}
    if matrix is not None:
        data["vehicle_T_camera"] = np.asarray(matrix, dtype=float).tolist()
    path = tmp_path / name
    path.write_text(json.dumps(data), encoding="utf-8")
    return str(path)


def test_calibration_file_matrix_is_checked_at_load(tmp_path):
    from stereoloc_gym.core.rig import aligned_xyzrpy_deg_to_camera

    good = aligned_xyzrpy_deg_to_camera(PITCHED)
    for f in (_calib(tmp_path, "vec.json", None), _calib(tmp_path, "both.json", good)):
        assert load_scenario("urban_grid", rig__calibration_file=f).rig.calibration_file == f
    nan = good.copy()
    nan[0, 3] = np.nan
    scaled = good.copy()
    scaled[:3, :3] *= 1.01
    mirrored = good.copy()
    mirrored[:3, 0] *= -1.0
    last_row = good.copy()
    last_row[3, 0] = 0.5
    other = aligned_xyzrpy_deg_to_camera((1.0, 0.0, -0.1, 0.0, 0.0, 0.0))
    cases = [
        ("nan.json", nan.tolist(), "must be a 4x4 list of finite numbers"),
        ("shape.json", good[:3].tolist(), "must be a 4x4 list of finite numbers"),
        ("scaled.json", scaled, "not a rigid transform: its rotation part is not orthonormal"),
        ("mirror.json", mirrored, "not a rigid transform: its rotation part is a reflection"),
        ("row.json", last_row, r"last row must be \[0, 0, 0, 1\]"),
        ("other.json", other, "disagrees with key 'vehicle_T_camera_xyzrpy'"),
    ]
    for name, matrix, message in cases:
        if name == "nan.json":  # JSON has no NaN: write Python's extension by hand
            f = _calib(tmp_path, name, None)
            data = json.loads(Path(f).read_text())
            data["vehicle_T_camera"] = matrix
            Path(f).write_text(json.dumps(data))
        else:
            f = _calib(tmp_path, name, matrix)
        with pytest.raises(ScenarioError) as ei:
            load_scenario("urban_grid", rig__calibration_file=f)
        msg = str(ei.value)
        assert "rig.calibration_file" in msg and f in msg and "'vehicle_T_camera'" in msg, msg
        assert re.search(message, msg), msg


def test_written_calibration_file_is_what_the_scenario_reads(tmp_path):
    from stereoloc_gym.calibration.offline import CalibrationResult, write_calibration_file
    from stereoloc_gym.config.rigs import tracker_rig
    from stereoloc_gym.core.rig import (
        CalibrationFileError,
        StereoRig,
        aligned_xyzrpy_deg_to_camera,
    )

    T = aligned_xyzrpy_deg_to_camera(PITCHED)
    result = CalibrationResult(
        optimizer="pso", seed=0, budget=10, evaluations=10, wall_time_s=0.1, cost=1.0,
        true_cost=1.0, estimate_xyzrpy=np.array(PITCHED), vehicle_T_camera=T,
        feature_space=0.0, translation_mm=0.0, rotation_deg=0.0, guess_translation_mm=0.0,
        guess_rotation_deg=0.0,
    )  # fmt: skip
    path = write_calibration_file(tmp_path / "c.json", result)
    assert "vehicle_T_camera" in json.loads(path.read_text())
    s = load_scenario("urban_grid", rig__calibration_file=str(path))
    rig = tracker_rig(s, StereoRig.from_config(s.rig))
    assert np.allclose(rig.vehicle_T_camera, T)
    bad = dataclasses.replace(result, vehicle_T_camera=aligned_xyzrpy_deg_to_camera([0.0] * 6))
    with pytest.raises(CalibrationFileError, match="disagrees"):
        write_calibration_file(tmp_path / "bad.json", bad)


def test_deprecated_scenario_module_keeps_the_01_names():
    import importlib
    import sys

    sys.modules.pop("stereoloc_gym.scenario", None)
    with pytest.warns(DeprecationWarning, match=r"moved to stereoloc_gym\.config"):
        old = importlib.import_module("stereoloc_gym.scenario")
    for name in old.__all__:
        assert hasattr(old, name), name
    assert old.load_scenario is load_scenario and old.ScenarioError is ScenarioError
    s = old.load_scenario("urban_grid")
    s = dataclasses.replace(
        s,
        rig=dataclasses.replace(s.rig, calibration_file="c.json"),
        world=dataclasses.replace(s.world, mesh_file="m.glb"),
    )
    here = Path(s.source_file).parent
    assert old.resolve_calibration_path(s) == here / "c.json"
    assert old.resolve_mesh_path(s) == here / "m.glb"


# ------------------------------------------------------------ defaults by world kind


def test_log_scenarios_score_with_the_fast_backend_unless_they_say_otherwise(tmp_path):
    """``cost.backend`` defaults to ``"fast"`` for every ``world.kind = "log"`` scenario
    (shipped or not); the file or an override can still pick the reference."""
    assert load_scenario("kitti06_clip").cost.backend == "fast"
    assert load_scenario("kitti06_clip", cost__backend="pyrender").cost.backend == "pyrender"
    for name in scenario_names():
        scn = load_scenario(name)
        if scn.world.kind == "log":
            assert scn.cost.backend == "fast", name
        else:  # the other kinds keep the reference as their default
            text = (REPO / "scenarios" / f"{name}.toml").read_text()
            if not re.search(r"^backend\s*=", text, re.M):
                assert scn.cost.backend == "pyrender", name
    # a log scenario of the user's own, with and without the key
    data = (REPO / "scenarios" / "data" / "kitti_odometry" / "sequences" / "06").as_posix()
    text = (
        'name = "mine"\n[world]\nkind = "log"\n[log]\nformat = "kitti_odometry"\n'
        f'path = "{data}"\nposes_file = "{data}/poses_0000-0020.txt"\n[map]\nkind = "stereo"\n'
    )
    (tmp_path / "mine.toml").write_text(text)
    assert load_scenario(tmp_path / "mine.toml").cost.backend == "fast"
    (tmp_path / "ref.toml").write_text(text + '[cost]\nbackend = "pyrender"\n')
    assert load_scenario(tmp_path / "ref.toml").cost.backend == "pyrender"
