"""ROS 1 (``.bag``), ROS 2 (sqlite3 directory or ``.db3``) and MCAP recordings to a
native log (``stereoloc import-bag``).

What is read (topics named by :class:`BagTopics`):

* a rectified stereo pair: ``sensor_msgs/Image`` or ``CompressedImage`` on the left
  and right image topics, and their ``CameraInfo`` (the first message of each). The
  rig is the left ``P`` (``fx, fy, cx, cy``) and the baseline ``B`` from the right
  ``P[3] = -fx * B``; both ``P`` must share their intrinsics and the images their size.
  Left and right images are paired by the nearest ``header.stamp`` within
  ``pair_tolerance_s``; a left image without a partner is dropped (counted). A frame
  is a pair, timed by its left stamp;
* ground truth: ``geometry_msgs/PoseStamped``, ``nav_msgs/Odometry`` (``pose.pose``) or
  tf (``tf2_msgs/TFMessage``, the direct edge ``truth_tf = (parent, child)``), taken as
  ``world_T_vehicle`` (the child is the vehicle, x forward, y left, z up: REP 103's
  ``base_link``) and interpolated at each frame (linear position, slerp rotation).
  Frames before the first or after the last truth sample are dropped (counted); a gap
  of more than ``max_gap_s`` between truth samples around a frame is an error;
* GNSS (optional): ``sensor_msgs/NavSatFix``, the fix nearest each frame within half a
  frame interval (else that frame has no fix), written as latitude, longitude and
  altitude with the manifest's ``geodetic_origin`` (given, or the first valid fix);
  the reader turns them into the local ENU frame (pymap3d). The INS attitude is the
  ``Imu`` orientation when an IMU topic is given, else zeros (a note says so);
* odometry (optional): ``nav_msgs/Odometry`` ``twist.twist.linear.x`` (speed) and
  ``angular.z`` (yaw rate), interpolated at each frame; with an ``Imu`` topic its
  ``angular_velocity.z`` is the yaw rate. An IMU without odometry is refused (the
  native odometry channel needs the speed).

Every error is a :class:`~stereoloc_gym.recordings.types.RecordingError` naming the bag
and the topic (a missing topic lists the bag's topics and types); nothing is written
unless the whole import succeeds (:class:`~stereoloc_gym.recordings.native.NativeLogWriter`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from stereoloc_gym.core.geometry import matrix_to_xyzrpy
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import MissingDependencyError
from stereoloc_gym.recordings import bag_messages as bm
from stereoloc_gym.recordings.native import NativeLogWriter
from stereoloc_gym.recordings.types import RecordingError

INSTALL_HINT = "pip install 'stereoloc-gym[bag]'"

__all__ = ["BagImport", "BagTopics", "import_bag"]


@dataclass(frozen=True)
class BagTopics:
    """The topics of a bag to import (``None``: not recorded / not wanted).

    Attributes:
        left_image, right_image: rectified ``Image`` or ``CompressedImage`` topics.
        left_info, right_info: their ``CameraInfo`` topics.
        truth: ``PoseStamped``, ``Odometry`` or ``TFMessage`` topic of the ground truth.
        truth_tf: ``(parent, child)`` frame ids when ``truth`` is a tf topic.
        gnss: ``NavSatFix`` topic.
        imu: ``Imu`` topic (yaw rate; attitude of the GNSS rows).
        odometry: ``Odometry`` topic (speed and yaw rate).
    """

    left_image: str
    right_image: str
    left_info: str
    right_info: str
    truth: str
    truth_tf: tuple[str, str] | None = None
    gnss: str | None = None
    imu: str | None = None
    odometry: str | None = None


@dataclass(frozen=True)
class BagImport:
    """What :func:`import_bag` wrote.

    Attributes:
        path: the log directory.
        frames: frames written.
        unpaired: left images without a right partner within the tolerance.
        outside_truth: pairs before the first or after the last truth sample.
        notes: the notes written to the manifest.
    """

    path: Path
    frames: int
    unpaired: int
    outside_truth: int
    notes: tuple[str, ...] = field(default=())


def _open_reader(bag: Path) -> Any:
    try:
        from rosbags.highlevel import AnyReader
    except ImportError as exc:
        raise MissingDependencyError(
            f"stereoloc import-bag needs the rosbags package ({exc}); install it with "
            f"{INSTALL_HINT}"
        ) from None
    if not bag.exists():
        raise RecordingError(f"{bag}: no such bag (a ROS 1 .bag file, a ROS 2 directory, "
                             "a .db3 or an .mcap file)")  # fmt: skip
    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as exc:  # rosbags raises its own errors and OSError on bad files
        raise RecordingError(f"{bag}: not a readable ROS bag: {exc}") from None
    return reader


def _check_topics(bag: Path, reader: Any, topics: BagTopics) -> dict[str, str]:
    """``{topic: msgtype}`` of the wanted topics, each present with an accepted type."""
    have = {name: info.msgtype for name, info in reader.topics.items()}
    listing = ", ".join(f"{n} ({t})" for n, t in sorted(have.items())) or "none"
    roles = (
        ("--left-image", topics.left_image, bm.IMAGE_TYPES),
        ("--right-image", topics.right_image, bm.IMAGE_TYPES),
        ("--left-info", topics.left_info, bm.INFO_TYPES),
        ("--right-info", topics.right_info, bm.INFO_TYPES),
        ("--truth", topics.truth, bm.TRUTH_TYPES),
        ("--gnss", topics.gnss, bm.GNSS_TYPES),
        ("--imu", topics.imu, bm.IMU_TYPES),
        ("--odometry", topics.odometry, bm.ODOMETRY_TYPES),
    )
    out = {}
    for flag, name, types in roles:
        if name is None:
            continue
        if name not in have:
            raise RecordingError(f"{bag}: {flag} topic {name!r} is not in the bag; its "
                                 f"topics: {listing}")  # fmt: skip
        if have[name] not in types:
            raise RecordingError(f"{bag}: {flag} topic {name!r} is {have[name]}; expected "
                                 f"{' or '.join(types)}")  # fmt: skip
        out[name] = have[name]
    if out[topics.truth].endswith("TFMessage") and topics.truth_tf is None:
        raise RecordingError(f"{bag}: --truth topic {topics.truth!r} is tf: name the edge "
                             "with --truth-frames PARENT,CHILD")  # fmt: skip
    if topics.imu is not None and topics.odometry is None:
        raise RecordingError(f"{bag}: --imu needs --odometry too (the native odometry "
                             "channel is speed and yaw rate; an IMU gives no speed)")  # fmt: skip
    return out


def _messages(reader: Any, names: list[str]) -> Iterator[tuple[str, str, int, Any]]:
    """``(topic, msgtype, index on its topic, message)`` in bag order."""
    conns = [c for c in reader.connections if c.topic in names]
    seen: dict[str, int] = {}
    for conn, _t, raw in reader.messages(connections=conns):
        k = seen.get(conn.topic, 0)
        seen[conn.topic] = k + 1
        yield conn.topic, conn.msgtype, k, reader.deserialize(raw, conn.msgtype)


def _where(bag: Path, topic: str, k: int) -> str:
    return f"{bag}: topic {topic!r}, message {k}"


def _pair(
    left: NDArray[np.float64], right: NDArray[np.float64], tol: float
) -> list[tuple[int, int]]:
    """``(left index, right index)`` pairs: the nearest right stamp within ``tol``,
    each right image used once."""
    order = np.argsort(right)
    rs = right[order]
    used: set[int] = set()
    out = []
    for i, t in enumerate(left):
        j = int(np.searchsorted(rs, t))
        cands = [c for c in (j - 1, j) if 0 <= c < len(rs) and int(order[c]) not in used]
        if not cands:
            continue
        c = min(cands, key=lambda c: abs(rs[c] - t))
        if abs(rs[c] - t) <= tol:
            used.add(int(order[c]))
            out.append((i, int(order[c])))
    return out


def _interp_poses(t: NDArray[np.float64], ts: NDArray[np.float64], T: NDArray[np.float64],
                  max_gap_s: float, where: str) -> NDArray[np.float64]:  # fmt: skip
    """``(len(t), 4, 4)`` poses at ``t`` (inside ``ts``'s span) from samples ``T``."""
    order = np.argsort(ts)
    ts, T = ts[order], T[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])
    ts, T = ts[keep], T[keep]
    j = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
    gap = ts[j] - ts[j - 1]
    if (gap > max_gap_s).any():
        k = int(np.flatnonzero(gap > max_gap_s)[0])
        raise RecordingError(f"{where}: no ground truth for {gap[k]:.3g} s around the frame "
                             f"at {t[k]:.6f} s (more than {max_gap_s:g} s)")  # fmt: skip
    out = np.tile(np.eye(4), (len(t), 1, 1))
    if len(ts) == 1:
        out[:] = T[0]
        return out
    rot = Slerp(ts, Rotation.from_matrix(T[:, :3, :3]))(t)
    out[:, :3, :3] = rot.as_matrix()
    for a in range(3):
        out[:, a, 3] = np.interp(t, ts, T[:, a, 3])
    return out


