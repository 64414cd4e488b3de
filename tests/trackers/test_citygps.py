"""``citygps``: the tracker by name, its parameters and map file, and a short drive
without GNSS (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.errors import InvalidValueError, ServiceUnavailableError
from stereoloc_gym.trackers import available_trackers, make_tracker
from stereoloc_gym.trackers.bundle import point_errors
from stereoloc_gym.trackers.citygps import CityGpsTracker
from stereoloc_gym.trackers.landmark_map import MapFileError, load_map, save_map
from stereoloc_gym.trackers.landmarks import Tracks
from stereoloc_gym.trackers.protocol import MapServices, TrackerContext

#: GNSS off from 0.5 s: 5 bootstrap frames (0.0-0.4 s), then tracked frames only.
NO_GNSS_AFTER_BOOTSTRAP = {"outages": {"intervals_s": [[0.5, 1000.0]]}}


def _context(rig, available, drive=None):
    def no_drive():
        raise AssertionError("the mapping drive was asked for")

    services = MapServices(
        scenario="test_street", map_model=None, available=available, view=None,
        vehicle_T_camera=rig.vehicle_T_camera, mapping_drive=drive or no_drive,
    )  # fmt: skip
    return TrackerContext("test_street", rig, 10.0, TrackerConfig(), services)


def test_citygps_is_registered_and_needs_images_and_a_mapping_drive(rig):
    assert "citygps" in available_trackers()
    with pytest.raises(ServiceUnavailableError, match=r"'citygps' needs the 'mapping_drive'"):
        make_tracker("citygps", _context(rig, ("images", "virtual_view")), np.random.default_rng(0))
    with pytest.raises(ServiceUnavailableError, match=r"'citygps' needs the 'images'"):
        make_tracker("citygps", _context(rig, ("mapping_drive",)), np.random.default_rng(0))


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"descriptor": "sift"}, "unknown descriptor 'sift'"),
        ({"bootstrap_weight": 1.5}, r"bootstrap_weight must be in \[0, 1\]"),
        ({"neighbours": 0}, "neighbours must be at least 1"),
    ],
)
def test_bad_parameters_are_refused_before_any_mapping(rig, params, message):
    ctx = _context(rig, ("images", "mapping_drive"))
    with pytest.raises(InvalidValueError, match=message):
        CityGpsTracker(ctx, np.random.default_rng(0), **params)


def test_a_corrupt_map_file_fails_at_construction_naming_it(rig, tmp_path):
    path = tmp_path / "street_map.npz"
    path.write_bytes(b"not a map")
    ctx = _context(rig, ("images", "mapping_drive"))
    with pytest.raises(MapFileError, match="street_map.npz"):
        make_tracker("citygps", ctx, np.random.default_rng(0), map_path=str(path))
    assert path.read_bytes() == b"not a map"  # left as it was


@pytest.mark.slow
def test_citygps_tracks_30_frames_without_gnss_under_half_a_metre(tmp_path, rig):
    """The issue's done-criteria on a short synthetic drive: after pruning every
    landmark's back-projection error is under 2 px; 30 frames without GNSS under
    0.5 m mean error. (~3 min on two cores: a 35-frame mapping drive and episode.)"""
    path = tmp_path / "urban_grid_map.npz"
    res = run_episode(
        scenario="urban_grid", tracker="citygps", seed=0, episode_frames=35,
        tracker_params={"map_path": str(path)}, tracker_errors="raise",
        **NO_GNSS_AFTER_BOOTSTRAP,
    )  # fmt: skip
    tracked = [r for r in res.records if r.mode == "track"]
    assert len(tracked) == 30 and not any(r.gnss_valid for r in tracked)
    mean_t = float(np.mean([r.translation_m for r in tracked]))
    assert mean_t < 0.5, mean_t
    assert float(np.mean([r.rotation_deg for r in tracked])) < 1.0
    assert not res.counts_evaluations

    m = load_map(path)  # the map the tracker built, saved by it
    info = m.build_info
    assert info["frames"] == 35 and info["landmarks"] > 500 and info["build_s"] > 0
    tracks = Tracks(m.obs_frame, m.obs_landmark, m.obs_uvd, m.obs_descriptors,
                    m.descriptor, len(m.world_T_vehicle))  # fmt: skip
    m.check_rig(rig, str(path))  # urban_grid has the default rig
    np.testing.assert_array_equal(m.vehicle_T_camera, rig.vehicle_T_camera)
    _, err = point_errors(m.world_T_vehicle, m.points, tracks, rig)
    assert err.max() < 2.0  # every landmark under 2 px after pruning
    np.testing.assert_allclose(err, m.error_px, atol=1e-9)
    back = load_map(save_map(m, tmp_path / "copy.npz"))
    np.testing.assert_array_equal(back.points, m.points)
    np.testing.assert_array_equal(back.obs_descriptors, m.obs_descriptors)


def test_tracked_frames_never_read_gnss():
    """The localization reads images and odometry only: no ``gnss`` attribute is
    touched in the tracked-frame code (the bootstrap's Kalman pose comes from the
    protocol, through the history)."""
    import ast
    import inspect
    import textwrap

    for fn in (CityGpsTracker.track, CityGpsTracker.localize, CityGpsTracker._candidates):
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
        names = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        names |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        assert not {n for n in names if "gnss" in n.lower()}, fn.__name__
