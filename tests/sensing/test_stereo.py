"""Tests of :mod:`stereoloc_gym.sensing.stereo` on real pyrender renderings and real OpenCV SGBM.

The scenes are built here with trimesh + pyrender (independent of the package's own
city generator and renderer): textured quads for a road, building walls, a pole and
car/pedestrian-sized boxes, rendered unlit (``RenderFlags.FLAT``) at the default rig
intrinsics from a left camera and a right camera ``+B`` along the left camera's x
axis. pyrender's depth (metres along the optical axis, 0 for background) is the
ground truth; its segmentation render labels the objects.

Accuracy bound used below: a disparity error ``dd`` maps to a depth error
``dZ = Z^2 / (fx B) * dd``. SGBM's sub-pixel estimates on well-textured surfaces are
good to a few tenths of a pixel; we require the median absolute disparity error to be
below 0.35 px and the median depth error in each band ``[Z0, Z1)`` to be below
``Z1^2 / (fx B) * 0.5 px`` (0.5 px being a generous quantisation-plus-interpolation
error), i.e. 0.26 m for Z < 10 m, 1.0 m for 10-20 m, 4.1 m for 20-40 m with the
default rig (fx B = 193.3 px m).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import stereoloc_gym  # noqa: F401  (sets PYOPENGL_PLATFORM before pyrender)
from stereoloc_gym.config.schema import StereoConfig
from stereoloc_gym.core.geometry import opengl_T_opencv
from stereoloc_gym.sensing.stereo import (
    PruneResult,
    SgbmMatcher,
    StereoResult,
    depth_to_disparity,
    disparity_to_depth,
    min_disparity_px,
    noise_model_depth,
    vdisparity_prune,
)

pyrender = pytest.importorskip("pyrender")
trimesh = pytest.importorskip("trimesh")
PIL_Image = pytest.importorskip("PIL.Image")

W, H = 640, 192
FX = FY = 358.0
CX, CY = 319.5, 95.5
B = 0.54
CAM_H = 1.6
MAX_DEPTH = 80.0
CFG = StereoConfig()


# --------------------------------------------------------------------------- scene


def _texture(seed: int, size: int = 512) -> object:
    """A multi-scale random texture (PIL image) that SGBM can match at any range."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size), np.float64)
    for cell, weight in ((1, 0.35), (4, 0.35), (16, 0.3)):
        n = size // cell
        img += weight * np.kron(rng.random((n, n)), np.ones((cell, cell)))
    tint = rng.uniform(0.6, 1.0, 3)
    rgb = np.clip(img[..., None] * tint * 255.0, 0, 255).astype(np.uint8)
    return PIL_Image.fromarray(rgb, "RGB")


def _quad(origin, e1, e2, seed: int, texel_m: float = 0.03, tex_px: int = 512):
    """A textured planar rectangle ``origin + s*e1 + t*e2``, ``s, t`` in [0, 1]."""
    o, e1, e2 = (np.asarray(x, float) for x in (origin, e1, e2))
    verts = np.array([o, o + e1, o + e1 + e2, o + e2])
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])  # both sides
    rep = tex_px * texel_m
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    uv *= [np.linalg.norm(e1) / rep, np.linalg.norm(e2) / rep]
    vis = trimesh.visual.TextureVisuals(uv=uv, image=_texture(seed, tex_px))
    return trimesh.Trimesh(verts, faces, visual=vis, process=False)


def _box(center_xy, size_xyz, seed: int):
    """Five textured quads of an axis-aligned box standing on z = 0 (world frame)."""
    cx, cy = center_xy
    sx, sy, sz = size_xyz
    x0, x1, y0, y1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2
    quads = [
        _quad([x0, y0, 0], [0, sy, 0], [0, 0, sz], seed),  # rear (faces the camera)
        _quad([x1, y0, 0], [0, sy, 0], [0, 0, sz], seed + 1),
        _quad([x0, y0, 0], [sx, 0, 0], [0, 0, sz], seed + 2),
        _quad([x0, y1, 0], [sx, 0, 0], [0, 0, sz], seed + 3),
        _quad([x0, y0, sz], [sx, 0, 0], [0, sy, 0], seed + 4),
    ]
    return trimesh.util.concatenate(quads)


