"""Stereo depth: OpenCV SGBM matching, a cheap noise model, and v-disparity pruning.

Conventions:

* Images are ``(H, W)`` arrays in row-major order; ``v`` is the row (down), ``u`` the
  column (right). The left camera is the stereo frame (OpenCV: x right, y down,
  z forward); the right camera sits ``+baseline_m`` along the left camera's x axis.
  Both are rectified pinholes with the same intrinsics, so a point at depth ``Z``
  appears ``d = fx * baseline_m / Z`` pixels further left in the right image.
* Disparities are ``float32`` pixels with ``NaN`` where invalid. Depths are
  ``float32`` metres along the optical axis (z, not range) with ``0.0`` where invalid
  (the same "no return" value pyrender uses for background). :class:`StereoResult`
  also carries the boolean ``valid`` mask so callers never need to test either
  sentinel.
* The left ``num_disparities`` columns are always invalid: there the full search
  range falls outside the right image and SGBM (and therefore the noise model, which
  mimics it) has no reliable match.

All functions are pure: inputs are never modified.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import StereoConfig
from stereoloc_gym.errors import InvalidTypeError, InvalidValueError

__all__ = [
    "PruneResult",
    "SgbmMatcher",
    "StereoResult",
    "depth_to_disparity",
    "disparity_to_depth",
    "min_disparity_px",
    "noise_model_depth",
    "vdisparity_prune",
]

F32 = NDArray[np.float32]
BoolArray = NDArray[np.bool_]


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class StereoResult:
    """A disparity/depth map pair from the stereo rig (left-camera frame).

    Attributes:
        disparity_px: ``(H, W) float32`` disparity in pixels; ``NaN`` where invalid.
        depth_m: ``(H, W) float32`` depth along the optical axis in metres; ``0.0``
            where invalid.
        valid: ``(H, W) bool``; ``True`` exactly where ``disparity_px`` is finite and
            ``depth_m > 0``.
    """

    disparity_px: F32
    depth_m: F32
    valid: BoolArray

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(H, W)``."""
        return (int(self.disparity_px.shape[0]), int(self.disparity_px.shape[1]))

    @property
    def valid_fraction(self) -> float:
        """Share of pixels with a valid measurement, in ``[0, 1]``."""
        return float(self.valid.mean()) if self.valid.size else 0.0


def _make_result(disp: F32, fx: float, baseline_m: float) -> StereoResult:
    """Freeze ``disp`` (NaN-invalid, owned) into a result with the matching depth."""
    valid = np.isfinite(disp) & (disp > 0)
    disp[~valid] = np.nan
    depth = np.zeros(disp.shape, np.float32)
    depth[valid] = np.float32(fx * baseline_m) / disp[valid]
    for arr in (disp, depth, valid):
        arr.setflags(write=False)
    return StereoResult(disparity_px=disp, depth_m=depth, valid=valid)


# --------------------------------------------------------------------------- conversions


def _check_rig(fx: float, baseline_m: float) -> None:
    if not (np.isfinite(fx) and fx > 0):
        raise InvalidValueError(f"fx must be a positive focal length in pixels, got {fx!r}")
    if not (np.isfinite(baseline_m) and baseline_m > 0):
        raise InvalidValueError(f"baseline_m must be positive metres, got {baseline_m!r}")


def min_disparity_px(fx: float, baseline_m: float, max_depth_m: float) -> float:
    """The smallest disparity kept: that of a point at ``max_depth_m``.

    Args:
        fx: focal length in pixels.
        baseline_m: stereo baseline in metres.
        max_depth_m: largest depth reported, metres (``> 0``).

    Returns:
        ``fx * baseline_m / max_depth_m`` in pixels.
    """
    _check_rig(fx, baseline_m)
    if not (np.isfinite(max_depth_m) and max_depth_m > 0):
        raise InvalidValueError(f"max_depth_m must be positive metres, got {max_depth_m!r}")
    return float(fx * baseline_m / max_depth_m)


def disparity_to_depth(disp_px: NDArray[np.floating], fx: float, baseline_m: float) -> F32:
    """Convert disparity to depth, ``Z = fx * B / d``.

    Args:
        disp_px: disparity in pixels, any shape. Non-finite or ``<= 0`` entries are
            invalid.
        fx: focal length in pixels.
        baseline_m: stereo baseline in metres.

    Returns:
        ``float32`` depth in metres, same shape; ``0.0`` where the disparity is invalid.
    """
    _check_rig(fx, baseline_m)
    d = np.asarray(disp_px, dtype=np.float32)
    out = np.zeros(d.shape, np.float32)
    ok = np.isfinite(d) & (d > 0)
    out[ok] = np.float32(fx * baseline_m) / d[ok]
    return out


