"""citymodel_vision: the pipeline's functions on synthetic data, the PnP pose on a real
rendered urban_grid frame against the map's virtual view, and an episode (slow)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereoloc_gym.core.geometry import perturb, rotation_angle_deg, xyzrpy_to_matrix
from stereoloc_gym.errors import InvalidValueError, MissingDependencyError, ServiceUnavailableError
from stereoloc_gym.render.renderer import CameraView
from stereoloc_gym.trackers.citymodel_vision import (
    AVAILABLE_FEATURES,
    CityModelVisionTracker,
    back_project,
    locate,
    make_feature,
    match_features,
    solve_pnp,
)
from stereoloc_gym.trackers.registry import available_trackers, make_tracker

K = np.array([[358.0, 0.0, 319.5], [0.0, 358.0, 95.5], [0.0, 0.0, 1.0]])


def _texture(rng: np.random.Generator, h: int = 192, w: int = 640) -> np.ndarray:
    """A blurred random texture, RGB uint8."""
    g = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    g = cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


def test_back_project_a_plane_and_drop_edges_and_sky() -> None:
    depth = np.full((192, 640), 10.0, np.float32)
    depth[:, 400:] = 30.0  # a depth edge at column 400
    depth[:20] = 0.0  # sky
    world_T_camera = xyzrpy_to_matrix([5.0, -2.0, 1.5, -np.pi / 2, 0.0, -np.pi / 2])
    px = np.array([[100.0, 100.0], [319.5, 95.5], [400.0, 100.0], [100.0, 5.0], [500.0, 150.0]])
    pts, ok = back_project(px, depth, K, world_T_camera)
    np.testing.assert_array_equal(ok, [True, True, False, False, True])
    cam = (np.linalg.inv(world_T_camera) @ np.c_[pts[ok], np.ones(ok.sum())].T).T[:, :3]
    np.testing.assert_allclose(cam[:, 2], [10.0, 10.0, 30.0])
    proj = (K @ cam.T).T
    np.testing.assert_allclose(proj[:, :2] / proj[:, 2:], px[ok], atol=1e-9)
    assert np.isnan(pts[~ok]).all()
    _, ok = back_project(px, depth, K, world_T_camera, max_depth_m=20.0)
    assert not ok[4]  # beyond the range


def test_solve_pnp_recovers_a_pose_through_outliers() -> None:
    rng = np.random.default_rng(0)
    truth = xyzrpy_to_matrix([10.0, 3.0, 1.6, -np.pi / 2 + 0.02, 0.01, -np.pi / 2 + 0.1])
    cam = np.c_[rng.uniform(-8, 8, 200), rng.uniform(-3, 2, 200), rng.uniform(5, 40, 200)]
    world = cam @ truth[:3, :3].T + truth[:3, 3]
    px = (K @ cam.T).T
    px = px[:, :2] / px[:, 2:] + rng.normal(0, 0.3, (200, 2))
    px[:60] = rng.uniform([0, 0], [640, 192], (60, 2))  # 30 % outliers
    guess = perturb(truth, [0.8, -0.3, 0.5, 0.01, 0.02, -0.03])
    T, inl, rms = solve_pnp(world, px, K, guess, np.random.default_rng(1))
    assert T is not None
    assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.05
    assert rotation_angle_deg(truth[:3, :3].T @ T[:3, :3]) < 0.1
    assert np.count_nonzero(inl >= 60) >= 130 and np.count_nonzero(inl < 60) < 10
    assert rms < 1.0
    assert solve_pnp(world[:5], px[:5], K, guess, np.random.default_rng(1))[0] is None


@pytest.mark.parametrize("feature", AVAILABLE_FEATURES)
def test_match_features_follow_a_known_shift(feature: str) -> None:
    img = _texture(np.random.default_rng(3))
    shifted = np.roll(img, (3, -7), axis=(0, 1))
    m = match_features(img, shifted, feature=feature)
    assert len(m) > 50
    d = m.virtual_px - m.camera_px
    good = np.all(np.abs(d - [-7.0, 3.0]) < 1.5, axis=1)
    assert good.mean() > 0.9


def test_match_features_bad_input() -> None:
    img = _texture(np.random.default_rng(0))
    with pytest.raises(InvalidValueError, match="camera image must be an"):
        match_features(img[..., 0], img)
    with pytest.raises(InvalidValueError, match="virtual image must be an"):
        match_features(img, img.astype(np.float32))
    with pytest.raises(InvalidValueError, match="differ in size"):
        match_features(img, img[:100])
    with pytest.raises(InvalidValueError, match="ratio"):
        match_features(img, img, ratio=1.5)
    with pytest.raises(InvalidValueError, match="unknown feature 'surf'"):
        make_feature("surf", 100)
    if "akaze" not in AVAILABLE_FEATURES:
        with pytest.raises(MissingDependencyError, match="akaze"):
            make_feature("akaze", 100)


def test_locate_falls_back_on_an_empty_view_and_says_why() -> None:
    img = _texture(np.random.default_rng(0))
    sky = CameraView(color=np.full_like(img, 180), depth_m=np.zeros(img.shape[:2], np.float32))
    fix = locate(img, sky, np.eye(4), K, np.random.default_rng(0))
    assert fix.world_T_camera is None
    assert fix.fallback is not None and "min_inliers" in fix.fallback
    assert fix.info()["vision_ok"] is False
    # a textured view without depth (the map has no surface there): no 3D points
    flat = CameraView(color=img, depth_m=np.zeros(img.shape[:2], np.float32))
    fix = locate(img, flat, np.eye(4), K, np.random.default_rng(0))
    assert fix.world_T_camera is None and "virtual depth" in fix.fallback
    assert fix.matches > 50
    with pytest.raises(InvalidValueError, match="unknown parameters"):
        locate(img, flat, np.eye(4), K, np.random.default_rng(0), nfeatures=10)
    with pytest.raises(InvalidValueError, match="no colour"):
        locate(img, CameraView(None, flat.depth_m), np.eye(4), K, np.random.default_rng(0))


def test_registered_and_checked(vision_context, depth_only_context) -> None:
    assert {"citymodel_vision", "imm_ukf"} <= set(available_trackers())
    t = make_tracker("citymodel_vision", vision_context, np.random.default_rng(0))
    assert isinstance(t, CityModelVisionTracker) and t.counts_evaluations is False
    with pytest.raises(ServiceUnavailableError, match="citymodel_vision.*'images'"):
        make_tracker("citymodel_vision", depth_only_context, np.random.default_rng(0))
    with pytest.raises(ServiceUnavailableError, match="imm_ukf"):
        make_tracker("imm_ukf", depth_only_context, np.random.default_rng(0))
    with pytest.raises(InvalidValueError, match="unknown feature"):
        CityModelVisionTracker(vision_context, np.random.default_rng(0), feature="surf")
    with pytest.raises(InvalidValueError, match="min_inliers"):
        CityModelVisionTracker(vision_context, np.random.default_rng(0), min_inliers=3)
    with pytest.raises(InvalidValueError, match="unknown parameters"):
        CityModelVisionTracker(vision_context, np.random.default_rng(0), nfeatures=3)


@pytest.fixture(scope="module")
def urban_frame():
    """urban_grid seed 0, frame 0: the camera's left image, the true pose, the map."""
    import gymnasium as gym

    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=2, images=True,
        stereo__mode="noise_model",
    )  # fmt: skip
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    yield obs["left"], u.source.true_trajectory()[0], u.map_renderer, u.tracker_rig
    env.close()