@dataclass
class _Collected:
    left_t: list[float] = field(default_factory=list)
    right_t: list[float] = field(default_factory=list)
    info: dict[str, bm.Intrinsics] = field(default_factory=dict)
    truth_t: list[float] = field(default_factory=list)
    truth: list[NDArray[np.float64]] = field(default_factory=list)
    fixes: list[tuple[float, bool, float, float, float, float]] = field(default_factory=list)
    imu: list[tuple[float, float, NDArray[np.float64]]] = field(default_factory=list)
    odo: list[tuple[float, float, float]] = field(default_factory=list)


def _collect(bag: Path, reader: Any, topics: BagTopics, types: dict[str, str],
             gnss_sigma_m: float | None) -> _Collected:  # fmt: skip
    """Everything but the image pixels (first pass)."""
    c = _Collected()
    for topic, mt, k, msg in _messages(reader, list(types)):
        try:
            if topic == topics.left_image:
                c.left_t.append(bm.stamp_s(msg))
            elif topic == topics.right_image:
                c.right_t.append(bm.stamp_s(msg))
            elif topic in (topics.left_info, topics.right_info) and topic not in c.info:
                c.info[topic] = bm.intrinsics(msg)
            if topic == topics.truth:
                if mt.endswith("TFMessage"):
                    assert topics.truth_tf is not None
                    parent, child = topics.truth_tf
                    for tf in msg.transforms:
                        if tf.header.frame_id == parent and tf.child_frame_id == child:
                            c.truth_t.append(bm.stamp_s(tf))
                            c.truth.append(bm.transform_matrix(tf))
                else:
                    c.truth_t.append(bm.stamp_s(msg))
                    c.truth.append(bm.pose_matrix(msg, mt))
            if topic == topics.gnss:
                c.fixes.append((bm.stamp_s(msg), *bm.fix_values(msg, gnss_sigma_m)))
            if topic == topics.imu:
                w = float(msg.angular_velocity.z)
                c.imu.append((bm.stamp_s(msg), w, bm.orientation_matrix(msg)))
            if topic == topics.odometry:
                tw = msg.twist.twist
                c.odo.append((bm.stamp_s(msg), float(tw.linear.x), float(tw.angular.z)))
        except RecordingError as exc:
            raise RecordingError(f"{_where(bag, topic, k)}: {exc}") from None
    for flag, name, got in (("--left-image", topics.left_image, c.left_t),
                            ("--right-image", topics.right_image, c.right_t),
                            ("--truth", topics.truth, c.truth_t)):  # fmt: skip
        if not got:
            extra = f" for the tf edge {topics.truth_tf}" if flag == "--truth" else ""
            raise RecordingError(f"{bag}: {flag} topic {name!r} has no messages{extra}")
    for flag, name in (("--left-info", topics.left_info), ("--right-info", topics.right_info)):
        if name not in c.info:
            raise RecordingError(f"{bag}: {flag} topic {name!r} has no messages")
    return c