def depth_to_disparity(depth_m: NDArray[np.floating], fx: float, baseline_m: float) -> F32:
    """Convert depth to disparity, ``d = fx * B / Z`` (inverse of :func:`disparity_to_depth`).

    Args:
        depth_m: depth along the optical axis in metres, any shape. Non-finite or
            ``<= 0`` entries (pyrender's ``0`` for background) are invalid.
        fx: focal length in pixels.
        baseline_m: stereo baseline in metres.

    Returns:
        ``float32`` disparity in pixels, same shape; ``NaN`` where the depth is invalid.
    """
    _check_rig(fx, baseline_m)
    z = np.asarray(depth_m, dtype=np.float32)
    out = np.full(z.shape, np.nan, np.float32)
    ok = np.isfinite(z) & (z > 0)
    out[ok] = np.float32(fx * baseline_m) / z[ok]
    return out


# --------------------------------------------------------------------------- SGBM


def _check_stereo_cfg(cfg: StereoConfig) -> None:
    if cfg.num_disparities <= 0 or cfg.num_disparities % 16:
        raise InvalidValueError(
            f"num_disparities must be a positive multiple of 16, got {cfg.num_disparities}"
        )
    if cfg.block_size < 1 or cfg.block_size % 2 == 0:
        raise InvalidValueError(f"block_size must be a positive odd integer, got {cfg.block_size}")


def _check_image(name: str, img: NDArray[np.generic]) -> None:
    if not isinstance(img, np.ndarray):
        raise InvalidTypeError(f"{name} must be a numpy array, got {type(img).__name__}")
    if img.dtype != np.uint8:
        raise InvalidTypeError(f"{name} must be uint8, got {img.dtype}")
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3)):
        raise InvalidValueError(f"{name} must be (H, W) or (H, W, 3), got shape {img.shape}")


