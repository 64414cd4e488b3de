"""The ``rgb_array`` picture of a step: what a person needs to read one frame.

Left column: the left camera image, the stereo depth (pruned pixels greyed), the
virtual depth of the map at the current estimate. Right: a top-down map with the
true track (green), the estimates (red), the GNSS fixes (blue dots) and the frames
in GNSS outage shaded along the true track (orange).

The env hands the view a :class:`FrameSnapshot` (built by
:meth:`~stereoloc_gym.envs.stereoloc.StereoLocEnv.frame_snapshot`); a
:class:`FrameView` draws it and keeps the top-down map between frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.world.types import Label, World

_LABEL_BGR = {
    Label.ROAD: (70, 70, 70),
    Label.SIDEWALK: (140, 140, 140),
    Label.BUILDING: (60, 90, 160),
    Label.POLE: (200, 200, 200),
    Label.TREE: (40, 120, 40),
    Label.PARKED_CAR: (150, 80, 80),
    Label.STRUCTURE: (110, 110, 150),
}


def depth_to_color(
    depth_m: NDArray[np.float32], max_depth_m: float, mask: NDArray[np.bool_] | None = None
) -> NDArray[np.uint8]:
    """Colour-map a depth image by inverse depth (near = warm, far = cool).

    Inverse depth is what stereo measures, and it spreads a street's 2-80 m over the
    whole colour map. Invalid pixels are black; valid pixels outside ``mask`` (pruned)
    are greyed.
    """
    z = np.asarray(depth_m, np.float32)
    near_m = 2.0
    inv = np.where(z > 0, 1.0 / np.maximum(z, near_m), 0.0)
    t = np.clip((inv - 1.0 / max_depth_m) / (1.0 / near_m - 1.0 / max_depth_m), 0.0, 1.0)
    rgb = cv2.applyColorMap((np.sqrt(t) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    rgb = rgb[..., ::-1].copy()
    rgb[z <= 0] = 0
    if mask is not None:
        drop = (z > 0) & ~mask
        rgb[drop] = (0.35 * rgb[drop] + 90).astype(np.uint8)
    return rgb


class TopDownMap:
    """A raster of the world seen from above, with a metric transform.

    Args:
        world: the world (parts are drawn by label) or ``None`` (a blank canvas).
        bounds_xy: ``(2, 2)`` area to draw, metres.
        size_px: side of the square image.
    """

    def __init__(self, world: World | None, bounds_xy: NDArray[np.float64], size_px: int) -> None:
        lo, hi = np.asarray(bounds_xy[0], float), np.asarray(bounds_xy[1], float)
        span = float(max(hi - lo)) * 1.05
        self.centre = (lo + hi) / 2
        self.scale = size_px / span
        self.size = size_px
        img = np.full((size_px, size_px, 3), 235, np.uint8)
        if world is not None:
            order = sorted(world.parts, key=lambda p: p.mesh.vertices[:, 2].max())
            for part in order:
                color = _LABEL_BGR.get(part.label, (120, 120, 120))[::-1]
                tri = part.mesh.vertices[part.mesh.faces][:, :, :2]
                pts = self.to_px(tri.reshape(-1, 2)).reshape(-1, 3, 2)
                cv2.fillPoly(img, list(pts.astype(np.int32)), color)
        self.background = img

    def to_px(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, 2)`` metres to ``(N, 2)`` pixel coordinates (x right, north up)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        u = (xy[:, 0] - self.centre[0]) * self.scale + self.size / 2
        v = self.size / 2 - (xy[:, 1] - self.centre[1]) * self.scale
        return np.stack([u, v], axis=1)


def _polyline(img: NDArray[np.uint8], pts: NDArray[np.float64], color, thickness: int) -> None:
    if len(pts) >= 2:
        cv2.polylines(img, [pts.astype(np.int32)], False, color, thickness, cv2.LINE_AA)


@dataclass(frozen=True)
class FrameSnapshot:
    """One frame of an env as its picture shows it: the frame, the episode so far and
    the episode's true track. Positions are east, north in the world frame.

    Attributes:
        frame: index of the frame.
        t_s: timestamp of the frame, seconds from the episode start.
        gnss_valid: whether the frame has a GNSS-INS fix.
        left: ``(H, W, 3) uint8`` left camera image, or ``None`` when the source has
            no images (drawn black).
        stereo_depth_m: ``(H, W) float32`` stereo depth, metres, 0 where invalid.
        stereo_keep: ``(H, W) bool`` pixels the cost uses (valid, not pruned).
        max_depth_m: the rig's maximum depth, metres (the far end of the colour map).
        virtual_depth_m: ``(h, w) float32`` depth of the prior map at the cost grid's
            resolution, metres, 0 where empty, seen from the latest estimate (else from
            the frame's GNSS-INS pose when it is valid); ``None`` when there is neither.
        estimates_xy: ``(K, 2) float64`` positions of the ``K`` estimates scored so
            far, metres.
        gnss_fixes_xy: ``(G, 2) float64`` positions of the valid GNSS-INS fixes of
            the frames so far, metres.
        translation_error_m: translation error of the last estimate scored, metres;
            ``None`` before the first step.
        rotation_error_deg: rotation error of the last estimate scored, degrees;
            ``None`` before the first step.
        true_track_xy: ``(N, 2) float64`` true positions of the episode's ``N``
            frames, metres.
        track_gnss_valid: ``(N,) bool`` GNSS validity of each frame of the episode.
        world: the source's world (the top-down map's background), or ``None``.

    Raises:
        ValueError: naming the field whose shape does not fit.
    """

    frame: int
    t_s: float
    gnss_valid: bool
    left: NDArray[np.uint8] | None
    stereo_depth_m: NDArray[np.float32]
    stereo_keep: NDArray[np.bool_]
    max_depth_m: float
    virtual_depth_m: NDArray[np.float32] | None
    estimates_xy: NDArray[np.float64]
    gnss_fixes_xy: NDArray[np.float64]
    translation_error_m: float | None
    rotation_error_deg: float | None
    true_track_xy: NDArray[np.float64]
    track_gnss_valid: NDArray[np.bool_]
    world: World | None = None

    def __post_init__(self) -> None:
        hw = np.shape(self.stereo_depth_m)
        if len(hw) != 2:
            raise InvalidValueError(f"FrameSnapshot.stereo_depth_m must be (H, W), got shape {hw}")
        shapes = {
            "stereo_keep": (np.shape(self.stereo_keep), hw),
            "left": (None if self.left is None else np.shape(self.left), (*hw, 3)),
        }
        for name, (got, want) in shapes.items():
            if got is not None and got != want:
                raise InvalidValueError(f"FrameSnapshot.{name} must have shape {want}, got {got}")
        for name in ("estimates_xy", "gnss_fixes_xy", "true_track_xy"):
            got = np.shape(getattr(self, name))
            if len(got) != 2 or got[1] != 2:
                raise InvalidValueError(f"FrameSnapshot.{name} must be (N, 2), got shape {got}")
        n = np.shape(self.true_track_xy)[0]
        if n == 0:
            raise InvalidValueError(
                "FrameSnapshot.true_track_xy is empty: the episode has no frames"
            )
        if np.shape(self.track_gnss_valid) != (n,):
            raise InvalidValueError(
                f"FrameSnapshot.track_gnss_valid must have shape ({n},) like true_track_xy, "
                f"got {np.shape(self.track_gnss_valid)}"
            )


class FrameView:
    """Draws :class:`FrameSnapshot` s: the env's ``rgb_array`` picture.

    The top-down map (the world rasterised from above) is drawn once and kept; it is
    drawn again only when the world, the true track's extent or the picture's height
    changes.
    """

    def __init__(self) -> None:
        self._topdown: TopDownMap | None = None
        self._world: World | None = None
        self._bounds: NDArray[np.float64] | None = None

    def topdown(self, snap: FrameSnapshot, size_px: int) -> TopDownMap:
        """The top-down map of ``snap.world`` around ``snap.true_track_xy`` (40 m
        margin), ``size_px`` square: the kept one when it is of the same world, extent
        and size, else a new one (then kept)."""
        track = np.asarray(snap.true_track_xy, np.float64)
        bounds = np.stack([track.min(0) - 40, track.max(0) + 40])
        tdm = self._topdown
        same = (
            tdm is not None
            and tdm.size == size_px
            and snap.world is self._world
            and self._bounds is not None
            and np.array_equal(bounds, self._bounds)
        )
        if tdm is None or not same:
            tdm = self._topdown = TopDownMap(snap.world, bounds, size_px)
            self._world, self._bounds = snap.world, bounds
        return tdm

    def draw(self, snap: FrameSnapshot) -> NDArray[np.uint8]:
        """The ``(3 H, W + 3 H, 3) uint8`` picture of ``snap`` (``H, W``: the image
        size)."""
        h, w = snap.stereo_depth_m.shape
        left = snap.left if snap.left is not None else np.zeros((h, w, 3), np.uint8)
        stereo = depth_to_color(snap.stereo_depth_m, snap.max_depth_m, snap.stereo_keep)
        if snap.virtual_depth_m is not None:
            virtual = cv2.resize(
                depth_to_color(snap.virtual_depth_m, snap.max_depth_m),
                (w, h),
                interpolation=cv2.INTER_NEAREST,
            )
        else:
            virtual = np.zeros((h, w, 3), np.uint8)
        column = np.concatenate([left, stereo, virtual], axis=0)
        for i, text in enumerate(
            ["left camera", "stereo depth (grey: pruned)", "virtual depth @ estimate"]
        ):
            cv2.putText(
                column, text, (6, i * h + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1
            )

        tdm = self.topdown(snap, 3 * h)
        img = tdm.background.copy()
        ptrue = tdm.to_px(snap.true_track_xy)
        for i in np.flatnonzero(~np.asarray(snap.track_gnss_valid, bool)):
            cv2.circle(img, tuple(int(c) for c in ptrue[i]), 5, (255, 170, 60), -1)
        _polyline(img, ptrue, (0, 160, 0), 2)
        if len(snap.gnss_fixes_xy):
            for p in tdm.to_px(snap.gnss_fixes_xy):
                cv2.circle(img, (int(p[0]), int(p[1])), 1, (30, 60, 220), -1)
        if len(snap.estimates_xy):
            _polyline(img, tdm.to_px(snap.estimates_xy), (220, 20, 20), 2)
        k = min(snap.frame, len(ptrue) - 1)
        cv2.circle(img, tuple(int(c) for c in ptrue[k]), 4, (0, 0, 0), -1)
        status = "GNSS ok" if snap.gnss_valid else "GNSS OUTAGE"
        cv2.putText(
            img,
            f"frame {snap.frame}  t={snap.t_s:.1f}s  {status}",
            (6, 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 0, 0),
            1,
        )
        if snap.translation_error_m is not None and snap.rotation_error_deg is not None:
            cv2.putText(
                img,
                f"err {snap.translation_error_m:.2f} m  {snap.rotation_error_deg:.2f} deg",
                (6, 34),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (0, 0, 0),
                1,
            )
        return np.ascontiguousarray(np.concatenate([column, img], axis=1))
