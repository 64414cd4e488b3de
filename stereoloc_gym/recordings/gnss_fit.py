"""Fit the scenario's GNSS error model to real fixes recorded against a ground truth.

The model is the one :func:`stereoloc_gym.sensing.sensors.simulate_gnss` draws from
(``[gnss]`` of a scenario, :class:`stereoloc_gym.config.schema.GnssConfig`): per horizontal
axis, error = white noise (``sigma_m``) + a first-order Gauss-Markov bias (stationary
``bias_sigma_m``, correlation time ``bias_tau_s``). Its autocovariance is::

    C(0) = sigma_m**2 + bias_sigma_m**2,    C(lag) = bias_sigma_m**2 exp(-lag / bias_tau_s)

:func:`fit_gnss_noise` (pure) aligns the fixes to the ground truth (unknown clock
offset, optionally an unknown ground-truth clock rate, and an unknown rigid 3D
transform, found robustly), takes the residuals in the fix frame (x, y horizontal,
z up), estimates their autocovariance from all sample pairs binned by time lag, and
fits ``bias_sigma_m`` and ``bias_tau_s`` to ``C(lag > 0)`` by weighted least squares;
``sigma_m`` is what ``C(0)`` leaves. The alignment absorbs the residuals' mean and a
small rotation, so a bias that is slow compared with the record is underestimated.

``python -m stereoloc_gym.recordings.gnss_fit`` runs it on the shipped real data: the 470
GPS fixes of KITTI raw drive 2011_10_03_0027 (``kitti_gps/KittiGps_converted.txt``,
about 1 Hz) against the ground truth of the same drive, odometry sequence 00
(``kitti_odometry/poses/00.txt``, camera-0 poses at 10 Hz nominal; the shipped copy
has no ``times.txt`` and ``KittiGps_metadata.txt`` is empty, so the clock offset and
the frame period are searched). The camera poses are moved to the OXTS unit with
:data:`~stereoloc_gym.recordings.kitti_odometry.NOMINAL_VEHICLE_T_CAM0` before the fit.
"""

from __future__ import annotations

import argparse
import importlib.resources
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, minimize

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.recordings.kitti_files import read_kitti_gps
from stereoloc_gym.recordings.kitti_odometry import kitti_sequence_antenna_track

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GnssFit:
    """The fitted GNSS error model and the alignment it rests on.

    Attributes:
        time_offset_s: ``c`` in ``fix_t = c + clock_scale * gt_t``, seconds.
        clock_scale: fix-clock seconds per ground-truth second (1 unless searched).
        fix_T_gt: ``(4, 4)`` transform taking ground-truth positions into the fix
            frame: rigid, or ``[s R | t]`` with ``with_scale``.
        scale: its uniform scale ``s`` (1 for a rigid alignment).
        rate_hz: median fix rate.
        n_fixes: fixes inside the ground truth's time span (used for the fit).
        n_outliers: of those, residuals beyond 5 robust sigmas, left out of the noise fit.
        residual_t_s: ``(M,)`` fix times of the inlier residuals, seconds.
        residual_m: ``(M, 3)`` inlier residuals (fix - aligned truth), fix frame, m.
        lags_s: ``(L,)`` time lags of the autocovariance, 0 first, seconds.
        autocov_m2: ``(L,)`` horizontal per-axis autocovariance (mean of x and y), m^2.
        horizontal_rms_m: RMS of the per-axis horizontal inlier residual, metres.
        vertical_rms_m: RMS of the vertical inlier residual, metres.
        sigma_m: white-noise 1-sigma per horizontal axis, metres.
        bias_sigma_m: stationary 1-sigma of the Gauss-Markov bias, metres.
        bias_tau_s: its correlation time, seconds.
        vertical_sigma_m: vertical white noise, ``sqrt(C_z(0) - bias_sigma_m**2)``
            (the simulator uses the same bias on all axes), metres.
    """

    time_offset_s: float
    clock_scale: float
    fix_T_gt: FloatArray
    scale: float
    rate_hz: float
    n_fixes: int
    n_outliers: int
    residual_t_s: FloatArray
    residual_m: FloatArray
    lags_s: FloatArray
    autocov_m2: FloatArray
    horizontal_rms_m: float
    vertical_rms_m: float
    sigma_m: float
    bias_sigma_m: float
    bias_tau_s: float
    vertical_sigma_m: float

    def toml(self) -> str:
        """The equivalent ``[gnss]`` lines of a scenario file (``canyon_gain = 0``: the
        fit already holds the real street's degradation)."""
        return "\n".join(
            [
                "[gnss]",
                f"rate_hz = {self.rate_hz:.3g}",
                f"sigma_m = {self.sigma_m:.3f}",
                f"vertical_sigma_m = {self.vertical_sigma_m:.3f}",
                f"bias_sigma_m = {self.bias_sigma_m:.3f}",
                f"bias_tau_s = {self.bias_tau_s:.1f}",
                "canyon_gain = 0.0",
            ]
        )


