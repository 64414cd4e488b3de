"""Dynamic clutter: moving cars and pedestrians near the ego route, absent from the map.

Everything is placed in the ego path's own frame (arc length ``s`` along the ego's
positions, lateral offset ``q`` to the left of them, with straight extrapolation
before the start and after the end), which keeps the clutter near the ego and in
its lanes:

* cars **ahead** of and **behind** the ego in its lane, at gaps that vary smoothly
  but stay at least ``MIN_GAP_M`` (8 m, bumper to bumper clearance ``>= 3.7 m``);
* **oncoming** cars in the opposite lane (``q = 2 * lane offset``) at their own
  speed; each respawns ``max_distance_m`` ahead once it is that far behind;
* pedestrians walking along the sidewalks, and some crossing the ego's street
  ahead of it, timed so that they have left the ego lane before the ego is within
  ``CROSS_CLEAR_M``; each respawns ahead once it is far behind.

Actors whose place would leave the streets (extrapolated past a dead end) are
hidden at ``z = HIDDEN_Z_M`` for those frames. Clutter actors may overlap each
other (cars of the same kind keep distinct slots; pedestrians are not checked).
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray

from stereoloc_gym.config.schema import ClutterConfig
from stereoloc_gym.world import city
from stereoloc_gym.world import textures as tex
from stereoloc_gym.world.route import ANTENNA_HEIGHT_M
from stereoloc_gym.world.types import Actor, Label, Trajectory, World

F64 = NDArray[np.float64]

MIN_GAP_M = 8.0
CROSS_CLEAR_M = 15.0
HIDDEN_Z_M = -1000.0
PEDESTRIAN_SIZE_M = (0.4, 0.5, 1.75)  # x depth, y width, z height
_LANE_OFFSET_M = 1.8  # ego-lane to street centreline, used for the opposite lane
_CURB_CLEAR_M = 1.2  # pedestrians walk this far inside the curb


class _PathFrame:
    """Arc-length / lateral-offset frame along the ego positions."""

    def __init__(self, traj: Trajectory, world: World, extend_m: float) -> None:
        p = traj.world_T_vehicle[:, :2, 3]
        keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-4])
        self.xy = p[keep]
        if len(self.xy) < 2:  # the ego never moves: use its heading
            T = traj.world_T_vehicle[0]
            self.xy = np.stack([T[:2, 3], T[:2, 3] + T[:2, 0]])
        elif world.streets is not None and traj.speed_mps[-1] > 0.1:
            self.xy = np.concatenate([self.xy, _finish_turn(world, traj, extend_m)])
        d = np.linalg.norm(np.diff(self.xy, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(d)])
        h = np.arctan2(*np.diff(self.xy, axis=0).T[::-1])
        self.h = np.unwrap(np.concatenate([h, h[-1:]]))
        # ego arc length at every frame (constant while it stands still)
        idx = np.cumsum(keep) - 1
        self.ego_s = self.s[idx] if keep.sum() > 1 else np.zeros(len(p))

    def heading(self, s: F64) -> F64:
        return np.interp(s, self.s, self.h)

    def point(self, s: F64, q: F64) -> tuple[F64, F64]:
        """World ``(xy (N, 2), heading (N,))`` at arc length ``s`` and left offset ``q``."""
        s = np.asarray(s, dtype=np.float64)
        h = self.heading(s)
        base = np.stack(
            [np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1
        )
        lo, hi = s < 0, s > self.s[-1]
        base[lo] = self.xy[0] + s[lo, None] * np.stack([np.cos(h[lo]), np.sin(h[lo])], -1)
        ext = s[hi] - self.s[-1]
        base[hi] = self.xy[-1] + ext[:, None] * np.stack([np.cos(h[hi]), np.sin(h[hi])], -1)
        left = np.stack([-np.sin(h), np.cos(h)], -1)
        return base + q[..., None] * left, h


def _finish_turn(world: World, traj: Trajectory, length_m: float) -> F64:
    """Points continuing the ego path past its end: finish a turn, then go straight.

    The arc is continued with the final curvature until the heading meets the nearest
    street direction, so that actors ahead of the ego stay in its lane.
    """
    assert world.streets is not None
    T = traj.world_T_vehicle[-1]
    pos, yaw = T[:2, 3].copy(), float(np.arctan2(T[1, 0], T[0, 0]))
    kappa = float(traj.yaw_rate_rps[-1] / traj.speed_mps[-1])
    st = world.streets
    dv = st.nodes_xy[st.edges[:, 1]] - st.nodes_xy[st.edges[:, 0]]
    dirs = np.concatenate([np.arctan2(dv[:, 1], dv[:, 0]), np.arctan2(-dv[:, 1], -dv[:, 0])])
    step, out, travelled = 0.5, [], 0.0
    while travelled < length_m:
        err = (dirs - yaw + np.pi) % (2 * np.pi) - np.pi
        target = err[np.argmin(np.abs(err))]
        if abs(kappa) > 1e-4 and abs(target) > 1e-3 and np.sign(target) == np.sign(kappa):
            yaw += float(np.sign(kappa) * min(abs(kappa) * step, abs(target)))
        else:
            kappa = 0.0
            yaw += float(target)
        pos = pos + step * np.array([np.cos(yaw), np.sin(yaw)])
        out.append(pos)
        travelled += step
    return np.array(out)


def _street_distance(world: World, xy: F64) -> F64:
    """Distance from points to the nearest street centreline (inf-free; 0 w/o streets)."""
    if world.streets is None:
        return np.zeros(len(xy))
    st = world.streets
    a = st.nodes_xy[st.edges[:, 0]]
    ab = st.nodes_xy[st.edges[:, 1]] - a
    ap = xy[:, None, :] - a[None]
    u = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    return np.linalg.norm(ap - u[..., None] * ab, axis=-1).min(axis=1)


def _poses(xy: F64, yaw: F64, z: float = 0.0) -> F64:
    n = len(xy)
    T = np.zeros((n, 4, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, :2, 3] = xy
    T[:, 2, 3] = z
    return T


def _car_mesh(rng: np.random.Generator, atlas: tex.Image) -> trimesh.Trimesh:
    length = rng.uniform(3.9, 4.8)
    lo, hi, kind = city.car_boxes(length, rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6))
    cell = tex.PAINT_CELLS[int(rng.integers(len(tex.PAINT_CELLS)))]
    soup = city.Soup()
    soup.add(*city.car_soup(lo, hi, kind, cell, rng))
    return soup.mesh(atlas)


def _pedestrian_mesh(rng: np.random.Generator) -> trimesh.Trimesh:
    dx, wy, hz = PEDESTRIAN_SIZE_M
    hz = hz * rng.uniform(0.92, 1.08)
    lo = np.array(
        [[-dx / 2, -wy / 2 + 0.05, 0.0], [-dx / 2, -wy / 2, 0.45 * hz], [-0.11, -0.1, 0.87 * hz]]
    )
    hi = np.array(
        [[dx / 2 - 0.05, wy / 2 - 0.05, 0.47 * hz], [dx / 2, wy / 2, 0.86 * hz], [0.11, 0.1, hz]]
    )
    tris, _ = city.boxes_to_soup(lo, hi, bottom=True)
    per = len(tris) // 3
    legs = rng.uniform(20, 90, 3) if rng.random() < 0.6 else rng.uniform(60, 140, 3)
    shirt = rng.uniform(30, 230, 3)
    skin = np.array([225.0, 180.0, 140.0]) * rng.uniform(0.45, 1.0)
    rgb = np.repeat(np.stack([legs, shirt, skin]), per, axis=0)
    soup = city.Soup()
    soup.add(tris, colours=city.noisy_colours(rng, len(tris), rgb, 14.0))
    return soup.mesh()


def _ego_time_at(frame: _PathFrame, t: F64, s: float) -> float:
    """First frame time at which the ego has reached arc length ``s`` (inf if never)."""
    k = int(np.searchsorted(frame.ego_s, s, side="left"))
    return float(t[k]) if k < len(t) else float("inf")


def generate_clutter(
    world: World, traj: Trajectory, cfg: ClutterConfig, rng: np.random.Generator
) -> tuple[Actor, ...]:
    """Moving cars and pedestrians for one episode.

    Args:
        world: the static world (its street graph keeps actors on the streets).
        traj: the ego trajectory ``T`` frames long.
        cfg: counts and the distance ``max_distance_m`` within which actors are kept.
        rng: source of randomness.

    Returns:
        ``cfg.moving_cars`` MOVING_CAR actors then ``cfg.pedestrians`` PEDESTRIAN
        actors, meshes in their own frame (origin on the ground), ``(T, 4, 4)`` poses.
    """
    t = traj.t_s
    n_t = len(t)
    reach = max(cfg.max_distance_m, MIN_GAP_M + 10.0)
    frame = _PathFrame(traj, world, 2.0 * reach + 30.0)
    es = frame.ego_s
    ground = float(traj.world_T_vehicle[0, 2, 3]) - ANTENNA_HEIGHT_M
    half = world.streets.width_m / 2 if world.streets is not None else 5.0
    lane = min(_LANE_OFFSET_M, half / 2)
    actors: list[Actor] = []
    atlas = tex.car_paint_atlas(np.random.default_rng(rng.integers(2**63)))

    # --- cars: kinds cycle ahead, oncoming, ahead, behind, ...
    kinds = ["ahead", "oncoming", "ahead", "behind"]
    slot = {"ahead": 0, "behind": 0, "oncoming": 0}
    v_on = rng.uniform(6.0, 12.0)
    for i in range(cfg.moving_cars):
        kind = kinds[i % len(kinds)]
        k = slot[kind]
        slot[kind] += 1
        if kind in ("ahead", "behind"):
            g0 = MIN_GAP_M + 4.0 + 11.0 * k + rng.uniform(0.0, 3.0)
            amp = min(2.0, g0 - MIN_GAP_M - 0.5)
            gap = g0 + amp * np.sin(2 * np.pi * rng.uniform(0.02, 0.08) * t + rng.uniform(0, 6.3))
            s = es + (gap if kind == "ahead" else -gap)
            q = np.zeros(n_t)
            xy, h = frame.point(s, q)
        else:
            span = 2.0 * reach
            start = es[0] + rng.uniform(0.2, 1.0) * reach - 12.0 * k
            # own speed v_on towards the ego; respawn reach ahead when reach behind
            rel = np.mod(start - v_on * t - es + reach, span) - reach
            s = es + rel
            xy, h = frame.point(s, np.full(n_t, 2.0 * lane))
            h = h + np.pi
        z = np.where(_street_distance(world, xy) > half - 0.5, HIDDEN_Z_M, ground)
        T = _poses(xy, h)
        T[:, 2, 3] = z
        actors.append(Actor(Label.MOVING_CAR, _car_mesh(rng, atlas), T))

    # --- pedestrians
    side_q = (-(half - lane) - _CURB_CLEAR_M, (half + lane) + _CURB_CLEAR_M)  # right, left
    for _ in range(cfg.pedestrians):
        crossing = rng.random() < 0.3
        speed = rng.uniform(0.8, 1.6)
        xy = np.zeros((n_t, 2))
        yaw = np.zeros(n_t)
        life_end = -1
        while life_end < n_t - 1:
            k0 = life_end + 1
            anchor = es[k0] + max(rng.uniform(0.3, 1.0) * reach, CROSS_CLEAR_M + 5.0)
            # the life lasts until the ego is reach/2 past the anchor
            ends = np.flatnonzero(es[k0:] > anchor + reach / 2)
            life_end = k0 + int(ends[0]) if len(ends) else n_t - 1
            sl = slice(k0, life_end + 1)
            tt = t[sl]
            if crossing:
                qa, qb = side_q[1], side_q[0]  # left sidewalk to right sidewalk
                t_exit = _ego_time_at(frame, t, anchor - CROSS_CLEAR_M)
                t0 = t_exit - (qa - (-lane - 1.0)) / speed
                q = np.clip(qa - speed * (tt - t0), qb, qa)
                s = np.full(len(tt), anchor)
                p, h = frame.point(s, q)
                moving = (q > qb) & (q < qa)
                y = np.where(moving, h - np.pi / 2, h)
            else:
                q = np.full(len(tt), side_q[int(rng.integers(2))] + rng.uniform(-0.4, 0.4))
                direction = 1.0 if rng.random() < 0.5 else -1.0
                s = anchor + direction * speed * (tt - tt[0])
                p, h = frame.point(s, q)
                y = h if direction > 0 else h + np.pi
            xy[sl] = p
            yaw[sl] = y
        dist = _street_distance(world, xy)
        on_sidewalk = (dist > half) if world.streets is not None else np.zeros(n_t, bool)
        T = _poses(xy, yaw, ground)
        T[:, 2, 3] = ground + np.where(on_sidewalk, city.SIDEWALK_HEIGHT_M, 0.0)
        T[dist > half + 3.0, 2, 3] = HIDDEN_Z_M
        actors.append(Actor(Label.PEDESTRIAN, _pedestrian_mesh(rng), T))
    return tuple(actors)
