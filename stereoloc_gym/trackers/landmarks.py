"""City GPS mapping, first half: stereo landmarks tracked along a drive.

Each frame's stereo features (:mod:`stereoloc_gym.trackers.features`) are matched to
the previous frame's: the previous points, triangulated, are moved by the wheel
odometry's motion and projected, matched by descriptor within a radius, and the
matches kept by a RANSAC PnP; a matched point continues its predecessor's landmark, an
unmatched one may start a new one. Landmarks seen in fewer than ``min_views`` frames
are dropped. The bundle adjustment (:mod:`stereoloc_gym.trackers.bundle`) follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import invert, perturb
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.sources.mapping import MappingDrive
from stereoloc_gym.trackers.features import StereoFeatures, match_guided, stereo_features
from stereoloc_gym.tracking.task import odometry_delta

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def triangulate(uv: FloatArray, disparity: FloatArray, rig: StereoRig) -> FloatArray:
    """``(N, 3)`` camera-frame points (OpenCV optical, metres) of stereo pixels."""
    z = rig.fx * rig.baseline_m / disparity
    x = (uv[:, 0] - rig.cx) * z / rig.fx
    y = (uv[:, 1] - rig.cy) * z / rig.fy
    return np.stack([x, y, z], axis=1)


def stereo_project(points_cam: FloatArray, rig: StereoRig) -> FloatArray:
    """``(N, 3)`` ``(u, v, disparity)`` pixels of camera-frame points (z > 0)."""
    z = points_cam[:, 2]
    return np.stack(
        [
            rig.fx * points_cam[:, 0] / z + rig.cx,
            rig.fy * points_cam[:, 1] / z + rig.cy,
            rig.fx * rig.baseline_m / z,
        ],
        axis=1,
    )


@dataclass(frozen=True)
class Tracks:
    """Landmark observations along a drive.

    Attributes:
        frame, landmark: ``(K,)`` the frame and landmark index of each observation.
        uvd: ``(K, 3)`` observed ``(u, v, disparity)``, pixels.
        descriptors: ``(K, D)`` the observation's descriptor.
        kind: descriptor kind.
        n_frames: frames of the drive.
    """

    frame: IntArray
    landmark: IntArray
    uvd: FloatArray
    descriptors: NDArray[np.generic]
    kind: str
    n_frames: int

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks (ids ``0 .. n - 1``)."""
        return int(self.landmark.max()) + 1 if len(self.landmark) else 0


def _frame_features(drive: MappingDrive, rig: StereoRig, params: dict[str, Any]):
    max_d = rig.fx * rig.baseline_m / params["min_depth_m"]
    return [
        stereo_features(
            f.left,
            f.right,
            max_points=params["max_points"],
            max_disparity=max_d,
            kind=params["descriptor"],
        )  # fmt: skip
        for f in drive.frames
    ]


def match_frames(
    prev: StereoFeatures,
    cur: StereoFeatures,
    cur_T_prev_cam: FloatArray,
    rig: StereoRig,
    radius_px: float,
    ransac_px: float = 2.0,
) -> tuple[IntArray, IntArray]:
    """Matches between two stereo frames: ``prev``'s points moved by the predicted
    camera motion, matched within ``radius_px``, kept by a RANSAC PnP.

    Args:
        prev, cur: the frames' features.
        cur_T_prev_cam: ``(4, 4)`` predicted pose of the previous camera in the current.
        rig: the stereo rig.
        radius_px: search radius around the prediction, pixels.
        ransac_px: RANSAC reprojection threshold, pixels.

    Returns:
        ``(prev_index, cur_index)``.
    """
    P = triangulate(prev.uv, prev.disparity, rig)
    Pc = P @ cur_T_prev_cam[:3, :3].T + cur_T_prev_cam[:3, 3]
    ok = Pc[:, 2] > 0.5
    idx = np.flatnonzero(ok)
    pred = stereo_project(Pc[ok], rig)[:, :2]
    q, t = match_guided(pred, prev.descriptors[ok], cur.uv, cur.descriptors, cur.kind, radius_px)
    q = idx[q]
    if len(q) < 6:
        return q, t
    K = np.array([[rig.fx, 0, rig.cx], [0, rig.fy, rig.cy], [0, 0, 1.0]])
    rvec = cv2.Rodrigues(cur_T_prev_cam[:3, :3])[0]
    tvec = cur_T_prev_cam[:3, 3].reshape(3, 1).copy()
    found, rvec, tvec, inl = cv2.solvePnPRansac(
        P[q], cur.uv[t], K, None, rvec, tvec, useExtrinsicGuess=True,
        iterationsCount=100, reprojectionError=ransac_px, flags=cv2.SOLVEPNP_ITERATIVE,
    )  # fmt: skip
    if not found or inl is None:
        return q[:0], t[:0]
    inl = inl.ravel()
    return q[inl], t[inl]


