"""The map services and frame sensors a tracker gets: mapping drive, laser, virtual
views, and the errors of a service the scenario cannot give."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import stereoloc_gym  # noqa: F401
from stereoloc_gym.errors import ServiceUnavailableError, StateError
from stereoloc_gym.sources.mapping import MAX_LATERAL_OFFSET_M, MappingFrame

FRAMES = 6


@pytest.fixture(scope="module")
def env():
    e = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=FRAMES,
                 stereo__mode="noise_model")  # fmt: skip
    yield e
    e.close()


def test_services_of_a_synthetic_mesh_world(env) -> None:
    u = env.unwrapped
    assert u.services() == {"images", "laser", "mapping_drive", "virtual_scan", "virtual_view"}
    with pytest.raises(StateError, match="reset"):
        u.tracker_context().services.mapping_drive()


@pytest.mark.slow  # renders two mapping drives
def test_mapping_drive_is_another_pass_drawn_from_the_seed(env) -> None:
    u = env.unwrapped
    env.reset(seed=4)
    truth = u.source.true_trajectory()
    first_obs_gnss = u.problem().prior.gnss_world_T_vehicle.copy()
    drive = u.tracker_context().services.mapping_drive()
    assert len(drive.frames) == FRAMES and abs(drive.lateral_offset_m) <= MAX_LATERAL_OFFSET_M
    assert all(f.gnss.valid for f in drive.frames)  # surveyed with GNSS on every frame
    assert not hasattr(drive.frames[0], "world_T_vehicle_true")
    assert set(MappingFrame.__dataclass_fields__) == {
        "index", "t_s", "left", "right", "depth_m", "gnss", "speed_mps", "yaw_rate_rps"
    }  # fmt: skip
    # the same streets, a lateral offset away (GNSS noise of about a metre on top)
    d = np.linalg.norm(
        np.array([f.gnss.position_m for f in drive.frames]) - truth[:, :3, 3], axis=1
    )
    assert d.max() < abs(drive.lateral_offset_m) + 6.0
    # its own sensor noise: not the episode's GNSS
    assert not np.allclose(drive.frames[0].gnss.position_m, first_obs_gnss[:3, 3])
    assert drive.frames[2].right.shape == drive.frames[2].left.shape
    # the right camera's image, rendered though the noise-model mode renders only the left
    assert not np.array_equal(drive.frames[2].right, drive.frames[2].left)
    # the same seed gives the same drive; asking for it moved no episode draw
    again = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=FRAMES,
                     stereo__mode="noise_model")  # fmt: skip
    try:
        again.reset(seed=4)
        d2 = again.unwrapped.tracker_context().services.mapping_drive()
        assert d2.lateral_offset_m == drive.lateral_offset_m
        assert all(np.array_equal(a.left, b.left) and np.array_equal(a.depth_m, b.depth_m)
                   for a, b in zip(drive.frames, d2.frames, strict=True))  # fmt: skip
        assert np.array_equal(again.unwrapped.source.true_trajectory(), truth)
    finally:
        again.close()


def test_laser_and_virtual_scan_agree_where_the_map_is_the_world(env) -> None:
    u = env.unwrapped
    env.reset(seed=1)
    p = u.problem()
    scan = p.laser_scan
    assert scan is p.laser_scan  # simulated once per frame
    assert len(scan.angles_rad) == 361 and scan.valid.sum() > 100
    truth = u.source.true_trajectory()[0]
    virtual = u.tracker_context().services.virtual_scan(truth)
    both = scan.valid & virtual.valid
    # the map is the world's static parts: at the true pose the ranges agree but for
    # the noise and the clutter the map lacks
    assert np.median(np.abs(scan.ranges_m[both] - virtual.ranges_m[both])) < 0.05
    view = u.tracker_context().services.virtual_view(truth)
    assert view.color.shape == p.left_image.shape and view.depth_m.max() > 0


@pytest.mark.slow  # builds the clip's stereo map (about 20 s)
def test_a_recorded_drive_with_a_point_map() -> None:
    """A real log: images (both cameras recorded) and virtual views, but no laser, no
    mapping drive, and no virtual scan (its map is a point cloud)."""
    e = gym.make("stereoloc_gym:StereoLoc-v0", scenario="kitti06_clip")
    try:
        u = e.unwrapped
        assert u.services() == {"images", "virtual_view"}
        e.reset(seed=0)
        p = u.problem()
        assert p.left_image.shape[:2] == p.depth_m.shape
        with pytest.raises(
            ServiceUnavailableError, match=r"frame 0: kitti06_clip gives no 'laser'"
        ):
            _ = p.laser_scan
        ctx = u.tracker_context()
        with pytest.raises(ServiceUnavailableError, match="'virtual_scan'.*'kitti06_clip'"):
            ctx.services.virtual_scan(np.eye(4))
        with pytest.raises(ServiceUnavailableError, match="'mapping_drive'.*'kitti06_clip'"):
            ctx.services.mapping_drive()
    finally:
        e.close()
