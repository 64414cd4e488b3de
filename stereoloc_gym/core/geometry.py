"""Rigid-body geometry: SE(3) poses as 4x4 matrices, pose vectors, frame conventions.

Conventions (see DESIGN.md):

* Poses are ``(4, 4) float64`` homogeneous matrices named ``a_T_b``: they map points
  expressed in frame ``b`` into frame ``a``. Batches are ``(N, 4, 4)``.
* World: local metric ENU (x east, y north, z up). Vehicle: x forward, y left, z up.
* Camera: OpenCV (x right, y down, z forward). pyrender uses the OpenGL camera
  convention (x right, y up, z backward); :func:`opengl_T_opencv` is the only place
  where the two are converted.
* ``xyzrpy`` vectors are ``[x, y, z, roll, pitch, yaw]`` in metres and radians, with
  the rotation ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (intrinsic z-y'-x'').
* The paper's 7-dim "feature-space" vector is ``[e_x, e_y, e_z, theta, t_x, t_y, t_z]``:
  a unit rotation axis, the rotation angle in radians, and the translation in metres.

All functions are pure: they never modify their inputs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from stereoloc_gym.errors import InvalidValueError

FloatArray = NDArray[np.float64]


def _as_float(a: ArrayLike) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


def xyzrpy_to_matrix(xyzrpy: ArrayLike) -> FloatArray:
    """Build poses from ``[x, y, z, roll, pitch, yaw]`` vectors.

    Args:
        xyzrpy: ``(6,)`` or ``(N, 6)``; metres and radians.

    Returns:
        ``(4, 4)`` or ``(N, 4, 4)`` float64 poses.
    """
    v = _as_float(xyzrpy)
    single = v.ndim == 1
    v = np.atleast_2d(v)
    if v.shape[-1] != 6:
        raise InvalidValueError(f"xyzrpy must have 6 components, got shape {v.shape}")
    out = np.zeros((v.shape[0], 4, 4))
    out[:, :3, :3] = Rotation.from_euler("ZYX", v[:, [5, 4, 3]]).as_matrix()
    out[:, :3, 3] = v[:, :3]
    out[:, 3, 3] = 1.0
    return out[0] if single else out


def matrix_to_xyzrpy(T: ArrayLike) -> FloatArray:
    """Inverse of :func:`xyzrpy_to_matrix`.

    Args:
        T: ``(4, 4)`` or ``(N, 4, 4)`` poses.

    Returns:
        ``(6,)`` or ``(N, 6)`` ``[x, y, z, roll, pitch, yaw]``, angles in ``(-pi, pi]``.
    """
    M = _as_float(T)
    single = M.ndim == 2
    M = M.reshape(-1, 4, 4)
    ypr = Rotation.from_matrix(M[:, :3, :3]).as_euler("ZYX")
    out = np.concatenate([M[:, :3, 3], ypr[:, ::-1]], axis=1)
    return out[0] if single else out


def invert(T: ArrayLike) -> FloatArray:
    """Invert rigid transforms ``(…, 4, 4)`` exactly (transpose of the rotation)."""
    M = _as_float(T)
    R = M[..., :3, :3]
    t = M[..., :3, 3]
    out = np.zeros_like(M)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(a_T_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Map ``(M, 3)`` points from frame b to frame a with a ``(4, 4)`` pose."""
    T = _as_float(a_T_b)
    p = _as_float(points_b)
    return p @ T[:3, :3].T + T[:3, 3]


def opengl_T_opencv() -> FloatArray:
    """The fixed pose of an OpenCV camera frame in the OpenGL camera frame.

    OpenCV (x right, y down, z forward) to OpenGL (x right, y up, z backward) flips
    y and z. ``world_T_glcam = world_T_cvcam @ opengl_T_opencv()`` is what pyrender
    needs for a camera node. This is the only place the conventions meet.
    """
    return np.diag([1.0, -1.0, -1.0, 1.0])


def rotation_angle_deg(R_rel: ArrayLike) -> FloatArray:
    """Angle of rotation matrices ``(…, 3, 3)`` in degrees, robust near 0 and 180."""
    R = _as_float(R_rel)
    tr = np.trace(R, axis1=-2, axis2=-1)
    cos = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    # sin from the skew part keeps precision for tiny angles
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(w, axis=-1)
    return np.degrees(np.arctan2(sin, cos))


