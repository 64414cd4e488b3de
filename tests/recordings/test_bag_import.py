"""`stereoloc import-bag`: real KITTI 06 frames written into ROS 1, ROS 2 (sqlite3) and
MCAP bags with rosbags, imported with the CLI and read back exactly."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereoloc_gym.cli import main
from stereoloc_gym.core.geometry import matrix_to_xyzrpy
from stereoloc_gym.recordings.geodetic import local_to_geodetic
from stereoloc_gym.recordings.kitti_odometry import read_kitti_odometry
from stereoloc_gym.recordings.native import read_native

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SEQ = REPO / "scenarios" / "data" / "kitti_odometry" / "sequences" / "06"
N = 5
T0 = 1_700_000_000.0
ORIGIN = (52.0116, 4.3571, 45.0)


@pytest.fixture(scope="module")
def kitti():
    """5 real frames, downscaled by 2 (the rig scaled the same way)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        rec = read_kitti_odometry(SEQ, SEQ / "poses_0000-0020.txt", frames=slice(0, N))
    left = [cv2.imread(str(f.left), cv2.IMREAD_GRAYSCALE)[:, :1224] for f in rec.frames]
    right = [cv2.imread(str(f.right), cv2.IMREAD_GRAYSCALE)[:, :1224] for f in rec.frames]
    left = [np.ascontiguousarray(im[::2, ::2]) for im in left]
    right = [np.ascontiguousarray(im[::2, ::2]) for im in right]
    return rec, left, right


def _stamp(ts, t: float, ros1: bool):
    sec = int(t)
    ns = round((t - sec) * 1e9)
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns)


def _header(ts, t: float, frame: str, ros1: bool):
    H = ts.types["std_msgs/msg/Header"]
    st = _stamp(ts, t, ros1)
    return H(seq=0, stamp=st, frame_id=frame) if ros1 else H(stamp=st, frame_id=frame)


