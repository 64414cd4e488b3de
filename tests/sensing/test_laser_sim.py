"""The mesh ray-cast laser scanner: exact ranges in a hand-made room, noise from the
Generator only, clutter per frame, the map's virtual scanner."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from stereoloc_gym.errors import (
    InvalidTypeError,
    InvalidValueError,
    ServiceUnavailableError,
)
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.sensing.laser import LaserConfig
from stereoloc_gym.sensing.laser_sim import MeshScanner, map_scanner, scan_world, world_scanner
from stereoloc_gym.world.types import Actor, Label, MeshPart, World


def _room(ex: float = 10.0, ey: float = 6.0, ez: float = 4.0) -> trimesh.Trimesh:
    """A closed box room centred on the origin (walls at x = +-ex/2, y = +-ey/2)."""
    return trimesh.creation.box(extents=[ex, ey, ez])


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, z]
    return T


def _box_ranges(
    angles: np.ndarray, x: float, y: float, yaw: float, hx: float, hy: float
) -> np.ndarray:
    """Exact distance from (x, y) along world heading yaw + angle to the box's walls."""
    a = yaw + angles
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (hx - x) / c, np.where(c < 0, (-hx - x) / c, np.inf))
        ty = np.where(s > 0, (hy - y) / s, np.where(s < 0, (-hy - y) / s, np.inf))
    return np.minimum(tx, ty)


def test_room_ranges_are_exact() -> None:
    cfg = LaserConfig(max_range_m=40.0)
    scanner = MeshScanner([_room()], cfg)
    x, y, yaw = 1.2, -0.7, math.radians(20.0)
    scan = scanner.scan(_pose(x, y, 0.3, yaw))
    assert scan.ranges_m.shape == (361,)
    np.testing.assert_allclose(scan.angles_rad, cfg.angles_rad)
    want = _box_ranges(cfg.angles_rad, x, y, yaw, 5.0, 3.0)
    np.testing.assert_allclose(scan.ranges_m, want, atol=1e-6)
    # right, forward, left beams of the unrotated scanner at the origin
    s0 = scanner.scan(_pose())
    np.testing.assert_allclose(s0.ranges_m[[0, 180, 360]], [3.0, 5.0, 3.0], atol=1e-6)


def test_points_lie_on_the_walls() -> None:
    scan = MeshScanner([_room()], LaserConfig()).scan(_pose())
    p = scan.points_xy()
    on_x = np.isclose(np.abs(p[:, 0]), 5.0, atol=1e-6)
    on_y = np.isclose(np.abs(p[:, 1]), 3.0, atol=1e-6)
    on_wall = on_x | on_y
    assert on_wall.all()


def test_beyond_max_range_returns_zero() -> None:
    cfg = LaserConfig(max_range_m=4.0)
    scan = MeshScanner([_room()], cfg).scan(_pose())
    want = _box_ranges(cfg.angles_rad, 0.0, 0.0, 0.0, 5.0, 3.0)
    np.testing.assert_array_equal(scan.valid, want <= 4.0)
    np.testing.assert_allclose(scan.ranges_m[scan.valid], want[want <= 4.0], atol=1e-6)
    assert (scan.ranges_m[~scan.valid] == 0).all()
    # nothing at all: an open plane under the scanner, never hit by horizontal beams
    floor = trimesh.Trimesh([[-50, -50, -1], [50, -50, -1], [0, 50, -1]], [[0, 1, 2]])
    assert not MeshScanner([floor], cfg).scan(_pose()).valid.any()


def test_tilted_scanner_hits_the_floor() -> None:
    """A scanner pitched down by 10 deg, 0.6 m above the floor: the forward beam meets
    the floor at 0.6 / sin(10 deg)."""
    floor = trimesh.Trimesh([[-50, -50, 0], [50, -50, 0], [0, 50, 0]], [[0, 1, 2]])
    T = _pose(z=0.6)
    p = math.radians(10.0)
    T[:3, :3] = [[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]]
    scan = MeshScanner([floor], LaserConfig()).scan(T)
    assert scan.ranges_m[180] == pytest.approx(0.6 / math.sin(p), abs=1e-6)