def matrix_to_feature7(T: ArrayLike) -> FloatArray:
    """The paper's 7-dim pose vector ``[e_x, e_y, e_z, theta, t_x, t_y, t_z]``.

    For a zero rotation the axis is taken as ``[0, 0, 1]`` (the vehicle's up axis),
    so the vector is continuous for the planar motions that dominate driving.

    Args:
        T: ``(4, 4)`` or ``(N, 4, 4)`` poses.

    Returns:
        ``(7,)`` or ``(N, 7)``: unit axis, angle in radians ``[0, pi]``, translation m.
    """
    M = _as_float(T)
    single = M.ndim == 2
    M = M.reshape(-1, 4, 4)
    rv = Rotation.from_matrix(M[:, :3, :3]).as_rotvec()
    theta = np.linalg.norm(rv, axis=1)
    axis = np.tile([0.0, 0.0, 1.0], (len(rv), 1))
    nz = theta > 1e-12
    axis[nz] = rv[nz] / theta[nz, None]
    out = np.concatenate([axis, theta[:, None], M[:, :3, 3]], axis=1)
    return out[0] if single else out


def feature7_to_matrix(x: ArrayLike) -> FloatArray:
    """Inverse of :func:`matrix_to_feature7`; the axis need not be unit length.

    Args:
        x: ``(7,)`` or ``(N, 7)``.

    Returns:
        ``(4, 4)`` or ``(N, 4, 4)`` poses.
    """
    v = _as_float(x)
    single = v.ndim == 1
    v = np.atleast_2d(v)
    if v.shape[-1] != 7:
        raise InvalidValueError(f"feature-space vector must have 7 components, got {v.shape}")
    n = np.linalg.norm(v[:, :3], axis=1, keepdims=True)
    axis = np.where(n > 1e-12, v[:, :3] / np.where(n > 1e-12, n, 1.0), [0.0, 0.0, 1.0])
    out = np.zeros((len(v), 4, 4))
    out[:, :3, :3] = Rotation.from_rotvec(axis * v[:, 3:4]).as_matrix()
    out[:, :3, 3] = v[:, 4:7]
    out[:, 3, 3] = 1.0
    return out[0] if single else out


def perturb(center_T: ArrayLike, delta: ArrayLike) -> FloatArray:
    """Apply local perturbations to a centre pose: ``center @ exp(delta)``.

    This is how a tracking task maps an optimizer's d-vector to a pose: the first
    three components are a translation in metres in the centre's frame, the last
    three a rotation vector in radians in the centre's frame.

    Args:
        center_T: ``(4, 4)`` centre pose.
        delta: ``(6,)`` or ``(N, 6)`` ``[dx, dy, dz, rx, ry, rz]``.

    Returns:
        ``(4, 4)`` or ``(N, 4, 4)`` perturbed poses.
    """
    C = _as_float(center_T)
    d = _as_float(delta)
    single = d.ndim == 1
    d = np.atleast_2d(d)
    D = np.zeros((len(d), 4, 4))
    D[:, :3, :3] = Rotation.from_rotvec(d[:, 3:6]).as_matrix()
    D[:, :3, 3] = d[:, :3]
    D[:, 3, 3] = 1.0
    out = C @ D
    return out[0] if single else out


def relative_delta(center_T: ArrayLike, T: ArrayLike) -> FloatArray:
    """Inverse of :func:`perturb`: the ``(…, 6)`` delta with ``center @ exp(delta) = T``."""
    C = _as_float(center_T)
    M = _as_float(T)
    single = M.ndim == 2
    M = M.reshape(-1, 4, 4)
    D = invert(C) @ M
    rv = Rotation.from_matrix(D[:, :3, :3]).as_rotvec()
    out = np.concatenate([D[:, :3, 3], rv], axis=1)
    return out[0] if single else out


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles in radians to ``[-pi, pi)``."""
    return (_as_float(a) + np.pi) % (2.0 * np.pi) - np.pi