def _rig(bag: Path, topics: BagTopics, c: _Collected, vehicle_T_camera: NDArray[np.float64],
         max_depth_m: float, camera_height_m: float) -> StereoRig:  # fmt: skip
    L, R = c.info[topics.left_info], c.info[topics.right_info]
    for i, name in ((0, "fx"), (5, "fy"), (2, "cx"), (6, "cy")):
        if not np.isclose(L.P.flat[i], R.P.flat[i], rtol=1e-6, atol=1e-6):
            raise RecordingError(
                f"{bag}: CameraInfo {name} differs between {topics.left_info!r} "
                f"({L.P.flat[i]!r}) and {topics.right_info!r} ({R.P.flat[i]!r}): not a "
                "rectified pair"
            )
    if (L.width, L.height) != (R.width, R.height):
        raise RecordingError(f"{bag}: left and right CameraInfo sizes differ")
    baseline = -R.P[0, 3] / R.P[0, 0]
    if not baseline > 0:
        raise RecordingError(
            f"{bag}: topic {topics.right_info!r}: P[3] = {R.P[0, 3]!r} gives the baseline "
            f"{baseline!r} m; expected P[3] = -fx * B with B > 0 (the right camera)"
        )
    return StereoRig(
        width=L.width, height=L.height, fx=float(L.P[0, 0]), fy=float(L.P[1, 1]),
        cx=float(L.P[0, 2]), cy=float(L.P[1, 2]), baseline_m=float(baseline),
        vehicle_T_camera=np.asarray(vehicle_T_camera, dtype=np.float64),
        max_depth_m=max_depth_m, camera_height_m=camera_height_m,
    )  # fmt: skip


