"""The ``rgb_array`` picture of a step: what a person needs to read one frame.

Left column: the left camera image, the stereo depth (pruned pixels greyed), the
virtual depth of the map at the current estimate. Right: a top-down map with the
true track (green), the estimates (red), the GNSS fixes (blue dots) and the frames
in GNSS outage shaded along the true track (orange).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.world.types import Label, World

if TYPE_CHECKING:
    from stereoloc_gym.envs.stereoloc import StereoLocEnv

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


def compose_frame(env: StereoLocEnv) -> NDArray[np.uint8]:
    """The ``(H, W, 3) uint8`` picture of the env's current frame."""
    f, st = env._frame, env._stereo
    if f is None or st is None:
        raise RuntimeError("render() called before reset()")
    rig = env.rig
    w, h = rig.width, rig.height
    left = f.left if f.left is not None else np.zeros((h, w, 3), np.uint8)
    stereo = depth_to_color(st.depth_m, rig.max_depth_m, st.keep)
    est = env._estimates[-1] if env._estimates else None
    if est is None and f.gnss.valid:
        est = f.gnss.world_T_vehicle
    if est is not None:
        cam = est @ env.tracker_rig.vehicle_T_camera
        vd = env.map_renderer.view(cam, full_resolution=False).depth_m
        virtual = cv2.resize(
            depth_to_color(vd, rig.max_depth_m), (w, h), interpolation=cv2.INTER_NEAREST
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

    side = 3 * h
    tdm = getattr(env, "_topdown", None)
    if tdm is None or tdm.size != side:
        world = getattr(env.source, "world", None)
        truth = env.source.true_trajectory()[:, :2, 3]
        bounds = np.stack([truth.min(0) - 40, truth.max(0) + 40])
        tdm = env._topdown = TopDownMap(world, bounds, side)
    img = tdm.background.copy()
    truth = env.source.true_trajectory()[:, :2, 3]
    valid = env.source.gnss_valid()
    ptrue = tdm.to_px(truth)
    for i in np.flatnonzero(~valid):
        cv2.circle(img, tuple(int(c) for c in ptrue[i]), 5, (255, 170, 60), -1)
    _polyline(img, ptrue, (0, 160, 0), 2)
    if env._gnss_fixes:
        for p in tdm.to_px(np.array(env._gnss_fixes)[:, :2]):
            cv2.circle(img, (int(p[0]), int(p[1])), 1, (30, 60, 220), -1)
    if env._estimates:
        _polyline(img, tdm.to_px(np.array(env._estimates)[:, :2, 3]), (220, 20, 20), 2)
    k = min(f.index, len(ptrue) - 1)
    cv2.circle(img, tuple(int(c) for c in ptrue[k]), 4, (0, 0, 0), -1)
    status = "GNSS ok" if f.gnss.valid else "GNSS OUTAGE"
    cv2.putText(
        img,
        f"frame {f.index}  t={f.t_s:.1f}s  {status}",
        (6, 16),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
    )
    if env._errors:
        e = env._errors[-1]
        cv2.putText(
            img,
            f"err {e['translation_m']:.2f} m  {e['rotation_deg']:.2f} deg",
            (6, 34),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 0, 0),
            1,
        )
    return np.ascontiguousarray(np.concatenate([column, img], axis=1))
