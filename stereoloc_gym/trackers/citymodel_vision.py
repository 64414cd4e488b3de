"""``citymodel_vision``: the virtual 3D city model tracker (Dawood et al.), vision part.

Per tracked frame:

1. predict the pose with the odometry arc (:meth:`WholeTracker.odometry_prediction`);
2. render the map's virtual image and z-depth at the predicted pose
   (:meth:`MapServices.virtual_view`, the tracker rig's left camera);
3. detect and describe features in the camera's left image and in the virtual image
   (:data:`FEATURES`: ORB, AKAZE or SIFT from OpenCV) and match them (brute force, Lowe's
   ratio test, mutual check);
4. RANSAC on the matches (a fundamental matrix, :func:`filter_matches`);
5. back-project the virtual keypoints with the virtual depth into world points
   (:func:`back_project`; keypoints on depth edges or the sky are dropped);
6. pose by ``cv2.solvePnPRansac`` (``SOLVEPNP_ITERATIVE``, started at the prediction):
   ``world_T_camera``, then ``world_T_vehicle = world_T_camera @ inv(vehicle_T_camera)``.

Fallback: when a step leaves fewer than ``min_inliers`` correspondences, or the PnP
pose lies further than ``max_correction_m`` / ``max_correction_deg`` from the
prediction, the frame keeps the prediction (dead reckoning for that frame) and its info
says so: ``fallback`` is the reason (``None`` on a vision fix) and ``vision_ok`` is
False. Nothing is silent.

Feature choice, measured on urban_grid seed 0 (the camera's left image at the true
pose against the virtual view at a pose offset by U(-0.8, 0.8) m forward and sideways
and U(-2, 2) deg in yaw, 12 views on frames 5-55; ``scripts/citymodel_features.py``):
ORB 530 matches, 277 PnP inliers, 12/12 fixes, 0.029 m / 0.05 deg mean error, 106 ms;
SIFT 307 matches, 203 inliers, 12/12, 0.012 m / 0.03 deg, 208 ms. At 2 m / 5 deg
offsets: ORB 169 inliers, 0.067 m; SIFT 149 inliers, 0.051 m. Both are far inside the
1 m criterion; ORB is the default for half the time per frame. AKAZE is supported where
the installed OpenCV has it (OpenCV 5 moved it to the contrib modules, which
``opencv-python-headless`` 5.x lacks).

The map of ``urban_grid`` is the world's own textured parts (``map.kind = "mesh"``:
:func:`~stereoloc_gym.sources.scene.build_map` hands the world's ``MeshPart`` objects,
visuals included, to the map), so the virtual image carries the same textures as the
camera image; it lacks only the moving clutter (cars and pedestrians), which the ratio
test and RANSAC treat as outliers. A point map renders untextured grey splats
(:meth:`~stereoloc_gym.render.renderer.MapRenderer.view`), which share little texture
with the camera image: expect fallbacks there (not measured; each is reported).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import matrix_to_xyzrpy
from stereoloc_gym.errors import InvalidValueError, MissingDependencyError
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.render.renderer import CameraView
from stereoloc_gym.trackers.protocol import (
    MapServices,
    TrackerContext,
    TrackOutput,
    WholeTracker,
)

FloatArray = NDArray[np.float64]

#: Feature detectors and descriptors of OpenCV the pipeline can use.
FEATURES = ("orb", "akaze", "sift")

#: The features of :data:`FEATURES` the installed OpenCV has.
AVAILABLE_FEATURES = tuple(f for f in FEATURES if f != "akaze" or hasattr(cv2, "AKAZE_create"))

#: The tracker's parameters (override with ``tracker_params``).
DEFAULTS: dict[str, Any] = {
    "feature": "orb",
    "max_features": 2000,
    "ratio": 0.8,
    "match_ransac_px": 3.0,
    "pnp_reprojection_px": 3.0,
    "pnp_iterations": 200,
    "min_inliers": 12,
    "max_depth_m": 60.0,
    "max_correction_m": 3.0,
    "max_correction_deg": 10.0,
}


@dataclass(frozen=True)
class Matches:
    """Feature matches between the camera image and the virtual image.

    Attributes:
        camera_px: ``(N, 2) float64`` pixel positions ``(u, v)`` in the camera image.
        virtual_px: ``(N, 2) float64`` the matched positions in the virtual image.
        keypoints: ``(camera, virtual)`` keypoint counts before matching.
    """

    camera_px: FloatArray
    virtual_px: FloatArray
    keypoints: tuple[int, int]

    def __len__(self) -> int:
        return len(self.camera_px)

    def subset(self, keep: NDArray[np.bool_]) -> Matches:
        """The matches where ``keep`` (``(N,) bool``) is True."""
        return Matches(self.camera_px[keep], self.virtual_px[keep], self.keypoints)


@dataclass(frozen=True)
class VisionFix:
    """The outcome of :func:`locate` for one frame.

    Attributes:
        world_T_camera: ``(4, 4)`` the PnP camera pose, or ``None`` on a fallback.
        fallback: why there is no pose (``None`` when there is one).
        keypoints: ``(camera, virtual)`` keypoint counts.
        matches: matches after the ratio test.
        ransac_inliers: matches kept by the fundamental-matrix RANSAC.
        points_3d: matches with a valid virtual depth (world points).
        pnp_inliers: PnP RANSAC inliers (0 when PnP did not run or failed).
        reprojection_px: RMS reprojection error of the PnP inliers, pixels (NaN if none).
    """

    world_T_camera: FloatArray | None
    fallback: str | None
    keypoints: tuple[int, int]
    matches: int
    ransac_inliers: int
    points_3d: int
    pnp_inliers: int
    reprojection_px: float

    def info(self) -> dict[str, Any]:
        """JSON-friendly per-frame counts."""
        return {
            "vision_ok": self.world_T_camera is not None,
            "fallback": self.fallback,
            "keypoints_camera": self.keypoints[0],
            "keypoints_virtual": self.keypoints[1],
            "matches": self.matches,
            "ransac_inliers": self.ransac_inliers,
            "points_3d": self.points_3d,
            "pnp_inliers": self.pnp_inliers,
            "reprojection_px": self.reprojection_px,
        }


def make_feature(name: str, max_features: int) -> Any:
    """An OpenCV detector-descriptor and its matcher norm.

    Args:
        name: one of :data:`FEATURES`.
        max_features: the most keypoints per image (ORB, SIFT; AKAZE keeps its best
            ``max_features`` by response).

    Returns:
        ``(detector, norm)`` with ``norm`` a ``cv2.NORM_*`` for :class:`cv2.BFMatcher`.

    Raises:
        InvalidValueError: an unknown feature name.
    """
    if name == "orb":
        return cv2.ORB_create(nfeatures=max_features, fastThreshold=10), cv2.NORM_HAMMING
    if name == "akaze":
        if not hasattr(cv2, "AKAZE_create"):
            raise MissingDependencyError(
                f"feature 'akaze' needs an OpenCV with AKAZE (OpenCV {cv2.__version__} moved "
                "it to the contrib modules); use 'sift' or 'orb'"
            )
        return cv2.AKAZE_create(threshold=5e-4), cv2.NORM_HAMMING
    if name == "sift":
        return cv2.SIFT_create(nfeatures=max_features), cv2.NORM_L2
    raise InvalidValueError(f"unknown feature {name!r}; expected one of {', '.join(FEATURES)}")


def _grey(image: NDArray[np.uint8], what: str) -> NDArray[np.uint8]:
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise InvalidValueError(
            f"{what} must be an (H, W, 3) uint8 RGB image, got {a.dtype} {a.shape}"
        )
    return cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2GRAY)


def _detect(detector: Any, grey: NDArray[np.uint8], max_features: int) -> tuple[Any, Any]:
    kps, desc = detector.detectAndCompute(grey, None)
    if desc is None or len(kps) == 0:
        return (), None
    if len(kps) > max_features:
        order = np.argsort([-k.response for k in kps])[:max_features]
        kps = tuple(kps[i] for i in order)
        desc = desc[order]
    return kps, desc


def match_features(
    camera_rgb: NDArray[np.uint8],
    virtual_rgb: NDArray[np.uint8],
    *,
    feature: str = "orb",
    max_features: int = 2000,
    ratio: float = 0.8,
) -> Matches:
    """Match features between the camera image and the virtual image.

    Brute-force matching both ways; a match is kept when it passes Lowe's ratio test
    (best distance below ``ratio`` times the second best) and is mutual.

    Args:
        camera_rgb: ``(H, W, 3) uint8`` the camera's left image.
        virtual_rgb: ``(H, W, 3) uint8`` the virtual image at the predicted pose.
        feature: one of :data:`FEATURES`.
        max_features: the most keypoints per image.
        ratio: Lowe's ratio, in ``(0, 1]``.

    Returns:
        The :class:`Matches`.

    Raises:
        InvalidValueError: malformed images, an unknown feature or a bad ratio.
    """
    if not 0.0 < ratio <= 1.0:
        raise InvalidValueError(f"ratio must be in (0, 1], got {ratio}")
    g_cam = _grey(camera_rgb, "camera image")
    g_vir = _grey(virtual_rgb, "virtual image")
    if g_cam.shape != g_vir.shape:
        raise InvalidValueError(
            f"camera image {g_cam.shape} and virtual image {g_vir.shape} differ in size"
        )
    detector, norm = make_feature(feature, max_features)
    kc, dc = _detect(detector, g_cam, max_features)
    kv, dv = _detect(detector, g_vir, max_features)
    counts = (len(kc), len(kv))
    empty = np.zeros((0, 2))
    if dc is None or dv is None or len(kc) < 2 or len(kv) < 2:
        return Matches(empty, empty.copy(), counts)
    bf = cv2.BFMatcher(norm)
    fwd = bf.knnMatch(dc, dv, k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(dv, dc, k=2) if m}
    cam, vir = [], []
    for pair in fwd:
        if len(pair) < 2:
            continue
        m, n = pair
        if m.distance < ratio * n.distance and back.get(m.trainIdx) == m.queryIdx:
            cam.append(kc[m.queryIdx].pt)
            vir.append(kv[m.trainIdx].pt)
    if not cam:
        return Matches(empty, empty.copy(), counts)
    return Matches(np.array(cam, np.float64), np.array(vir, np.float64), counts)


def filter_matches(matches: Matches, threshold_px: float, rng: np.random.Generator) -> Matches:
    """RANSAC on the matches: keep those consistent with one fundamental matrix.

    The two views are a few decimetres and degrees apart, so a fundamental matrix is
    the right two-view model (a homography holds only for a plane). With fewer than 8
    matches nothing is estimated and the matches are returned as they are (PnP's own
    RANSAC still rejects outliers).

    Args:
        matches: the ratio-test matches.
        threshold_px: the largest distance to the epipolar line, pixels.
        rng: seeds OpenCV's RANSAC (``cv2.setRNGSeed``), so a run is repeatable.

    Returns:
        The inlier matches.
    """
    if len(matches) < 8:
        return matches
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    _, inl = cv2.findFundamentalMat(
        matches.camera_px, matches.virtual_px, cv2.FM_RANSAC, threshold_px, 0.999
    )
    if inl is None:
        return matches.subset(np.zeros(len(matches), bool))
    return matches.subset(inl.ravel().astype(bool))


def back_project(
    pixels: FloatArray,
    depth_m: NDArray[np.float32],
    K: FloatArray,
    world_T_camera: FloatArray,
    *,
    max_depth_m: float = 60.0,
    edge_ratio: float = 0.05,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """World points of virtual-image pixels from the virtual z-depth.

    A pixel is used when its nearest depth sample is in ``(0, max_depth_m]`` and its
    3x3 neighbourhood stays within ``edge_ratio`` of it (a keypoint on a depth edge
    would take the depth of the wrong side).

    Args:
        pixels: ``(N, 2)`` ``(u, v)`` positions in the virtual image.
        depth_m: ``(H, W) float32`` z-depth of the virtual view, 0 = no surface.
        K: ``(3, 3)`` intrinsics.
        world_T_camera: ``(4, 4)`` pose of the virtual camera (OpenCV frame).
        max_depth_m: farthest depth used, metres.
        edge_ratio: largest relative depth spread in the 3x3 neighbourhood.

    Returns:
        ``(points (N, 3) float64, valid (N,) bool)``: world points (ENU metres; NaN
        where invalid) and which are valid.
    """
    d = np.asarray(depth_m, dtype=np.float32)
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    H, W = d.shape
    c = np.clip(np.rint(px[:, 0]).astype(int), 0, W - 1)
    r = np.clip(np.rint(px[:, 1]).astype(int), 0, H - 1)
    z = d[r, c].astype(np.float64)
    lo = np.full(len(px), np.inf)
    hi = np.zeros(len(px))
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            zz = d[np.clip(r + dr, 0, H - 1), np.clip(c + dc, 0, W - 1)]
            lo = np.minimum(lo, zz)
            hi = np.maximum(hi, zz)
    valid = (z > 0) & (z <= max_depth_m) & (lo > 0) & ((hi - lo) <= edge_ratio * z)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    cam = np.stack([(px[:, 0] - cx) / fx * z, (px[:, 1] - cy) / fy * z, z], axis=1)
    world = cam @ world_T_camera[:3, :3].T + world_T_camera[:3, 3]
    world[~valid] = np.nan
    return world, valid


def solve_pnp(
    world_pts: FloatArray,
    image_px: FloatArray,
    K: FloatArray,
    world_T_camera_guess: FloatArray,
    rng: np.random.Generator,
    *,
    reprojection_px: float = 3.0,
    iterations: int = 200,
) -> tuple[FloatArray | None, NDArray[np.int64], float]:
    """Camera pose from 3D-2D correspondences: ``cv2.solvePnPRansac``, iterative.

    Args:
        world_pts: ``(N, 3)`` world points (metres).
        image_px: ``(N, 2)`` their pixels in the camera image.
        K: ``(3, 3)`` intrinsics (rectified images: no distortion).
        world_T_camera_guess: ``(4, 4)`` the starting pose (the prediction).
        rng: seeds OpenCV's RANSAC.
        reprojection_px: RANSAC inlier threshold, pixels.
        iterations: RANSAC iterations.

    Returns:
        ``(world_T_camera or None, inlier indices, RMS reprojection px of the inliers)``.
    """
    if len(world_pts) < 6:
        return None, np.zeros(0, np.int64), float("nan")
    cam_T_world = np.linalg.inv(world_T_camera_guess)
    rvec0, _ = cv2.Rodrigues(cam_T_world[:3, :3])
    tvec0 = cam_T_world[:3, 3].reshape(3, 1).copy()
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        np.ascontiguousarray(world_pts, np.float64),
        np.ascontiguousarray(image_px, np.float64),
        np.asarray(K, np.float64),
        None,
        rvec=rvec0,
        tvec=tvec0,
        useExtrinsicGuess=True,
        iterationsCount=iterations,
        reprojectionError=reprojection_px,
        confidence=0.999,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    if not ok or inl is None or not np.isfinite(rvec).all() or not np.isfinite(tvec).all():
        return None, np.zeros(0, np.int64), float("nan")
    idx = inl.ravel().astype(np.int64)
    proj, _ = cv2.projectPoints(world_pts[idx], rvec, tvec, K, None)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - image_px[idx]) ** 2, axis=1))))
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return np.linalg.inv(T), idx, rms


def _fix(fallback: str | None, T: FloatArray | None = None, **counts: Any) -> VisionFix:
    base = {
        "keypoints": (0, 0), "matches": 0, "ransac_inliers": 0, "points_3d": 0,
        "pnp_inliers": 0, "reprojection_px": float("nan"),
    }  # fmt: skip
    base.update(counts)
    return VisionFix(world_T_camera=T, fallback=fallback, **base)


def locate(
    camera_rgb: NDArray[np.uint8],
    view: CameraView,
    world_T_camera_virtual: FloatArray,
    K: FloatArray,
    rng: np.random.Generator,
    **params: Any,
) -> VisionFix:
    """The whole per-frame vision pipeline: match, RANSAC, back-project, PnP.

    Args:
        camera_rgb: ``(H, W, 3) uint8`` the camera's left image.
        view: the map's virtual view at ``world_T_camera_virtual`` (colour and depth).
        world_T_camera_virtual: ``(4, 4)`` pose the view was rendered at.
        K: ``(3, 3)`` intrinsics of both images.
        rng: seeds the RANSAC steps.
        **params: :data:`DEFAULTS` keys (``feature``, ``ratio``, ``min_inliers``...).

    Returns:
        The :class:`VisionFix`: a camera pose, or the reason there is none. The
        correction gate (``max_correction_*``) is applied here, against
        ``world_T_camera_virtual``.
    """
    p = {**DEFAULTS, **params}
    unknown = sorted(set(params) - set(DEFAULTS))
    if unknown:
        raise InvalidValueError(
            f"locate(): unknown parameters {unknown}; known: {sorted(DEFAULTS)}"
        )
    if view.color is None:
        raise InvalidValueError("locate(): the virtual view has no colour image")
    m = match_features(
        camera_rgb, view.color, feature=p["feature"], max_features=p["max_features"],
        ratio=p["ratio"],
    )  # fmt: skip
    counts: dict[str, Any] = {"keypoints": m.keypoints, "matches": len(m)}
    need = int(p["min_inliers"])
    if len(m) < need:
        return _fix(f"{len(m)} matches < min_inliers {need}", **counts)
    m = filter_matches(m, p["match_ransac_px"], rng)
    counts["ransac_inliers"] = len(m)
    if len(m) < need:
        return _fix(f"{len(m)} RANSAC inliers < min_inliers {need}", **counts)
    pts, valid = back_project(
        m.virtual_px, view.depth_m, K, world_T_camera_virtual, max_depth_m=p["max_depth_m"]
    )
    counts["points_3d"] = int(valid.sum())
    if valid.sum() < need:
        return _fix(f"{int(valid.sum())} matches with virtual depth < min_inliers {need}", **counts)
    T, idx, rms = solve_pnp(
        pts[valid], m.camera_px[valid], K, world_T_camera_virtual, rng,
        reprojection_px=p["pnp_reprojection_px"], iterations=p["pnp_iterations"],
    )  # fmt: skip
    counts["pnp_inliers"] = len(idx)
    counts["reprojection_px"] = rms
    if T is None or len(idx) < need:
        return _fix(f"{len(idx)} PnP inliers < min_inliers {need}", **counts)
    delta = np.linalg.inv(world_T_camera_virtual) @ T
    dt = float(np.linalg.norm(delta[:3, 3]))
    dr = float(np.degrees(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1))))
    if dt > p["max_correction_m"] or dr > p["max_correction_deg"]:
        return _fix(
            f"PnP pose {dt:.2f} m / {dr:.1f} deg from the prediction (gate "
            f"{p['max_correction_m']} m / {p['max_correction_deg']} deg)",
            **counts,
        )
    return _fix(None, T, **counts)


def vision_pose(
    services: MapServices,
    camera_rgb: NDArray[np.uint8],
    world_T_vehicle: FloatArray,
    K: FloatArray,
    vehicle_T_camera: FloatArray,
    rng: np.random.Generator,
    **params: Any,
) -> tuple[FloatArray | None, VisionFix]:
    """The vision pipeline at a predicted vehicle pose: render the map there, then
    :func:`locate`.

    Args:
        services: the map services (their ``virtual_view``).
        camera_rgb: ``(H, W, 3) uint8`` the camera's left image.
        world_T_vehicle: ``(4, 4)`` the predicted vehicle pose.
        K: ``(3, 3)`` intrinsics.
        vehicle_T_camera: ``(4, 4)`` the camera mount (the one ``services`` renders at).
        rng: seeds the RANSAC steps.
        **params: :data:`DEFAULTS` keys.

    Returns:
        ``(world_T_vehicle or None, fix)``: the vehicle pose of the PnP fix (``None`` on
        a fallback) and the :class:`VisionFix`.
    """
    view = services.virtual_view(world_T_vehicle)
    cam = world_T_vehicle @ vehicle_T_camera
    fix = locate(camera_rgb, view, cam, K, rng, **params)
    if fix.world_T_camera is None:
        return None, fix
    return fix.world_T_camera @ np.linalg.inv(vehicle_T_camera), fix


class CityModelVisionTracker(WholeTracker):
    """``citymodel_vision``: feature matching against the virtual city model, then PnP
    (module docstring). Parameters: :data:`DEFAULTS`.

    Info per tracked frame: :meth:`VisionFix.info` (``vision_ok``, ``fallback`` and the
    counts of each stage) and ``correction_m``, the distance from the prediction.
    """

    name: ClassVar[str] = "citymodel_vision"
    requires: ClassVar[frozenset[str]] = frozenset({"images", "virtual_view"})
    defaults: ClassVar[dict[str, Any]] = dict(DEFAULTS)

    def reset(self, context: TrackerContext) -> None:
        """Check the parameters and keep the intrinsics and the camera mount."""
        if self.params["feature"] not in FEATURES:
            raise InvalidValueError(
                f"tracker {self.name!r}: unknown feature {self.params['feature']!r}; "
                f"expected one of {', '.join(FEATURES)}"
            )
        if int(self.params["min_inliers"]) < 6:
            raise InvalidValueError(
                f"tracker {self.name!r}: min_inliers must be >= 6 (PnP), got "
                f"{self.params['min_inliers']}"
            )
        self._K = np.asarray(context.rig.K, dtype=np.float64)
        self._vehicle_T_camera = np.asarray(context.rig.vehicle_T_camera, dtype=np.float64)

    def vision_fix(
        self, problem: LocalizationProblem, world_T_vehicle: FloatArray
    ) -> tuple[FloatArray | None, VisionFix]:
        """The vision pipeline at a predicted vehicle pose (:func:`vision_pose`)."""
        return vision_pose(
            self.context.services, problem.left_image, world_T_vehicle, self._K,
            self._vehicle_T_camera, self.rng, **self.params,
        )  # fmt: skip

    def track(self, problem: LocalizationProblem, initialize: bool) -> TrackOutput:
        """One tracked frame: the vision fix, else the odometry prediction."""
        pred = self.odometry_prediction(problem)
        T, fix = self.vision_fix(problem, pred)
        info = fix.info()
        if T is None:
            info["correction_m"] = 0.0
            return TrackOutput(pred, info)
        info["correction_m"] = float(np.linalg.norm(T[:3, 3] - pred[:3, 3]))
        info["yaw_correction_deg"] = float(np.degrees(matrix_to_xyzrpy(np.linalg.inv(pred) @ T)[5]))
        return TrackOutput(T, info)


__all__ = [
    "DEFAULTS",
    "FEATURES",
    "CityModelVisionTracker",
    "Matches",
    "VisionFix",
    "back_project",
    "filter_matches",
    "locate",
    "make_feature",
    "match_features",
    "solve_pnp",
    "vision_pose",
]