def _world_T_cvcam(pitch_rad: float = 0.0, height: float = CAM_H, x: float = 0.0) -> np.ndarray:
    """Left camera looking along world +x (x forward, y left, z up), pitched down."""
    # vehicle-aligned camera (x fwd, y left, z up) -> OpenCV (x right, y down, z fwd)
    R_veh_cv = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c, s = np.cos(pitch_rad), np.sin(pitch_rad)
    R_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # +pitch = nose down
    T = np.eye(4)
    T[:3, :3] = R_pitch @ R_veh_cv
    T[:3, 3] = [x, 0.0, height]
    return T


@dataclasses.dataclass
class Rendered:
    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray
    seg: np.ndarray  # (H, W) int: object id, 0 background


def _render(objects: dict[int, object], world_T_cam: np.ndarray) -> Rendered:
    """Render left/right colour, left depth and left segmentation of ``objects``."""
    scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[1.0, 1.0, 1.0])
    seg_map = {}
    for oid, mesh in objects.items():
        node = scene.add(pyrender.Mesh.from_trimesh(mesh, smooth=False))
        seg_map[node] = np.array([oid, oid, oid], np.uint8)
    cam = pyrender.IntrinsicsCamera(FX, FY, CX, CY, znear=0.1, zfar=500.0)
    cam_node = scene.add(cam, pose=world_T_cam @ opengl_T_opencv())
    right_T = world_T_cam.copy()
    right_T[:3, 3] += world_T_cam[:3, 0] * B
    r = pyrender.OffscreenRenderer(W, H)
    try:
        left, depth = r.render(scene, flags=pyrender.RenderFlags.FLAT)
        seg, _ = r.render(scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map)
        scene.set_pose(cam_node, right_T @ opengl_T_opencv())
        right, _ = r.render(scene, flags=pyrender.RenderFlags.FLAT)
    finally:
        r.delete()
    return Rendered(left.copy(), right.copy(), depth.copy(), seg[..., 0].astype(int))


ROAD, WALL, CAR, POLE, PED, WALL2 = 1, 2, 3, 4, 5, 6


def _road(seed: int = 10):
    return _quad([-5.0, -12.0, 0.0], [120.0, 0.0, 0.0], [0.0, 24.0, 0.0], seed, texel_m=0.04)


@pytest.fixture(scope="module")
def accuracy_scene() -> Rendered:
    """Road, a near box wall (8 m) on the left, a mid wall (16 m), a far wall (32 m)."""
    objs = {
        ROAD: _road(),
        WALL: _quad([8.0, 0.5, 0.0], [0.0, 6.0, 0.0], [0.0, 0.0, 4.0], 20),
        WALL2: _quad([16.0, -4.0, 0.0], [0.0, 4.5, 0.0], [0.0, 0.0, 6.0], 30),
        CAR: _quad([32.0, -20.0, 0.0], [0.0, 40.0, 0.0], [0.0, 0.0, 20.0], 40),
    }
    return _render(objs, _world_T_cvcam())


@pytest.fixture(scope="module")
def street_scene() -> Rendered:
    """Road, a tall building front at 30 m, a car-sized box at 12 m, a pole, a person."""
    objs = {
        ROAD: _road(),
        WALL: _quad([30.0, -15.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 14.0], 50),
        CAR: _box((13.0, 0.3), (4.5, 1.8, 1.5), 60),
        POLE: _box((9.0, -4.0), (0.25, 0.25, 7.0), 70),
        PED: _box((8.0, 2.8), (0.5, 0.6, 1.8), 80),
    }
    return _render(objs, _world_T_cvcam())


# --------------------------------------------------------------------------- conversions


def test_disparity_depth_roundtrip_and_sentinels() -> None:
    d = np.array([[0.0, -1.0, np.nan, 19.33, 1.0]], np.float32)
    before = d.copy()
    z = disparity_to_depth(d, FX, B)
    np.testing.assert_array_equal(d, before)  # no input mutation
    assert z.dtype == np.float32
    np.testing.assert_array_equal(z[0, :3], 0.0)
    np.testing.assert_allclose(z[0, 3:], [FX * B / 19.33, FX * B], rtol=1e-6)
    back = depth_to_disparity(z, FX, B)
    assert np.isnan(back[0, :3]).all()
    np.testing.assert_allclose(back[0, 3:], d[0, 3:], rtol=1e-6)
    assert min_disparity_px(FX, B, MAX_DEPTH) == pytest.approx(FX * B / MAX_DEPTH)
    with pytest.raises(ValueError):
        disparity_to_depth(d, 0.0, B)
    with pytest.raises(ValueError):
        depth_to_disparity(d, FX, -1.0)


