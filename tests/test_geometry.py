"""Tests for camvla_suite.geometry: properties over random inputs plus edge cases (0, pi, bad input)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from camvla_suite import geometry
from camvla_suite.geometry import (
    R_MUJOCO_OPENCV,
    axis_angle_to_matrix,
    base_to_camera_action,
    bound_preserving_direction,
    camera_to_base_action,
    intrinsics_from_fovy,
    look_at,
    make_pose,
    matrix_to_axis_angle,
    matrix_to_quat_wxyz,
    mujoco_to_opencv_pose,
    mujoco_to_opencv_rotation,
    opencv_to_mujoco_pose,
    opencv_to_mujoco_rotation,
    pose_inverse,
    project_points,
    quat_wxyz_to_matrix,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    random_rotation,
    random_rotation_of_angle,
    rotation_angle,
    rotation_distance_deg,
    transform_points,
)

PROPERTY = settings(max_examples=150, deadline=None)
TOL = 1e-9  # float64 round trips: a few ulps of O(1) quantities, with margin

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


@st.composite
def unit_vectors(draw: st.DrawFn) -> np.ndarray:
    v = draw(vec3.filter(lambda v: np.linalg.norm(v) > 1e-3))
    return v / np.linalg.norm(v)


@st.composite
def rotvecs(draw: st.DrawFn, max_angle: float = np.pi - 1e-6) -> np.ndarray:
    return draw(unit_vectors()) * draw(st.floats(0.0, max_angle))


@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    return axis_angle_to_matrix(draw(rotvecs(np.pi)))


def random_rotvecs(rng: np.random.Generator, n: int, max_angle: float = np.pi - 1e-6) -> np.ndarray:
    axes = rng.standard_normal((n, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    return axes * rng.uniform(0.0, max_angle, (n, 1))


def assert_same_rotation(R1: np.ndarray, R2: np.ndarray, atol: float = TOL) -> None:
    np.testing.assert_allclose(R1, R2, rtol=0, atol=atol)


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# --------------------------------------------------------------------------------------------------
# Axis-angle
# --------------------------------------------------------------------------------------------------


@PROPERTY
@given(rotvecs())
def test_axis_angle_round_trip(omega: np.ndarray) -> None:
    np.testing.assert_allclose(matrix_to_axis_angle(axis_angle_to_matrix(omega)), omega, rtol=0, atol=TOL)


@PROPERTY
@given(rotvecs(4 * np.pi))
def test_axis_angle_matrix_is_rotation(omega: np.ndarray) -> None:
    R = axis_angle_to_matrix(omega)
    np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-150, 1e-12, 1e-8, 1e-4, 1e-3 * (1 - 1e-9), 1e-3 * (1 + 1e-9), 0.3])
def test_axis_angle_small_angles_relative_accuracy(angle: float) -> None:
    # Near 0 the round trip must keep relative precision (no cancellation), on both sides of the
    # Taylor-series switch at 1e-3, where a wrong or missing series term shows up above rounding.
    omega = np.array([0.2, -0.6, 0.3]) / 0.7 * angle
    R = axis_angle_to_matrix(omega)
    np.testing.assert_allclose(R, Rotation.from_rotvec(omega).as_matrix(), rtol=0, atol=1e-15)
    if angle > 0:
        # first order: the off-diagonal part is the skew matrix of omega
        # sin(t)/t to rounding on both sides of the Taylor switch (the t^4 term is ~1e-14 there)
        np.testing.assert_allclose(0.5 * (R - R.T), skew(omega) * np.sinc(angle / np.pi), rtol=2e-15, atol=0)
    np.testing.assert_allclose(matrix_to_axis_angle(R), omega, rtol=1e-14, atol=0)
    assert rotation_angle(R) == pytest.approx(angle, rel=1e-9, abs=0)


@pytest.mark.parametrize("gap", [1e-4, 1e-6, 1e-9])
def test_axis_angle_near_pi_keeps_axis_sign(gap: float) -> None:
    # Just below pi the antisymmetric part still fixes the sign, so omega must come back exactly.
    omega = np.array([1.0, -2.0, 0.5]) / np.sqrt(5.25) * (np.pi - gap)
    np.testing.assert_allclose(matrix_to_axis_angle(axis_angle_to_matrix(omega)), omega, rtol=0, atol=TOL)


def test_axis_angle_uniform_accuracy_towards_pi() -> None:
    # The log map must stay at rounding level (a few ulps of pi) all the way to pi: the axis must come
    # from the well-conditioned symmetric part, not from sin(t) * axis once sin(t) gets small.
    rng = np.random.default_rng(14)
    axes = rng.standard_normal((500, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    for gap in (0.3, 0.1, 0.03, 0.01, 1e-3, 1e-6, 1e-9):
        omega = axes * (np.pi - gap)
        error = np.abs(matrix_to_axis_angle(axis_angle_to_matrix(omega)) - omega).max()
        assert error < 4e-15, f"gap {gap}: error {error:.2g}"


@PROPERTY
@given(unit_vectors())
def test_axis_angle_exactly_pi_round_trips_as_rotation(axis: np.ndarray) -> None:
    R = axis_angle_to_matrix(np.pi * axis)
    omega = matrix_to_axis_angle(R)
    assert np.linalg.norm(omega) == pytest.approx(np.pi, abs=TOL)
    assert min(np.abs(omega - np.pi * axis).max(), np.abs(omega + np.pi * axis).max()) < 1e-8
    assert_same_rotation(axis_angle_to_matrix(omega), R)


def test_axis_angle_batched_shapes() -> None:
    rng = np.random.default_rng(0)
    omega = random_rotvecs(rng, 35).reshape(5, 7, 3)
    R = axis_angle_to_matrix(omega)
    assert R.shape == (5, 7, 3, 3)
    np.testing.assert_allclose(R[2, 3], axis_angle_to_matrix(omega[2, 3]), rtol=0, atol=0)
    np.testing.assert_allclose(matrix_to_axis_angle(R), omega, rtol=0, atol=TOL)
    assert rotation_angle(R).shape == (5, 7)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.4, np.pi / 2, 3.0, np.pi - 1e-9, np.pi])
def test_matrix_to_axis_angle_accepts_float32_and_slightly_non_orthonormal(angle: float) -> None:
    omega = np.array([0.48, 0.6, 0.64]) * angle
    R = axis_angle_to_matrix(omega)
    noise = np.random.default_rng(1).normal(scale=1e-6, size=(3, 3))
    for R_noisy in (R.astype(np.float32), R + noise, R * 1.00001):
        omega_noisy = matrix_to_axis_angle(R_noisy)
        assert np.isfinite(omega_noisy).all()
        assert np.linalg.norm(omega_noisy) <= np.pi + 1e-12
        assert_same_rotation(axis_angle_to_matrix(omega_noisy), R, atol=1e-4)


@PROPERTY
@given(rotvecs(np.pi))
def test_axis_angle_matches_scipy(omega: np.ndarray) -> None:
    R_scipy = Rotation.from_rotvec(omega).as_matrix()
    np.testing.assert_allclose(axis_angle_to_matrix(omega), R_scipy, rtol=0, atol=1e-12)
    assert_same_rotation(axis_angle_to_matrix(matrix_to_axis_angle(R_scipy)), R_scipy)


# --------------------------------------------------------------------------------------------------
# Quaternions
# --------------------------------------------------------------------------------------------------


@PROPERTY
@given(st.tuples(finite, finite, finite, finite).map(np.array).filter(lambda q: np.linalg.norm(q) > 1e-3))
def test_quaternion_matches_scipy(q_wxyz: np.ndarray) -> None:
    R = quat_wxyz_to_matrix(q_wxyz)  # unnormalised on purpose: normalisation is part of the contract
    R_scipy = Rotation.from_quat(quat_wxyz_to_xyzw(q_wxyz)).as_matrix()  # scipy is xyzw
    np.testing.assert_allclose(R, R_scipy, rtol=0, atol=1e-12)

    q_back = matrix_to_quat_wxyz(R)
    assert np.linalg.norm(q_back) == pytest.approx(1.0, abs=1e-12)
    assert q_back[0] >= 0
    q_unit = q_wxyz / np.linalg.norm(q_wxyz)
    # q and -q are the same rotation; w >= 0 picks one (both are valid when w == 0)
    assert min(np.abs(q_back - q_unit).max(), np.abs(q_back + q_unit).max()) < 1e-9


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1.0, np.pi - 1e-9, np.pi])
def test_matrix_to_quat_wxyz_edge_angles(angle: float) -> None:
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    R = axis_angle_to_matrix(axis * angle)
    q = matrix_to_quat_wxyz(R)
    expected = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    assert q[0] >= 0
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-12
    assert_same_rotation(quat_wxyz_to_matrix(q), R)


def test_quaternion_reordering() -> None:
    np.testing.assert_array_equal(quat_xyzw_to_wxyz([1.0, 2.0, 3.0, 4.0]), [4.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(quat_wxyz_to_xyzw([4.0, 1.0, 2.0, 3.0]), [1.0, 2.0, 3.0, 4.0])
    q = np.random.default_rng(2).normal(size=(6, 4))
    np.testing.assert_array_equal(quat_wxyz_to_xyzw(quat_xyzw_to_wxyz(q)), q)
    # MuJoCo's identity quaternion is [1, 0, 0, 0]
    np.testing.assert_array_equal(quat_wxyz_to_matrix([1.0, 0.0, 0.0, 0.0]), np.eye(3))


def test_quaternion_batched() -> None:
    q = np.random.default_rng(3).normal(size=(4, 5, 4))
    R = quat_wxyz_to_matrix(q)
    assert R.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(R, quat_wxyz_to_matrix(matrix_to_quat_wxyz(R)), rtol=0, atol=1e-12)


def test_torch_quaternion_matches_numpy_for_q_and_minus_q_and_zero_gives_zero() -> None:
    import torch

    from camvla_suite.geometry import quat_wxyz_to_matrix_torch

    q = np.random.default_rng(4).normal(size=(7, 4))
    R = quat_wxyz_to_matrix_torch(torch.from_numpy(q))
    np.testing.assert_allclose(R.numpy(), quat_wxyz_to_matrix(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(quat_wxyz_to_matrix_torch(torch.from_numpy(-q)).numpy(), R.numpy(), atol=1e-12)
    zero = quat_wxyz_to_matrix_torch(torch.zeros(2, 4))
    assert torch.equal(zero, torch.zeros(2, 3, 3))


# --------------------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------------------


@PROPERTY
@given(rotations(), vec3, rotations(), vec3, vec3)
def test_pose_identities(R_a_b, t_a_b, R_b_c, t_b_c, p_c) -> None:
    T_a_b, T_b_c = make_pose(R_a_b, t_a_b), make_pose(R_b_c, t_b_c)
    T_b_a = pose_inverse(T_a_b)
    np.testing.assert_allclose(T_a_b @ T_b_a, np.eye(4), rtol=0, atol=1e-12)
    np.testing.assert_allclose(T_b_a, np.linalg.inv(T_a_b), rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose_inverse(T_b_a), T_a_b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose_inverse(T_a_b @ T_b_c), pose_inverse(T_b_c) @ T_b_a, rtol=0, atol=1e-12)
    p_a = transform_points(T_a_b @ T_b_c, p_c)
    np.testing.assert_allclose(p_a, transform_points(T_a_b, transform_points(T_b_c, p_c)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_a, (T_a_b @ T_b_c @ np.append(p_c, 1.0))[:3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(transform_points(T_b_a, p_a), transform_points(T_b_c, p_c), rtol=0, atol=1e-11)


def test_transform_points_batching() -> None:
    rng = np.random.default_rng(4)
    T = make_pose(random_rotation(rng, 3), rng.normal(size=(3, 3)))
    p = rng.normal(size=(3, 8, 3))
    out = transform_points(T[:, None], p)
    assert out.shape == (3, 8, 3)
    np.testing.assert_allclose(out[1, 5], T[1, :3, :3] @ p[1, 5] + T[1, :3, 3], rtol=0, atol=1e-12)
    assert transform_points(T[0], p[0]).shape == (8, 3)  # one pose, N points


def test_pose_validation() -> None:
    with pytest.raises(ValueError, match=r"R_a_b is not a rotation: \|R\^T R - I\| = 3 "):
        make_pose(2.0 * np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"t_a_b must have shape \(\.\.\., 3\), got \(2,\)"):
        make_pose(np.eye(3), np.zeros(2))
    T = np.eye(4)
    T[3, 0] = 0.5
    with pytest.raises(ValueError, match="last row deviates from"):
        pose_inverse(T)
    with pytest.raises(ValueError, match=r"det\(R\) = -1"):
        pose_inverse(np.diag([1.0, 1.0, -1.0, 1.0]))


# --------------------------------------------------------------------------------------------------
# MuJoCo / OpenCV camera axes
# --------------------------------------------------------------------------------------------------


@PROPERTY
@given(rotations(), vec3)
def test_mujoco_opencv_involution(R_world_cam: np.ndarray, t: np.ndarray) -> None:
    R_cv = mujoco_to_opencv_rotation(R_world_cam)
    np.testing.assert_allclose(opencv_to_mujoco_rotation(R_cv), R_world_cam, rtol=0, atol=1e-15)
    # optical axis: OpenCV +z is MuJoCo -z; image down (OpenCV +y) is MuJoCo -y
    np.testing.assert_array_equal(R_cv[:, 2], -R_world_cam[:, 2])
    np.testing.assert_array_equal(R_cv[:, 1], -R_world_cam[:, 1])
    np.testing.assert_array_equal(R_cv[:, 0], R_world_cam[:, 0])
    T = make_pose(R_world_cam, t)
    T_cv = mujoco_to_opencv_pose(T)
    np.testing.assert_array_equal(T_cv[:3, :3], R_cv)
    np.testing.assert_array_equal(T_cv[:3, 3], t)
    np.testing.assert_allclose(opencv_to_mujoco_pose(T_cv), T, rtol=0, atol=1e-15)


def test_r_mujoco_opencv_constant() -> None:
    np.testing.assert_array_equal(R_MUJOCO_OPENCV, np.diag([1.0, -1.0, -1.0]))
    with pytest.raises(ValueError):
        R_MUJOCO_OPENCV[0, 0] = 2.0  # read-only: a shared constant must not be mutated by accident


# --------------------------------------------------------------------------------------------------
# look_at and projection
# --------------------------------------------------------------------------------------------------

W, H, FOVY = 128, 96, 45.0
K = intrinsics_from_fovy(FOVY, W, H)


def camera_world_to_cam(eye, target, roll_deg=0.0):
    return pose_inverse(make_pose(look_at(eye, target, roll_deg=roll_deg), eye))


eyes_and_targets = st.tuples(vec3, vec3).filter(
    # keep away from looking straight up/down, where the roll is (nearly) undefined
    lambda et: (
        np.linalg.norm(et[1] - et[0]) > 1e-2
        and np.linalg.norm(np.cross(et[1] - et[0], [0, 0, 1])) > 1e-2 * np.linalg.norm(et[1] - et[0])
    )
)


@PROPERTY
@given(eyes_and_targets, st.floats(-180.0, 180.0))
def test_look_at_optical_axis_hits_target(eye_target, roll_deg: float) -> None:
    eye, target = eye_target
    R_world_cam = look_at(eye, target, roll_deg=roll_deg)
    np.testing.assert_allclose(R_world_cam.T @ R_world_cam, np.eye(3), rtol=0, atol=1e-12)
    assert np.linalg.det(R_world_cam) == pytest.approx(1.0, abs=1e-12)
    target_in_cam = transform_points(camera_world_to_cam(eye, target, roll_deg), target)
    scale = max(1.0, np.abs(eye).max())
    np.testing.assert_allclose(target_in_cam[:2], 0.0, rtol=0, atol=1e-12 * scale)
    assert target_in_cam[2] == pytest.approx(np.linalg.norm(target - eye), rel=1e-12)
    uv, depth = project_points(K, camera_world_to_cam(eye, target, roll_deg), target[None])
    np.testing.assert_allclose(uv[0], [W / 2, H / 2], rtol=0, atol=1e-9)


@PROPERTY
@given(eyes_and_targets)
def test_look_at_world_up_is_image_up(eye_target) -> None:
    eye, target = eye_target
    T_cam_world = camera_world_to_cam(eye, target)
    lift = 1e-3 * np.linalg.norm(target - eye)
    uv, depth = project_points(K, T_cam_world, np.stack([target, target + [0, 0, lift]]))
    assert depth.min() > 0
    assert uv[1, 1] < uv[0, 1]  # above the target -> smaller row index (higher in the image)
    assert uv[1, 0] == pytest.approx(uv[0, 0], abs=1e-6)  # and straight above it
    # the image x axis is horizontal in the world (no roll)
    assert look_at(eye, target)[2, 0] == pytest.approx(0.0, abs=1e-12)


def test_look_at_explicit_axes() -> None:
    # looking along world +x with z up: image right is world -y, image down is world -z
    expected = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    np.testing.assert_allclose(look_at([0, 0, 0], [2, 0, 0]), expected, rtol=0, atol=1e-15)
    # roll +90: the camera turns clockwise seen from behind, so image right now points world-down
    rolled = look_at([0, 0, 0], [2, 0, 0], roll_deg=90.0)
    np.testing.assert_allclose(rolled[:, 0], [0, 0, -1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rolled[:, 2], [1, 0, 0], rtol=0, atol=1e-15)


@PROPERTY
@given(eyes_and_targets, st.floats(-180.0, 180.0))
def test_look_at_roll_rotates_image(eye_target, roll_deg: float) -> None:
    eye, target = eye_target
    rng = np.random.default_rng(5)
    # points near the target, in front of the camera
    p_world = target + 0.05 * np.linalg.norm(target - eye) * rng.normal(size=(6, 3))
    uv0, _ = project_points(K, camera_world_to_cam(eye, target), p_world)
    uv1, _ = project_points(K, camera_world_to_cam(eye, target, roll_deg), p_world)
    # camera clockwise by roll (seen from behind) => image content counter-clockwise by roll, which
    # with v pointing down is the matrix [[c, s], [-s, c]] acting on (u - cx, v - cy)
    c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
    centre = np.array([W / 2, H / 2])
    expected = (uv0 - centre) @ np.array([[c, s], [-s, c]]).T + centre
    np.testing.assert_allclose(uv1, expected, rtol=0, atol=1e-8)


def test_look_at_roll_example_up_goes_left() -> None:
    eye, target = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    uv, _ = project_points(K, camera_world_to_cam(eye, target, 90.0), [[1.0, 0.0, 0.1]])
    assert uv[0, 0] < W / 2 - 1 and uv[0, 1] == pytest.approx(H / 2)


def test_look_at_batched() -> None:
    rng = np.random.default_rng(6)
    eyes, targets, rolls = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), rng.uniform(-90, 90, 4)
    R = look_at(eyes, targets, roll_deg=rolls)
    assert R.shape == (4, 3, 3)
    np.testing.assert_allclose(R[2], look_at(eyes[2], targets[2], roll_deg=rolls[2]), rtol=0, atol=1e-15)


def test_look_at_degenerate_inputs() -> None:
    with pytest.raises(ValueError, match="eye and target coincide"):
        look_at([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="parallel to up"):
        look_at([0.0, 0.0, 2.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="parallel to up"):
        look_at([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], up=[-3.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"eye contains NaN/inf at index \(1,\): nan"):
        look_at([0.0, np.nan, 0.0], [1.0, 0.0, 0.0])


def test_intrinsics_from_fovy_values() -> None:
    f = 0.5 * H / np.tan(np.radians(FOVY / 2))
    np.testing.assert_allclose(K, [[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]], rtol=1e-15, atol=0)
    # fovy = 90: the vertical half-extent equals the focal length
    assert intrinsics_from_fovy(90.0, 10, 40)[1, 1] == pytest.approx(20.0)
    for bad in (0.0, 180.0, -5.0, np.nan):
        with pytest.raises(ValueError, match="fovy_deg"):
            intrinsics_from_fovy(bad, W, H)
    with pytest.raises(ValueError, match=r"height must be a positive integer, got 0"):
        intrinsics_from_fovy(45.0, W, 0)


@pytest.mark.parametrize("fovy_deg", [10.0, 45.0, 90.0, 150.0])
def test_projection_fov_edges(fovy_deg: float) -> None:
    K = intrinsics_from_fovy(fovy_deg, W, H)
    half = np.tan(np.radians(fovy_deg) / 2)
    half_x = half * W / H  # square pixels: horizontal extent from the aspect ratio
    z = 2.0
    p_in_cam = np.array([[0, 0, z], [0, -half * z, z], [0, half * z, z], [-half_x * z, 0, z], [half_x * z, 0, z]])
    uv, depth = project_points(K, np.eye(4), p_in_cam)
    expected = [[W / 2, H / 2], [W / 2, 0], [W / 2, H], [0, H / 2], [W, H / 2]]
    np.testing.assert_allclose(uv, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(depth, z)


def test_projection_with_mujoco_camera_pose() -> None:
    # A MuJoCo camera with identity orientation at height 1 looks down world -z; its image top is
    # world +y (MuJoCo camera y is up) and its right is world +x.
    T_world_cam = mujoco_to_opencv_pose(make_pose(np.eye(3), [0.0, 0.0, 1.0]))
    uv, depth = project_points(K, pose_inverse(T_world_cam), [[0.0, 0.0, 0.0], [0.1, 0.2, 0.0]])
    np.testing.assert_allclose(depth, [1.0, 1.0])
    np.testing.assert_allclose(uv[0], [W / 2, H / 2])
    assert uv[1, 0] > W / 2 and uv[1, 1] < H / 2


def test_projection_behind_camera_is_marked() -> None:
    uv, depth = project_points(K, np.eye(4), [[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.1, 0.1, 1.0]])
    np.testing.assert_array_equal(depth, [-1.0, 0.0, 1.0])
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()


def test_projection_matches_mujoco_render() -> None:
    mujoco = pytest.importorskip("mujoco")
    W_r, H_r = 160, 120
    cam_pos = np.array([0.1, -0.2, 0.3])
    x_axis, y_axis = np.array([0.8, 0.6, 0.0]), np.array([-0.36, 0.48, 0.8])
    R_world_cam_mujoco = np.stack([x_axis, y_axis, np.cross(x_axis, y_axis)], axis=-1)
    p_in_cam = np.array([[0.05, -0.03, 0.6], [-0.12, 0.08, 0.7], [0.1, 0.1, 0.5]])
    T_world_cam = mujoco_to_opencv_pose(make_pose(R_world_cam_mujoco, cam_pos))
    p_world = transform_points(T_world_cam, p_in_cam)
    spheres = "".join(f'<geom type="sphere" size="0.004" pos="{p[0]} {p[1]} {p[2]}"/>' for p in p_world)
    xml = f"""<mujoco><visual><global offwidth="{W_r}" offheight="{H_r}"/>
        <headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/></visual>
        <worldbody><camera name="c" pos="0.1 -0.2 0.3" xyaxes="0.8 0.6 0 -0.36 0.48 0.8" fovy="50"/>
        {spheres}</worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        renderer = mujoco.Renderer(model, H_r, W_r)
    except Exception as exc:  # no OpenGL backend on this machine
        pytest.skip(f"MuJoCo offscreen rendering unavailable: {exc}")
    K_r = intrinsics_from_fovy(float(model.cam_fovy[0]), W_r, H_r)
    uv, _ = project_points(K_r, pose_inverse(T_world_cam), p_world)
    rows, cols = np.indices((H_r, W_r))
    for i in range(len(p_world)):
        model.geom_rgba[:, 3] = 0.0
        model.geom_rgba[i, 3] = 1.0
        renderer.update_scene(data, camera="c")
        weight = renderer.render()[..., 0].astype(float)  # mujoco.Renderer returns top-down rows
        assert weight.sum() > 0
        # intensity centroid, with pixel centres at i + 0.5
        centroid = np.array([(cols * weight).sum(), (rows * weight).sum()]) / weight.sum() + 0.5
        np.testing.assert_allclose(centroid, uv[i], atol=0.3)