def build_tracks(
    drive: MappingDrive, rig: StereoRig, params: dict[str, Any]
) -> tuple[Tracks, list[StereoFeatures]]:
    """Landmark tracks of a drive (module docstring).

    Args:
        drive: the mapping drive.
        rig: the stereo rig (its ``vehicle_T_camera`` mounts the camera).
        params: ``max_points``, ``min_depth_m``, ``descriptor``, ``match_radius_px``,
            ``min_views``.

    Returns:
        The :class:`Tracks` and each frame's features.
    """
    feats = _frame_features(drive, rig, params)
    v_T_c = rig.vehicle_T_camera
    owner: list[IntArray] = [np.full(len(f), -1, dtype=np.intp) for f in feats]
    n_lm = 0
    dt = 1.0 / drive.rate_hz
    for k in range(1, len(feats)):
        fr = drive.frames[k]
        motion = perturb(np.eye(4), odometry_delta(fr.speed_mps, fr.yaw_rate_rps, dt))
        cur_T_prev = invert(v_T_c) @ invert(motion) @ v_T_c
        a, b = match_frames(feats[k - 1], feats[k], cur_T_prev, rig, params["match_radius_px"])
        for i, j in zip(a, b, strict=True):
            if owner[k - 1][i] < 0:
                owner[k - 1][i] = n_lm
                n_lm += 1
            owner[k][j] = owner[k - 1][i]
    frame = np.concatenate([np.full(len(f), k, dtype=np.intp) for k, f in enumerate(feats)])
    lm = np.concatenate(owner) if owner else np.zeros(0, dtype=np.intp)
    uvd = np.concatenate([np.column_stack([f.uv, f.disparity]) for f in feats])
    des = np.concatenate([f.descriptors for f in feats])
    keep = lm >= 0
    counts = np.bincount(lm[keep], minlength=n_lm)
    keep &= counts[np.maximum(lm, 0)] >= params["min_views"]
    _, new_id = np.unique(lm[keep], return_inverse=True)
    tr = Tracks(frame[keep], new_id.astype(np.intp), uvd[keep], des[keep], feats[0].kind,
                len(feats))  # fmt: skip
    return tr, feats


def initial_points(world_T_vehicle: FloatArray, tr: Tracks, rig: StereoRig) -> FloatArray:
    """``(M, 3)`` each landmark's world position: the mean of its observations'
    triangulations from the given poses."""
    Pc = triangulate(tr.uvd[:, :2], tr.uvd[:, 2], rig)
    w_T_c = world_T_vehicle @ rig.vehicle_T_camera
    Pw = np.einsum("kij,kj->ki", w_T_c[tr.frame, :3, :3], Pc) + w_T_c[tr.frame, :3, 3]
    m = tr.n_landmarks
    cnt = np.maximum(np.bincount(tr.landmark, minlength=m), 1)[:, None]
    return np.stack([np.bincount(tr.landmark, Pw[:, i], minlength=m) for i in range(3)], 1) / cnt


def mean_views(tracks: Tracks) -> float:
    """Mean observations per landmark."""
    m = tracks.n_landmarks
    return float(len(tracks.frame) / m) if m else math.nan


__all__ = [
    "Tracks",
    "build_tracks",
    "initial_points",
    "match_frames",
    "mean_views",
    "stereo_project",
    "triangulate",
]
