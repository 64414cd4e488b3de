"""From a sensor frame to what the cost uses: stereo depth, validity, pruning mask."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import StereoConfig
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.sensing.frames import SensorFrame
from stereoloc_gym.sensing.stereo import (
    SgbmMatcher,
    depth_to_disparity,
    disparity_to_depth,
    vdisparity_prune,
)


@dataclass(frozen=True)
class ProcessedStereo:
    """One frame's stereo measurement.

    Attributes:
        depth_m: ``(H, W) float32`` depth, 0 where invalid.
        disparity_px: ``(H, W) float32`` disparity, NaN where invalid.
        valid: ``(H, W) bool`` pixels with a measurement.
        keep: ``(H, W) bool`` valid pixels kept by pruning (the cost's pixels).
    """

    depth_m: NDArray[np.float32]
    disparity_px: NDArray[np.float32]
    valid: NDArray[np.bool_]
    keep: NDArray[np.bool_]


class StereoPipeline:
    """Runs the matcher (when the source gave images only) and the pruning.

    A frame's own disparity (a replayed log) is used first, then its depth, then the
    stereo pair.

    Args:
        cfg: the scenario's stereo section.
        rig: the stereo rig.
    """

    def __init__(self, cfg: StereoConfig, rig: StereoRig) -> None:
        self.cfg = cfg
        self.rig = rig
        self._matcher: SgbmMatcher | None = None

    def process(self, frame: SensorFrame) -> ProcessedStereo:
        """Stereo depth and cost mask of a frame.

        Raises:
            ValueError: naming the frame, when it carries neither depth nor a stereo pair.
        """
        rig = self.rig
        if frame.disparity_px is not None:
            disp = np.asarray(frame.disparity_px, dtype=np.float32)
            valid = np.isfinite(disp) & (disp > 0)
            disp = np.where(valid, disp, np.float32(np.nan)).astype(np.float32)
            depth = disparity_to_depth(disp, rig.fx, rig.baseline_m)
        elif frame.depth_m is not None:
            depth = np.asarray(frame.depth_m, dtype=np.float32)
            valid = np.isfinite(depth) & (depth > 0) & (depth <= rig.max_depth_m)
            depth = np.where(valid, depth, 0.0).astype(np.float32)
            disp = depth_to_disparity(depth, rig.fx, rig.baseline_m)
        elif frame.left is not None and frame.right is not None:
            if self._matcher is None:
                self._matcher = SgbmMatcher(self.cfg, rig.fx, rig.baseline_m, rig.max_depth_m)
            res = self._matcher.match(frame.left, frame.right)
            depth, disp, valid = res.depth_m, res.disparity_px, res.valid
        else:
            raise InvalidValueError(f"frame {frame.index}: neither a depth map nor a stereo pair")
        if self.cfg.prune:
            pr = vdisparity_prune(
                disp,
                fx=rig.fx,
                cy=rig.cy,
                baseline_m=rig.baseline_m,
                camera_height_m=rig.camera_height_m,
            )
            keep = valid & pr.keep
        else:
            keep = valid.copy()
        return ProcessedStereo(depth_m=depth, disparity_px=disp, valid=valid, keep=keep)