# --------------------------------------------------------------------------------------------------
# Random rotations and distances
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle_deg", [0.0, 1e-6, 2.5, 30.0, 90.0, 179.0, 180.0])
def test_random_rotation_of_angle_is_exact(angle_deg: float) -> None:
    R = random_rotation_of_angle(angle_deg, np.random.default_rng(7), size=2000)
    assert R.shape == (2000, 3, 3)
    np.testing.assert_allclose(np.degrees(rotation_angle(R)), angle_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rotation_distance_deg(np.eye(3), R), angle_deg, rtol=0, atol=1e-9)
    assert random_rotation_of_angle(angle_deg, np.random.default_rng(7)).shape == (3, 3)


def test_random_rotation_of_angle_axes_cover_sphere() -> None:
    n = 4000
    R = random_rotation_of_angle(40.0, np.random.default_rng(8), size=n)
    axes = matrix_to_axis_angle(R) / np.radians(40.0)
    np.testing.assert_allclose(np.linalg.norm(axes, axis=-1), 1.0, atol=1e-9)
    # uniform on the sphere: mean 0 (std of each component's mean is sqrt(1/(3n)) ~ 0.009),
    # second moment I/3
    np.testing.assert_allclose(axes.mean(axis=0), 0.0, atol=0.05)
    np.testing.assert_allclose(axes.T @ axes / n, np.eye(3) / 3, atol=0.03)
    assert (axes[:, 2] > 0.99).any() and (axes[:, 2] < -0.99).any()


