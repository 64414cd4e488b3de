"""The rig's tracker-side ``vehicle_T_camera``: calibration files and the scenario option."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.rigs import tracker_rig
from stereoloc_gym.config.schema import ScenarioError
from stereoloc_gym.core.rig import (
    CALIBRATION_FORMAT,
    CalibrationFileError,
    StereoRig,
    aligned_xyzrpy_deg_to_camera,
    read_calibration_file,
)

ENV = {"episode_frames": 3, "stereo": {"mode": "noise_model"}, "backend": "fast"}
PITCHED = [1.0, 0.0, -0.1, 0.0, 1.0, 0.0]  # the default transform, pitched by 1 deg


def _write(path, data) -> str:
    path.write_text(json.dumps(data), encoding="utf-8")
    return str(path)


def test_read_calibration_file(tmp_path):
    good = {"format": CALIBRATION_FORMAT, "vehicle_T_camera_xyzrpy": [1, 0, -0.1, 0, 0.5, 0]}
    assert read_calibration_file(_write(tmp_path / "a.json", good)) == (
        1.0, 0.0, -0.1, 0.0, 0.5, 0.0,
    )  # fmt: skip
    cases = [
        ({"vehicle_T_camera_xyzrpy": [0] * 6}, "key 'format'"),
        ({"format": CALIBRATION_FORMAT}, "key 'vehicle_T_camera_xyzrpy'"),
        ({"format": CALIBRATION_FORMAT, "vehicle_T_camera_xyzrpy": [0] * 5},
         "key 'vehicle_T_camera_xyzrpy'"),
        ({"format": CALIBRATION_FORMAT, "vehicle_T_camera_xyzrpy": [0, 0, 0, 0, 0, "x"]},
         "key 'vehicle_T_camera_xyzrpy'"),
    ]  # fmt: skip
    for i, (data, msg) in enumerate(cases):
        p = _write(tmp_path / f"bad{i}.json", data)
        with pytest.raises(CalibrationFileError, match=msg) as ei:
            read_calibration_file(p)
        assert p in str(ei.value)
    (tmp_path / "broken.json").write_text("{", encoding="utf-8")
    with pytest.raises(CalibrationFileError, match="not valid JSON"):
        read_calibration_file(tmp_path / "broken.json")
    with pytest.raises(CalibrationFileError, match="does not exist"):
        read_calibration_file(tmp_path / "missing.json")


def test_scenario_validates_the_option(tmp_path):
    with pytest.raises(ScenarioError, match=r"rig\.calibration_file.*does not exist"):
        load_scenario("urban_grid", rig__calibration_file=str(tmp_path / "none.json"))
    bad = _write(tmp_path / "bad.json", {"format": "other"})
    with pytest.raises(ScenarioError, match=r"rig\.calibration_file.*bad\.json.*'format'"):
        load_scenario("urban_grid", rig__calibration_file=bad)
    with pytest.raises(ScenarioError, match=r"rig\.tracker_vehicle_T_camera: expected 6"):
        load_scenario("urban_grid", rig__tracker_vehicle_T_camera=[1.0, 0.0])
    good = _write(tmp_path / "good.json",
                  {"format": CALIBRATION_FORMAT, "vehicle_T_camera_xyzrpy": PITCHED})  # fmt: skip
    with pytest.raises(ScenarioError, match="not both"):
        load_scenario("urban_grid", rig__calibration_file=good,
                      rig__tracker_vehicle_T_camera=PITCHED)  # fmt: skip


def test_tracker_rig_takes_the_option(tmp_path):
    s = load_scenario("urban_grid")
    rig = StereoRig.from_config(s.rig)
    assert tracker_rig(s, rig) is rig
    s2 = load_scenario("urban_grid", rig__tracker_vehicle_T_camera=PITCHED)
    r2 = tracker_rig(s2, StereoRig.from_config(s2.rig))
    assert np.allclose(r2.vehicle_T_camera, aligned_xyzrpy_deg_to_camera(PITCHED))
    assert np.array_equal(StereoRig.from_config(s2.rig).vehicle_T_camera, rig.vehicle_T_camera)
    f = _write(tmp_path / "c.json", {"format": CALIBRATION_FORMAT,
                                     "vehicle_T_camera_xyzrpy": PITCHED})  # fmt: skip
    s3 = load_scenario("urban_grid", rig__calibration_file=f)
    r3 = tracker_rig(s3, StereoRig.from_config(s3.rig))
    assert np.array_equal(r3.vehicle_T_camera, r2.vehicle_T_camera)


def test_env_tracker_cost_uses_the_option_and_the_sensors_do_not(make_env):
    """The observation is the same; the cost at the true pose is not (and is the same
    when the option repeats the true transform)."""

    def first_frame(**rig):
        env = make_env("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", **ENV,
                       **({"rig": rig} if rig else {}))  # fmt: skip
        obs, _ = env.reset(seed=0)
        u = env.unwrapped
        truth = u.source.true_trajectory()[0]
        return obs, float(u.problem().cost(truth[None])[0]), u

    obs0, cost0, u0 = first_frame()
    obs1, cost1, u1 = first_frame(tracker_vehicle_T_camera=PITCHED)
    obs2, cost2, _ = first_frame(tracker_vehicle_T_camera=[1.0, 0.0, -0.1, 0.0, 0.0, 0.0])
    assert np.array_equal(obs0["depth_m"], obs1["depth_m"])
    assert np.array_equal(obs0["mask"], obs1["mask"])
    assert np.array_equal(u0.rig.vehicle_T_camera, u1.rig.vehicle_T_camera)
    assert not np.allclose(u1.tracker_rig.vehicle_T_camera, u1.rig.vehicle_T_camera)
    assert cost1 > cost0 + 0.1  # a 1 deg pitch error is visible in the cost
    assert cost2 == cost0
