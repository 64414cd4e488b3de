"""ROS messages of a bag as numbers: images, camera intrinsics, fixes, twists, poses.

Pure functions over deserialized ``rosbags`` messages (ROS 1 and ROS 2 spell some
fields differently: ``CameraInfo.P`` / ``.p``; both are read). Every error is a
:class:`~stereoloc_gym.recordings.types.RecordingError` whose message the caller
prefixes with the bag, the topic and the message.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stereoloc_gym.recordings.types import RecordingError

#: Message types accepted for each role (ROS 2 names; ROS 1 bags read the same).
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
GNSS_TYPES = ("sensor_msgs/msg/NavSatFix",)
IMU_TYPES = ("sensor_msgs/msg/Imu",)
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry",)
TRUTH_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage")

_CHANNELS = {"mono8": 1, "8UC1": 1, "rgb8": 3, "bgr8": 3, "8UC3": 3, "rgba8": 4, "bgra8": 4}

__all__ = [
    "GNSS_TYPES",
    "IMAGE_TYPES",
    "IMU_TYPES",
    "INFO_TYPES",
    "ODOMETRY_TYPES",
    "TRUTH_TYPES",
    "Intrinsics",
    "decode_image",
    "fix_values",
    "intrinsics",
    "pose_matrix",
    "stamp_s",
]


def stamp_s(msg: Any) -> float:
    """The ``header.stamp`` of a message, seconds."""
    st = msg.header.stamp
    return float(st.sec) + 1e-9 * float(st.nanosec)


def decode_image(msg: Any, msgtype: str) -> NDArray[np.uint8]:
    """An ``Image`` or ``CompressedImage`` as ``(H, W)`` grey or ``(H, W, 3)`` RGB uint8.

    Raises:
        RecordingError: an encoding other than 8-bit mono/RGB/BGR(A), a short buffer,
            or compressed bytes that do not decode.
    """
    if msgtype.endswith("CompressedImage"):
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise RecordingError(f"compressed image (format {msg.format!r}) does not decode")
        if img.dtype != np.uint8:
            raise RecordingError(f"compressed image is {img.dtype}; 8-bit images only")
        if img.ndim == 3 and img.shape[2] == 4:
            return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
        if img.ndim == 3:
            return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        return img
    enc = str(msg.encoding)
    if enc not in _CHANNELS:
        known = ", ".join(_CHANNELS)
        raise RecordingError(f"image encoding {enc!r} is not supported (8-bit only: {known})")
    ch, h, w, step = _CHANNELS[enc], int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * ch or data.size < h * step:
        raise RecordingError(
            f"image {w}x{h} {enc}: {data.size} bytes with step {step}, expected {h} rows of "
            f">= {w * ch} bytes"
        )
    a = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if ch == 1:
        return np.ascontiguousarray(a[:, :, 0])
    a = a[:, :, :3]
    return np.ascontiguousarray(a[:, :, ::-1] if enc.startswith("bgr") else a)


@dataclass(frozen=True)
class Intrinsics:
    """A rectified camera from its ``CameraInfo``.

    Attributes:
        width, height: image size, pixels.
        P: ``(3, 4)`` projection matrix of the rectified image.
    """

    width: int
    height: int
    P: NDArray[np.float64]


def intrinsics(msg: Any) -> Intrinsics:
    """The size and ``P`` of a ``CameraInfo`` (ROS 1 ``P`` or ROS 2 ``p``).

    Raises:
        RecordingError: ``P`` is not 12 finite numbers, or its focal lengths are not
            positive.
    """
    P = np.asarray(getattr(msg, "p", None) if hasattr(msg, "p") else msg.P, dtype=np.float64)
    if P.size != 12 or not np.isfinite(P).all():
        raise RecordingError(f"CameraInfo P: expected 12 finite numbers, got {P.tolist()}")
    P = P.reshape(3, 4)
    for name, v in (("fx = P[0]", P[0, 0]), ("fy = P[5]", P[1, 1])):
        if not v > 0:
            raise RecordingError(f"CameraInfo {name} is {float(v)!r}; must be > 0")
    return Intrinsics(width=int(msg.width), height=int(msg.height), P=P)


def fix_values(msg: Any, sigma_m: float | None) -> tuple[bool, float, float, float, float]:
    """``(valid, lat_deg, lon_deg, alt_m, sigma_m)`` of a ``NavSatFix``.

    ``valid``: ``status.status >= 0`` (a fix). ``sigma_m``: the caller's value if given,
    else the root mean of the east and north variances of ``position_covariance``.

    Raises:
        RecordingError: a fix with an unknown covariance and no ``sigma_m`` given.
    """
    valid = int(msg.status.status) >= 0
    lat, lon, alt = float(msg.latitude), float(msg.longitude), float(msg.altitude)
    if sigma_m is None and valid:
        if int(msg.position_covariance_type) == 0:
            raise RecordingError(
                "NavSatFix has no covariance (position_covariance_type = 0): give the "
                "receiver's 1-sigma with --gnss-sigma"
            )
        c = np.asarray(msg.position_covariance, dtype=np.float64)
        sigma_m = float(np.sqrt(max(0.0, 0.5 * (c[0] + c[4]))))
    return valid, lat, lon, alt, float(sigma_m or 0.0)


def _pose(xyz: tuple[float, float, float], orientation: Any) -> NDArray[np.float64]:
    q = [orientation.x, orientation.y, orientation.z, orientation.w]
    if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
        raise RecordingError(f"orientation quaternion {q} is not a rotation")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = xyz
    if not np.isfinite(T).all():
        raise RecordingError(f"position {T[:3, 3].tolist()} is not finite")
    return T


def pose_matrix(msg: Any, msgtype: str) -> NDArray[np.float64]:
    """``(4, 4)`` pose of a ``PoseStamped`` or ``Odometry`` (``pose.pose``)."""
    if msgtype.endswith("Odometry"):
        pose = msg.pose.pose
    else:
        pose = msg.pose
    p = pose.position
    return _pose((p.x, p.y, p.z), pose.orientation)


def transform_matrix(tf: Any) -> NDArray[np.float64]:
    """``(4, 4)`` pose of a ``TransformStamped``."""
    t = tf.transform.translation
    return _pose((t.x, t.y, t.z), tf.transform.rotation)


def orientation_matrix(msg: Any) -> NDArray[np.float64]:
    """``(3, 3)`` rotation of an ``Imu``'s ``orientation``."""
    return _pose((0.0, 0.0, 0.0), msg.orientation)[:3, :3]