def test_random_rotation_of_angle_validation() -> None:
    rng = np.random.default_rng(9)
    with pytest.raises(ValueError, match=r"angle_deg must be in \[0, 180\].*got 200"):
        random_rotation_of_angle(200.0, rng)
    with pytest.raises(ValueError, match="angle_deg contains NaN/inf"):
        random_rotation_of_angle(np.inf, rng)
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        random_rotation_of_angle(5.0, 123)


def test_random_rotation_is_haar() -> None:
    n = 4000
    R = random_rotation(np.random.default_rng(10), size=n)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # Haar measure: E[R] = 0 and the angle has density (1 - cos t) / pi, mean pi/2 + 2/pi
    np.testing.assert_allclose(R.mean(axis=0), 0.0, atol=0.04)
    assert rotation_angle(R).mean() == pytest.approx(np.pi / 2 + 2 / np.pi, abs=0.03)
    assert (rotation_angle(R) < 1.0).mean() == pytest.approx((1.0 - np.sin(1.0)) / np.pi, abs=0.015)


@PROPERTY
@given(rotations(), rotvecs(np.pi))
def test_rotation_distance(R1: np.ndarray, omega: np.ndarray) -> None:
    R2 = R1 @ axis_angle_to_matrix(omega)
    expected = np.degrees(np.linalg.norm(omega))
    assert rotation_distance_deg(R1, R2) == pytest.approx(expected, abs=1e-6)
    assert rotation_distance_deg(R2, R1) == pytest.approx(expected, abs=1e-6)
    # bi-invariant: left-multiplying both by a rotation changes nothing
    assert rotation_distance_deg(R2 @ R1, R2 @ R2) == pytest.approx(expected, abs=1e-6)


