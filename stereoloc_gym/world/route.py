"""Vehicle routes: a lane path over the street graph and a speed profile, sampled.

The route drives in the right-hand lane (``lane_offset_m`` right of the street
centreline), optionally first crosses a named world zone straight through
(``RouteConfig.through_zone``), takes random turns at intersections (never U-turns
unless a street dead-ends), rounds corners with circular arcs that stay inside the
carriageway, cruises at ``cruise_speed_mps``, slows to ``turn_speed_mps`` on arcs and
keeps ``|accel| <= max_accel_mps2``. The vehicle frame origin is the GNSS antenna at
``ground_z_m + ANTENNA_HEIGHT_M``, or, in worlds with a ground height (city models),
``ANTENNA_HEIGHT_M`` above the road surface (Gaussian-smoothed over
``GROUND_SMOOTH_M``), pitched with its grade; a dip of the road heights along the route
deeper than ``BRIDGE_DIP_M`` and narrower than ``BRIDGE_SPAN_M`` is bridged (a city
model's road surfaces may stop at a bridge, leaving the water or terrain under it as the
only ground there: Delft's model drops 1.2 m for 5 m where its route crosses a canal).
Worlds without streets follow ``route.waypoints_xy`` or, when there are none, the
world's own ``route_xy`` (derived from a city model's road surfaces, followed along a
cubic spline). Pitch and roll are small smooth random motions (sums of sinusoids) plus
body roll from lateral and pitch from longitudinal acceleration
(``ROLL_PER_LAT_ACCEL_DEG``, ``PITCH_PER_LONG_ACCEL_DEG``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from stereoloc_gym.config.schema import RouteConfig
from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.core.rig import ANTENNA_HEIGHT_M
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.world.types import Streets, Trajectory, World

F64 = NDArray[np.float64]

#: Body roll (deg) per m/s^2 of lateral acceleration (leaning out of the turn).
ROLL_PER_LAT_ACCEL_DEG = 0.4
#: Body pitch (deg) per m/s^2 of longitudinal acceleration (nose down when braking).
PITCH_PER_LONG_ACCEL_DEG = 0.3
#: Clearance kept between the turning vehicle's lane path and the curb corner, m.
CORNER_MARGIN_M = 1.2
#: Largest lateral acceleration on arcs, m/s^2 (caps the speed on tight arcs).
MAX_LAT_ACCEL_MPS2 = 2.5
#: Largest corner radius, metres.
MAX_TURN_RADIUS_M = 15.0
#: 1-sigma of the Gaussian smoothing of road heights along the route, metres: the
#: vehicle's height and pitch follow the road with a wheelbase and a suspension, not
#: the steps of a city model's flat road triangles.
GROUND_SMOOTH_M = 3.0
#: Dips of the road heights along a route deeper than this are bridged, metres.
BRIDGE_DIP_M = 0.3
#: Widest dip that is bridged, metres.
BRIDGE_SPAN_M = 20.0
_DS = 0.05  # path discretisation, metres


def _left(d: F64) -> F64:
    return np.array([-d[1], d[0]])


def _line(p0: F64, p1: F64) -> tuple[F64, F64, F64]:
    """Dense samples (xy, heading, curvature) of a segment, end point excluded."""
    length = float(np.linalg.norm(p1 - p0))
    n = max(1, int(np.ceil(length / _DS)))
    f = np.arange(n)[:, None] / n
    xy = p0 + f * (p1 - p0)
    h = np.full(n, np.arctan2(*(p1 - p0)[::-1]))
    return xy, h, np.zeros(n)


def _arc(c: F64, r: float, a0: float, sweep: float) -> tuple[F64, F64, F64]:
    """Dense samples of an arc around ``c`` from polar angle ``a0`` by ``sweep`` rad."""
    n = max(1, int(np.ceil(abs(sweep) * r / _DS)))
    a = a0 + sweep * np.arange(n) / n
    xy = c + r * np.stack([np.cos(a), np.sin(a)], 1)
    sgn = np.sign(sweep)
    return xy, a + sgn * np.pi / 2, np.full(n, sgn / r)


def _fillet_path(pts: F64, radii: F64) -> tuple[F64, F64, F64]:
    """Polyline with circular fillets at its interior vertices.

    Args:
        pts: ``(K, 2)`` vertices.
        radii: ``(K,)`` fillet radius at each vertex (ends ignored), reduced where the
            adjacent segments are too short; reversals are handled by the caller.

    Returns:
        Dense ``(xy (N, 2), heading (N,), curvature (N,))``.
    """
    out_xy, out_h, out_k = [], [], []
    cur = pts[0]
    for i in range(1, len(pts) - 1):
        d1 = (pts[i] - pts[i - 1]) / np.linalg.norm(pts[i] - pts[i - 1])
        d2 = (pts[i + 1] - pts[i]) / np.linalg.norm(pts[i + 1] - pts[i])
        phi = float(np.arctan2(d1[0] * d2[1] - d1[1] * d2[0], d1 @ d2))
        if abs(phi) < 1e-6:
            continue
        lim = 0.45 * min(np.linalg.norm(pts[i] - pts[i - 1]), np.linalg.norm(pts[i + 1] - pts[i]))
        r = float(min(radii[i], lim / max(np.tan(abs(phi) / 2), 1e-9)))
        tl = r * np.tan(abs(phi) / 2)
        p1 = pts[i] - tl * d1
        sgn = np.sign(phi)
        c = p1 + sgn * r * _left(d1)
        for seg in (_line(cur, p1), _arc(c, r, float(np.arctan2(*(p1 - c)[::-1])), phi)):
            out_xy.append(seg[0])
            out_h.append(seg[1])
            out_k.append(seg[2])
        cur = pts[i] + tl * d2
    last = _line(cur, pts[-1])
    out_xy += [last[0], pts[-1][None]]
    out_h += [last[1], last[1][-1:]]
    out_k += [last[2], np.zeros(1)]
    return np.concatenate(out_xy), np.concatenate(out_h), np.concatenate(out_k)


def _adjacency(streets: Streets) -> dict[int, list[int]]:
    adj: dict[int, list[int]] = {i: [] for i in range(len(streets.nodes_xy))}
    for a, b in streets.edges:
        adj[int(a)].append(int(b))
        adj[int(b)].append(int(a))
    return adj


def _is_straight(d_in: F64, d_out: F64, tol_rad: float) -> bool:
    return abs(np.arctan2(*_cross_dot(d_in, d_out))) < tol_rad


def _plan_nodes(
    streets: Streets, length_m: float, cfg: RouteConfig, rng: np.random.Generator
) -> tuple[list[int], float]:
    """Random walk over the graph; returns node ids and the start fraction on edge 0."""
    nodes = streets.nodes_xy
    adj = _adjacency(streets)
    a, b = (int(v) for v in streets.edges[int(rng.integers(len(streets.edges)))])
    if rng.random() < 0.5:
        a, b = b, a
    frac = float(rng.uniform(0.1, 0.6))
    path = [a, b]
    total = (1 - frac) * float(np.linalg.norm(nodes[b] - nodes[a]))
    _walk(streets, adj, path, total, length_m, cfg, rng)
    return path, frac


def _walk(
    streets: Streets,
    adj: dict[int, list[int]],
    path: list[int],
    total: float,
    length_m: float,
    cfg: RouteConfig,
    rng: np.random.Generator,
) -> None:
    """Extend ``path`` (in place) by random turns until it is ``length_m`` long."""
    nodes = streets.nodes_xy
    while total < length_m:
        prev, here = path[-2], path[-1]
        d_in = nodes[here] - nodes[prev]
        opts = [n for n in adj[here] if n != prev]
        if not opts:
            nxt = prev  # dead end: turn around
        else:
            ang = [abs(np.arctan2(*_cross_dot(d_in, nodes[n] - nodes[here]))) for n in opts]
            straight = [n for n, g in zip(opts, ang, strict=True) if g < np.radians(20)]
            turns = [n for n, g in zip(opts, ang, strict=True) if g >= np.radians(20)]
            if turns and (not straight or rng.random() < cfg.turn_probability):
                nxt = turns[int(rng.integers(len(turns)))]
            else:
                nxt = straight[int(rng.integers(len(straight)))]
        total += float(np.linalg.norm(nodes[nxt] - nodes[here]))
        path.append(nxt)


def _zone_street(streets: Streets, zone: F64) -> list[int]:
    """The straight chain of nodes of the street a zone covers, ordered along it.

    The zone's long bounding-box axis gives the street direction; the chain is the
    longest run of collinear edges (within 1 degree) that starts from an edge along
    that axis whose centreline lies inside the zone's band and overlaps the zone.

    Raises:
        ValueError: no street runs through the zone.
    """
    nodes = streets.nodes_xy
    lo, hi = zone.min(axis=0), zone.max(axis=0)
    ax = int(np.argmax(hi - lo))
    oth = 1 - ax
    best: tuple[float, int, int] | None = None
    for a, b in streets.edges:
        pa, pb = nodes[a], nodes[b]
        d = pb - pa
        if abs(d[oth]) > 1e-6 * max(abs(d[ax]), 1.0) or abs(d[ax]) < 1e-9:
            continue
        if not lo[oth] - 1e-6 <= pa[oth] <= hi[oth] + 1e-6:
            continue
        overlap = min(hi[ax], max(pa[ax], pb[ax])) - max(lo[ax], min(pa[ax], pb[ax]))
        if overlap > 0 and (best is None or overlap > best[0]):
            best = (overlap, int(a), int(b))
    if best is None:
        raise InvalidValueError("route.through_zone: no street runs through the zone")
    _, a, b = best
    if nodes[b][ax] < nodes[a][ax]:
        a, b = b, a
    adj = _adjacency(streets)
    tol = np.radians(1.0)

    def extend(chain: list[int]) -> list[int]:
        while True:
            d = nodes[chain[-1]] - nodes[chain[-2]]
            nxt = [
                n
                for n in adj[chain[-1]]
                if n not in chain and _is_straight(d, nodes[n] - nodes[chain[-1]], tol)
            ]
            if not nxt:
                return chain
            chain.append(nxt[0])

    fwd = extend([a, b])
    back = extend([b, a])
    return back[::-1][:-2] + fwd


def _plan_through_zone(
    world: World, length_m: float, cfg: RouteConfig, rng: np.random.Generator
) -> tuple[list[int], float]:
    """A node path that starts ``cfg.lead_in_m`` before a zone and drives straight through.

    Returns:
        Node ids and the start fraction on edge 0 (as :func:`_plan_nodes`).

    Raises:
        ValueError: unknown zone (names ``route.through_zone`` and lists the zones),
            or no street runs through it.
    """
    assert world.streets is not None
    streets = world.streets
    if cfg.through_zone not in world.zones:
        known = ", ".join(sorted(world.zones)) or "none"
        raise InvalidValueError(
            f"route.through_zone: the world has no zone {cfg.through_zone!r}; zones: {known}"
        )
    zone = np.asarray(world.zones[cfg.through_zone], dtype=np.float64)
    chain = _zone_street(streets, zone)
    nodes = streets.nodes_xy
    seg = np.linalg.norm(np.diff(nodes[chain], axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = (nodes[chain[-1]] - nodes[chain[0]]) / cum[-1]
    along = (zone - nodes[chain[0]]) @ d
    s_in, s_out = float(np.clip(along.min(), 0, cum[-1])), float(np.clip(along.max(), 0, cum[-1]))
    if rng.random() < 0.5:  # enter from the other end
        chain = chain[::-1]
        cum = cum[-1] - cum[::-1]
        s_in, s_out = float(cum[-1] - s_out), float(cum[-1] - s_in)
    s0 = max(0.0, s_in - cfg.lead_in_m)
    k = int(np.clip(np.searchsorted(cum, s0, side="right") - 1, 0, len(chain) - 2))
    frac = float((s0 - cum[k]) / (cum[k + 1] - cum[k]))
    # go on straight until the first corner arc cannot reach back into the zone
    clear = s_out + streets.width_m / 2 + MAX_TURN_RADIUS_M
    beyond = np.flatnonzero(cum >= clear)
    j = int(beyond[0]) if len(beyond) else len(chain) - 1
    path = chain[k : max(j, k + 1) + 1]
    total = float(cum[k + len(path) - 1] - s0)
    _walk(streets, _adjacency(streets), path, total, length_m, cfg, rng)
    return path, frac


def _cross_dot(a: F64, b: F64) -> tuple[float, float]:
    return float(a[0] * b[1] - a[1] * b[0]), float(a @ b)


def _lane_path(
    streets: Streets, path: list[int], frac: float, cfg: RouteConfig
) -> tuple[F64, F64, F64]:
    """Dense right-lane path along a node sequence, with corner arcs."""
    nodes = streets.nodes_xy
    o = cfg.lane_offset_m
    half = streets.width_m / 2
    # lane vertices: offset-line intersections at the interior nodes
    dirs = [
        (nodes[path[i + 1]] - nodes[path[i]]) / np.linalg.norm(nodes[path[i + 1]] - nodes[path[i]])
        for i in range(len(path) - 1)
    ]
    right = [np.array([d[1], -d[0]]) for d in dirs]
    start = nodes[path[0]] + frac * (nodes[path[1]] - nodes[path[0]]) + o * right[0]
    pts: list[F64] = [start]
    radii: list[float] = [0.0]
    segs_xy, segs_h, segs_k = [], [], []
    for i in range(1, len(path) - 1):
        d1, d2 = dirs[i - 1], dirs[i]
        cr, dt = _cross_dot(d1, d2)
        if dt < -0.999:  # U-turn at a dead end: half circle of radius o to the other lane
            pts.append(nodes[path[i]] + o * right[i - 1])
            radii.append(0.0)
            xy, h, k = _fillet_path(np.array(pts), np.array(radii))
            segs_xy.append(xy[:-1])
            segs_h.append(h[:-1])
            segs_k.append(k[:-1])
            a0 = float(np.arctan2(right[i - 1][1], right[i - 1][0]))
            ax, ah, ak = _arc(nodes[path[i]], max(o, 0.5), a0, np.pi)
            segs_xy.append(ax)
            segs_h.append(ah)
            segs_k.append(ak)
            pts, radii = [nodes[path[i]] + o * right[i]], [0.0]
            continue
        if abs(cr) < 1e-6:
            continue
        # intersection of the two offset lines
        p1 = nodes[path[i]] + o * right[i - 1]
        p2 = nodes[path[i]] + o * right[i]
        tt = _cross_dot(p2 - p1, d2)[0] / cr
        pts.append(p1 + tt * d1)
        # right turn (cr < 0): the inside corner is on the lane side
        inside = half - o if cr < 0 else half + o
        phi = np.arccos(np.clip(dt, -1, 1))
        # the arc's mid-point clears the curb corner by CORNER_MARGIN_M along the bisector
        r_max = (inside - CORNER_MARGIN_M) / max(1.0 - np.cos(phi / 2), 1e-6)
        radii.append(float(np.clip(r_max, 2.0, MAX_TURN_RADIUS_M)))
    pts.append(nodes[path[-1]] + o * right[-1])
    radii.append(0.0)
    xy, h, k = _fillet_path(np.array(pts), np.array(radii))
    segs_xy.append(xy)
    segs_h.append(h)
    segs_k.append(k)
    return np.concatenate(segs_xy), np.concatenate(segs_h), np.concatenate(segs_k)


def _spline_path(xy: F64) -> tuple[F64, F64, F64]:
    """Dense samples (xy, heading, curvature) of a cubic spline through a smooth path.

    Args:
        xy: ``(K, 2)`` points of an already smooth path (e.g. ``World.route_xy``), metres.

    Returns:
        Dense ``(xy (N, 2), heading (N,), curvature (N,))`` every ``_DS`` metres, with
        heading and curvature from the spline's derivatives.
    """
    from scipy.interpolate import CubicSpline

    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
    pts = pts[keep]
    if len(pts) < 2:
        raise InvalidValueError("the world's route_xy needs at least 2 distinct points")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    cs = CubicSpline(s, pts, axis=0, bc_type="natural")
    su = np.append(np.arange(0.0, s[-1], _DS), s[-1])
    d1, d2 = cs(su, 1), cs(su, 2)
    speed = np.maximum(np.linalg.norm(d1, axis=1), 1e-9)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
    return cs(su), np.arctan2(d1[:, 1], d1[:, 0]), kappa


def _waypoint_path(cfg: RouteConfig) -> tuple[F64, F64, F64]:
    wp = np.asarray(cfg.waypoints_xy, dtype=np.float64).reshape(-1, 2)
    if len(wp) < 2:
        raise InvalidValueError(
            f"route.waypoints_xy needs at least 2 points for a world without streets, got {len(wp)}"
        )
    keep = np.concatenate([[True], np.linalg.norm(np.diff(wp, axis=0), axis=1) > 1e-6])
    wp = wp[keep]
    if len(wp) < 2:
        raise InvalidValueError("route.waypoints_xy: all points coincide")
    return _fillet_path(wp, np.full(len(wp), 10.0))


def _sample_step(s: F64) -> float:
    """The spacing of arc lengths ``s`` (about even; at least 1e-6 m), metres."""
    return max(float(np.median(np.diff(s))), 1e-6)


def _smooth(values: F64, s: F64, sigma_m: float) -> F64:
    """Gaussian smoothing (1-sigma ``sigma_m`` metres) of ``values`` sampled at arc
    lengths ``s`` (about evenly spaced), the ends held."""
    if len(s) < 2:
        return values.copy()
    step = _sample_step(s)
    return ndimage.gaussian_filter1d(values, sigma_m / step, mode="nearest", truncate=4.0)


def _bridge_dips(z: F64, s: F64) -> F64:
    """Road heights ``z`` along arc lengths ``s`` with their dips bridged.

    A sample lies in a dip when the profile rises more than ``BRIDGE_DIP_M`` above it
    on both sides within ``BRIDGE_SPAN_M``: a grey closing over that span lifts it by
    more than ``BRIDGE_DIP_M``; such samples take the closed height (the lower of the
    two rims), every other sample keeps its own, so a profile without such dips is
    returned unchanged.
    """
    if len(s) < 3:
        return z.copy()
    size = max(3, int(round(BRIDGE_SPAN_M / _sample_step(s))) | 1)
    closed = ndimage.grey_closing(z, size=size, mode="nearest")
    return np.where(closed - z > BRIDGE_DIP_M, closed, z)


def _speed_profile(kappa: F64, cfg: RouteConfig) -> F64:
    """Speed at each dense path sample: curvature limits + accel-limited passes."""
    vmax = np.full(len(kappa), cfg.cruise_speed_mps)
    curved = np.abs(kappa) > 1e-9
    vturn = np.minimum(
        cfg.turn_speed_mps, np.sqrt(MAX_LAT_ACCEL_MPS2 / np.maximum(np.abs(kappa), 1e-9))
    )
    vmax[curved] = np.minimum(vmax[curved], vturn[curved])
    a2 = 2.0 * cfg.max_accel_mps2 * _DS
    v = vmax.copy()
    for i in range(1, len(v)):  # forward: accelerate
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + a2))
    for i in range(len(v) - 2, -1, -1):  # backward: brake in time
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + a2))
    return v


def _sinusoids(rng: np.random.Generator, t: F64, amplitude: float) -> F64:
    n = 3
    freq = rng.uniform(0.05, 0.6, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    w = rng.uniform(0.5, 1.0, n)
    w = w / w.sum()
    return amplitude * np.sum(
        w[:, None] * np.sin(2 * np.pi * freq[:, None] * t + phase[:, None]), axis=0
    )


def generate_route(
    world: World, cfg: RouteConfig, rate_hz: float, num_frames: int, rng: np.random.Generator
) -> Trajectory:
    """Draw a route and sample the vehicle's true motion along it.

    With a street graph the route is a random drive of at least ``cfg.length_m``
    (longer when ``num_frames`` need it) in the right lane; without one it follows
    ``cfg.waypoints_xy`` (or, without them, ``world.route_xy``) and, at the last waypoint,
    brakes to a stop and waits.
    With ``cfg.through_zone`` the drive starts ``cfg.lead_in_m`` before that zone,
    crosses it straight (entering from a random end) and then walks on at random.

    Args:
        world: the world (uses ``world.streets``).
        cfg: route parameters.
        rate_hz: sample rate; frame ``k`` is at ``t = k / rate_hz`` seconds.
        num_frames: number of samples ``T``.
        rng: source of randomness (turns, start, zone entry end, pitch/roll wobble).

    Returns:
        The :class:`Trajectory`: ``(T,)`` times, ``(T, 4, 4)`` world_T_vehicle poses
        (origin at the antenna, ``ANTENNA_HEIGHT_M`` above ``cfg.ground_z_m`` or above
        ``world.ground_z`` where the world has one),
        ``(T,)`` forward speed m/s and yaw rate rad/s.

    Raises:
        ValueError: no streets, no ``world.route_xy`` and fewer than 2
            ``route.waypoints_xy``; an unknown
            ``route.through_zone`` (the message lists the world's zones), one that no
            street runs through, or one set for a world without streets.
    """
    if num_frames < 1 or rate_hz <= 0:
        raise InvalidValueError("generate_route needs num_frames >= 1 and rate_hz > 0")
    t = np.arange(num_frames) / rate_hz
    need = cfg.cruise_speed_mps * float(t[-1]) + 50.0
    if world.streets is not None and cfg.through_zone:
        path, frac = _plan_through_zone(world, max(cfg.length_m, need), cfg, rng)
        xy, heading, kappa = _lane_path(world.streets, path, frac, cfg)
        stop_at_end = False
    elif world.streets is not None:
        path, frac = _plan_nodes(world.streets, max(cfg.length_m, need), cfg, rng)
        xy, heading, kappa = _lane_path(world.streets, path, frac, cfg)
        stop_at_end = False
    else:
        if cfg.through_zone:
            raise InvalidValueError(
                "route.through_zone needs a world with a street graph (a procedural city)"
            )
        if (
            not cfg.waypoints_xy
            and world.route_xy is None
            and world.metadata.get("route_unavailable")
        ):
            raise InvalidValueError(
                f"route.waypoints_xy is required: {world.metadata['route_unavailable']}"
            )
        if cfg.waypoints_xy or world.route_xy is None:
            xy, heading, kappa = _waypoint_path(cfg)
        else:
            xy, heading, kappa = _spline_path(world.route_xy)
        stop_at_end = True
    heading = np.unwrap(heading)
    ds = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    v = _speed_profile(kappa, cfg)
    if stop_at_end:
        v[-1] = 0.0
        a2 = 2.0 * cfg.max_accel_mps2
        v = np.minimum(v, np.sqrt(a2 * (s[-1] - s)))
    # time along the path: trapezoidal integration of ds / v
    vm = np.maximum(0.5 * (v[1:] + v[:-1]), 1e-6)
    tp = np.concatenate([[0.0], np.cumsum(ds / vm)])
    sk = np.interp(t, tp, s)  # holds the last point when the path ends (stopped)
    vk = np.interp(t, tp, v)
    vk = np.where(t > tp[-1], 0.0, vk)
    px = np.interp(sk, s, xy[:, 0])
    py = np.interp(sk, s, xy[:, 1])
    yaw = np.interp(sk, s, heading)
    kk = np.interp(sk, s, kappa)
    yaw_rate = kk * vk
    acc = np.interp(sk, s, np.gradient(0.5 * v**2, s) if len(s) > 1 else np.zeros_like(s))
    roll = np.radians(
        _sinusoids(rng, t, cfg.roll_amplitude_deg) + ROLL_PER_LAT_ACCEL_DEG * vk * yaw_rate
    )
    pitch = np.radians(_sinusoids(rng, t, cfg.pitch_amplitude_deg) - PITCH_PER_LONG_ACCEL_DEG * acc)
    if world.ground_z is None:
        z = np.full(num_frames, cfg.ground_z_m + ANTENNA_HEIGHT_M)
    else:
        zg = _smooth(_bridge_dips(world.ground_z(xy), s), s, GROUND_SMOOTH_M)
        # climbing lifts the nose: negative pitch about the vehicle's y (left) axis
        if len(s) > 1:
            pitch = pitch - np.interp(sk, s, np.arctan(np.gradient(zg, s)))
        z = np.interp(sk, s, zg) + ANTENNA_HEIGHT_M
    poses = xyzrpy_to_matrix(np.stack([px, py, z, roll, pitch, yaw], axis=1))
    return Trajectory(t_s=t, world_T_vehicle=poses, speed_mps=vk, yaw_rate_rps=yaw_rate)


def route_length_m(traj: Trajectory) -> float:
    """Length of the driven path: the sum of distances between consecutive positions, m."""
    p = traj.world_T_vehicle[:, :3, 3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