class SgbmMatcher:
    """OpenCV semi-global block matching tuned for street scenes.

    Parameters follow the OpenCV recommendations for colour input: ``P1 = 8*3*bs^2``,
    ``P2 = 32*3*bs^2``, ``MODE_SGBM_3WAY`` (8-direction quality at 5-direction speed),
    ``uniquenessRatio = 10``, speckle filtering (windows of 100 px, range 2 px),
    ``disp12MaxDiff = 1`` (OpenCV's built-in left-right check on the cost volume) and
    ``preFilterCap = 63``. SGBM's 1/16-pixel fixed-point output is converted to
    float pixels.

    A pixel is invalid (``NaN`` disparity, ``0`` depth) where SGBM found no unique
    match (its ``minDisparity - 1`` sentinel), in the left band ``u < num_disparities``
    where the search range leaves the right image, where the disparity is below
    ``fx * B / max_depth_m`` (deeper than ``max_depth_m``), and, with ``lr_check``,
    where an explicit right-to-left match disagrees by more than ``lr_tol_px``.

    Args:
        cfg: stereo configuration (``num_disparities``, ``block_size``).
        fx: focal length in pixels.
        baseline_m: baseline in metres.
        max_depth_m: deepest valid depth in metres.
        subpixel: keep SGBM's 1/16-pixel resolution; ``False`` rounds to whole pixels.
        lr_check: run a second SGBM on the mirrored pair and reject pixels whose
            left and right disparities disagree. Doubles the cost; the built-in
            ``disp12MaxDiff`` check is usually enough, so it is off by default.
        lr_tol_px: tolerance of the explicit left-right check, pixels.
        uniqueness_ratio, speckle_window_size, speckle_range, disp12_max_diff,
        pre_filter_cap: passed to ``cv2.StereoSGBM_create``.
        texture_threshold: pixels whose mean absolute horizontal grey-level step
            (``|I(u+1) - I(u-1)| / 2``, averaged over the ``block_size`` window) is
            below this are invalid; ``0`` disables the test.

    Raises:
        ValueError: on a malformed configuration or rig.
    """

    def __init__(
        self,
        cfg: StereoConfig,
        fx: float,
        baseline_m: float,
        max_depth_m: float,
        *,
        subpixel: bool = True,
        lr_check: bool = False,
        lr_tol_px: float = 1.0,
        uniqueness_ratio: int = 10,
        speckle_window_size: int = 100,
        speckle_range: int = 2,
        disp12_max_diff: int = 1,
        pre_filter_cap: int = 63,
        texture_threshold: float = 0.2,
    ) -> None:
        _check_stereo_cfg(cfg)
        self.min_disparity = min_disparity_px(fx, baseline_m, max_depth_m)
        self.cfg = cfg
        self.fx = float(fx)
        self.baseline_m = float(baseline_m)
        self.max_depth_m = float(max_depth_m)
        self.subpixel = bool(subpixel)
        self.lr_check = bool(lr_check)
        self.lr_tol_px = float(lr_tol_px)
        if not texture_threshold >= 0:
            raise InvalidValueError(f"texture_threshold must be >= 0, got {texture_threshold!r}")
        self.texture_threshold = float(texture_threshold)
        bs = cfg.block_size
        self._sgbm = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=cfg.num_disparities,
            blockSize=bs,
            P1=8 * 3 * bs * bs,
            P2=32 * 3 * bs * bs,
            disp12MaxDiff=disp12_max_diff,
            preFilterCap=pre_filter_cap,
            uniquenessRatio=uniqueness_ratio,
            speckleWindowSize=speckle_window_size,
            speckleRange=speckle_range,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )

    def _raw(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> F32:
        fixed = self._sgbm.compute(left, right)  # int16, 1/16 px, -16 where invalid
        disp = fixed.astype(np.float32) * np.float32(1.0 / 16.0)
        disp[fixed < 0] = np.nan
        return disp

    def _texture(self, img: NDArray[np.uint8]) -> F32:
        """Mean absolute horizontal grey-level step over the block window."""
        grey = img.astype(np.float32)
        if grey.ndim == 3:
            grey = grey.mean(axis=2)
        gx = np.abs(cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=1)) * np.float32(0.5)
        bs = self.cfg.block_size
        return cv2.boxFilter(gx, -1, (bs, bs), borderType=cv2.BORDER_REPLICATE)

    def match(self, left_rgb: NDArray[np.uint8], right_rgb: NDArray[np.uint8]) -> StereoResult:
        """Match a rectified pair.

        Args:
            left_rgb: ``(H, W, 3) uint8`` left image (``(H, W)`` grey also accepted).
            right_rgb: right image, same shape and dtype.

        Returns:
            :class:`StereoResult` in the left camera, ``(H, W)``.

        Raises:
            TypeError, ValueError: on wrong dtypes or shapes, or images narrower than
                the search range.
        """
        _check_image("left_rgb", left_rgb)
        _check_image("right_rgb", right_rgb)
        if left_rgb.shape != right_rgb.shape:
            raise InvalidValueError(f"image shapes differ: {left_rgb.shape} vs {right_rgb.shape}")
        h, w = left_rgb.shape[:2]
        nd = self.cfg.num_disparities
        if w <= nd:
            raise InvalidValueError(f"image width {w} must exceed num_disparities {nd}")
        left = np.ascontiguousarray(left_rgb)
        right = np.ascontiguousarray(right_rgb)
        disp = self._raw(left, right)
        if self.lr_check:
            # matching the mirrored pair (right as reference) gives the right-image
            # disparity, mirrored back; a left pixel u with disparity d maps to u - d
            disp_r = self._raw(
                np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1])
            )[:, ::-1]
            cols = np.arange(w, dtype=np.float32)[None, :]
            ur = np.rint(cols - np.nan_to_num(disp, nan=0.0)).astype(np.intp)
            np.clip(ur, 0, w - 1, out=ur)
            back = np.take_along_axis(disp_r, ur, axis=1)
            disp[~(np.abs(back - disp) <= self.lr_tol_px)] = np.nan
        if self.texture_threshold > 0:
            disp[self._texture(left) < self.texture_threshold] = np.nan
        if not self.subpixel:
            disp = np.rint(disp)
        disp[:, :nd] = np.nan
        with np.errstate(invalid="ignore"):
            disp[disp < self.min_disparity] = np.nan
        return _make_result(disp, self.fx, self.baseline_m)


# --------------------------------------------------------------------------- noise model