def test_noise_comes_from_the_generator_only() -> None:
    cfg = LaserConfig(sigma_m=0.05)
    scanner = MeshScanner([_room()], cfg)
    clean = scanner.scan(_pose())
    a = scanner.scan(_pose(), np.random.default_rng(3))
    b = scanner.scan(_pose(), np.random.default_rng(3))
    np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
    d = a.ranges_m - clean.ranges_m
    assert 0.03 < d.std() < 0.07 and abs(d.mean()) < 0.02
    np.testing.assert_array_equal(clean.ranges_m, scanner.scan(_pose()).ranges_m)
    quiet = MeshScanner([_room()], LaserConfig(sigma_m=0.0)).scan(_pose(), np.random.default_rng(3))
    np.testing.assert_allclose(quiet.ranges_m, clean.ranges_m)


def test_extra_meshes_occlude_for_one_scan_only() -> None:
    scanner = MeshScanner([_room()], LaserConfig())
    post = trimesh.creation.box(extents=[0.4, 0.4, 2.0])
    post.apply_translation([2.0, 0.0, 0.0])
    with_post = scanner.scan(_pose(), extra_meshes=[post])
    assert with_post.ranges_m[180] == pytest.approx(1.8, abs=1e-6)
    assert scanner.scan(_pose()).ranges_m[180] == pytest.approx(5.0, abs=1e-6)


def _world_with_actor() -> tuple[World, tuple[Actor, ...]]:
    world = World(parts=(MeshPart("walls", Label.BUILDING, _room(20.0, 20.0, 5.0)),), streets=None)
    car = trimesh.creation.box(extents=[1.0, 1.0, 1.5])
    car.apply_translation([0.0, 0.0, 0.75])
    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    poses[:, 0, 3] = [3.0, 6.0, 50.0]  # ahead at 3 m, then 6 m, then gone (outside the room)
    return world, (Actor(Label.MOVING_CAR, car, poses),)


def test_scan_world_poses_actors_per_frame() -> None:
    world, actors = _world_with_actor()
    cfg = LaserConfig()
    T = _pose(z=0.6)
    r = [scan_world(world, actors, k, T, cfg, None).ranges_m[180] for k in range(4)]
    assert r[0] == pytest.approx(2.5, abs=1e-6)
    assert r[1] == pytest.approx(5.5, abs=1e-6)
    assert r[2] == pytest.approx(10.0, abs=1e-6)
    assert r[3] == pytest.approx(10.0, abs=1e-6)  # past the actor's track: its last pose
    # the static scene is built once per world and shared
    assert world_scanner(world, cfg) is world_scanner(world, cfg)


def test_map_scanner_and_point_maps() -> None:
    cfg = LaserConfig()
    room = _room()
    by_mesh = map_scanner(MapModel(kind="mesh", mesh=room), cfg).scan(_pose())
    by_parts = map_scanner(
        MapModel(kind="mesh", parts=(MeshPart("w", Label.BUILDING, room),)), cfg
    ).scan(_pose())
    np.testing.assert_allclose(by_mesh.ranges_m, by_parts.ranges_m)
    pts = MapModel(kind="points", points_m=np.zeros((10, 3), np.float32))
    with pytest.raises(ServiceUnavailableError, match="'points' map has no virtual laser scan"):
        map_scanner(pts, cfg)


def test_bad_input() -> None:
    cfg = LaserConfig()
    with pytest.raises(InvalidValueError, match="at least one mesh"):
        MeshScanner([], cfg)
    with pytest.raises(InvalidTypeError, match=r"meshes\[0\]"):
        MeshScanner([np.zeros((3, 3))], cfg)  # type: ignore[list-item]
    with pytest.raises(InvalidTypeError, match="LaserConfig"):
        MeshScanner([_room()], {"fov_deg": 180})  # type: ignore[arg-type]
    scanner = MeshScanner([_room()], cfg)
    with pytest.raises(InvalidValueError, match=r"world_T_laser .*\(3, 3\)"):
        scanner.scan(np.eye(3))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(InvalidValueError, match="non-finite"):
        scanner.scan(bad)
    with pytest.raises(InvalidTypeError, match="Generator"):
        scanner.scan(np.eye(4), rng=3)  # type: ignore[arg-type]
    world, actors = _world_with_actor()
    with pytest.raises(InvalidValueError, match="frame k"):
        scan_world(world, actors, -1, np.eye(4), cfg, None)
