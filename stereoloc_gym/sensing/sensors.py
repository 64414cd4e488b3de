"""Sensor models: GNSS-INS receiver with outages, wheel odometry, dead reckoning.

Everything here is a pure function of its inputs: nothing is modified in place and
all randomness comes from the :class:`numpy.random.Generator` passed in, so the same
inputs and the same generator state give bit-identical outputs.

GNSS noise is drawn for *every* frame of the episode, whatever the outage script, so
that changing the outages of a scenario never changes the readings of the frames that
keep GNSS (comparable runs).

Conventions: world ENU metres, vehicle x forward / y left / z up, poses ``(4, 4)``
``world_T_vehicle``, angles in radians unless a name says ``_deg``/``_dps``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.config.schema import GnssConfig, OdometryConfig, OutageConfig
from stereoloc_gym.config.validation import check_ranges
from stereoloc_gym.core.geometry import matrix_to_xyzrpy, wrap_angle, xyzrpy_to_matrix
from stereoloc_gym.errors import FrameIndexError, InvalidTypeError, InvalidValueError
from stereoloc_gym.world.types import Trajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "GnssReading",
    "GnssReadings",
    "Odometry",
    "dead_reckon",
    "fix_schedule",
    "outage_mask",
    "points_in_polygon",
    "simulate_gnss",
    "simulate_odometry",
]

# Tolerance (in GNSS periods) when deciding on which frame a fix epoch falls, so that
# e.g. t = 0.3 s at 10 Hz (3 - 1e-15 periods) counts as the third epoch.
_EPOCH_EPS = 1e-6


def _readonly(a: NDArray) -> NDArray:
    out = np.array(a, copy=True)
    out.setflags(write=False)
    return out


def _check_times(t_s: ArrayLike, name: str = "t_s") -> FloatArray:
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise InvalidValueError(f"{name} must be 1-D (T,), got shape {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InvalidValueError(f"{name}[{bad[0]}] is not finite ({t[bad[0]]!r})")
    if t.size > 1:
        back = np.flatnonzero(np.diff(t) <= 0.0)
        if back.size:
            k = int(back[0]) + 1
            raise InvalidValueError(
                f"{name} must be strictly increasing; {name}[{k}] = {t[k]!r} <= "
                f"{name}[{k - 1}] = {t[k - 1]!r}"
            )
    return t


def _check_trajectory(traj: Trajectory) -> tuple[FloatArray, FloatArray]:
    t = _check_times(traj.t_s, "traj.t_s")
    T = np.asarray(traj.world_T_vehicle, dtype=np.float64)
    if T.shape != (len(t), 4, 4):
        raise InvalidValueError(
            f"traj.world_T_vehicle must have shape ({len(t)}, 4, 4), got {T.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))
    if bad.size:
        raise InvalidValueError(f"traj.world_T_vehicle[{bad[0]}] is not finite")
    return t, T


# ------------------------------------------------------------------------ outages


def points_in_polygon(points_xy: ArrayLike, polygon_xy: ArrayLike) -> BoolArray:
    """Even-odd (ray casting) point-in-polygon test.

    The polygon may be given open or closed (first vertex repeated); it may be
    concave. Points exactly on an edge may fall either side.

    Args:
        points_xy: ``(N, 2)`` query points, metres.
        polygon_xy: ``(P, 2)`` polygon vertices, ``P >= 3``, metres.

    Returns:
        ``(N,) bool``, True where the point is inside.

    Raises:
        ValueError: on wrong shapes or non-finite values.
    """
    p = np.asarray(points_xy, dtype=np.float64)
    poly = np.asarray(polygon_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidValueError(f"points_xy must have shape (N, 2), got {p.shape}")
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
        raise InvalidValueError(f"polygon must have shape (P >= 3, 2), got {poly.shape}")
    if not np.isfinite(poly).all():
        raise InvalidValueError("polygon has non-finite vertices")
    x = p[:, 0:1]
    y = p[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > y) != (y1 > y)  # (N, P); horizontal edges never straddle
    dy = np.where(y1 == y0, 1.0, y1 - y0)
    x_cross = x0 + (y - y0) * (x1 - x0) / dy
    crossings = straddles & (x < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1


def outage_mask(
    t_s: ArrayLike,
    positions_xy: ArrayLike,
    cfg: OutageConfig,
    zones: Mapping[str, ArrayLike],
) -> BoolArray:
    """Frames where GNSS is out, from a scenario's outage script.

    The mask is the union of three kinds of outage:

    * ``cfg.intervals_s``: ``[t0, t1)`` half-open intervals in seconds from episode
      start, compared with ``t_s``.
    * the periodic pattern: from frame ``periodic_start_frame`` on, ``periodic_on_frames``
      frames with GNSS then ``periodic_off_frames`` without, repeating. Frames before
      the start have GNSS. ``on = off = 0`` disables it. With ``on = off = 5`` and start
      0, frames 0-4 have GNSS, 5-9 are out, 10-14 have GNSS, ...
    * ``cfg.zones``: names of polygons in ``zones``; a frame whose ``positions_xy`` is
      inside any of them (even-odd rule) is out.

    Args:
        t_s: ``(T,)`` frame timestamps, seconds, strictly increasing.
        positions_xy: ``(T, 2)`` true vehicle positions, metres (world frame).
        cfg: the outage script.
        zones: the world's named zones, ``name -> (P, 2)`` polygons in metres.

    Returns:
        ``(T,) bool``: True where GNSS is OUT.

    Raises:
        ValueError: on wrong shapes, a malformed script, or a zone name that the
            world does not define (the message names ``outages.zones`` and lists the
            known zones).
    """
    t = _check_times(t_s)
    xy = np.asarray(positions_xy, dtype=np.float64)
    if xy.shape != (len(t), 2):
        raise InvalidValueError(f"positions_xy must have shape ({len(t)}, 2), got {xy.shape}")
    mask = np.zeros(len(t), dtype=bool)

    for i, iv in enumerate(cfg.intervals_s):
        if len(iv) != 2:
            raise InvalidValueError(f"outages.intervals_s[{i}] must be [t0, t1], got {iv!r}")
        t0, t1 = float(iv[0]), float(iv[1])
        if not (np.isfinite(t0) and np.isfinite(t1)) or t1 <= t0:
            raise InvalidValueError(f"outages.intervals_s[{i}]: need finite t0 < t1, got {iv!r}")
        mask |= (t >= t0) & (t < t1)

    on, off, start = cfg.periodic_on_frames, cfg.periodic_off_frames, cfg.periodic_start_frame
    if on < 0 or off < 0 or start < 0:
        raise InvalidValueError(
            "outages.periodic_on_frames, periodic_off_frames and periodic_start_frame "
            f"must be >= 0, got {on}, {off}, {start}"
        )
    if (on > 0) != (off > 0):
        raise InvalidValueError(
            "outages.periodic_off_frames: set both periodic_on_frames and "
            f"periodic_off_frames (> 0) or neither, got {on} and {off}"
        )
    if on > 0:
        k = np.arange(len(t))
        phase = (k - start) % (on + off)
        mask |= (k >= start) & (phase >= on)

    for name in cfg.zones:
        if name not in zones:
            known = ", ".join(sorted(zones)) or "(none)"
            raise InvalidValueError(
                f"outages.zones: unknown zone {name!r}; this world defines: {known}"
            )
        if len(t):
            mask |= points_in_polygon(xy, zones[name])
    return mask


# ------------------------------------------------------------------------ GNSS


@dataclass(frozen=True)
class GnssReading:
    """One frame's GNSS-INS reading (see :class:`GnssReadings` for the rules).

    Attributes:
        valid: True when the reading holds a fix; False during an outage.
        fix: True when a new fix arrived on this frame.
        world_p_antenna: ``(3,) float64`` position fix, metres (zeros when invalid).
        rpy_rad: ``(3,) float64`` roll, pitch, yaw, radians (zeros when invalid).
        sigma_m: reported horizontal 1-sigma per axis, metres (0 when invalid).
    """

    valid: bool
    fix: bool
    world_p_antenna: FloatArray
    rpy_rad: FloatArray
    sigma_m: float

    def world_T_antenna(self) -> FloatArray:
        """The reading as a ``(4, 4)`` pose (identity-rotation zeros when invalid)."""
        return xyzrpy_to_matrix(np.concatenate([self.world_p_antenna, self.rpy_rad]))


@dataclass(frozen=True)
class GnssReadings:
    """GNSS-INS readings for every frame of an episode (arrays are read-only).

    Rules:

    * ``fix[k]``: a new fix arrived on frame ``k``. Fix epochs are at multiples of
      ``1 / rate_hz`` seconds from the first frame; a frame takes a fix when an epoch
      falls in ``(t[k-1], t[k]]`` (frame 0 always is an epoch). No fix arrives on a
      frame that is out (``outage[k]``).
    * between fixes the reading *holds the last fix*: position, attitude and sigma
      repeat the values of the most recent fix frame.
    * ``valid[k]``: the frame is not out and a fix has arrived since the last outage
      frame (after an outage the reading becomes valid again with the next fix).
    * fill rule: where ``valid`` is False, ``world_p_antenna`` and ``rpy_rad`` are
      zeros and ``sigma_m`` is 0, so observations stay finite (no NaN) and inside a
      Gym Box. The zeros mean nothing: **consumers must check ``valid``**.

    Attributes:
        valid: ``(T,) bool``.
        fix: ``(T,) bool``.
        world_p_antenna: ``(T, 3) float64`` position fix in the world frame, metres.
            The antenna is at the vehicle origin (no lever arm).
        rpy_rad: ``(T, 3) float64`` INS roll, pitch, yaw, radians in ``[-pi, pi)``.
        sigma_m: ``(T,) float64`` reported horizontal 1-sigma per axis, metres,
            including the bias and the urban-canyon degradation (see
            :func:`simulate_gnss`).
    """

    valid: BoolArray
    fix: BoolArray
    world_p_antenna: FloatArray
    rpy_rad: FloatArray
    sigma_m: FloatArray

    def __len__(self) -> int:
        return len(self.valid)

    def at(self, k: int) -> GnssReading:
        """The reading of frame ``k`` (negative indices count from the end).

        Raises:
            IndexError: when ``k`` is out of range.
        """
        n = len(self)
        if not -n <= k < n:
            raise FrameIndexError(f"frame {k} out of range for {n} GNSS readings")
        return GnssReading(
            valid=bool(self.valid[k]),
            fix=bool(self.fix[k]),
            world_p_antenna=self.world_p_antenna[k].copy(),
            rpy_rad=self.rpy_rad[k].copy(),
            sigma_m=float(self.sigma_m[k]),
        )


def fix_schedule(t_s: ArrayLike, rate_hz: float) -> BoolArray:
    """Frames on which a receiver running at ``rate_hz`` delivers a fix.

    Epochs are at ``t_s[0] + n / rate_hz``; frame ``k > 0`` takes a fix when an epoch
    lies in ``(t_s[k-1], t_s[k]]``; frame 0 always does. With 10 Hz frames and a
    5 Hz receiver that is frames 0, 2, 4, ...

    Args:
        t_s: ``(T,)`` strictly increasing timestamps, seconds.
        rate_hz: receiver rate, Hz, > 0.

    Returns:
        ``(T,) bool``.
    """
    t = _check_times(t_s)
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise InvalidValueError(f"gnss.rate_hz must be > 0, got {rate_hz!r}")
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    epoch = np.floor((t - t[0]) * rate_hz + _EPOCH_EPS)
    out = np.ones(len(t), dtype=bool)
    out[1:] = epoch[1:] > epoch[:-1]
    return out


def simulate_gnss(
    traj: Trajectory,
    cfg: GnssConfig,
    outage: ArrayLike,
    sky_openness: ArrayLike,
    rng: np.random.Generator,
) -> GnssReadings:
    """Simulate a GNSS-INS receiver along a trajectory.

    Error model, per frame ``k`` with degradation factor
    ``g_k = 1 + canyon_gain * (1 - openness_k)`` (1 under open sky):

    * position = truth + ``g_k * (b_k + n_k)``; ``n_k`` white, ``sigma_m`` per
      horizontal axis and ``vertical_sigma_m`` vertically; ``b_k`` a first-order
      Gauss-Markov bias per axis (x, y, z) with stationary std ``bias_sigma_m`` and
      time constant ``bias_tau_s``, discretised exactly:
      ``b_k = phi_k b_{k-1} + sqrt(1 - phi_k^2) bias_sigma_m w_k`` with
      ``phi_k = exp(-(t_k - t_{k-1}) / bias_tau_s)``, ``b_0`` drawn from the stationary
      distribution. The bias evolves every frame, also between fixes and in outages.
    * attitude = true roll/pitch/yaw + white noise (``attitude_sigma_deg`` on roll and
      pitch, ``heading_sigma_deg`` on yaw), not degraded by the canyon (the INS
      carries the attitude); wrapped to ``[-pi, pi)``.
    * reported ``sigma_m`` = ``g_k * sqrt(sigma_m**2 + bias_sigma_m**2)``: the honest
      per-axis horizontal 1-sigma of the total error.

    Random numbers are drawn for all frames, in a fixed order (position white noise
    ``(T, 3)``, bias innovations ``(T, 3)``, attitude noise ``(T, 3)``), regardless of
    ``outage``, so the outage script never changes the readings of frames that keep
    GNSS. See :class:`GnssReadings` for the fix/hold/valid/fill rules.

    Args:
        traj: the true trajectory (``T`` frames).
        cfg: receiver model; ``rate_hz`` must not exceed the frame rate.
        outage: ``(T,) bool``, True where GNSS is out (see :func:`outage_mask`).
        sky_openness: ``(T,)`` open-sky fraction in ``[0, 1]`` at the true positions.
        rng: the source of all randomness; it is advanced.

    Returns:
        The episode's :class:`GnssReadings`.

    Raises:
        ValueError: on wrong shapes, non-finite inputs, negative sigmas,
            ``bias_tau_s <= 0``, openness outside ``[0, 1]`` or a receiver rate above
            the frame rate.
    """
    t, W = _check_trajectory(traj)
    n = len(t)
    if n == 0:
        raise InvalidValueError("traj has no frames")
    out_mask = np.asarray(outage)
    if out_mask.shape != (n,) or out_mask.dtype != np.bool_:
        raise InvalidValueError(
            f"outage must be a ({n},) bool array, got {out_mask.dtype} {out_mask.shape}"
        )
    sky = np.asarray(sky_openness, dtype=np.float64)
    if sky.shape != (n,):
        raise InvalidValueError(f"sky_openness must have shape ({n},), got {sky.shape}")
    bad = np.flatnonzero(~(np.isfinite(sky) & (sky >= 0.0) & (sky <= 1.0)))
    if bad.size:
        raise InvalidValueError(f"sky_openness[{bad[0]}] = {sky[bad[0]]!r} is not in [0, 1]")
    check_ranges(cfg, "gnss")  # the schema's ranges, for a config built in code too
    if not isinstance(rng, np.random.Generator):
        raise InvalidTypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if n > 1:
        frame_rate = (n - 1) / (t[-1] - t[0])
        if cfg.rate_hz > frame_rate * (1.0 + 1e-6):
            raise InvalidValueError(
                f"gnss.rate_hz = {cfg.rate_hz} exceeds the frame rate {frame_rate:.6g} Hz"
            )
    scheduled = fix_schedule(t, cfg.rate_hz)

    # All draws, for all frames, in a fixed order.
    white = rng.standard_normal((n, 3))
    innov = rng.standard_normal((n, 3))
    att = rng.standard_normal((n, 3))

    bias = np.empty((n, 3))
    phi = np.exp(-np.diff(t) / cfg.bias_tau_s)
    q = np.sqrt(1.0 - phi * phi) * cfg.bias_sigma_m
    bias[0] = cfg.bias_sigma_m * innov[0]
    for k in range(1, n):
        bias[k] = phi[k - 1] * bias[k - 1] + q[k - 1] * innov[k]

    gain = 1.0 + cfg.canyon_gain * (1.0 - sky)
    white_std = np.array([cfg.sigma_m, cfg.sigma_m, cfg.vertical_sigma_m])
    pose = matrix_to_xyzrpy(W)
    pos_meas = pose[:, :3] + gain[:, None] * (bias + white * white_std)
    att_std = np.radians([cfg.attitude_sigma_deg, cfg.attitude_sigma_deg, cfg.heading_sigma_deg])
    rpy_meas = wrap_angle(pose[:, 3:] + att * att_std)
    sigma_meas = gain * float(np.hypot(cfg.sigma_m, cfg.bias_sigma_m))

    fix = scheduled & ~out_mask
    # Hold the last fix: index of the most recent fix frame (or -1).
    idx = np.where(fix, np.arange(n), -1)
    held = np.maximum.accumulate(idx)
    # Most recent outage frame (or -1): valid iff a fix came after it.
    last_out = np.maximum.accumulate(np.where(out_mask, np.arange(n), -1))
    valid = (held >= 0) & (held > last_out)

    src = np.where(valid, held, 0)
    world_p = np.where(valid[:, None], pos_meas[src], 0.0)
    rpy = np.where(valid[:, None], rpy_meas[src], 0.0)
    sig = np.where(valid, sigma_meas[src], 0.0)
    return GnssReadings(
        valid=_readonly(valid),
        fix=_readonly(fix),
        world_p_antenna=_readonly(world_p.astype(np.float64)),
        rpy_rad=_readonly(rpy.astype(np.float64)),
        sigma_m=_readonly(sig.astype(np.float64)),
    )


# ------------------------------------------------------------------------ odometry


@dataclass(frozen=True)
class Odometry:
    """Wheel-speed and yaw-rate measurements for every frame (read-only arrays).

    Always available (no outages).

    Attributes:
        speed_mps: ``(T,) float64`` measured forward speed, m/s.
        yaw_rate_rps: ``(T,) float64`` measured yaw rate, rad/s (positive = left).
    """

    speed_mps: FloatArray
    yaw_rate_rps: FloatArray

    def __len__(self) -> int:
        return len(self.speed_mps)


def simulate_odometry(traj: Trajectory, cfg: OdometryConfig, rng: np.random.Generator) -> Odometry:
    """Simulate wheel odometry and a yaw-rate gyro along a trajectory.

    ``speed = true_speed * (1 + speed_scale_bias) + N(0, speed_sigma_mps)`` and
    ``yaw_rate = true_yaw_rate + yaw_rate_bias + N(0, yaw_rate_sigma)`` with the
    ``_dps`` settings converted to rad/s. Biases are constant over the episode.
    Draws, in order: ``(T,)`` speed noise, ``(T,)`` yaw-rate noise.

    Args:
        traj: the true trajectory (``speed_mps`` and ``yaw_rate_rps`` are used).
        cfg: sensor model.
        rng: the source of all randomness; it is advanced.

    Returns:
        The episode's :class:`Odometry`.

    Raises:
        ValueError: on wrong shapes, non-finite values or negative sigmas.
    """
    t = _check_times(traj.t_s, "traj.t_s")
    n = len(t)
    v = np.asarray(traj.speed_mps, dtype=np.float64)
    w = np.asarray(traj.yaw_rate_rps, dtype=np.float64)
    for name, a in (("traj.speed_mps", v), ("traj.yaw_rate_rps", w)):
        if a.shape != (n,):
            raise InvalidValueError(f"{name} must have shape ({n},), got {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InvalidValueError(f"{name}[{bad[0]}] is not finite")
    check_ranges(cfg, "odometry")  # the schema's ranges, for a config built in code too
    if not isinstance(rng, np.random.Generator):
        raise InvalidTypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    dv = rng.standard_normal(n)
    dw = rng.standard_normal(n)
    speed = v * (1.0 + cfg.speed_scale_bias) + cfg.speed_sigma_mps * dv
    yaw_rate = w + np.radians(cfg.yaw_rate_bias_dps) + np.radians(cfg.yaw_rate_sigma_dps) * dw
    return Odometry(speed_mps=_readonly(speed), yaw_rate_rps=_readonly(yaw_rate))


def dead_reckon(x0_xyyaw: ArrayLike, odometry: Odometry, dt: float | ArrayLike) -> FloatArray:
    """Integrate odometry in the plane from a start state.

    Over each interval ``k-1 -> k`` the speed and yaw rate are taken constant at the
    mean of the samples at ``k-1`` and ``k`` (trapezoid), and the unicycle motion is
    integrated exactly (a circular arc; a straight line when the yaw rate is ~0). A
    trajectory with constant speed and yaw rate is therefore reproduced exactly.

    Args:
        x0_xyyaw: ``(3,)`` start ``[x, y, yaw]`` of frame 0, metres and radians.
        odometry: ``T`` frames of measurements.
        dt: interval between frames, seconds: a scalar, or ``(T-1,)`` per interval.

    Returns:
        ``(T, 3) float64`` ``[x, y, yaw]`` per frame; row 0 is ``x0`` (yaw wrapped
        to ``[-pi, pi)``).

    Raises:
        ValueError: on wrong shapes, non-finite values or non-positive ``dt``.
    """
    x0 = np.asarray(x0_xyyaw, dtype=np.float64)
    if x0.shape != (3,) or not np.isfinite(x0).all():
        raise InvalidValueError(f"x0_xyyaw must be a finite (3,) [x, y, yaw], got {x0!r}")
    v = np.asarray(odometry.speed_mps, dtype=np.float64)
    w = np.asarray(odometry.yaw_rate_rps, dtype=np.float64)
    n = len(v)
    if v.shape != (n,) or w.shape != (n,):
        raise InvalidValueError(f"odometry arrays must both be (T,), got {v.shape} and {w.shape}")
    if n == 0:
        raise InvalidValueError("odometry has no frames")
    if not (np.isfinite(v).all() and np.isfinite(w).all()):
        raise InvalidValueError("odometry contains non-finite values")
    h = np.asarray(dt, dtype=np.float64)
    if h.ndim == 0:
        h = np.full(n - 1, float(h))
    elif h.shape != (n - 1,):
        raise InvalidValueError(f"dt must be a scalar or ({n - 1},), got shape {h.shape}")
    if not (np.isfinite(h).all() and (h > 0).all()):
        raise InvalidValueError("dt must be finite and > 0")
    vm = 0.5 * (v[1:] + v[:-1])
    wm = 0.5 * (w[1:] + w[:-1])
    dyaw = wm * h
    out = np.empty((n, 3))
    out[0] = x0
    x, y, yaw = x0
    for k in range(1, n):
        a = dyaw[k - 1]
        if abs(a) > 1e-9:
            r = vm[k - 1] / wm[k - 1]
            x += r * (np.sin(yaw + a) - np.sin(yaw))
            y += r * (np.cos(yaw) - np.cos(yaw + a))
        else:
            s = vm[k - 1] * h[k - 1]
            x += s * np.cos(yaw + 0.5 * a)
            y += s * np.sin(yaw + 0.5 * a)
        yaw += a
        out[k] = (x, y, yaw)
    out[:, 2] = wrap_angle(out[:, 2])
    return out