# --------------------------------------------------------------------------- SGBM


def test_sgbm_matches_rendered_depth(accuracy_scene: Rendered) -> None:
    sc = accuracy_scene
    matcher = SgbmMatcher(CFG, FX, B, MAX_DEPTH)
    left_before = sc.left.copy()
    res = matcher.match(sc.left, sc.right)
    np.testing.assert_array_equal(sc.left, left_before)
    assert isinstance(res, StereoResult)
    assert res.disparity_px.shape == res.depth_m.shape == res.valid.shape == (H, W)
    assert res.disparity_px.dtype == np.float32 and res.depth_m.dtype == np.float32
    np.testing.assert_array_equal(res.valid, np.isfinite(res.disparity_px))
    np.testing.assert_array_equal(res.valid, res.depth_m > 0)
    assert not res.valid[:, : CFG.num_disparities].any()  # the left band

    true = sc.depth
    geo = (true > 0) & (true < MAX_DEPTH)
    geo[:, : CFG.num_disparities] = False
    valid_share = res.valid[geo].mean()
    assert valid_share > 0.9, valid_share

    both = geo & res.valid
    d_true = FX * B / true[both]
    d_err = np.abs(res.disparity_px[both] - d_true)
    assert np.median(d_err) < 0.35, np.median(d_err)
    z_err = np.abs(res.depth_m - true)
    for z0, z1 in ((0.0, 10.0), (10.0, 20.0), (20.0, 40.0)):
        band = both & (true >= z0) & (true < z1)
        assert band.sum() > 2000, (z0, z1, band.sum())
        bound = z1**2 / (FX * B) * 0.5
        assert np.median(z_err[band]) < bound, (z0, z1, np.median(z_err[band]), bound)
    # the black, textureless background is not filled in by SGBM's aggregation
    bg = true == 0
    bg[:, : CFG.num_disparities] = False
    assert res.valid[bg].mean() < 0.1, res.valid[bg].mean()
    # depths beyond max_depth_m are invalid
    assert (res.depth_m[res.valid] <= MAX_DEPTH + 1e-3).all()


def test_sgbm_lr_check_and_integer_mode(accuracy_scene: Rendered) -> None:
    sc = accuracy_scene
    base = SgbmMatcher(CFG, FX, B, MAX_DEPTH).match(sc.left, sc.right)
    lr = SgbmMatcher(CFG, FX, B, MAX_DEPTH, lr_check=True).match(sc.left, sc.right)
    assert not (lr.valid & ~base.valid).any()  # the check only removes pixels
    assert lr.valid.mean() > 0.8 * base.valid.mean()
    integer = SgbmMatcher(CFG, FX, B, MAX_DEPTH, subpixel=False).match(sc.left, sc.right)
    d = integer.disparity_px[integer.valid]
    np.testing.assert_array_equal(d, np.rint(d))


def test_sgbm_rejects_bad_input() -> None:
    m = SgbmMatcher(CFG, FX, B, MAX_DEPTH)
    img = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(TypeError):
        m.match(img.astype(np.float32), img)
    with pytest.raises(ValueError):
        m.match(img, img[:, :-1])
    with pytest.raises(ValueError):
        SgbmMatcher(dataclasses.replace(CFG, num_disparities=40), FX, B, MAX_DEPTH)
    with pytest.raises(ValueError):
        SgbmMatcher(dataclasses.replace(CFG, block_size=4), FX, B, MAX_DEPTH)
    with pytest.raises(ValueError):
        SgbmMatcher(CFG, FX, B, 0.0)


# --------------------------------------------------------------------------- noise model