def rigid_align(
    src: ArrayLike, dst: ArrayLike, weights: ArrayLike | None = None, with_scale: bool = False
) -> FloatArray:
    """Weighted least-squares rigid (or similarity) transform, Umeyama's method.

    Args:
        src, dst: ``(N, 3)`` corresponding points.
        weights: ``(N,)`` non-negative weights (default all 1).
        with_scale: also fit a uniform scale ``s``.

    Returns:
        ``(4, 4)`` ``dst_T_src = [s R | t]`` minimising ``sum w |dst - (s R src + t)|^2``
        (``s = 1`` unless ``with_scale``).
    """
    a = np.asarray(src, dtype=np.float64)
    b = np.asarray(dst, dtype=np.float64)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    ca, cb = w @ a, w @ b
    H = (a - ca).T @ ((b - cb) * w[:, None])
    u, sv, vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    D = np.array([1.0, 1.0, d])
    R = vt.T @ np.diag(D) @ u.T
    if with_scale:
        R = R * ((sv * D).sum() / (w @ ((a - ca) ** 2).sum(axis=1)))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cb - R @ ca
    return T


def _robust_align(
    src: FloatArray, dst: FloatArray, with_scale: bool, iters: int = 4
) -> tuple[FloatArray, FloatArray]:
    """Rigid alignment with Huber reweighting; returns ``(dst_T_src, residual norms)``."""
    w = np.ones(len(src))
    for _ in range(iters):
        T = rigid_align(src, dst, w, with_scale)
        r = np.linalg.norm(dst - (src @ T[:3, :3].T + T[:3, 3]), axis=1)
        k = 2.0 * max(1.4826 * np.median(r), 1e-6)
        w = np.minimum(1.0, k / np.maximum(r, 1e-12))
    return T, r


def _interp(gt_t: FloatArray, gt_xyz: FloatArray, t: FloatArray) -> FloatArray:
    return np.stack([np.interp(t, gt_t, gt_xyz[:, i]) for i in range(3)], axis=1)


def _overlap(fix_t, gt_t, offset, scale) -> tuple[NDArray[np.bool_], FloatArray]:
    tg = (fix_t - offset) / scale
    return (tg >= gt_t[0]) & (tg <= gt_t[-1]), tg


def _alignment_cost(params, fix_t, fix_xyz, gt_t, gt_xyz, min_used, with_scale) -> float:
    offset, scale = params
    inside, tg = _overlap(fix_t, gt_t, offset, scale)
    if inside.sum() < min_used:
        return 1e12
    src = _interp(gt_t, gt_xyz, tg[inside])
    _, r = _robust_align(src, fix_xyz[inside], with_scale, iters=2)
    r2 = np.sort(r**2)
    return float(r2[: max(3, int(0.9 * len(r2)))].mean())


