"""``citymodel_laser``: registered by name, refused where the scenario has no laser,
and on short urban_grid drives (real rendering, real ray-cast scans) it holds the
vehicle's horizontal pose to centimetres where odometry alone drifts."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from stereoloc_gym.config import load_scenario
from stereoloc_gym.core.geometry import matrix_to_xyzrpy
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.errors import InvalidValueError, ServiceUnavailableError
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.sensing.laser import LaserConfig
from stereoloc_gym.sensing.laser_sim import map_scanner
from stereoloc_gym.trackers.citymodel_laser import CityModelLaserTracker
from stereoloc_gym.trackers.protocol import MapServices, TrackerContext
from stereoloc_gym.trackers.registry import available_trackers, make_tracker

#: Short drives: noise-model depth (the tracker reads the laser, not the depth), the
#: GNSS outage from 0.5 s on (5 bootstrap frames, then tracked frames only).
SHORT = {
    "stereo__mode": "noise_model",
    "outages__intervals_s": [[0.5, 7.5]],
    "tracker__bootstrap_frames": 5,
}


def test_registered_by_name() -> None:
    assert "citymodel_laser" in available_trackers()
    assert CityModelLaserTracker.requires == frozenset({"laser", "virtual_scan"})


def _context(available: tuple[str, ...]) -> TrackerContext:
    """A context over a box-room map (no env): enough to build the tracker."""
    scenario = load_scenario("urban_grid")
    cfg = LaserConfig()
    room = MapModel(kind="mesh", mesh=trimesh.creation.box(extents=[30.0, 20.0, 5.0]))
    services = MapServices(
        scenario="urban_grid", map_model=room, available=available, view=None,
        vehicle_T_camera=np.eye(4), laser_config=cfg, scan=map_scanner(room, cfg).scan,
    )  # fmt: skip
    return TrackerContext(
        scenario="urban_grid", rig=StereoRig.from_config(scenario.rig), rate_hz=10.0,
        config=scenario.tracker, services=services,
    )  # fmt: skip


def test_refused_without_a_laser() -> None:
    ctx = _context(("virtual_view", "virtual_scan"))
    with pytest.raises(ServiceUnavailableError, match="'citymodel_laser' needs the 'laser'"):
        make_tracker("citymodel_laser", ctx, np.random.default_rng(0))


def test_bad_parameters() -> None:
    ctx = _context(("laser", "virtual_scan"))
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidValueError, match="unknown parameters"):
        make_tracker("citymodel_laser", ctx, rng, pitch=1.0)
    with pytest.raises(InvalidValueError, match="pitch_deg must be finite numbers including 0"):
        make_tracker("citymodel_laser", ctx, rng, pitch_deg=(-1.0, 1.0))
    with pytest.raises(InvalidValueError, match="max_pair_m"):
        make_tracker("citymodel_laser", ctx, rng, max_pair_m=-1.0)
    with pytest.raises(InvalidValueError, match="attitude must be 'road' or 'search'"):
        make_tracker("citymodel_laser", ctx, rng, attitude="level")
    with pytest.raises(InvalidValueError, match="ride_height_m"):
        make_tracker("citymodel_laser", ctx, rng, ride_height_m=0.0)


@pytest.mark.slow
def test_untrusted_alignments_fall_back_to_odometry(make_env) -> None:
    """With more returns required than the scanner has beams, every tracked frame is
    the odometry prediction, exactly dead reckoning's estimate."""
    laser = run_episode(
        make_env(scenario="urban_grid", episode_frames=9, **SHORT),
        tracker="citymodel_laser",
        seed=0,
        tracker_params={"min_points": 10_000},
        tracker_errors="raise",
    )
    dead = run_episode(
        make_env(scenario="urban_grid", episode_frames=9, **SHORT),
        tracker="dead_reckoning",
        seed=0,
        tracker_errors="raise",
    )
    np.testing.assert_allclose(laser.estimates, dead.estimates, atol=1e-9)


def _errors(result, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Horizontal error (m), |height error| (m) and |yaw error| (deg), tracked frames."""
    track = [i for i, r in enumerate(result.records) if r.mode == "track"]
    rel = [matrix_to_xyzrpy(np.linalg.inv(truth[i]) @ result.estimates[i]) for i in track]
    e = np.array(rel)
    return np.hypot(e[:, 0], e[:, 1]), np.abs(e[:, 2]), np.abs(np.degrees(e[:, 5]))


@pytest.mark.slow
def test_tracks_a_30_frame_urban_grid_drive(make_env) -> None:
    """30 frames (25 tracked, no GNSS): mean horizontal error under 0.05 m, height
    error under 0.02 m (seated on the map's road), yaw error under 0.1 deg (measured on
    seed 0: 0.004 m, 0.000 m, 0.005 deg over 55 frames), against dead reckoning's
    0.5 m horizontal and 0.65 m height error from the same hand-over."""
    env = make_env(scenario="urban_grid", episode_frames=30, **SHORT)
    res = run_episode(env, tracker="citymodel_laser", seed=0, tracker_errors="raise")
    truth = env.unwrapped.source.true_trajectory()
    horiz, dz, yaw = _errors(res, truth)
    assert len(horiz) == 25
    assert horiz.mean() < 0.05 and horiz.max() < 0.2
    assert dz.mean() < 0.02
    assert yaw.mean() < 0.1
    assert res.summary_tracked is not None and math.isfinite(res.ms_per_frame)
    env2 = make_env(scenario="urban_grid", episode_frames=30, **SHORT)
    dead = run_episode(env2, tracker="dead_reckoning", seed=0, tracker_errors="raise")
    d_horiz, d_dz, _ = _errors(dead, env2.unwrapped.source.true_trajectory())
    assert horiz.mean() < 0.2 * d_horiz.mean() and dz.mean() < 0.2 * d_dz.mean()