def test_noise_model_statistics_and_determinism(accuracy_scene: Rendered) -> None:
    true = accuracy_scene.depth.astype(np.float32)
    before = true.copy()
    cfg = dataclasses.replace(CFG, noise_px=0.3, dropout=0.2)
    r1 = noise_model_depth(true, cfg, FX, B, MAX_DEPTH, np.random.default_rng(7))
    np.testing.assert_array_equal(true, before)
    r2 = noise_model_depth(true, cfg, FX, B, MAX_DEPTH, np.random.default_rng(7))
    r3 = noise_model_depth(true, cfg, FX, B, MAX_DEPTH, np.random.default_rng(8))
    assert r1.disparity_px.tobytes() == r2.disparity_px.tobytes()  # bit for bit
    assert r1.depth_m.tobytes() == r2.depth_m.tobytes()
    assert r1.disparity_px.tobytes() != r3.disparity_px.tobytes()

    assert not r1.valid[:, : cfg.num_disparities].any()
    assert not r1.valid[true == 0].any()
    geo = (true > 0) & (true < 0.8 * MAX_DEPTH)
    geo[:, : cfg.num_disparities] = False
    dropped = 1.0 - r1.valid[geo].mean()
    assert abs(dropped - cfg.dropout) < 0.05, dropped
    err = r1.disparity_px[geo & r1.valid] - FX * B / true[geo & r1.valid]
    assert abs(err.std() - cfg.noise_px) < 0.02, err.std()
    assert abs(err.mean()) < 0.02
    # dropout is blobby: a dropped pixel's right neighbour is dropped far more often
    # than the base rate
    drop = ~r1.valid & (true > 0)
    drop[:, : cfg.num_disparities + 1] = False
    inner = drop[:, :-1]
    assert drop[:, 1:][inner].mean() > 0.6

    iid = noise_model_depth(
        true, cfg, FX, B, MAX_DEPTH, np.random.default_rng(7), blob_sigma_px=0.0
    )
    assert abs((1.0 - iid.valid[geo].mean()) - cfg.dropout) < 0.05
    zero = dataclasses.replace(cfg, noise_px=0.0, dropout=0.0)
    exact = noise_model_depth(true, zero, FX, B, MAX_DEPTH, np.random.default_rng(0))
    np.testing.assert_allclose(exact.depth_m[geo], true[geo], rtol=1e-5)
    with pytest.raises(ValueError):
        noise_model_depth(true[None], cfg, FX, B, MAX_DEPTH, np.random.default_rng(0))
    with pytest.raises(ValueError):
        noise_model_depth(-true, cfg, FX, B, MAX_DEPTH, np.random.default_rng(0))


# --------------------------------------------------------------------------- pruning


def _prune_rates(pr: PruneResult, res: StereoResult, seg: np.ndarray) -> dict[int, float]:
    """Share of each object's valid pixels that the pruning keeps."""
    return {
        oid: float(pr.keep[res.valid & (seg == oid)].mean())
        for oid in (ROAD, WALL, CAR, POLE, PED)
        if (res.valid & (seg == oid)).sum() > 0
    }


def test_prune_sgbm_street(street_scene: Rendered) -> None:
    sc = street_scene
    res = SgbmMatcher(CFG, FX, B, MAX_DEPTH).match(sc.left, sc.right)
    disp_before = res.disparity_px.copy()
    pr = vdisparity_prune(res.disparity_px, FX, CY, B, CAM_H)
    np.testing.assert_array_equal(res.disparity_px, disp_before)
    assert pr.fit_ok
    # the fit uses road-like pixels only: no bias from the car, pole and wall
    assert pr.camera_height_m == pytest.approx(CAM_H, abs=0.03)
    assert abs(pr.pitch_rad) < np.radians(0.25)
    assert not (pr.keep & ~res.valid).any()
    np.testing.assert_array_equal(pr.clutter, res.valid & ~pr.keep)

    kept = _prune_rates(pr, res, sc.seg)
    car = res.valid & (sc.seg == CAR)
    assert car.sum() > 1000
    assert 1.0 - kept[CAR] > 0.85, kept
    assert 1.0 - kept[PED] > 0.85, kept
    static = res.valid & ((sc.seg == ROAD) | (sc.seg == WALL))
    assert pr.keep[static].mean() > 0.9, kept
    assert kept[POLE] > 0.8, kept
    road = res.valid & (sc.seg == ROAD)
    assert pr.ground[road].mean() > 0.85
    assert pr.obstacle[res.valid & (sc.seg == WALL)].mean() > 0.9


def test_prune_noise_model_pitched_camera() -> None:
    """The ground fit follows a pitched camera; pruning works on noise-model depth."""
    pitch = np.radians(2.0)
    objs = {
        ROAD: _road(),
        WALL: _quad([28.0, -15.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 14.0], 50),
        CAR: _box((11.0, -0.5), (4.5, 1.8, 1.5), 60),
    }
    sc = _render(objs, _world_T_cvcam(pitch_rad=pitch, height=1.5))
    res = noise_model_depth(sc.depth, CFG, FX, B, MAX_DEPTH, np.random.default_rng(3))
    pr = vdisparity_prune(res.disparity_px, FX, CY, B, 1.6, fy=FY)
    assert pr.fit_ok
    assert pr.pitch_rad == pytest.approx(pitch, abs=np.radians(0.3))
    assert pr.camera_height_m == pytest.approx(1.5, abs=0.04)
    assert pr.horizon_row == pytest.approx(CY - FY * np.tan(pitch), abs=2.0)
    kept = _prune_rates(pr, res, sc.seg)
    assert 1.0 - kept[CAR] > 0.8, kept
    assert kept[ROAD] > 0.9 and kept[WALL] > 0.9, kept