def _nearest(ts: NDArray[np.float64], t: float, tol: float) -> int | None:
    if len(ts) == 0:
        return None
    j = int(np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)) if len(ts) > 1 else 0
    best = min((c for c in (j - 1, j) if 0 <= c < len(ts)), key=lambda c: abs(ts[c] - t))
    return best if abs(ts[best] - t) <= tol else None


def import_bag(
    bag: str | Path,
    out_dir: str | Path,
    topics: BagTopics,
    *,
    vehicle_T_camera: NDArray[np.float64],
    pair_tolerance_s: float = 0.005,
    max_gap_s: float = 1.0,
    geodetic_origin: tuple[float, float, float] | None = None,
    gnss_sigma_m: float | None = None,
    max_depth_m: float = 80.0,
    camera_height_m: float = 1.6,
    name: str | None = None,
    overwrite: bool = False,
) -> BagImport:
    """Convert a ROS bag into a native log (see the module docstring).

    Args:
        bag: a ROS 1 ``.bag`` file, a ROS 2 bag directory, a ``.db3`` or ``.mcap`` file.
        out_dir: the log directory to create.
        topics: the topics to read.
        vehicle_T_camera: ``(4, 4)`` pose of the left camera's optical frame (OpenCV
            axes) in the vehicle frame of the ground truth.
        pair_tolerance_s: left/right stamps further apart are not a pair, s.
        max_gap_s: longest gap between ground-truth samples to interpolate over, s.
        geodetic_origin: ``(lat_deg, lon_deg, alt_m)`` of the world frame (default:
            the first valid fix); needed to place GNSS in the world frame.
        gnss_sigma_m: the receiver's horizontal 1-sigma, m (default: from each fix's
            covariance).
        max_depth_m, camera_height_m: rig settings written to the manifest.
        name: the log's name (default: the directory name).
        overwrite: replace an existing ``out_dir``.

    Returns:
        A :class:`BagImport`.

    Raises:
        RecordingError: naming the bag, topic and message at fault.
        MissingDependencyError: ``rosbags`` is not installed.
    """
    bag = Path(bag)
    reader = _open_reader(bag)
    try:
        types = _check_topics(bag, reader, topics)
        c = _collect(bag, reader, topics, types, gnss_sigma_m)
        rig = _rig(bag, topics, c, vehicle_T_camera, max_depth_m, camera_height_m)
        left_t, right_t = np.asarray(c.left_t), np.asarray(c.right_t)
        pairs = _pair(left_t, right_t, pair_tolerance_s)
        truth_t = np.asarray(c.truth_t)
        inside = [(i, j) for i, j in pairs if truth_t.min() <= left_t[i] <= truth_t.max()]
        inside.sort(key=lambda p: left_t[p[0]])
        if len(inside) < 2:
            raise RecordingError(
                f"{bag}: {len(inside)} stereo pair(s) within the ground truth's time span "
                f"({len(pairs)} pairs of {len(left_t)} left images within "
                f"{pair_tolerance_s:g} s): a log needs at least 2 frames"
            )
        t = left_t[[i for i, _ in inside]]
        if np.any(np.diff(t) <= 0):
            raise RecordingError(f"{bag}: topic {topics.left_image!r}: repeated header stamps")
        poses = _interp_poses(t, truth_t, np.stack(c.truth), max_gap_s,
                              f"{bag}: --truth topic {topics.truth!r}")  # fmt: skip
        dt = float(np.median(np.diff(t)))
        notes = [f"imported from {bag.name}: {len(t)} stereo pairs of {topics.left_image} "
                 f"and {topics.right_image}, ground truth {topics.truth}"]  # fmt: skip
        gnss_rows, origin = _gnss_rows(bag, topics, c, t, dt, geodetic_origin, notes)
        odo_rows = _odometry_rows(bag, topics, c, t, max_gap_s)
        wanted = {topics.left_image: {i: k for k, (i, _) in enumerate(inside)},
                  topics.right_image: {j: k for k, (_, j) in enumerate(inside)}}  # fmt: skip
        with NativeLogWriter(
            out_dir, rig, 1.0 / dt, name=name, overwrite=overwrite,
            geodetic_origin=origin, gnss_geodetic=gnss_rows is not None, notes=notes,
        ) as w:  # fmt: skip
            pending: dict[int, dict[str, NDArray[np.uint8]]] = {}
            nxt = 0
            img_topics = [topics.left_image, topics.right_image]
            for topic, mt, k, msg in _messages(reader, img_topics):
                frame = wanted[topic].get(k)
                if frame is None:
                    continue
                try:
                    img = bm.decode_image(msg, mt)
                except RecordingError as exc:
                    raise RecordingError(f"{_where(bag, topic, k)}: {exc}") from None
                if img.shape[:2] != (rig.height, rig.width):
                    raise RecordingError(
                        f"{_where(bag, topic, k)}: image is {img.shape[1]}x{img.shape[0]}, "
                        f"the CameraInfo says {rig.width}x{rig.height}"
                    )
                side = "left" if topic == topics.left_image else "right"
                pending.setdefault(frame, {})[side] = img
                while len(pending.get(nxt, {})) == 2:
                    pair = pending.pop(nxt)
                    w.add_frame(
                        float(t[nxt] - t[0]), poses[nxt], pair["left"], right=pair["right"],
                        gnss=gnss_rows[nxt] if gnss_rows is not None else None,
                        odometry=odo_rows[nxt] if odo_rows is not None else None,
                    )  # fmt: skip
                    nxt += 1
            if nxt != len(t):  # the second pass must see the images the first one did
                raise RecordingError(
                    f"{bag}: frame {nxt} of {len(t)}: its images were not found again on "
                    f"{topics.left_image!r} / {topics.right_image!r}"
                )
    finally:
        reader.close()
    return BagImport(
        path=Path(out_dir), frames=len(t), unpaired=len(left_t) - len(pairs),
        outside_truth=len(pairs) - len(inside), notes=tuple(notes),
    )  # fmt: skip