def test_rotation_angle_robust_to_trace_outside_range() -> None:
    # traces a hair beyond [-1, 3] (rounding or float32) must not give NaN
    assert rotation_angle(np.eye(3) * (1 + 1e-7)) == 0.0
    assert rotation_angle(np.diag([-1.0, -1.0, 1.0]) * (1 + 1e-7)) == pytest.approx(np.pi)
    assert rotation_angle(axis_angle_to_matrix([0.0, 0.0, 1e-9])) == pytest.approx(1e-9, rel=1e-9)


# --------------------------------------------------------------------------------------------------
# CamVLA action composition
# --------------------------------------------------------------------------------------------------

vectors = st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=8).map(np.array)


@PROPERTY
@given(vectors, st.floats(0.1, 3.0))
def test_bound_preserving_direction(v: np.ndarray, bound: float) -> None:
    out = bound_preserving_direction(v, bound)
    assert np.abs(out).max() <= bound * (1 + 1e-12)
    if np.abs(v).max() <= bound:
        np.testing.assert_array_equal(out, v)
    else:
        assert np.abs(out).max() == pytest.approx(bound, rel=1e-12)  # lands on the box
        cosine = out @ v / (np.linalg.norm(out) * np.linalg.norm(v))
        assert cosine == pytest.approx(1.0, abs=1e-12)