def noise_model_depth(
    true_depth_m: NDArray[np.floating],
    cfg: StereoConfig,
    fx: float,
    baseline_m: float,
    max_depth_m: float,
    rng: np.random.Generator,
    *,
    blob_sigma_px: float = 3.0,
) -> StereoResult:
    """Cheap stand-in for SGBM: rendered depth plus disparity-domain noise and dropout.

    Steps: ``d = fx * B / Z`` on pixels with geometry; add ``N(0, cfg.noise_px^2)``
    pixels of disparity noise; drop ``cfg.dropout`` of all pixels in spatially
    correlated blobs (a white noise field blurred with a Gaussian of
    ``blob_sigma_px`` and thresholded at its ``1 - dropout`` quantile, so the share is
    exact up to ties); invalidate the left ``cfg.num_disparities`` columns, noisy
    disparities ``<= 0`` and those below ``fx * B / max_depth_m``.

    The random draws are made in a fixed order from ``rng`` (noise, then the dropout
    field), so equal generator states give bit-identical results.

    Args:
        true_depth_m: ``(H, W)`` depth in metres; ``0`` (or non-finite) where there
            is no geometry.
        cfg: stereo configuration (``noise_px``, ``dropout``, ``num_disparities``).
        fx: focal length in pixels.
        baseline_m: baseline in metres.
        max_depth_m: deepest valid depth in metres.
        rng: source of randomness; advanced by this call.
        blob_sigma_px: spatial correlation of the dropout blobs, pixels; ``0`` gives
            i.i.d. dropout.

    Returns:
        :class:`StereoResult`, ``(H, W)``.

    Raises:
        ValueError: on a non-2-D depth, negative depths, or a bad configuration.
    """
    _check_stereo_cfg(cfg)
    dmin = min_disparity_px(fx, baseline_m, max_depth_m)
    z = np.asarray(true_depth_m)
    if z.ndim != 2:
        raise InvalidValueError(f"true_depth_m must be (H, W), got shape {z.shape}")
    if np.any(z < 0):
        raise InvalidValueError("true_depth_m must be >= 0 (0 for no geometry)")
    if not 0.0 <= cfg.dropout < 1.0:
        raise InvalidValueError(f"cfg.dropout must be in [0, 1), got {cfg.dropout}")
    if cfg.noise_px < 0:
        raise InvalidValueError(f"cfg.noise_px must be >= 0, got {cfg.noise_px}")
    if blob_sigma_px < 0:
        raise InvalidValueError(f"blob_sigma_px must be >= 0, got {blob_sigma_px}")
    h, w = z.shape
    disp = depth_to_disparity(z, fx, baseline_m)  # fresh array, NaN where no geometry
    noise = rng.standard_normal((h, w), dtype=np.float32)
    disp += np.float32(cfg.noise_px) * noise
    if cfg.dropout > 0:
        field = rng.standard_normal((h, w), dtype=np.float32)
        if blob_sigma_px > 0:
            field = cv2.GaussianBlur(
                field, (0, 0), sigmaX=blob_sigma_px, borderType=cv2.BORDER_REFLECT
            )
        k = int(round(cfg.dropout * field.size))
        if k > 0:
            thresh = np.partition(field.ravel(), field.size - k)[field.size - k]
            disp[field >= thresh] = np.nan
    disp[:, : cfg.num_disparities] = np.nan
    with np.errstate(invalid="ignore"):
        disp[~(disp >= dmin)] = np.nan
    return _make_result(disp, fx, baseline_m)


# --------------------------------------------------------------------------- pruning