def _gnss_rows(
    bag: Path, topics: BagTopics, c: _Collected, t: NDArray[np.float64], dt: float,
    origin: tuple[float, float, float] | None, notes: list[str],
) -> tuple[list[Any] | None, tuple[float, float, float] | None]:  # fmt: skip
    """Per-frame ``(valid, (lat, lon, alt), rpy, sigma)`` and the geodetic origin."""
    if topics.gnss is None:
        return None, origin
    if not c.fixes:
        raise RecordingError(f"{bag}: --gnss topic {topics.gnss!r} has no messages")
    fx = sorted(c.fixes)
    ft = np.asarray([f[0] for f in fx])
    if origin is None:
        first = next((f for f in fx if f[1]), None)
        if first is None:
            raise RecordingError(f"{bag}: --gnss topic {topics.gnss!r} has no valid fix")
        origin = (first[2], first[3], first[4])
        notes.append("geodetic_origin: the first valid fix of " + topics.gnss)
    imu_t = np.asarray([m[0] for m in c.imu])
    if topics.imu is None:
        notes.append("GNSS attitude unknown (no IMU topic): roll, pitch, yaw written as 0")
    rows = []
    for k, tk in enumerate(t):
        j = _nearest(ft, float(tk), 0.5 * dt)
        if j is None or not fx[j][1]:
            rows.append((False, np.zeros(3), np.zeros(3), 0.0))
            continue
        rpy = np.zeros(3)
        i = _nearest(imu_t, float(tk), 0.5 * dt) if topics.imu is not None else None
        if topics.imu is not None:
            if i is None:
                raise RecordingError(f"{bag}: --imu topic {topics.imu!r}: no message within "
                                     f"{0.5 * dt:.3g} s of frame {k}")  # fmt: skip
            T = np.eye(4)
            T[:3, :3] = c.imu[i][2]
            rpy = matrix_to_xyzrpy(T)[3:]
        rows.append((True, np.asarray(fx[j][2:5]), rpy, float(fx[j][5])))
    return rows, origin


