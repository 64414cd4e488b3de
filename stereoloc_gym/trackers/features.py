"""Stereo features of City GPS: salient points, descriptors, row-wise stereo matching.

A frame's features are salient points of the left image (OpenCV's FAST corners with
non-maximum suppression, the strongest kept on a grid so that they spread over the
image), each with a descriptor and, where the right image matches along the same row
(the pair is rectified), a sub-pixel disparity. Two descriptors are offered:

* ``"patch"``: the paper's grey-value patch, 16 x 16 = 256 values around the point,
  zero-mean and unit-norm, so that the squared distance of two is ``2 - 2 NCC``;
* ``"orb"``: OpenCV's ORB (256 bits), compared by Hamming distance.

The disparity of a point is the best normalised cross-correlation of its left patch
along the right image's row (``cv2.matchTemplate``), refined by a parabola through
the correlation peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]

#: Descriptor kinds (module docstring).
DESCRIPTORS = ("patch", "orb")
#: Side of the grey-value patch descriptor, pixels (16 x 16 = 256 values).
PATCH_SIDE = 16
#: Half-size of the stereo correlation window, pixels (a 11 x 11 window).
STEREO_HALF = 5


@dataclass(frozen=True)
class StereoFeatures:
    """A frame's salient points with descriptors and stereo disparities.

    Attributes:
        uv: ``(N, 2) float64`` left-image pixel positions (column, row).
        disparity: ``(N,) float64`` left minus right column, pixels (NaN: no match).
        descriptors: ``(N, D)``: ``float32`` unit patches (``"patch"``, D = 256) or
            ``uint8`` bit strings (``"orb"``, D = 32).
        kind: the descriptor kind.
    """

    uv: FloatArray
    disparity: FloatArray
    descriptors: NDArray[np.generic]
    kind: str

    def __len__(self) -> int:
        return len(self.uv)

    def subset(self, keep: NDArray[np.bool_] | NDArray[np.intp]) -> StereoFeatures:
        """The features at ``keep`` (a mask or indices)."""
        return StereoFeatures(
            self.uv[keep], self.disparity[keep], self.descriptors[keep], self.kind
        )


def to_gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """``(H, W) uint8`` grey image of an ``(H, W, 3)`` RGB or ``(H, W)`` image."""
    a = np.asarray(image)
    if a.ndim == 3:
        return cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(a, dtype=np.uint8)


def detect(
    gray: NDArray[np.uint8], max_points: int, *, threshold: int = 12, cell_px: int = 16
) -> FloatArray:
    """Salient points: FAST corners with non-maximum suppression, the strongest per
    grid cell, then the strongest ``max_points`` overall.

    Args:
        gray: ``(H, W) uint8`` image.
        max_points: most points returned.
        threshold: FAST intensity threshold.
        cell_px: grid cell side, pixels (one point per cell at most).

    Returns:
        ``(N, 2) float64`` pixel positions, a border of :data:`PATCH_SIDE` left out.
    """
    fast = cv2.FastFeatureDetector_create(threshold=threshold, nonmaxSuppression=True)
    kps = fast.detect(gray, None)
    if not kps:
        return np.zeros((0, 2))
    pts = np.array([k.pt for k in kps], dtype=np.float64)
    resp = np.array([k.response for k in kps], dtype=np.float64)
    h, w = gray.shape
    m = PATCH_SIDE
    ok = (pts[:, 0] >= m) & (pts[:, 0] < w - m) & (pts[:, 1] >= m) & (pts[:, 1] < h - m)
    pts, resp = pts[ok], resp[ok]
    cell = (pts[:, 1] // cell_px).astype(np.int64) * (w // cell_px + 1) + (
        pts[:, 0] // cell_px
    ).astype(np.int64)
    order = np.lexsort((-resp, cell))
    first = np.ones(len(order), dtype=bool)
    first[1:] = cell[order][1:] != cell[order][:-1]
    best = order[first]
    best = best[np.argsort(-resp[best])][:max_points]
    return pts[best]


def describe(
    gray: NDArray[np.uint8], uv: FloatArray, kind: str
) -> tuple[FloatArray, NDArray[np.generic]]:
    """Descriptors of points of a grey image.

    Args:
        gray: ``(H, W) uint8`` image.
        uv: ``(N, 2)`` pixel positions.
        kind: one of :data:`DESCRIPTORS`.

    Returns:
        ``(uv_kept (M, 2), descriptors (M, D))``: ORB drops points it cannot describe.
    """
    if kind == "patch":
        h = PATCH_SIDE // 2
        iu = np.round(uv).astype(np.int64)
        rows = iu[:, 1, None] + np.arange(-h, h)[None, :]
        cols = iu[:, 0, None] + np.arange(-h, h)[None, :]
        p = gray[rows[:, :, None], cols[:, None, :]].reshape(len(uv), -1).astype(np.float32)
        p -= p.mean(axis=1, keepdims=True)
        n = np.linalg.norm(p, axis=1, keepdims=True)
        return uv, p / np.maximum(n, 1e-6)
    if kind == "orb":
        orb = cv2.ORB_create(edgeThreshold=PATCH_SIDE, patchSize=PATCH_SIDE * 2 - 1)
        kps = [cv2.KeyPoint(float(u), float(v), 31.0) for u, v in uv]
        kps, des = orb.compute(gray, kps)
        if des is None or not kps:
            return np.zeros((0, 2)), np.zeros((0, 32), dtype=np.uint8)
        return np.array([k.pt for k in kps], dtype=np.float64), des
    raise InvalidValueError(f"unknown descriptor {kind!r}; known: {', '.join(DESCRIPTORS)}")


def stereo_disparity(
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    uv: FloatArray,
    max_disparity: float,
    *,
    min_disparity: float = 1.0,
    min_ncc: float = 0.85,
) -> FloatArray:
    """Sub-pixel disparity of left-image points along the right image's row.

    Args:
        left, right: ``(H, W) uint8`` rectified grey images.
        uv: ``(N, 2)`` left-image positions.
        max_disparity, min_disparity: the search range, pixels.
        min_ncc: least correlation accepted.

    Returns:
        ``(N,) float64`` disparities, NaN where no unique match (low correlation, the
        peak on the range's edge, or a second peak as high).
    """
    h = STEREO_HALF
    out = np.full(len(uv), np.nan)
    W = left.shape[1]
    for i, (u, v) in enumerate(np.round(uv).astype(np.int64)):
        lo = int(max(u - max_disparity - h - 1, 0))
        hi = int(min(u - min_disparity + h + 2, W))
        if hi - lo < 2 * h + 4:
            continue
        tpl = left[v - h : v + h + 1, u - h : u + h + 1]
        strip = right[v - h : v + h + 1, lo:hi]
        c = cv2.matchTemplate(strip, tpl, cv2.TM_CCOEFF_NORMED)[0]
        j = int(np.argmax(c))
        if c[j] < min_ncc or j == 0 or j == len(c) - 1:
            continue
        others = np.abs(np.arange(len(c)) - j) > 2
        if others.any() and c[others].max() > c[j] - 0.05:
            continue  # ambiguous (repeated texture along the row)
        den = c[j - 1] - 2 * c[j] + c[j + 1]
        off = 0.5 * (c[j - 1] - c[j + 1]) / den if den < 0 else 0.0
        u_right = lo + h + j + off
        d = u - u_right
        if min_disparity <= d <= max_disparity:
            out[i] = d
    return out


def stereo_features(
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    *,
    max_points: int,
    max_disparity: float,
    kind: str = "patch",
) -> StereoFeatures:
    """Salient points of a stereo frame with descriptors and disparities; points
    without a stereo match are dropped.

    Args:
        left, right: ``(H, W, 3)`` RGB or ``(H, W)`` grey rectified images.
        max_points: most points detected.
        max_disparity: largest disparity searched, pixels.
        kind: descriptor kind (:data:`DESCRIPTORS`).
    """
    gl, gr = to_gray(left), to_gray(right)
    uv = detect(gl, max_points)
    uv, des = describe(gl, uv, kind)
    d = stereo_disparity(gl, gr, uv, max_disparity)
    ok = np.isfinite(d)
    return StereoFeatures(uv[ok], d[ok], des[ok], kind)


def descriptor_distance(a: NDArray[np.generic], b: NDArray[np.generic], kind: str) -> FloatArray:
    """``(len(a), len(b))`` distances: squared L2 of unit patches, or Hamming bits."""
    if kind == "patch":
        return np.maximum(2.0 - 2.0 * (a.astype(np.float32) @ b.astype(np.float32).T), 0.0)
    if kind == "orb":
        x = np.unpackbits(a.astype(np.uint8), axis=1).astype(np.float32)
        y = np.unpackbits(b.astype(np.uint8), axis=1).astype(np.float32)
        return x.sum(1)[:, None] + y.sum(1)[None, :] - 2.0 * (x @ y.T)
    raise InvalidValueError(f"unknown descriptor {kind!r}; known: {', '.join(DESCRIPTORS)}")


#: Largest accepted distance per descriptor kind (patch: NCC >= 0.7; ORB: 64 bits).
MAX_DISTANCE = {"patch": 0.6, "orb": 64.0}


def match_guided(
    query_uv: FloatArray,
    query_des: NDArray[np.generic],
    train_uv: FloatArray,
    train_des: NDArray[np.generic],
    kind: str,
    radius_px: float,
    *,
    ratio: float = 0.8,
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Match each query (a predicted position) to the train points within
    ``radius_px``: the nearest descriptor, if under :data:`MAX_DISTANCE` and clearly
    better than the second (``ratio``); each train point kept for its best query.

    Returns:
        ``(query_index, train_index)`` of the matches.
    """
    empty = np.zeros(0, dtype=np.intp)
    if len(query_uv) == 0 or len(train_uv) == 0:
        return empty, empty
    near = np.linalg.norm(query_uv[:, None, :] - train_uv[None, :, :], axis=2) <= radius_px
    qi, ti = np.nonzero(near)
    if len(qi) == 0:
        return empty, empty
    if kind == "patch":
        d = np.maximum(2.0 - 2.0 * np.einsum("ij,ij->i", query_des[qi], train_des[ti]), 0.0)
    elif kind == "orb":
        d = np.unpackbits(query_des[qi] ^ train_des[ti], axis=1).sum(axis=1).astype(np.float64)
    else:
        raise InvalidValueError(f"unknown descriptor {kind!r}; known: {', '.join(DESCRIPTORS)}")
    order = np.lexsort((d, qi))
    qi, ti, d = qi[order], ti[order], d[order]
    start = np.flatnonzero(np.r_[True, qi[1:] != qi[:-1]])
    end = np.r_[start[1:], len(qi)]
    d1 = d[start]
    d2 = np.where(end - start > 1, d[np.minimum(start + 1, len(d) - 1)], np.inf)
    ok = (d1 < MAX_DISTANCE[kind]) & (d1 < ratio * d2)
    q, t, dq = qi[start][ok], ti[start][ok], d1[ok]
    if len(q) == 0:
        return empty, empty
    # a train point goes to its nearest query only
    o = np.lexsort((dq, t))
    q, t = q[o], t[o]
    first = np.r_[True, t[1:] != t[:-1]]
    return q[first].astype(np.intp), t[first].astype(np.intp)


__all__ = [
    "DESCRIPTORS",
    "MAX_DISTANCE",
    "StereoFeatures",
    "describe",
    "descriptor_distance",
    "detect",
    "match_guided",
    "stereo_disparity",
    "stereo_features",
    "to_gray",
]
