"""``citygps``: City GPS (Lategahn and Stiller), a stereo landmark map and
Levenberg-Marquardt localization in it.

**Mapping** (once per episode, in :meth:`CityGpsTracker.reset`): the scenario's
mapping drive, an earlier pass through the same streets with GNSS on every frame, is
turned into a landmark map: stereo features tracked into landmarks
(:mod:`~stereoloc_gym.trackers.landmarks`), a bundle adjustment over the poses and the
landmarks with GNSS-INS priors on the poses, landmarks over 2 px back-projection error
pruned and the problem solved again (:mod:`~stereoloc_gym.trackers.bundle`). The map
may be saved and loaded (``map_path``; :mod:`~stereoloc_gym.trackers.landmark_map`).

**Localization** (each tracked frame): the odometry prediction
(:meth:`~stereoloc_gym.trackers.protocol.WholeTracker.odometry_prediction`) picks the
``neighbours`` nearest mapping poses; the landmarks they saw are projected into the
predicted camera and matched, by descriptor within ``search_radius_px``, to the
frame's stereo features; a RANSAC PnP rejects outliers and Levenberg-Marquardt with a
robust (Huber) loss on the stereo reprojection error ``(u, v, disparity)`` gives the
6-DoF pose. No GNSS is read after the bootstrap.

**Fallback**: with fewer than ``min_inliers`` inliers, or a correction of the
prediction over ``max_correction_m`` / ``max_correction_deg`` (a wrong match set), the
frame keeps the odometry prediction and its info says why (``"fallback"``, else
``None``); each fallback in a row widens the next frame's search radius and accepted
correction by one more step (up to ``init_radius_px``), as the odometry drifts on.

**Map frame**: the map lies where the mapping drive's GNSS put it, so it carries that
drive's slowly drifting GNSS bias; the bootstrap's Kalman pose carries the episode's
own, independent one. At each (re)initialisation the tracker measures the offset
between its map pose and the Kalman pose and shifts its answers by
``bootstrap_weight`` times the mean offset (0: the map's frame as it is; 0.5: the
average of the two independent GNSS frames). Info ``"map_offset_m"`` reports it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np

from stereoloc_gym.core.geometry import invert, relative_delta
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError, StateError
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.sources.mapping import MappingDrive
from stereoloc_gym.trackers.bundle import bundle_adjust, refine_pose
from stereoloc_gym.trackers.features import (
    DESCRIPTORS,
    StereoFeatures,
    match_guided,
    stereo_features,
)
from stereoloc_gym.trackers.landmark_map import LandmarkMap, load_map, save_map
from stereoloc_gym.trackers.landmarks import build_tracks, mean_views, stereo_project
from stereoloc_gym.trackers.protocol import FloatArray, TrackerContext, TrackOutput, WholeTracker

#: Parameters of the mapping (feature, tracking and bundle settings).
MAPPING_KEYS = (
    "descriptor", "max_points", "min_depth_m", "match_radius_px", "min_views",
    "attitude_sigma_deg", "huber_px", "max_iterations", "prune_px", "max_rounds",
)  # fmt: skip


#: Fewest landmarks a map may have: a drive that gives fewer is an error, not a map
#: that silently falls back to dead reckoning on every frame.
MIN_MAP_LANDMARKS = 20


def build_map(drive: MappingDrive, rig: StereoRig, params: dict[str, Any]) -> LandmarkMap:
    """A landmark map of a mapping drive (module docstring).

    Args:
        drive: the mapping drive (GNSS valid on every frame).
        rig: the stereo rig.
        params: the :data:`MAPPING_KEYS`.

    Returns:
        The :class:`LandmarkMap`; ``build_info`` has the seconds spent and the counts.
    """
    if params["descriptor"] not in DESCRIPTORS:
        raise InvalidValueError(
            f"citygps: unknown descriptor {params['descriptor']!r}; known: {', '.join(DESCRIPTORS)}"
        )
    if not drive.frames:
        raise InvalidValueError("citygps: the mapping drive has no frames")
    bad = [f.index for f in drive.frames if not f.gnss.valid]
    if bad:
        raise InvalidValueError(f"citygps: mapping frames {bad[:5]} have no GNSS fix")
    t0 = time.perf_counter()
    tracks, feats = build_tracks(drive, rig, params)
    t1 = time.perf_counter()
    gnss = np.array([f.gnss.world_T_vehicle for f in drive.frames])
    sigma = np.array([f.gnss.sigma_m for f in drive.frames])
    ba = bundle_adjust(tracks, gnss, sigma, rig, params)
    t2 = time.perf_counter()
    if len(ba.points) < MIN_MAP_LANDMARKS:
        raise StateError(
            f"citygps: the mapping drive of {len(drive.frames)} frames gave "
            f"{len(ba.points)} landmarks ({tracks.n_landmarks} tracked, {ba.pruned} pruned), "
            f"fewer than {MIN_MAP_LANDMARKS}: no map to localize in (are its right images "
            "the right camera's?)"
        )
    tr = ba.tracks
    info = {
        "frames": len(drive.frames),
        "features_per_frame": float(np.mean([len(f) for f in feats])),
        "landmarks_tracked": tracks.n_landmarks,
        "landmarks": len(ba.points),
        "pruned": ba.pruned,
        "observations": len(tr.frame),
        "mean_views": mean_views(tr),
        "ba_rounds": ba.rounds,
        "ba_iterations": ba.iterations,
        "max_error_px": float(ba.error_px.max()) if len(ba.error_px) else 0.0,
        "features_s": t1 - t0,
        "bundle_s": t2 - t1,
        "params": {k: params[k] for k in MAPPING_KEYS},
    }
    return LandmarkMap(
        ba.world_T_vehicle, ba.points, ba.error_px, tr.frame.astype(np.int64),
        tr.landmark.astype(np.int64), tr.uvd, tr.descriptors, tr.kind,
        LandmarkMap.rig_intrinsics(rig), np.array(rig.vehicle_T_camera, dtype=np.float64), info,
    )  # fmt: skip


class CityGpsTracker(WholeTracker):
    """``citygps``: localization in a stereo landmark map (module docstring).

    Parameters (``defaults``): the mapping's (:data:`MAPPING_KEYS`), and
    ``neighbours`` (mapping poses whose landmarks are matched), ``search_radius_px``
    (``init_radius_px`` at a (re)initialisation), ``min_inliers``, ``inlier_px``,
    ``max_correction_m`` / ``max_correction_deg``, ``bootstrap_weight`` and
    ``map_path`` (load the map from this ``.npz`` if it exists, else build it and save
    it there; ``None``: build, keep in memory).

    Attributes:
        landmark_map: the episode's :class:`LandmarkMap`.
        map_build_s: seconds spent building (or loading) it, the mapping drive's
            recording included (also in the first tracked frame's info and, for a
            built map, in its ``build_info``: ``mapping_drive_s``, ``features_s``,
            ``bundle_s``, ``build_s``).
    """

    name = "citygps"
    requires = frozenset({"images", "mapping_drive"})
    defaults: ClassVar[dict[str, Any]] = {
        "descriptor": "patch",
        "max_points": 600,
        "min_depth_m": 3.0,
        "match_radius_px": 30.0,
        "min_views": 2,
        "attitude_sigma_deg": 0.5,
        "huber_px": 2.0,
        "max_iterations": 30,
        "prune_px": 2.0,
        "max_rounds": 5,
        "neighbours": 3,
        "search_radius_px": 30.0,
        "init_radius_px": 80.0,
        "min_inliers": 12,
        "inlier_px": 3.0,
        "max_correction_m": 1.5,
        "max_correction_deg": 5.0,
        "bootstrap_weight": 0.5,
        "map_path": None,
    }

    def reset(self, context: TrackerContext) -> None:
        """Check the parameters, then build (or load) the episode's landmark map."""
        p = self.params
        if p["descriptor"] not in DESCRIPTORS:
            raise InvalidValueError(
                f"citygps: unknown descriptor {p['descriptor']!r}; known: {', '.join(DESCRIPTORS)}"
            )
        if not 0.0 <= float(p["bootstrap_weight"]) <= 1.0:
            raise InvalidValueError(
                f"citygps: bootstrap_weight must be in [0, 1], got {p['bootstrap_weight']!r}"
            )
        for key in ("neighbours", "min_inliers", "max_points", "min_views"):
            if int(p[key]) < 1:
                raise InvalidValueError(f"citygps: {key} must be at least 1, got {p[key]!r}")
        t0 = time.perf_counter()
        path = Path(p["map_path"]) if p["map_path"] is not None else None
        if path is not None and path.exists():
            m = load_map(path)
            m.check_rig(context.rig, str(path))
            if m.descriptor != p["descriptor"]:
                raise InvalidValueError(
                    f"{path}: landmark map of {m.descriptor!r} descriptors, the tracker's "
                    f"descriptor is {p['descriptor']!r}"
                )
        else:
            drive = context.services.mapping_drive()
            t1 = time.perf_counter()
            m = build_map(drive, context.rig, p)
            m.build_info["mapping_drive_s"] = t1 - t0
            m.build_info["build_s"] = time.perf_counter() - t0
            if path is not None:
                save_map(m, path)
        self.landmark_map = m
        self.map_build_s = time.perf_counter() - t0
        self._offsets: list[FloatArray] = []
        self._shift = np.zeros(3)
        self._reported_build = False
        self._misses = 0
        self._v_T_c = np.array(context.rig.vehicle_T_camera, dtype=np.float64)

    # ------------------------------------------------------------------ localization
    def _candidates(self, world_T_vehicle: FloatArray) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """Observations of the landmarks the nearest mapping poses saw (one per
        landmark, from the nearest pose): ``(observation indices, landmark ids,
        the poses)``."""
        m = self.landmark_map
        P = m.world_T_vehicle
        d = np.linalg.norm(P[:, :3, 3] - world_T_vehicle[:3, 3], axis=1)
        same_way = P[:, :3, 0] @ world_T_vehicle[:3, 0] > math.cos(math.radians(60))
        d = np.where(same_way, d, np.inf)
        near = [int(i) for i in np.argsort(d)[: self.params["neighbours"]] if np.isfinite(d[i])]
        rank = np.full(len(P), len(near), dtype=np.int64)
        rank[near] = np.arange(len(near))
        obs = np.flatnonzero(rank[m.obs_frame] < len(near))
        obs = obs[np.argsort(rank[m.obs_frame[obs]], kind="stable")]
        _, first = np.unique(m.obs_landmark[obs], return_index=True)
        obs = obs[first]
        return obs, m.obs_landmark[obs], near

    def localize(
        self,
        left: np.ndarray,
        right: np.ndarray,
        predicted: FloatArray,
        radius_px: float,
        max_correction_m: float,
    ) -> tuple[FloatArray | None, dict[str, Any]]:
        """The vehicle pose in the map's frame from one stereo frame.

        Args:
            left, right: ``(H, W, 3) uint8`` rectified images.
            predicted: ``(4, 4)`` predicted ``world_T_vehicle`` in the map's frame.
            radius_px: matching radius around each landmark's predicted pixel.
            max_correction_m: largest accepted distance from the prediction, metres.

        Returns:
            ``(pose or None, info)``: ``None`` with ``info["fallback"]`` saying why.
        """
        p, rig, m = self.params, self.context.rig, self.landmark_map
        cur: StereoFeatures = stereo_features(
            left, right, max_points=p["max_points"],
            max_disparity=rig.fx * rig.baseline_m / p["min_depth_m"], kind=m.descriptor,
        )  # fmt: skip
        obs, lms, near = self._candidates(predicted)
        info: dict[str, Any] = {"features": len(cur), "neighbours": near}
        X = m.points[lms]
        c_T_w = invert(predicted @ self._v_T_c)
        Pc = X @ c_T_w[:3, :3].T + c_T_w[:3, 3]
        uv = stereo_project(np.column_stack([Pc[:, :2], np.maximum(Pc[:, 2], 1e-3)]), rig)[:, :2]
        vis = (Pc[:, 2] > 1.0) & (uv[:, 0] >= 0) & (uv[:, 0] < rig.width)
        vis &= (uv[:, 1] >= 0) & (uv[:, 1] < rig.height)
        q, t = match_guided(uv[vis], m.obs_descriptors[obs[vis]], cur.uv, cur.descriptors,
                            m.descriptor, radius_px)  # fmt: skip
        X = X[vis][q]
        uvd = np.column_stack([cur.uv[t], cur.disparity[t]])
        info["matches"] = len(q)
        if len(q) < p["min_inliers"]:
            info["fallback"] = f"too few matches ({len(q)} < {p['min_inliers']})"
            return None, info
        K = np.array([[rig.fx, 0, rig.cx], [0, rig.fy, rig.cy], [0, 0, 1.0]])
        rvec = cv2.Rodrigues(c_T_w[:3, :3])[0]
        tvec = c_T_w[:3, 3].reshape(3, 1).copy()
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, uvd[:, :2].copy(), K, None, rvec, tvec, useExtrinsicGuess=True,
            iterationsCount=100, reprojectionError=p["inlier_px"], flags=cv2.SOLVEPNP_ITERATIVE,
        )  # fmt: skip
        sel = inl.ravel() if ok and inl is not None and len(inl) >= 6 else np.arange(len(q))
        info["ransac_inliers"] = int(len(sel)) if ok and inl is not None else 0
        pose, _ = refine_pose(predicted, X[sel], uvd[sel], rig, huber_px=1.0)
        _, e = refine_pose(pose, X, uvd, rig, max_iterations=0)
        inliers = e < p["inlier_px"]
        info["inliers"] = int(inliers.sum())
        info["rms_px"] = float(np.sqrt(np.mean(e[inliers] ** 2))) if inliers.any() else None
        if inliers.sum() < p["min_inliers"]:
            info["fallback"] = f"too few inliers ({int(inliers.sum())} < {p['min_inliers']})"
            return None, info
        d = relative_delta(predicted, pose)
        dm, ddeg = float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))
        info["correction_m"], info["correction_deg"] = dm, ddeg
        if dm > max_correction_m or ddeg > p["max_correction_deg"]:
            info["fallback"] = f"implausible correction ({dm:.2f} m, {ddeg:.1f} deg)"
            return None, info
        return pose, info

    def track(self, problem: LocalizationProblem, initialize: bool) -> TrackOutput:
        """One tracked frame (module docstring); reads images and odometry, not GNSS."""
        pred = self.odometry_prediction(problem)
        shift = self._shift
        pred_map = pred.copy()
        pred_map[:3, 3] -= shift
        p = self.params
        # at a (re)initialisation the map's offset from the Kalman frame is not known
        # yet: a wider search, and a correction up to the bootstrap's GNSS error
        # after a fallback the odometry drifts on: widen the search, frame by frame
        grow = 1 + self._misses
        radius = min(p["search_radius_px"] * grow, max(p["init_radius_px"], p["search_radius_px"]))
        limit = p["max_correction_m"] * grow
        if initialize:
            radius = max(radius, p["init_radius_px"])
            limit = max(limit, 3.0)
        pose, info = self.localize(problem.left_image, problem.right_image, pred_map, radius, limit)
        if pose is not None and initialize:
            self._offsets.append(pose[:3, 3] - pred[:3, 3])
            self._shift = -p["bootstrap_weight"] * np.mean(self._offsets, axis=0)
        info["map_offset_m"] = [float(v) for v in -self._shift]
        if not self._reported_build:
            info["map_build_s"] = self.map_build_s
            info["map"] = dict(self.landmark_map.build_info)
            self._reported_build = True
        if pose is None:
            self._misses += 1
            info["fallbacks_in_a_row"] = self._misses
            return TrackOutput(pred, info)
        self._misses = 0
        out = pose.copy()
        out[:3, 3] += self._shift
        info["fallback"] = None
        return TrackOutput(out, info)


__all__ = ["MAPPING_KEYS", "CityGpsTracker", "build_map"]