def _odometry_rows(
    bag: Path, topics: BagTopics, c: _Collected, t: NDArray[np.float64], max_gap_s: float
) -> list[tuple[float, float]] | None:
    if topics.odometry is None:
        return None
    if not c.odo:
        raise RecordingError(f"{bag}: --odometry topic {topics.odometry!r} has no messages")
    o = np.asarray(sorted(c.odo))
    speed = _interp_checked(t, o[:, 0], o[:, 1], max_gap_s, f"{bag}: --odometry topic "
                            f"{topics.odometry!r}")  # fmt: skip
    yaw = _interp_checked(t, o[:, 0], o[:, 2], max_gap_s, "")
    if topics.imu is not None:
        m = np.asarray(sorted((a, b) for a, b, _ in c.imu))
        yaw = _interp_checked(t, m[:, 0], m[:, 1], max_gap_s, f"{bag}: --imu topic "
                              f"{topics.imu!r}")  # fmt: skip
    return [(float(a), float(b)) for a, b in zip(speed, yaw, strict=True)]


def _interp_checked(t: NDArray[np.float64], ts: NDArray[np.float64], v: NDArray[np.float64],
                    max_gap_s: float, where: str) -> NDArray[np.float64]:  # fmt: skip
    j = np.clip(np.searchsorted(ts, t), 0, len(ts) - 1)
    near = np.minimum(np.abs(ts[j] - t), np.abs(ts[np.maximum(j - 1, 0)] - t))
    if (near > max_gap_s).any():
        k = int(np.flatnonzero(near > max_gap_s)[0])
        raise RecordingError(f"{where}: no message within {max_gap_s:g} s of frame {k}")
    return np.interp(t, ts, v)