def autocovariance(t_s: ArrayLike, e: ArrayLike, dt_s: float, max_lag_s: float) -> tuple:
    """Autocovariance of an irregularly sampled zero-mean series, lags binned by ``dt_s``.

    Args:
        t_s: ``(N,)`` increasing sample times, seconds.
        e: ``(N,)`` or ``(N, K)`` values (columns averaged: one per-axis estimate).
        dt_s: bin width (the nominal sample period), seconds.
        max_lag_s: largest lag, seconds.

    Returns:
        ``(lags_s, cov, counts)``: ``(L,)`` bin centres ``b * dt_s``, the mean product
        per bin, and the number of sample pairs in it (bins without pairs: NaN).
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(e, dtype=np.float64).reshape(len(t), -1)
    nb = int(np.floor(max_lag_s / dt_s)) + 1
    sums = np.zeros(nb)
    counts = np.zeros(nb, dtype=np.int64)
    for m in range(min(nb, len(t))):
        b = np.rint((t[m:] - t[: len(t) - m]) / dt_s).astype(np.int64)
        prod = (v[m:] * v[: len(t) - m]).mean(axis=1)
        keep = b < nb
        np.add.at(sums, b[keep], prod[keep])
        np.add.at(counts, b[keep], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return np.arange(nb) * dt_s, cov, counts


def fit_gauss_markov(
    lags_s: ArrayLike,
    cov: ArrayLike,
    counts: ArrayLike,
    max_var: float = np.inf,
    cutoff: float = 0.2,
) -> tuple[float, float]:
    """Fit ``bias_sigma**2 * exp(-lag / tau)`` to the autocovariance at lags > 0.

    Only the lags before the covariance first falls below ``cutoff`` times its
    first-lag value are fitted (at least three): far lags hold little signal and
    strongly correlated estimation noise. Least squares weighted by the pair counts,
    with ``bias_sigma**2 <= max_var`` (the lag-0 value: the bias cannot hold more
    variance than the whole error).

    Returns:
        ``(bias_sigma, tau_s)``; ``(0, first lag)`` when the first-lag covariance is
        not positive (no correlated part).
    """
    lag = np.asarray(lags_s, dtype=np.float64)
    c = np.asarray(cov, dtype=np.float64)
    n = np.asarray(counts, dtype=np.float64)
    ok = (lag > 0) & np.isfinite(c) & (n > 0)
    lag, c, n = lag[ok], c[ok], n[ok]
    if lag.size < 3 or c[0] <= 0 or not max_var > 0:
        return 0.0, float(lag[0]) if lag.size else 1.0
    below = np.flatnonzero(c < cutoff * c[0])
    keep = max(3, int(below[0]) if below.size else lag.size)
    lag, c, n = lag[:keep], c[:keep], n[:keep]
    below = np.flatnonzero(c < c[0] / np.e)
    tau0 = float(lag[below[0]]) if below.size else float(lag[-1])
    sw = np.sqrt(n / n.max())

    def resid(p):
        return sw * (p[0] ** 2 * np.exp(-lag / p[1]) - c)

    sol = least_squares(
        resid,
        x0=[min(np.sqrt(c[0]), 0.999 * np.sqrt(max_var)), max(tau0, lag[0])],
        bounds=([0.0, 0.05 * lag[0]], [np.sqrt(max_var), 1000.0 * lag[-1]]),
    )
    return float(sol.x[0]), float(sol.x[1])


def fit_gnss_noise(
    fix_t_s: ArrayLike,
    fix_xyz_m: ArrayLike,
    gt_t_s: ArrayLike,
    gt_xyz_m: ArrayLike,
    *,
    max_offset_s: float = 30.0,
    clock_scale_range: tuple[float, float] = (1.0, 1.0),
    max_lag_s: float | None = None,
    min_overlap: float = 0.8,
    with_scale: bool = False,
) -> GnssFit:
    """Align GNSS fixes to a ground truth and fit the white + Gauss-Markov error model.

    Args:
        fix_t_s: ``(N,)`` increasing fix times, seconds (any clock).
        fix_xyz_m: ``(N, 3)`` fixes in a local metric frame with z up, metres.
        gt_t_s: ``(M,)`` increasing ground-truth times, seconds (another clock).
        gt_xyz_m: ``(M, 3)`` true antenna positions in any metric frame, metres.
        max_offset_s: the clock offset is searched within ``+-max_offset_s`` of the one
            that puts the first fix on the first ground-truth sample.
        clock_scale_range: ``(lo, hi)`` of fix-clock seconds per ground-truth second
            to search (``(1, 1)``: the clocks run at the same rate).
        max_lag_s: largest autocovariance lag (default: a fifth of the record, at
            most 120 s).
        min_overlap: least share of fixes that must fall in the ground truth's span.
        with_scale: align with a similarity (uniform scale) instead of a rigid
            transform, for fixes and truth whose map projections differ in scale.

    Returns:
        The :class:`GnssFit`.

    Raises:
        ValueError: on wrong shapes, non-finite values, non-increasing times, too few
            fixes (< 10) or no alignment with enough overlap.
    """
    ft = np.asarray(fix_t_s, dtype=np.float64)
    fx = np.asarray(fix_xyz_m, dtype=np.float64)
    gt = np.asarray(gt_t_s, dtype=np.float64)
    gx = np.asarray(gt_xyz_m, dtype=np.float64)
    for name, t, x in (("fix", ft, fx), ("gt", gt, gx)):
        if t.ndim != 1 or x.shape != (len(t), 3):
            raise InvalidValueError(
                f"{name}_t_s must be (N,) and {name}_xyz_m (N, 3); got {t.shape}, {x.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise InvalidValueError(f"{name} times or positions are not finite")
        if np.any(np.diff(t) <= 0):
            raise InvalidValueError(f"{name}_t_s must increase")
    if len(ft) < 10:
        raise InvalidValueError(f"need at least 10 fixes, got {len(ft)}")
    min_used = max(10, int(np.ceil(min_overlap * len(ft))))
    args = (ft, fx, gt, gx, min_used, with_scale)

    base = ft[0] - gt[0]
    step = max(0.25, float(np.median(np.diff(ft))) / 4.0)
    offsets = base + np.arange(-max_offset_s, max_offset_s + step / 2, step)
    lo, hi = clock_scale_range
    scales = np.linspace(lo, hi, max(1, int(round((hi - lo) / 0.002)) + 1))
    costs = np.array([[_alignment_cost((o, s), *args) for o in offsets] for s in scales])
    si, oi = np.unravel_index(np.argmin(costs), costs.shape)
    if costs[si, oi] >= 1e12:
        raise InvalidValueError(
            f"no time offset within +-{max_offset_s} s overlaps {min_overlap:.0%} of fixes"
        )
    x0 = np.array([offsets[oi], scales[si]])
    if lo == hi:
        sol = minimize(
            lambda p: _alignment_cost((p[0], lo), *args),
            x0[:1],
            method="Nelder-Mead",
            options={"xatol": 1e-3, "fatol": 1e-9, "initial_simplex": [[x0[0]], [x0[0] + step]]},
        )
        offset, scale = float(sol.x[0]), lo
    else:
        simplex = [x0, x0 + [step, 0.0], x0 + [0.0, 0.002]]
        sol = minimize(
            lambda p: _alignment_cost(p, *args),
            x0,
            method="Nelder-Mead",
            options={"xatol": 1e-5, "fatol": 1e-9, "initial_simplex": simplex},
        )
        offset, scale = float(sol.x[0]), float(sol.x[1])

    inside, tg = _overlap(ft, gt, offset, scale)
    src = _interp(gt, gx, tg[inside])
    T, _ = _robust_align(src, fx[inside], with_scale)
    res = fx[inside] - (src @ T[:3, :3].T + T[:3, 3])
    t_in = ft[inside]
    h = np.linalg.norm(res[:, :2], axis=1)
    limit = (
        5.0 * 1.4826 * np.median(np.abs(res[:, :2] - np.median(res[:, :2], axis=0))) * np.sqrt(2)
    )
    inl = h <= max(limit, 1e-9)
    res, t_in = res[inl], t_in[inl]
    res = res - res.mean(axis=0)

    dt = float(np.median(np.diff(ft)))
    span = t_in[-1] - t_in[0]
    lag_max = max_lag_s if max_lag_s is not None else min(span / 5.0, 120.0)
    lags, cov, counts = autocovariance(t_in, res[:, :2], dt, lag_max)
    c0 = float(cov[0])
    bias_sigma, tau = fit_gauss_markov(lags, cov, counts, max_var=c0)
    cz0 = float(np.mean(res[:, 2] ** 2))
    return GnssFit(
        time_offset_s=offset,
        clock_scale=scale,
        fix_T_gt=T,
        scale=float(np.cbrt(np.linalg.det(T[:3, :3]))),
        rate_hz=1.0 / dt,
        n_fixes=int(inside.sum()),
        n_outliers=int((~inl).sum()),
        residual_t_s=t_in,
        residual_m=res,
        lags_s=lags,
        autocov_m2=cov,
        horizontal_rms_m=float(np.sqrt(c0)),
        vertical_rms_m=float(np.sqrt(cz0)),
        sigma_m=float(np.sqrt(max(c0 - bias_sigma**2, 0.0))),
        bias_sigma_m=bias_sigma,
        bias_tau_s=tau,
        vertical_sigma_m=float(np.sqrt(max(cz0 - bias_sigma**2, 0.0))),
    )


def _shipped(*parts: str) -> Path:
    return Path(str(importlib.resources.files("stereoloc_gym.scenarios").joinpath("data", *parts)))


def format_fits(fits: dict[str, GnssFit], gt_period_s: float = 0.1) -> str:
    """Fits side by side as a plain-text table, then each one's ``[gnss]`` lines.

    Args:
        fits: ``{column title: fit}``.
        gt_period_s: the nominal ground-truth sample period (for the period row).
    """

    def rows(f: GnssFit) -> list[str]:
        yaw = np.degrees(np.arctan2(f.fix_T_gt[1, 0], f.fix_T_gt[0, 0]))
        return [
            f"{f.n_fixes} / {f.n_outliers}",
            f"{f.rate_hz:.3f} Hz",
            f"{f.time_offset_s:.3f} s",
            f"{gt_period_s * f.clock_scale:.5f} s",
            f"{yaw:.2f} deg",
            f"{f.scale:.5f}",
            f"{f.horizontal_rms_m:.3f} m",
            f"{f.vertical_rms_m:.4f} m",
            f"{f.sigma_m:.3f} m",
            f"{f.bias_sigma_m:.3f} m",
            f"{f.bias_tau_s:.1f} s",
            f"{f.vertical_sigma_m:.4f} m",
        ]

    names = [
        "fixes used / outliers",
        "fix rate",
        "clock offset (fix t at gt t = 0)",
        "ground-truth sample period",
        "alignment yaw",
        "alignment scale",
        "horizontal RMS per axis",
        "vertical RMS",
        "sigma_m (white)",
        "bias_sigma_m (Gauss-Markov)",
        "bias_tau_s (Gauss-Markov)",
        "vertical_sigma_m",
    ]
    cols = {title: rows(f) for title, f in fits.items()}
    w0 = max(len(n) for n in names)
    ws = {t: max(len(t), *(len(v) for v in c)) for t, c in cols.items()}
    out = [
        "  ".join([f"{'quantity':<{w0}}", *(f"{t:>{ws[t]}}" for t in cols)]),
        "  ".join(["-" * w0, *("-" * ws[t] for t in cols)]),
    ]
    for i, n in enumerate(names):
        out.append("  ".join([f"{n:<{w0}}", *(f"{c[i]:>{ws[t]}}" for t, c in cols.items())]))
    for title, f in fits.items():
        ac = ", ".join(
            f"{lag:.0f} s: {c:.4f}" for lag, c in zip(f.lags_s[:6], f.autocov_m2[:6], strict=True)
        )
        out += ["", f"# {title}: autocovariance (m^2) {ac}", f.toml()]
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Fit the GNSS model to the shipped KITTI GPS fixes and print the table."""
    p = argparse.ArgumentParser(
        prog="python -m stereoloc_gym.recordings.gnss_fit",
        description="Fit the [gnss] error model to KITTI GPS fixes against odometry ground truth.",
    )
    p.add_argument("--gps", type=Path, default=_shipped("kitti_gps", "KittiGps_converted.txt"))
    p.add_argument("--poses", type=Path, default=_shipped("kitti_odometry", "poses", "00.txt"))
    p.add_argument("--max-offset-s", type=float, default=30.0)
    p.add_argument(
        "--clock-scale",
        type=float,
        nargs=2,
        default=(1.0, 1.08),
        help="range of fix seconds per nominal 10 Hz ground-truth second to search",
    )
    args = p.parse_args(argv)
    meta = args.gps.with_name("KittiGps_metadata.txt")
    if meta.is_file() and not meta.read_text().strip():
        print(f"{meta} is empty: the clock offset and the frame period are searched.\n")
    fix_t, fix_xyz = read_kitti_gps(args.gps)
    gt_t, gt_xyz = kitti_sequence_antenna_track(args.poses)
    fits = {
        title: fit_gnss_noise(
            fix_t,
            fix_xyz,
            gt_t,
            gt_xyz,
            max_offset_s=args.max_offset_s,
            clock_scale_range=tuple(args.clock_scale),
            with_scale=with_scale,
        )
        for title, with_scale in (("rigid", False), ("similarity", True))
    }
    print(format_fits(fits))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