def test_bound_preserving_direction_batched_rows_independent() -> None:
    v = np.array([[0.5, -0.2, 0.1], [3.0, -1.5, 0.0], [0.0, 0.0, 0.0], [1.0, -1.0, 1.0]])
    out = bound_preserving_direction(v)
    np.testing.assert_array_equal(out[[0, 2, 3]], v[[0, 2, 3]])
    np.testing.assert_allclose(out[1], [1.0, -0.5, 0.0])
    with pytest.raises(ValueError, match="bound must be positive"):
        bound_preserving_direction(v, 0.0)
    with pytest.raises(ValueError, match=r"v contains NaN/inf at index \(1, 2\): inf"):
        bound_preserving_direction([[0.0, 0.0, 0.0], [0.0, 0.0, np.inf]])


actions = st.tuples(*[st.floats(-1.0, 1.0)] * 7).map(np.array)


@PROPERTY
@given(rotations(), actions)
def test_camera_base_action_round_trip(R_base_cam: np.ndarray, a_cam: np.ndarray) -> None:
    a_base = camera_to_base_action(R_base_cam, a_cam, bound=False)
    np.testing.assert_allclose(a_base[:3], R_base_cam @ a_cam[:3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(a_base[3:6], R_base_cam @ a_cam[3:6], rtol=0, atol=1e-15)
    assert a_base[6] == a_cam[6]
    np.testing.assert_allclose(base_to_camera_action(R_base_cam, a_base), a_cam, rtol=0, atol=1e-12)
    # the rotation part changes frame by conjugation: R exp(dr_cam) R^T = exp(dr_base)
    assert_same_rotation(
        axis_angle_to_matrix(a_base[3:6]), R_base_cam @ axis_angle_to_matrix(a_cam[3:6]) @ R_base_cam.T
    )
    # when the rotated action already lies in the box, bounding changes nothing
    bounded = camera_to_base_action(R_base_cam, a_cam, bound=True)
    if np.abs(a_base).max() <= 1.0:
        np.testing.assert_array_equal(bounded, a_base)


@PROPERTY
@given(rotations(), actions)
def test_camera_to_base_action_bounding(R_base_cam: np.ndarray, a_cam: np.ndarray) -> None:
    a_base = camera_to_base_action(R_base_cam, a_cam)
    raw = camera_to_base_action(R_base_cam, a_cam, bound=False)
    assert np.abs(a_base).max() <= 1.0 + 1e-12
    assert a_base[6] == a_cam[6]  # gripper untouched
    for part in (slice(0, 3), slice(3, 6)):  # each part scaled on its own, direction kept
        np.testing.assert_allclose(a_base[part], bound_preserving_direction(raw[part]), rtol=0, atol=0)


def test_camera_to_base_action_examples() -> None:
    R_z90 = axis_angle_to_matrix([0.0, 0.0, np.pi / 2])
    a_cam = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.5, -1.0])
    np.testing.assert_allclose(camera_to_base_action(R_z90, a_cam), [0, 1, 0, 0, 0, 0.5, -1], atol=1e-15)
    # rotated out of the box: dp = (1, 1, 0) -> (sqrt2, 0, 0) gets scaled back; dr is inside, untouched
    R_z45 = axis_angle_to_matrix([0.0, 0.0, -np.pi / 4])
    a_base = camera_to_base_action(R_z45, [1.0, 1.0, 0.0, 0.1, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(a_base[:3], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(a_base[3:], [0.1 / np.sqrt(2), -0.1 / np.sqrt(2), 0.0, 1.0], atol=1e-15)


def test_action_batching() -> None:
    rng = np.random.default_rng(11)
    R = random_rotation(rng, size=(4, 5))
    a_cam = rng.uniform(-1, 1, size=(4, 5, 7))
    a_base = camera_to_base_action(R, a_cam, bound=False)
    assert a_base.shape == (4, 5, 7)
    np.testing.assert_allclose(a_base[3, 2], camera_to_base_action(R[3, 2], a_cam[3, 2], bound=False))
    np.testing.assert_allclose(base_to_camera_action(R, a_base), a_cam, atol=1e-12)
    # one rotation for a batch of actions, and a batch of rotations for one action
    assert camera_to_base_action(R[0, 0], a_cam).shape == (4, 5, 7)
    one = camera_to_base_action(R, a_cam[0, 0])
    assert one.shape == (4, 5, 7)
    np.testing.assert_array_equal(one[..., 6], a_cam[0, 0, 6])


@pytest.mark.parametrize(
    ("R", "action", "message"),
    [
        (np.eye(3), np.zeros(6), r"action a_cam must have shape \(\.\.\., 7\), got \(6,\)"),
        (np.eye(3), np.zeros((2, 8)), r"got \(2, 8\)"),
        (np.eye(3), [0, 0, np.nan, 0, 0, 0, 0], r"action a_cam contains NaN/inf at index \(2,\): nan"),
        (np.eye(3), [[0] * 7, [0, 0, 0, 0, 0, 0, -np.inf]], r"at index \(1, 6\): -inf"),
        (np.eye(2), np.zeros(7), r"R_base_cam must have shape \(\.\.\., 3, 3\), got \(2, 2\)"),
        (1.3 * np.eye(3), np.zeros(7), r"R_base_cam is not a rotation: \|R\^T R - I\| = 0\.69"),
        (np.diag([1.0, 1.0, -1.0]), np.zeros(7), r"R_base_cam is not a rotation: det\(R\) = -1"),
        (np.full((3, 3), np.nan), np.zeros(7), r"R_base_cam contains NaN/inf at index \(0, 0\)"),
        (np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((3, 7)), "does not broadcast"),
    ],
)
def test_action_validation(R, action, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        camera_to_base_action(R, action)
    with pytest.raises(ValueError, match=message.replace("a_cam", "a_base")):
        base_to_camera_action(R, action)


def test_rotation_check_tolerance_accepts_float32() -> None:
    R = random_rotation(np.random.default_rng(12)).astype(np.float32)
    camera_to_base_action(R, np.zeros(7))  # float32 rounding (~1e-7) is well inside 1e-4
    with pytest.raises(ValueError, match="not a rotation"):
        camera_to_base_action(R + 1e-3, np.zeros(7))


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: axis_angle_to_matrix(np.zeros((2, 4))),
            r"omega must have shape \(\.\.\., 3\), got \(2, 4\)$",
        ),
        (lambda: axis_angle_to_matrix([0.0, np.inf, 0.0]), r"omega contains NaN/inf at index \(1,\): inf"),
        (lambda: matrix_to_axis_angle(np.eye(4)), r"R must have shape \(\.\.\., 3, 3\), got \(4, 4\)"),
        (lambda: quat_wxyz_to_matrix(np.zeros(4)), r"q_wxyz has zero norm at index \(\)"),
        (lambda: quat_wxyz_to_matrix(np.zeros(3)), r"q_wxyz must have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: transform_points(np.eye(4), np.zeros((5, 2))), r"p_b must have shape \(\.\.\., 3\)"),
        (
            lambda: project_points(np.eye(4), np.eye(4), np.zeros(3)),
            r"K must have shape \(3, 3\), got \(4, 4\)",
        ),
    ],
)
def test_input_validation(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()


# --------------------------------------------------------------------------------------------------
# torch versions
# --------------------------------------------------------------------------------------------------


def test_importing_geometry_does_not_import_torch() -> None:
    # Load the module file on its own so that whatever the package __init__ imports does not count.
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('geometry_alone', {geometry.__file__!r})\n"
        "spec.loader.exec_module(importlib.util.module_from_spec(spec))\n"
        "print('torch' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


@pytest.fixture(scope="module")
def torch():
    return pytest.importorskip("torch")


def test_torch_versions_match_numpy(torch) -> None:
    rng = np.random.default_rng(13)
    omega = random_rotvecs(rng, 300)
    omega[:4] = [[0, 0, 0], [1e-12, 0, 0], [0, 0, np.pi - 1e-9], [0, np.pi, 0]]
    R = axis_angle_to_matrix(omega)
    R_t = geometry.axis_angle_to_matrix_torch(torch.from_numpy(omega))
    assert R_t.dtype == torch.float64
    np.testing.assert_allclose(R_t.numpy(), R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        geometry.matrix_to_axis_angle_torch(torch.from_numpy(R)).numpy(), matrix_to_axis_angle(R), atol=1e-9
    )
    np.testing.assert_allclose(geometry.rotation_angle_torch(torch.from_numpy(R)).numpy(), rotation_angle(R))
    a_cam = rng.uniform(-1, 1, (300, 7))
    np.testing.assert_allclose(
        geometry.camera_to_base_action_torch(torch.from_numpy(R), torch.from_numpy(a_cam)).numpy(),
        camera_to_base_action(R, a_cam, bound=False),
        rtol=0,
        atol=1e-12,
    )
    # float32 stays float32 and is accurate to single precision
    R32 = geometry.axis_angle_to_matrix_torch(torch.from_numpy(omega).float())
    assert R32.dtype == torch.float32
    np.testing.assert_allclose(R32.numpy(), R, atol=1e-6)


def test_torch_gradients_finite_at_zero_and_pi(torch) -> None:
    omega = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    R = geometry.axis_angle_to_matrix_torch(omega)
    (grad,) = torch.autograd.grad(
        (R * torch.arange(9.0, dtype=torch.float64).reshape(3, 3)).sum(), omega, retain_graph=True
    )
    assert torch.isfinite(grad).all()
    # dR/domega at 0 is the skew-matrix generator: d/dw_z of (R[1, 0] - R[0, 1]) = 2
    (grad_z,) = torch.autograd.grad(R[1, 0] - R[0, 1], omega)
    np.testing.assert_allclose(grad_z.numpy(), [0.0, 0.0, 2.0], atol=1e-12)

    near_pi = axis_angle_to_matrix([0.0, np.pi - 1e-9, 0.0])
    for R0 in (np.eye(3), axis_angle_to_matrix([0.0, 0.0, np.pi]), near_pi):
        R_in = torch.tensor(R0, requires_grad=True)
        for f in (geometry.matrix_to_axis_angle_torch, geometry.rotation_angle_torch):
            (g,) = torch.autograd.grad(f(R_in).sum(), R_in)
            assert torch.isfinite(g).all(), f.__name__

    # the log map is the inverse of exp around the identity: d log(exp(w)) / dw = I at w = 0
    jac = torch.autograd.functional.jacobian(
        lambda w: geometry.matrix_to_axis_angle_torch(geometry.axis_angle_to_matrix_torch(w)),
        torch.zeros(3, dtype=torch.float64),
    )
    np.testing.assert_allclose(jac.numpy(), np.eye(3), atol=1e-12)


def test_torch_gradcheck(torch) -> None:
    omega = torch.tensor([[0.3, -0.2, 0.5], [1e-4, 2e-4, -1e-4], [1.0, 2.0, 0.5]], dtype=torch.float64)
    assert torch.autograd.gradcheck(geometry.axis_angle_to_matrix_torch, (omega.requires_grad_(),))
    R = torch.from_numpy(axis_angle_to_matrix(np.array([[0.3, -0.2, 0.5], [0.0, 2.5, 0.1]])))
    assert torch.autograd.gradcheck(
        lambda R: geometry.matrix_to_axis_angle_torch(R), (R.clone().requires_grad_(),), atol=1e-6
    )
    a_cam = torch.rand(2, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        geometry.camera_to_base_action_torch, (R.clone().requires_grad_(), a_cam), atol=1e-6
    )


def test_torch_shape_validation(torch) -> None:
    with pytest.raises(ValueError, match=r"action a_cam must have shape \(\.\.\., 7\), got \(6,\)"):
        geometry.camera_to_base_action_torch(torch.eye(3), torch.zeros(6))
    with pytest.raises(ValueError, match=r"omega must have shape \(\.\.\., 3\), got \(4,\)"):
        geometry.axis_angle_to_matrix_torch(torch.zeros(4))