def _quat(ts, R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return ts.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _pose_msg(ts, T):
    P = ts.types["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3])
    return ts.types["geometry_msgs/msg/Pose"](position=P, orientation=_quat(ts, T[:3, :3]))


def _cov(n: int):
    return np.zeros(n, dtype=np.float64)


def _messages(ts, rec, left, right, ros1: bool, truth: str, compressed: bool):
    """``(topic, msgtype, t_ns, message)`` of the whole bag."""
    h, w = left[0].shape
    fx, fy, cx, cy = rec.rig.fx / 2, rec.rig.fy / 2, rec.rig.cx / 2, rec.rig.cy / 2
    T = ts.types
    out = []
    for side, tx in (("left", 0.0), ("right", -fx * rec.rig.baseline_m)):
        P = np.array([fx, 0, cx, tx, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
        k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
        names = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
        mats = dict(zip(names, (np.zeros(5), k, np.eye(3).ravel(), P), strict=True))
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                    do_rectify=False)  # fmt: skip
        info = T["sensor_msgs/msg/CameraInfo"](
            header=_header(ts, T0, side, ros1), height=h, width=w, distortion_model="plumb_bob",
            binning_x=0, binning_y=0, roi=roi, **mats,
        )  # fmt: skip
        out.append((f"/{side}/camera_info", "sensor_msgs/msg/CameraInfo", T0, info))
    geo = local_to_geodetic(rec.world_T_vehicle[:, :3, 3], ORIGIN)
    for k in range(N):
        t = T0 + 0.1 * k
        for side, img, dt in (("left", left[k], 0.0), ("right", right[k], 0.0013)):
            hd = _header(ts, t + dt, side, ros1)
            if compressed:
                data = np.frombuffer(cv2.imencode(".png", img)[1].tobytes(), np.uint8)
                msg = T["sensor_msgs/msg/CompressedImage"](header=hd, format="png", data=data)
                typ = "sensor_msgs/msg/CompressedImage"
            else:
                msg = T["sensor_msgs/msg/Image"](
                    header=hd, height=h, width=w, encoding="mono8", is_bigendian=0, step=w,
                    data=img.ravel(),
                )  # fmt: skip
                typ = "sensor_msgs/msg/Image"
            out.append((f"/{side}/image_rect", typ, t + dt, msg))
        Tv = rec.world_T_vehicle[k]
        if truth == "pose":
            msg = T["geometry_msgs/msg/PoseStamped"](header=_header(ts, t, "map", ros1),
                                                     pose=_pose_msg(ts, Tv))  # fmt: skip
            out.append(("/truth", "geometry_msgs/msg/PoseStamped", t, msg))
        else:
            tr = T["geometry_msgs/msg/Vector3"](x=Tv[0, 3], y=Tv[1, 3], z=Tv[2, 3])
            tf = T["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, t, "map", ros1), child_frame_id="base_link",
                transform=T["geometry_msgs/msg/Transform"](translation=tr,
                                                           rotation=_quat(ts, Tv[:3, :3])),
            )  # fmt: skip
            out.append(("/tf", "tf2_msgs/msg/TFMessage", t, T["tf2_msgs/msg/TFMessage"](
                transforms=[tf])))  # fmt: skip
        status = T["sensor_msgs/msg/NavSatStatus"](status=0 if k != 2 else -1, service=1)
        cov = np.zeros(9)
        cov[0] = cov[4] = 0.25
        fix = T["sensor_msgs/msg/NavSatFix"](
            header=_header(ts, t + 0.02, "gps", ros1), status=status, latitude=geo[k, 0],
            longitude=geo[k, 1], altitude=geo[k, 2], position_covariance=cov,
            position_covariance_type=2,
        )  # fmt: skip
        out.append(("/fix", "sensor_msgs/msg/NavSatFix", t + 0.02, fix))
        V3 = T["geometry_msgs/msg/Vector3"]
        tw = T["geometry_msgs/msg/Twist"](linear=V3(x=10.0 + k, y=0.0, z=0.0),
                                          angular=V3(x=0.0, y=0.0, z=0.01 * k))  # fmt: skip
        odo = T["nav_msgs/msg/Odometry"](
            header=_header(ts, t, "odom", ros1), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose_msg(ts, np.eye(4)),
                                                           covariance=_cov(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=_cov(36)),
        )  # fmt: skip
        out.append(("/odom", "nav_msgs/msg/Odometry", t, odo))
        imu = T["sensor_msgs/msg/Imu"](
            header=_header(ts, t + 0.004, "imu", ros1), orientation=_quat(ts, Tv[:3, :3]),
            orientation_covariance=_cov(9), angular_velocity=V3(x=0.0, y=0.0, z=0.02 * k),
            angular_velocity_covariance=_cov(9), linear_acceleration=V3(x=0.0, y=0.0, z=9.8),
            linear_acceleration_covariance=_cov(9),
        )  # fmt: skip
        out.append(("/imu", "sensor_msgs/msg/Imu", t + 0.004, imu))
    out.sort(key=lambda m: m[2])
    return out


def write_bag(path: Path, kind: str, kitti, truth: str = "pose", compressed: bool = False):
    rec, left, right = kitti
    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    msgs = _messages(ts, rec, left, right, ros1, truth, compressed)
    if ros1:
        w = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        w = Writer2(path, version=9, storage_plugin=plugin)
    w.open()
    conns = {}
    for topic, typ, _, _ in msgs:
        if topic not in conns:
            conns[topic] = w.add_connection(topic, typ, typestore=ts)
    for topic, typ, t, msg in msgs:
        raw = ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ)
        w.write(conns[topic], int(round(t * 1e9)), raw)
    w.close()
    return path


def _args(bag: Path, out: Path, rec, *extra: str) -> list[str]:
    vtc = ",".join(repr(float(v)) for v in rec.rig.vehicle_T_camera.ravel())
    return [
        "import-bag", str(bag), "--out", str(out),
        "--left-image", "/left/image_rect", "--right-image", "/right/image_rect",
        "--left-info", "/left/camera_info", "--right-info", "/right/camera_info",
        "--vehicle-T-camera", vtc, "--gnss", "/fix", "--odometry", "/odom",
        "--geodetic-origin", ",".join(map(str, ORIGIN)), *extra,
    ]  # fmt: skip


def _check_round_trip(log: Path, kitti, imu: bool = False) -> None:
    rec, left, right = kitti
    got = read_native(log)
    assert len(got.frames) == N
    for k in range(N):
        f = got.frames[k]
        assert np.array_equal(cv2.imread(str(f.left), cv2.IMREAD_UNCHANGED), left[k])
        assert np.array_equal(cv2.imread(str(f.right), cv2.IMREAD_UNCHANGED), right[k])
    np.testing.assert_allclose(got.world_T_vehicle, rec.world_T_vehicle, atol=1e-9)
    np.testing.assert_allclose(got.t_s, 0.1 * np.arange(N), atol=1e-6)
    assert got.rig.width == left[0].shape[1] and got.rig.height == left[0].shape[0]
    assert got.rig.fx == pytest.approx(rec.rig.fx / 2)
    assert got.rig.fy == pytest.approx(rec.rig.fy / 2)
    assert got.rig.cx == pytest.approx(rec.rig.cx / 2)
    assert got.rig.baseline_m == pytest.approx(rec.rig.baseline_m)
    np.testing.assert_allclose(got.rig.vehicle_T_camera, rec.rig.vehicle_T_camera, atol=1e-12)
    # GNSS: WGS-84 fixes back in the local frame; frame 2 had no fix
    assert got.gnss is not None and got.geodetic_origin == ORIGIN
    assert got.gnss.valid.tolist() == [True, True, False, True, True]
    ok = got.gnss.valid
    np.testing.assert_allclose(got.gnss.position_m[ok], rec.world_T_vehicle[ok, :3, 3], atol=1e-6)
    assert np.allclose(got.gnss.sigma_m[ok], 0.5)
    assert got.odometry is not None
    np.testing.assert_allclose(got.odometry[:, 0], 10.0 + np.arange(N))
    if not imu:
        np.testing.assert_allclose(got.odometry[:, 1], 0.01 * np.arange(N))
        assert np.all(got.gnss.rpy_rad == 0.0)
        return
    # with --imu: the yaw rate is the IMU's, interpolated at the frame stamps (4 ms before
    # the IMU's; frame 0, before the first IMU message, holds it), the GNSS attitude its
    # orientation
    want_rate = np.maximum(0.02 * np.arange(N) - 0.02 * 0.04, 0.0)
    np.testing.assert_allclose(got.odometry[:, 1], want_rate, atol=1e-6)
    want = matrix_to_xyzrpy(rec.world_T_vehicle[ok])[:, 3:]
    np.testing.assert_allclose(got.gnss.rpy_rad[ok], want, atol=1e-9)


@pytest.mark.parametrize(
    ("kind", "name", "truth", "compressed", "imu"),
    [("ros1", "drive.bag", "pose", False, False), ("ros2", "drive_ros2", "tf", True, True),
     ("mcap", "drive_mcap", "pose", True, False)],
)  # fmt: skip
def test_import_round_trip(tmp_path, kitti, capsys, kind, name, truth, compressed, imu):
    bag = write_bag(tmp_path / name, kind, kitti, truth=truth, compressed=compressed)
    extra = ["--truth", "/tf", "--truth-frames", "map,base_link"] if truth == "tf" else [
        "--truth", "/truth"]  # fmt: skip
    if imu:
        extra += ["--imu", "/imu"]
    assert main(_args(bag, tmp_path / "log", kitti[0], *extra)) == 0
    assert "5 frames" in capsys.readouterr().out
    _check_round_trip(tmp_path / "log", kitti, imu=imu)


def test_missing_topic_lists_the_bags_topics(tmp_path, kitti, capsys):
    bag = write_bag(tmp_path / "drive.bag", "ros1", kitti)
    args = _args(bag, tmp_path / "log", kitti[0], "--truth", "/ground_truth")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--truth topic '/ground_truth' is not in the bag" in err
    assert "/left/image_rect (sensor_msgs/msg/Image)" in err and "drive.bag" in err
    assert not (tmp_path / "log").exists()


def test_wrong_message_type_is_named(tmp_path, kitti, capsys):
    bag = write_bag(tmp_path / "drive.bag", "ros1", kitti)
    args = _args(bag, tmp_path / "log", kitti[0], "--truth", "/fix")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--truth topic '/fix' is sensor_msgs/msg/NavSatFix; expected" in err


def test_unpaired_images_beyond_the_tolerance_are_dropped(tmp_path, kitti, capsys):
    bag = write_bag(tmp_path / "drive.bag", "ros1", kitti)
    # the right images are 1.3 ms late: a 1 ms tolerance pairs none
    args = _args(bag, tmp_path / "log", kitti[0], "--truth", "/truth", "--pair-tolerance", "0.001")
    assert main(args) == 2
    assert "0 stereo pair(s)" in capsys.readouterr().err


def test_imported_log_runs_as_an_episode(tmp_path, kitti, capsys):
    bag = write_bag(tmp_path / "drive.bag", "ros1", kitti)
    log = tmp_path / "log"
    assert main(_args(bag, log, kitti[0], "--truth", "/truth")) == 0
    scn = tmp_path / "imported.toml"
    scn.write_text(
        'name = "imported"\ndescription = "an imported bag"\nrate_hz = 10.0\n'
        "episode_frames = 0\ndivergence_m = 10.0\n"
        '[world]\nkind = "log"\n'
        '[log]\nformat = "native"\npath = "log"\ngnss = "recorded"\n'
        '[map]\nkind = "stereo"\nvoxel_m = 0.5\nmapping_stride = 1\nmax_range_m = 30.0\n'
        '[stereo]\nmode = "sgbm"\nnum_disparities = 48\nblock_size = 5\n'
        '[cost]\nbackend = "pyrender"\ndownsample = 8\npoint_size_px = 1.0\n'
        '[tracker]\noptimizer = "mpml"\nbootstrap_frames = 2\nbudget = 10\n'
        "max_speed_mps = 15.0\n"
    )
    capsys.readouterr()
    assert main(["episode", "--scenario", str(scn), "--optimizer", "mpml", "--json"]) == 0
    import json

    d = json.loads(capsys.readouterr().out)
    # every frame played; the frame without a fix (frame 2) is the one outage frame
    assert d["frames_played"] == N and d["frames_gnss"] == N - 1 and d["frames_outage"] == 1
    assert np.isfinite(d["mean_translation_m"]) and not d["diverged"]


def test_missing_rosbags_says_how_to_install(tmp_path, kitti, capsys, monkeypatch):
    bag = write_bag(tmp_path / "drive.bag", "ros1", kitti)
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # import fails
    assert main(_args(bag, tmp_path / "log", kitti[0], "--truth", "/truth")) == 2
    err = capsys.readouterr().err
    assert "needs the rosbags package" in err and "pip install 'stereoloc-gym[bag]'" in err