@pytest.mark.parametrize(
    "offset", [[0.5, -0.8, 0.0, 0.0, 0.0, 0.035], [-0.8, 0.6, 0.1, 0.0, 0.01, -0.03]]
)
def test_pnp_pose_within_a_metre_on_a_rendered_frame(urban_frame, offset) -> None:
    """The world's camera image at the true pose against the map's virtual view at a
    pose about 1 m and 2 deg off: the PnP pose is within 1 m of the truth (the issue's
    criterion; measured: a few centimetres)."""
    left, truth, renderer, rig = urban_frame
    pred = perturb(truth, offset)
    cam = pred @ rig.vehicle_T_camera
    fix = locate(left, renderer.view(cam), cam, rig.K, np.random.default_rng(0))
    assert fix.world_T_camera is not None, fix.fallback
    T = fix.world_T_camera @ np.linalg.inv(rig.vehicle_T_camera)
    err = np.linalg.norm(T[:3, 3] - truth[:3, 3])
    assert err < 1.0
    assert err < 0.25  # and far better than the prediction it started from
    assert rotation_angle_deg(truth[:3, :3].T @ T[:3, :3]) < 1.0
    assert fix.pnp_inliers >= 50


@pytest.mark.slow
def test_episode_tracks_within_a_metre(play) -> None:
    """urban_grid seed 0, 20 frames (SGBM, clutter): every tracked frame is a vision fix
    within 1 m of the truth."""
    recs = play("citymodel_vision", 0, 20)
    tr = [r for r in recs if r["mode"] == "track"]
    assert len(tr) == 15
    assert all(r["info"]["vision_ok"] for r in tr), [r["info"]["fallback"] for r in tr]
    assert max(r["t_m"] for r in tr) < 1.0
    assert np.mean([r["t_m"] for r in tr]) < 0.2