def test_prune_crowd_and_car_row_wider_than_a_blob() -> None:
    """A row of 12 people side by side (7 m wide) and a row of three cars bumper to
    bumper from the left image border (14 m long): each column's run stands on the
    ground and ends below ``clutter_max_height_m``, so all go, however wide the group
    (the former blob test kept both: footprint over 6 m). Wall and pole stay."""
    objs = {
        ROAD: _road(),
        WALL: _quad([25.0, -15.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 14.0], 50),
        POLE: _box((9.0, -2.0), (0.25, 0.25, 7.0), 70),
    }
    for i in range(12):
        objs[100 + i] = _box((12.0, -3.0 - 0.6 * i), (0.5, 0.6, 1.8), 100 + 7 * i)
    for i in range(3):
        objs[200 + i] = _box((4.0 + 5.0 * i, 3.2), (4.6, 1.8, 1.5), 200 + 7 * i)
    sc = _render(objs, _world_T_cvcam())
    res = SgbmMatcher(CFG, FX, B, MAX_DEPTH).match(sc.left, sc.right)
    pr = vdisparity_prune(res.disparity_px, FX, CY, B, CAM_H)
    assert pr.camera_height_m == pytest.approx(CAM_H, abs=0.03)
    assert abs(pr.pitch_rad) < np.radians(0.25)
    people = res.valid & (sc.seg >= 100) & (sc.seg < 200)
    cars = res.valid & (sc.seg >= 200)
    assert people.sum() > 5000 and cars.sum() > 5000
    assert 1.0 - pr.keep[people].mean() > 0.85
    assert 1.0 - pr.keep[cars].mean() > 0.85
    kept = _prune_rates(pr, res, sc.seg)
    assert kept[WALL] > 0.97 and kept[ROAD] > 0.95 and kept[POLE] > 0.9, kept


def test_prune_keeps_close_building_and_falls_back_without_ground() -> None:
    # a facade parallel to the street 5 m to the right: its columns reach far higher
    # than a car (and the top border), noise-model holes inside are bridged -> kept
    objs = {
        ROAD: _road(),
        WALL: _quad([2.0, -5.0, 0.0], [40.0, 0.0, 0.0], [0.0, 0.0, 12.0], 90),
    }
    sc = _render(objs, _world_T_cvcam())
    res = noise_model_depth(sc.depth, CFG, FX, B, MAX_DEPTH, np.random.default_rng(1))
    pr = vdisparity_prune(res.disparity_px, FX, CY, B, CAM_H)
    kept = _prune_rates(pr, res, sc.seg)
    assert kept[WALL] > 0.95 and kept[ROAD] > 0.95, kept

    empty = np.full((H, W), np.nan, np.float32)
    pe = vdisparity_prune(empty, FX, CY, B, CAM_H)
    assert not pe.fit_ok and not pe.keep.any()
    assert pe.camera_height_m == pytest.approx(CAM_H)
    with pytest.raises(ValueError):
        vdisparity_prune(empty[0], FX, CY, B, CAM_H)
    with pytest.raises(ValueError):
        vdisparity_prune(empty, FX, CY, B, 0.0)


def test_bench_sgbm_match(benchmark, street_scene: Rendered) -> None:
    """Time of match() at 640x192 (``pytest --benchmark-enable`` to measure)."""
    m = SgbmMatcher(CFG, FX, B, MAX_DEPTH)
    res = benchmark(m.match, street_scene.left, street_scene.right)
    assert res.valid.any()


def test_bench_vdisparity_prune(benchmark, street_scene: Rendered) -> None:
    """Time of vdisparity_prune() at 640x192 (``pytest --benchmark-enable``)."""
    disp = SgbmMatcher(CFG, FX, B, MAX_DEPTH).match(street_scene.left, street_scene.right)
    pr = benchmark(vdisparity_prune, disp.disparity_px, FX, CY, B, CAM_H)
    assert pr.fit_ok