@dataclass(frozen=True)
class PruneResult:
    """Output of :func:`vdisparity_prune`; all masks ``(H, W) bool``.

    Attributes:
        keep: pixels to use in the depth cost (valid and not dynamic clutter).
        ground: valid pixels on the fitted ground surface.
        obstacle: valid pixels standing more than ``curb_height_m`` above the ground
            (buildings, poles, trees, vehicles, people alike).
        clutter: pixels removed as vehicle/pedestrian-like objects (``valid & ~keep``).
        height_m: ``(H, W) float32`` height above the fitted ground, metres; ``NaN``
            where the disparity is invalid.
        ground_slope: ``a`` of the fitted ground plane
            ``d(u, v) = a * (v - v0) + b * (u - cx)``, pixels of disparity per row.
        horizon_row: ``v0``, the row where the ground disparity reaches 0 in column
            ``cx``.
        camera_height_m: camera height implied by the plane,
            ``fx * B / |(b fx, a fy, a (cy - v0))|``.
        pitch_rad: camera pitch (down positive) implied by the plane,
            ``atan2(a (cy - v0), |(b fx, a fy)|)`` (``atan((cy - v0) / fy)`` when
            ``b = 0``).
        fit_ok: ``False`` when too few ground pixels supported a fit and the prior
            plane (flat road, ``camera_height_m``, ``pitch_prior_rad``, no roll) was
            used.
        n_ground_support: ground-candidate pixels supporting the final fit.
        ground_slope_u: ``b`` of the fitted plane, pixels of disparity per column
            (camera roll relative to the road; 0 for the prior).
    """

    keep: BoolArray
    ground: BoolArray
    obstacle: BoolArray
    clutter: BoolArray
    height_m: F32
    ground_slope: float
    horizon_row: float
    camera_height_m: float
    pitch_rad: float
    fit_ok: bool
    n_ground_support: int
    ground_slope_u: float = 0.0


#: Half-step, rows, of the vertical disparity difference that picks ground candidates.
_GRAD_STEP = 2


def _vdisparity(disp: F32, valid: BoolArray, n_bins: int) -> NDArray[np.int64]:
    """``(H, n_bins)`` histogram of integer-rounded disparities per row."""
    h = disp.shape[0]
    rows = np.broadcast_to(np.arange(h)[:, None], disp.shape)[valid]
    bins = np.clip(np.rint(disp[valid]).astype(np.intp), 0, n_bins - 1)
    return np.bincount(rows * n_bins + bins, minlength=h * n_bins).reshape(h, n_bins)


