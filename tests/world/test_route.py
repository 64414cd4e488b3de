"""Routes over the street graph and along waypoints."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.config.schema import CityConfig, RouteConfig
from stereoloc_gym.core.geometry import matrix_to_xyzrpy
from stereoloc_gym.world.city import generate_city
from stereoloc_gym.world.route import (
    ANTENNA_HEIGHT_M,
    PITCH_PER_LONG_ACCEL_DEG,
    ROLL_PER_LAT_ACCEL_DEG,
    generate_route,
    route_length_m,
)
from stereoloc_gym.world.types import World

RATE = 10.0


@pytest.fixture(scope="module")
def world():
    return generate_city(CityConfig(), 0)


def _street_distance(world: World, xy: np.ndarray) -> np.ndarray:
    st = world.streets
    a, b = st.nodes_xy[st.edges[:, 0]], st.nodes_xy[st.edges[:, 1]]
    ab = b - a
    ap = xy[:, None] - a[None]
    u = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    return np.linalg.norm(ap - u[..., None] * ab, axis=-1).min(axis=1)


@pytest.fixture(scope="module")
def routes(world):
    cfg = RouteConfig()
    n = int(cfg.length_m / cfg.cruise_speed_mps * RATE)
    return [generate_route(world, cfg, RATE, n, np.random.default_rng(s)) for s in range(6)]


def test_deterministic(world):
    cfg = RouteConfig()
    a = generate_route(world, cfg, RATE, 300, np.random.default_rng(7))
    b = generate_route(world, cfg, RATE, 300, np.random.default_rng(7))
    c = generate_route(world, cfg, RATE, 300, np.random.default_rng(8))
    assert np.array_equal(a.world_T_vehicle, b.world_T_vehicle)
    assert np.array_equal(a.speed_mps, b.speed_mps)
    assert not np.array_equal(a.world_T_vehicle, c.world_T_vehicle)


def test_sampling_and_height(routes):
    for tr in routes:
        n = len(tr)
        np.testing.assert_allclose(tr.t_s, np.arange(n) / RATE)
        assert tr.world_T_vehicle.shape == (n, 4, 4)
        np.testing.assert_allclose(tr.world_T_vehicle[:, 2, 3], ANTENNA_HEIGHT_M)


def test_stays_on_streets(world, routes):
    half = world.streets.width_m / 2
    for tr in routes:
        d = _street_distance(world, tr.world_T_vehicle[:, :2, 3])
        assert d.max() <= half - 0.9  # the whole car body stays on the carriageway


def test_length_matches_speed_integral(routes):
    for tr in routes:
        integral = np.trapezoid(tr.speed_mps, tr.t_s)
        assert abs(route_length_m(tr) - integral) < 0.01 * integral + 1.0
        assert route_length_m(tr) > 700.0


def test_speed_consistent_with_positions(routes):
    for tr in routes:
        p = tr.world_T_vehicle[:, :2, 3]
        fd = np.linalg.norm(np.diff(p, axis=0), axis=1) * RATE
        mid = 0.5 * (tr.speed_mps[1:] + tr.speed_mps[:-1])
        assert np.abs(fd - mid).max() < 0.1


def test_yaw_rate_consistent_with_heading(routes):
    for tr in routes:
        yaw = np.unwrap(matrix_to_xyzrpy(tr.world_T_vehicle)[:, 5])
        w = tr.yaw_rate_rps
        step = np.diff(yaw) - 0.5 * (w[1:] + w[:-1]) / RATE
        # exact on lines and arcs; off by at most half a step where the curvature jumps
        assert np.all(np.abs(step) <= 0.5 * np.abs(np.diff(w)) / RATE + 1e-3)
        assert abs((yaw[-1] - yaw[0]) - np.trapezoid(w, tr.t_s)) < 0.05 * np.abs(w).sum() / RATE
        # heading follows the direction of travel
        v = np.diff(tr.world_T_vehicle[:, :2, 3], axis=0)
        course = np.arctan2(v[:, 1], v[:, 0])
        err = (course - 0.5 * (yaw[1:] + yaw[:-1]) + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(err).max() < 0.1


def test_turns_and_speed_bounds(routes):
    cfg = RouteConfig()
    n_turns = 0
    for tr in routes:
        assert tr.speed_mps.max() <= cfg.cruise_speed_mps + 1e-9
        assert tr.speed_mps.min() >= 0.0
        acc = np.diff(tr.speed_mps) * RATE
        assert np.abs(acc).max() <= cfg.max_accel_mps2 * 1.05
        turning = np.abs(tr.yaw_rate_rps) > 0.1
        assert np.all(tr.speed_mps[turning] <= cfg.turn_speed_mps + 0.05)
        n_turns += int(np.sum(np.diff(turning.astype(int)) == 1))
    assert n_turns >= len(routes)  # ~1 km routes contain turns


def test_pitch_roll_bounds(routes):
    cfg = RouteConfig()
    for tr in routes:
        rpy = matrix_to_xyzrpy(tr.world_T_vehicle)
        lat = np.abs(tr.speed_mps * tr.yaw_rate_rps).max()
        roll_max = cfg.roll_amplitude_deg + ROLL_PER_LAT_ACCEL_DEG * lat
        pitch_max = cfg.pitch_amplitude_deg + PITCH_PER_LONG_ACCEL_DEG * cfg.max_accel_mps2
        assert np.degrees(np.abs(rpy[:, 3])).max() <= roll_max + 1e-6
        assert np.degrees(np.abs(rpy[:, 4])).max() <= pitch_max + 1e-6
        assert np.degrees(np.abs(rpy[:, 3])).max() > 0.01


def test_long_episode_keeps_driving(world):
    cfg = RouteConfig(length_m=200.0)
    tr = generate_route(world, cfg, RATE, 1500, np.random.default_rng(3))
    assert route_length_m(tr) > 1000.0
    assert tr.speed_mps[-100:].min() > 1.0
    d = _street_distance(world, tr.world_T_vehicle[:, :2, 3])
    assert d.max() <= world.streets.width_m / 2


def test_waypoints_for_mesh_worlds():
    w = World(parts=(), streets=None)
    with pytest.raises(ValueError, match="route.waypoints_xy"):
        generate_route(w, RouteConfig(), RATE, 10, np.random.default_rng(0))
    cfg = RouteConfig(waypoints_xy=((0.0, 0.0), (100.0, 0.0), (100.0, 80.0)), ground_z_m=2.0)
    tr = generate_route(w, cfg, RATE, 400, np.random.default_rng(0))
    p = tr.world_T_vehicle[:, :3, 3]
    np.testing.assert_allclose(p[:, 2], 2.0 + ANTENNA_HEIGHT_M)
    # near the polyline, ends stopped at the last waypoint
    near_a = np.abs(p[:, 1]) * (p[:, 0] < 90)
    assert near_a.max() < 1e-6
    np.testing.assert_allclose(p[-1, :2], [100.0, 80.0], atol=0.05)
    assert tr.speed_mps[-1] == 0.0
    assert np.abs(np.diff(tr.speed_mps) * RATE).max() <= cfg.max_accel_mps2 * 1.05


# ------------------------------------------------------------------ through a zone


@pytest.fixture(scope="module")
def tunnel_scenario():
    from stereoloc_gym.config.loading import load_scenario

    s = load_scenario("tunnel")
    return s, generate_city(s.world.city, s.world.seed)


def _in_zone(poly: np.ndarray, xy: np.ndarray) -> np.ndarray:
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    return np.all((xy >= lo) & (xy <= hi), axis=1)


def test_tunnel_scenario_drives_through_the_tunnel(tunnel_scenario):
    from stereoloc_gym.sensing.sensors import outage_mask

    s, world = tunnel_scenario
    assert s.route.through_zone == "tunnel" and s.outages.intervals_s == ()
    zone = world.zones["tunnel"]
    starts = set()
    for seed in range(4):
        tr = generate_route(
            world, s.route, s.rate_hz, s.episode_frames, np.random.default_rng(seed)
        )
        xy = tr.world_T_vehicle[:, :2, 3]
        inside = _in_zone(zone, xy)
        idx = np.flatnonzero(inside)
        assert len(idx) and np.all(np.diff(idx) == 1)  # one contiguous pass
        assert abs(tr.t_s[idx[0]] - 5.0) <= 1.0
        assert abs(len(idx) / s.rate_hz - 60.0) <= 3.0
        assert idx[-1] < len(tr) - 1  # the episode ends after leaving the tunnel
        # straight from the start until past the exit, in the right-hand lane
        assert np.abs(tr.yaw_rate_rps[: idx[-1] + 1]).max() < 1e-9
        mask = outage_mask(tr.t_s, xy, s.outages, world.zones)
        assert np.array_equal(mask, inside)
        starts.add(tuple(np.round(xy[0])))
    assert len(starts) == 2  # both tunnel ends get used


def test_through_zone_lane_and_heading(tunnel_scenario):
    _, world = tunnel_scenario
    zone = world.zones["tunnel"]
    cy = zone[:, 1].mean()
    cfg = RouteConfig(through_zone="tunnel", lead_in_m=30.0, cruise_speed_mps=10.0)
    for seed in range(4):
        tr = generate_route(world, cfg, RATE, 900, np.random.default_rng(seed))
        xy = tr.world_T_vehicle[:, :2, 3]
        yaw = matrix_to_xyzrpy(tr.world_T_vehicle[:1])[0, 5]
        fwd = np.array([np.cos(yaw), np.sin(yaw)])
        right = np.array([fwd[1], -fwd[0]])
        # right-hand lane of the zone's street, heading along it into the zone
        assert abs(abs(fwd[0]) - 1.0) < 1e-9
        assert (zone.mean(axis=0) - xy[0]) @ fwd > 0
        np.testing.assert_allclose((xy[0] - [xy[0, 0], cy]) @ right, cfg.lane_offset_m)
        idx = np.flatnonzero(_in_zone(zone, xy))
        assert abs(tr.t_s[idx[0]] - 3.0) <= 0.15
        # then the usual random walk: stays on the streets and keeps driving
        assert route_length_m(tr) > 700.0
        turns = np.abs(tr.yaw_rate_rps) > 0.1
        assert turns.any() and np.flatnonzero(turns)[0] > idx[-1]
        d = _street_distance(world, xy)
        assert d.max() <= world.streets.width_m / 2 - 0.9


def test_through_zone_is_deterministic(tunnel_scenario):
    s, world = tunnel_scenario
    a = generate_route(world, s.route, RATE, 200, np.random.default_rng(5))
    b = generate_route(world, s.route, RATE, 200, np.random.default_rng(5))
    assert np.array_equal(a.world_T_vehicle, b.world_T_vehicle)


def test_through_zone_errors(world, tunnel_scenario):
    with pytest.raises(ValueError, match=r"route\.through_zone.*'bridge'.*zones: none"):
        generate_route(
            world, RouteConfig(through_zone="bridge"), RATE, 10, np.random.default_rng(0)
        )
    _, tw = tunnel_scenario
    with pytest.raises(ValueError, match=r"route\.through_zone.*'bridge'.*tunnel"):
        generate_route(tw, RouteConfig(through_zone="bridge"), RATE, 10, np.random.default_rng(0))
    mesh_world = World(parts=(), streets=None, zones=tw.zones)
    cfg = RouteConfig(through_zone="tunnel", waypoints_xy=((0.0, 0.0), (10.0, 0.0)))
    with pytest.raises(ValueError, match=r"route\.through_zone.*street graph"):
        generate_route(mesh_world, cfg, RATE, 10, np.random.default_rng(0))


def test_route_seed_draws_the_route():
    """``route.seed`` picks the route (with the episode seed); 0 keeps the episode's own."""
    from stereoloc_gym.config.loading import load_scenario
    from stereoloc_gym.sources.synthetic import SyntheticSource

    def drive(**overrides):
        src = SyntheticSource(load_scenario("urban_grid", episode_frames=20, **overrides))
        out = {}
        for episode_seed in (0, 1):
            src.reset(np.random.default_rng(episode_seed))
            out[episode_seed] = (src.trajectory.world_T_vehicle.copy(), src.gnss)
        src.close()
        return out

    base, again = drive(), drive(route__seed=0)
    one, two = drive(route__seed=1), drive(route__seed=2)
    for e in (0, 1):
        assert np.array_equal(base[e][0], again[e][0])
        a, b, c = (r[e][0][:, :2, 3] for r in (base, one, two))
        assert min(np.abs(a - b).max(), np.abs(a - c).max(), np.abs(b - c).max()) > 1.0
    assert np.abs(one[0][0][:, :2, 3] - one[1][0][:, :2, 3]).max() > 1.0  # and the episode seed
    assert np.abs(drive(route__seed=1)[0][0] - one[0][0]).max() == 0.0
