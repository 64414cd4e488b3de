"""Pose helpers: round trips, the OpenCV/OpenGL conversion, purity."""

from __future__ import annotations

import numpy as np

from stereoloc_gym.core import geometry as g


def test_xyzrpy_round_trip_batched_equals_single():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(0, 50, (20, 3)), rng.uniform(-1.2, 1.2, (20, 3))], axis=1)
    T = g.xyzrpy_to_matrix(v)
    assert np.allclose(g.matrix_to_xyzrpy(T), v, atol=1e-12)
    for i in range(5):
        assert np.allclose(g.xyzrpy_to_matrix(v[i]), T[i], atol=1e-15)


def test_yaw_rotates_x_into_y():
    T = g.xyzrpy_to_matrix([0, 0, 0, 0, 0, np.pi / 2])
    assert np.allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0])


def test_invert_and_transform_points():
    T = g.xyzrpy_to_matrix([1, 2, 3, 0.1, -0.2, 0.3])
    assert np.allclose(g.invert(T) @ T, np.eye(4), atol=1e-12)
    p = np.array([[1.0, 0, 0], [0, 2.0, 1]])
    back = g.transform_points(g.invert(T), g.transform_points(T, p))
    assert np.allclose(back, p)


def test_feature7_round_trip_and_zero_rotation_axis():
    T = g.xyzrpy_to_matrix([1, 2, 3, 0.1, -0.2, 0.3])
    f = g.matrix_to_feature7(T)
    assert np.isclose(np.linalg.norm(f[:3]), 1.0)
    assert np.allclose(g.feature7_to_matrix(f), T, atol=1e-12)
    f0 = g.matrix_to_feature7(np.eye(4))
    assert np.allclose(f0, [0, 0, 1, 0, 0, 0, 0])


def test_perturb_relative_delta_inverse():
    C = g.xyzrpy_to_matrix([10, -5, 1.7, 0.01, 0.02, 2.0])
    d = np.array([[0.5, -0.2, 0.1, 0.01, -0.02, 0.05], [0, 0, 0, 0, 0, 0]])
    T = g.perturb(C, d)
    assert np.allclose(g.relative_delta(C, T), d, atol=1e-12)
    # forward translation in the centre frame moves along its heading
    Tf = g.perturb(C, [1.0, 0, 0, 0, 0, 0])
    assert np.allclose(Tf[:3, 3] - C[:3, 3], C[:3, 0])


def test_opengl_conversion_flips_y_and_z():
    M = g.opengl_T_opencv()
    assert np.allclose(M @ [0, 0, 1, 1], [0, 0, -1, 1])  # OpenCV forward is GL -z
    assert np.allclose(M @ M, np.eye(4))


def test_rotation_angle_small_and_large():
    for deg in (1e-4, 2.0, 90.0, 179.9):
        R = g.xyzrpy_to_matrix([0, 0, 0, 0, 0, np.radians(deg)])[:3, :3]
        assert np.isclose(g.rotation_angle_deg(R), deg, atol=1e-6)


def test_functions_do_not_mutate_inputs():
    T = g.xyzrpy_to_matrix([1, 2, 3, 0.1, 0.2, 0.3])
    keep = T.copy()
    g.invert(T)
    g.matrix_to_xyzrpy(T)
    g.matrix_to_feature7(T)
    g.perturb(T, np.zeros(6))
    assert np.array_equal(T, keep)