def _fit_ground(
    disp: F32,
    valid: BoolArray,
    *,
    cx: float,
    a_prior: float,
    v0_prior: float,
    a_range: float,
    v0_range_px: float,
    search_tol_px: float,
    min_support_px: int,
) -> tuple[float, float, float, bool, int]:
    """Fit the ground plane ``d = a (v - v0) + b (u - cx)``; returns ``(a, b, v0, ok, n)``.

    Only **ground candidates** vote: valid pixels whose vertical disparity difference
    ``d(v + k) - d(v - k)`` (``k = _GRAD_STEP``) is road-like, i.e. within
    ``[0.6 (1 - a_range), 1.5 (1 + a_range)] * 2 k a_prior``. Fronto-parallel
    surfaces (cars, people, facades, poles) have a difference near 0 and are left out,
    so dense clutter cannot pull the line (in plain v-disparity their constant-``d``
    columns flatten the least-squares slope, i.e. inflate the camera height).
    A coarse Hough-style search over ``(a, v0)`` around the prior scores each line by
    the candidates' v-disparity counts within ``search_tol_px`` of it (rows below the
    line's horizon only); the best line is refined by three rounds of least squares on
    the candidates within a shrinking band, the last two fitting the roll term ``b``.
    """
    h, w = disp.shape
    k = _GRAD_STEP
    a_grid = a_prior * np.linspace(1.0 - a_range, 1.0 + a_range, 25)
    v0_grid = v0_prior + np.linspace(-v0_range_px, v0_range_px, 33)
    r0 = int(np.clip(np.floor(v0_grid[0]) + 1, k, h - k))  # no ground above this row
    if h <= 2 * k:
        return a_prior, 0.0, v0_prior, False, 0
    grad = np.full_like(disp, np.nan)
    grad[k:-k] = disp[2 * k :] - disp[: -2 * k]
    g_lo = np.float32(2 * k * a_prior * (1.0 - a_range) * 0.6)
    g_hi = np.float32(2 * k * a_prior * (1.0 + a_range) * 1.5)
    with np.errstate(invalid="ignore"):
        cand = valid & (grad >= g_lo) & (grad <= g_hi)
    cand[:r0] = False
    cand[h - k :] = False
    sub, sub_c = disp[r0:], cand[r0:]
    if np.count_nonzero(sub_c) < min_support_px:
        return a_prior, 0.0, v0_prior, False, int(np.count_nonzero(sub_c))
    n_bins = int(np.max(sub[sub_c])) + 2
    hist = _vdisparity(sub, sub_c, n_bins)
    hh = h - r0
    # cumulative counts along disparity: band sums in O(1) per (row, line)
    cum = np.zeros((hh, n_bins + 1), np.int64)
    np.cumsum(hist, axis=1, out=cum[:, 1:])
    rows = np.arange(r0, h, dtype=np.float32)
    pred = (a_grid[:, None, None] * (rows[None, None, :] - v0_grid[None, :, None])).astype(
        np.float32
    )
    base = (np.arange(hh, dtype=np.intp) * (n_bins + 1))[None, None, :]
    lo = np.clip(np.floor(pred + np.float32(0.5 - search_tol_px)).astype(np.intp), 0, n_bins)
    hi = np.clip(np.floor(pred + np.float32(1.5 + search_tol_px)).astype(np.intp), 0, n_bins)
    flat = cum.ravel()
    band = flat[base + hi] - flat[base + lo]
    score = np.where(pred > 1.0, band, 0).sum(axis=2)
    ia, iv = np.unravel_index(int(np.argmax(score)), score.shape)
    a, b, v0 = float(a_grid[ia]), 0.0, float(v0_grid[iv])

    idx = np.flatnonzero(sub_c)
    vv = (idx // w).astype(np.float64) + r0
    uu = (idx % w).astype(np.float64) - cx
    dd = sub.ravel()[idx].astype(np.float64)
    n = 0
    for it, tol in enumerate((search_tol_px, 0.5 * search_tol_px, 0.3 * search_tol_px)):
        sel = (np.abs(dd - a * (vv - v0) - b * uu) <= tol) & (vv > v0 + 1.0)
        n = int(np.count_nonzero(sel))
        if n < min_support_px:
            return a_prior, 0.0, v0_prior, False, n
        cols = [vv[sel], np.ones(n)] + ([uu[sel]] if it > 0 else [])
        coef = np.linalg.lstsq(np.stack(cols, axis=1), dd[sel], rcond=None)[0]
        if not coef[0] > 0:
            return a_prior, 0.0, v0_prior, False, n
        a, v0 = float(coef[0]), float(-coef[1] / coef[0])
        b = float(coef[2]) if it > 0 else 0.0
    return a, b, v0, True, n


def vdisparity_prune(
    disparity_px: NDArray[np.floating],
    fx: float,
    cy: float,
    baseline_m: float,
    camera_height_m: float,
    *,
    fy: float | None = None,
    cx: float | None = None,
    pitch_prior_rad: float = 0.0,
    max_pitch_rad: float = np.radians(4.0),
    height_range: float = 0.3,
    ground_tol_px: float = 0.6,
    ground_tol_m: float = 0.1,
    curb_height_m: float = 0.3,
    clutter_max_height_m: float = 2.5,
    clutter_max_extent_m: float | None = None,
    jump_rel: float = 0.08,
    jump_min_px: float = 1.0,
    max_gap_px: int = 32,
    min_ground_support_px: int = 200,
) -> PruneResult:
    """Prune dynamic clutter from a disparity map: v-disparity ground + column runs.

    As in the paper, the road and curbs and the static structure are kept and
    vehicles and pedestrians are dropped from the depth cost. Steps:

    1. **Ground plane.** For a flat road seen by a camera at height ``h`` pitched
       down by ``theta`` the ground disparity is linear in the row,
       ``d(v) = a * (v - v0)`` with ``a = (fx / fy) * B * cos(theta) / h`` and horizon
       ``v0 = cy - fy * tan(theta)`` (from ``n . X = h`` with the plane normal
       ``n = (0, cos(theta), sin(theta))`` in the camera frame and ``d = fx B / Z``);
       a small roll adds ``b * (u - cx)``. Only ground candidates vote: pixels whose
       vertical disparity difference over ``2 * _GRAD_STEP`` rows is road-like (see
       :func:`_fit_ground`), which leaves out the fronto-parallel faces of cars,
       people and buildings. The line is found in the candidates' v-disparity
       histogram (rows x integer disparities) by a Hough-style search in ``a`` within
       ``+-height_range`` of the prior and in ``v0`` within ``+-max_pitch_rad`` of
       ``pitch_prior_rad``, scoring the counts within ``ground_tol_px`` of each line
       (plus one pixel of search slack), then refined by least squares on the
       supporting candidates (the last two rounds with the roll term). Too little
       support (``< min_ground_support_px``) falls back to the prior plane
       (``fit_ok=False``).
    2. **Height.** With the fitted plane ``d_g(u, v)`` the height above the ground of
       a pixel with disparity ``d`` is ``h_fit * (d - d_g) / d``, where
       ``h_fit = fx B / |(b fx, a fy, a (cy - v0))|`` is the camera height implied by
       the plane.
    3. **Classes.** ``ground``: within ``ground_tol_px`` of the plane or within
       ``ground_tol_m`` of it in height. ``obstacle``: higher than ``curb_height_m``.
       Non-ground pixels above the plane but lower than that are "low" (curbs,
       sidewalks, car sills, wheels, feet).
    4. **Column runs (stixel-like).** In every image column the valid non-ground
       pixels above the plane (obstacle and low) are split into vertical runs: two
       consecutive valid pixels of the column belong to the same run when both are
       such pixels, at most ``max_gap_px`` invalid rows lie between them and their
       disparities differ by at most ``max(jump_min_px, jump_rel * d)`` (a ground or
       below-ground pixel, a longer hole or a depth jump ends the run). A run is
       **clutter** when its top (highest point above the ground) is at least
       ``curb_height_m`` but below ``clutter_max_height_m`` and its top pixel is not
       in the top image row (a run cut by the border may be taller). Cars and
       people are such short runs standing on the road or sidewalk, even in crowds
       and rows and at the image border, while facades, poles and tree trunks (which
       continue into their crowns) reach higher. A clutter run loses its obstacle
       pixels and its low pixels within ``max(jump_min_px, jump_rel * d_max)`` of the
       disparity range of its obstacle pixels (the bottom of a car or of the legs,
       not the sidewalk in front). Parked cars go too, even when the map holds them;
       so do static objects lower than ``clutter_max_height_m`` (low walls, hedges).

    The cost is a few milliseconds at 640x192 (vectorised numpy: a cumulative
    v-disparity for the search, a column-major pass with ``ufunc.reduceat`` over the
    runs).

    Args:
        disparity_px: ``(H, W)`` disparity in pixels, ``NaN`` (or ``<= 0``) invalid.
        fx: focal length in pixels (x).
        cy: principal point row in pixels.
        baseline_m: baseline in metres.
        camera_height_m: prior camera height above the road, metres.
        fy: focal length in pixels (y); defaults to ``fx``.
        cx: principal point column in pixels; defaults to the image centre
            ``(W - 1) / 2``. Only the roll term's reference column.
        pitch_prior_rad: prior pitch of the camera, down positive, radians.
        max_pitch_rad: half-width of the pitch search, radians.
        height_range: relative half-width of the search in ``a`` (camera height,
            load and road-slope uncertainty).
        ground_tol_px: ground band half-width in disparity pixels.
        ground_tol_m: ground band half-width in metres of height.
        curb_height_m: pixels lower than this above the road are kept as curbs unless
            they belong to a clutter run.
        clutter_max_height_m: runs whose top is lower are clutter.
        clutter_max_extent_m: ignored; accepted for compatibility with the former
            blob test (the column runs need no footprint limit).
        jump_rel: relative disparity jump that ends a run.
        jump_min_px: smallest disparity jump that ends a run, pixels.
        max_gap_px: longest hole (invalid rows) a run bridges.
        min_ground_support_px: pixels needed to trust the ground fit.

    Returns:
        :class:`PruneResult`.

    Raises:
        ValueError: on a non-2-D disparity or a non-physical rig/prior.
    """
    del clutter_max_extent_m  # compatibility only
    _check_rig(fx, baseline_m)
    fy_ = float(fx if fy is None else fy)
    if not fy_ > 0:
        raise InvalidValueError(f"fy must be positive pixels, got {fy!r}")
    if not (np.isfinite(camera_height_m) and camera_height_m > 0):
        raise InvalidValueError(f"camera_height_m must be positive metres, got {camera_height_m!r}")
    if not 0 <= height_range < 1:
        raise InvalidValueError(f"height_range must be in [0, 1), got {height_range}")
    d_in = np.asarray(disparity_px)
    if d_in.ndim != 2:
        raise InvalidValueError(f"disparity_px must be (H, W), got shape {d_in.shape}")
    disp = d_in.astype(np.float32, copy=True)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(disp) & (disp > 0)
    disp[~valid] = np.nan
    h_img, w_img = disp.shape
    cx_ = (w_img - 1) / 2.0 if cx is None else float(cx)

    # 1. ground plane
    a_prior = (fx / fy_) * baseline_m * np.cos(pitch_prior_rad) / camera_height_m
    v0_prior = cy - fy_ * np.tan(pitch_prior_rad)
    v0_range = fy_ * (np.tan(abs(pitch_prior_rad) + max_pitch_rad) - np.tan(abs(pitch_prior_rad)))
    a, b, v0, fit_ok, n_sup = _fit_ground(
        disp,
        valid,
        cx=cx_,
        a_prior=float(a_prior),
        v0_prior=float(v0_prior),
        a_range=height_range,
        v0_range_px=float(v0_range),
        search_tol_px=ground_tol_px + 1.0,
        min_support_px=min_ground_support_px,
    )
    d_c = a * (cy - v0)  # ground disparity at the principal point
    cam_h = float(fx * baseline_m / np.sqrt((b * fx) ** 2 + (a * fy_) ** 2 + d_c**2))
    pitch = float(np.arctan2(d_c, np.hypot(b * fx, a * fy_)))

    # 2. height above the fitted plane
    rows = np.arange(h_img, dtype=np.float32)[:, None]
    cols = np.arange(w_img, dtype=np.float32)[None, :]
    d_ground = np.float32(a) * (rows - np.float32(v0)) + np.float32(b) * (cols - np.float32(cx_))
    diff = disp - d_ground  # NaN where invalid
    height = np.float32(cam_h) * diff / disp

    # 3. classes
    with np.errstate(invalid="ignore"):
        ground = valid & ((np.abs(diff) <= ground_tol_px) | (np.abs(height) <= ground_tol_m))
        above = valid & ~ground & (height > 0)
        obstacle = above & (height >= curb_height_m)

    # 4. vertical runs, column-major over the valid pixels (index u * H + v)
    clutter = np.zeros_like(valid)
    pix = np.flatnonzero(valid.T)
    memb = above.T.ravel().take(pix)
    if memb.any():
        col, row = np.divmod(pix, h_img)
        dv = disp.T.ravel().take(pix)
        dmax = np.maximum(dv[1:], dv[:-1])
        link = np.zeros(pix.size, bool)
        link[1:] = (
            memb[1:]
            & memb[:-1]
            & (col[1:] == col[:-1])
            & (row[1:] - row[:-1] <= max_gap_px + 1)
            & (np.abs(dv[1:] - dv[:-1]) <= np.maximum(np.float32(jump_min_px), jump_rel * dmax))
        )
        mi = np.flatnonzero(memb)
        start = ~link.take(mi)  # first member of each run
        run = np.cumsum(start) - 1
        starts = np.flatnonzero(start)
        dm = dv.take(mi)
        obs = obstacle.T.ravel().take(pix.take(mi))
        top = np.maximum.reduceat(height.T.ravel().take(pix.take(mi)), starts)
        top_row = np.minimum.reduceat(row.take(mi), starts)
        d_obs = np.where(obs, dm, np.float32(np.nan))
        with np.errstate(invalid="ignore"):
            d_lo = np.fmin.reduceat(d_obs, starts)  # NaN for runs without obstacle
            d_hi = np.fmax.reduceat(d_obs, starts)
            is_clutter = (top >= curb_height_m) & (top < clutter_max_height_m) & (top_row > 0)
            band = np.maximum(np.float32(jump_min_px), np.float32(jump_rel) * d_hi)
            lo_r, hi_r = (d_lo - band).take(run), (d_hi + band).take(run)
            take = is_clutter.take(run) & (obs | ((dm >= lo_r) & (dm <= hi_r)))
        flat_t = np.zeros(w_img * h_img, bool)
        flat_t[pix.take(mi[take])] = True
        clutter = np.ascontiguousarray(flat_t.reshape(w_img, h_img).T)
    keep = valid & ~clutter
    for arr in (keep, ground, obstacle, clutter, height):
        arr.setflags(write=False)
    return PruneResult(
        keep=keep,
        ground=ground,
        obstacle=obstacle,
        clutter=clutter,
        height_m=height,
        ground_slope=float(a),
        horizon_row=float(v0),
        camera_height_m=cam_h,
        pitch_rad=pitch,
        fit_ok=bool(fit_ok),
        n_ground_support=int(n_sup),
        ground_slope_u=float(b),
    )
