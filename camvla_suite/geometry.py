"""Rigid-body geometry, camera models and CamVLA action-frame conversion.

Everything here is plain numpy (float64 in, float64 out); the few ``*_torch`` functions import torch
lazily, so importing this module never imports torch.

Conventions
-----------
Frames
    ``T_a_b`` is a 4x4 homogeneous transform mapping coordinates in frame ``b`` to frame ``a``:
    ``p_a = T_a_b @ p_b``; ``R_a_b`` is its 3x3 rotation part (the columns of ``R_a_b`` are the axes of
    ``b`` expressed in ``a``). Transforms compose by matrix product, ``T_a_c = T_a_b @ T_b_c``, and
    ``pose_inverse(T_a_b)`` is ``T_b_a``. Points and vectors carry their frame in the name
    (``p_in_cam``, ``p_world``).
Rotations
    Matrices and axis-angle vectors (``omega = angle * unit_axis``, ``|omega|`` in radians) are the
    project's representations. Quaternions only appear at the simulator boundary and every quaternion
    function names its component order: MuJoCo uses ``wxyz`` (scalar first), robosuite's
    ``transform_utils`` (and scipy) use ``xyzw`` (scalar last).
Angles
    Radians everywhere, except arguments whose name ends in ``_deg`` (and ``rotation_distance_deg``,
    which returns degrees).
Camera axes
    Camera frames use OpenCV axes: x right, y down, z forward along the optical axis. MuJoCo cameras
    look along their -z axis with y up, so ``R_world_cam_opencv = R_world_cam_mujoco @ R_MUJOCO_OPENCV``
    with ``R_MUJOCO_OPENCV = diag(1, -1, -1)``; that matrix is its own inverse, so the same product
    converts back. Camera positions are unaffected.
Pixels
    Images are stored top-down (row 0 is the top of the picture, as OpenCV and robosuite's flipped
    renders store them). A pixel coordinate ``(u, v)`` is (column, row) in *continuous* image
    coordinates with the origin at the top-left corner of the image: pixel ``(i, j)`` (column i, row j)
    covers ``[i, i + 1) x [j, j + 1)`` and its centre is at ``(i + 0.5, j + 0.5)``. The image spans
    ``u in [0, W]``, ``v in [0, H]``. The pinhole model matching MuJoCo's renderer is::

        u = f * x / z + W / 2,    v = f * y / z + H / 2,    f = 0.5 * H / tan(fovy / 2)

    with (x, y, z) in the OpenCV camera frame, ``fovy`` MuJoCo's vertical field of view, square pixels
    and the principal point at the image centre. A point at the top edge of the vertical field of view
    lands on ``v = 0``, one at the bottom edge on ``v = H``. OpenCV's own functions put pixel centres
    at integer coordinates instead; to use ``K`` with them subtract 0.5 from ``cx`` and ``cy``.

CamVLA actions
    A 7-D delta action is ``[dp (3), dr (3, axis-angle), g (1)]``, each component nominally in
    ``[-1, 1]``. Changing the frame of an action rotates ``dp`` and ``dr`` (``R exp(dr) R^T =
    exp(R dr)``) and leaves the gripper command ``g`` alone.
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import torch

__all__ = [
    "R_MUJOCO_OPENCV",
    "axis_angle_to_matrix",
    "axis_angle_to_matrix_torch",
    "base_to_camera_action",
    "bound_preserving_direction",
    "camera_to_base_action",
    "camera_to_base_action_torch",
    "intrinsics_from_fovy",
    "look_at",
    "make_pose",
    "matrix_to_axis_angle",
    "matrix_to_axis_angle_torch",
    "matrix_to_quat_wxyz",
    "mujoco_to_opencv_pose",
    "mujoco_to_opencv_rotation",
    "opencv_to_mujoco_pose",
    "opencv_to_mujoco_rotation",
    "pose_inverse",
    "project_points",
    "quat_wxyz_to_matrix",
    "quat_wxyz_to_matrix_torch",
    "quat_wxyz_to_xyzw",
    "quat_xyzw_to_wxyz",
    "random_rotation",
    "random_rotation_of_angle",
    "rotation_angle",
    "rotation_angle_torch",
    "rotation_distance_deg",
    "transform_points",
]

#: ``diag(1, -1, -1)``: right-multiplying a camera orientation by it converts MuJoCo camera axes
#: (-z forward, y up) to OpenCV camera axes (z forward, y down) and back.
R_MUJOCO_OPENCV: np.ndarray = np.diag([1.0, -1.0, -1.0])
R_MUJOCO_OPENCV.setflags(write=False)

#: Below this squared argument sin(x)/x and asin(s)/s switch to their Taylor series. At x = 1e-3 the
#: first dropped term is < 1e-19, far below float64 resolution, and the direct formulas just above
#: the switch have no cancellation, so both branches are accurate to rounding.
_SMALL_SQ = 1e-6

#: Tolerance of the rotation checks on user input: loose enough for matrices that went through
#: float32 (MuJoCo's ``xmat`` in single-precision pipelines), tight enough to catch a wrong matrix.
_ROTATION_TOL = 1e-4

_ACTION_DIM = 7


# --------------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------------


def _format_shape(trailing: tuple[int, ...]) -> str:
    return "(..., " + ", ".join(str(d) for d in trailing) + ")"


def _check_shape(shape: tuple[int, ...], name: str, trailing: tuple[int, ...]) -> None:
    """Raise ValueError unless ``shape`` ends with ``trailing``."""
    shape = tuple(shape)
    if len(shape) < len(trailing) or shape[len(shape) - len(trailing) :] != trailing:
        raise ValueError(f"{name} must have shape {_format_shape(trailing)}, got {shape}")


def _check_finite(arr: np.ndarray, name: str) -> None:
    """Raise ValueError naming the first NaN/inf entry of ``arr``."""
    bad = ~np.isfinite(arr)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} contains NaN/inf at index {index}: {arr[index]}")


def _as_array(x: ArrayLike, name: str, trailing: tuple[int, ...] = ()) -> np.ndarray:
    """``x`` as a finite float64 array whose shape ends with ``trailing``."""
    arr = np.asarray(x, dtype=np.float64)
    _check_shape(arr.shape, name, trailing)
    _check_finite(arr, name)
    return arr


def _check_rotation(R: np.ndarray, name: str, tol: float = _ROTATION_TOL) -> None:
    """Raise ValueError unless every matrix in ``R`` (..., 3, 3) is orthonormal with det > 0."""
    if R.size == 0:
        return
    err = float(np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max())
    if err > tol:
        raise ValueError(f"{name} is not a rotation: |R^T R - I| = {err:.3g} (tolerance {tol:g})")
    det = float(np.linalg.det(R).min())
    if det <= 0:
        raise ValueError(f"{name} is not a rotation: det(R) = {det:.3g} (a reflection)")


def _as_rotation(R: ArrayLike, name: str) -> np.ndarray:
    arr = _as_array(R, name, (3, 3))
    _check_rotation(arr, name)
    return arr


def _as_pose(T: ArrayLike, name: str) -> np.ndarray:
    """``T`` as a validated (..., 4, 4) rigid transform."""
    arr = _as_array(T, name, (4, 4))
    if arr.size:
        err = float(np.abs(arr[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max())
        if err > _ROTATION_TOL:
            raise ValueError(f"{name} is not a rigid transform: last row deviates from [0, 0, 0, 1] by {err:.3g}")
    _check_rotation(arr[..., :3, :3], f"rotation part of {name}")
    return arr


def _batch_shape(size: int | tuple[int, ...] | None) -> tuple[int, ...]:
    if size is None:
        return ()
    return (size,) if isinstance(size, int) else tuple(size)


def _check_generator(rng: Any) -> None:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng)}")


# --------------------------------------------------------------------------------------------------
# Array-library agnostic kernels. ``xp`` is ``numpy`` or ``torch``; only functions that exist with the
# same name and positional signature in both are used, so the numpy and torch APIs share one
# implementation of the numerically delicate parts.
# --------------------------------------------------------------------------------------------------


def _masked_sqrt(x_sq: Any, xp: ModuleType) -> Any:
    """sqrt(x_sq) with sqrt(0) = 0 and a zero (not infinite/NaN) gradient at 0."""
    positive = x_sq > 0
    return xp.where(positive, xp.sqrt(xp.where(positive, x_sq, xp.ones_like(x_sq))), xp.zeros_like(x_sq))


def _sinc_from_sq(x_sq: Any, xp: ModuleType) -> Any:
    """sin(x) / x from x**2, with a Taylor series near 0 (exact at and differentiable through 0)."""
    small = x_sq < _SMALL_SQ
    # The double ``where`` keeps the unused branch finite so autograd never sees 0/0.
    x = xp.sqrt(xp.where(small, xp.ones_like(x_sq), x_sq))
    return xp.where(small, 1.0 - x_sq / 6.0 + x_sq * x_sq / 120.0, xp.sin(x) / x)


def _stack_matrix(rows: list[list[Any]], xp: ModuleType) -> Any:
    """Assemble (..., 3, 3) from nine (...) entries given row by row."""
    return xp.stack([xp.stack(row, -1) for row in rows], -2)


def _unit_quat_matrix(w: Any, x: Any, y: Any, z: Any, xp: ModuleType) -> Any:
    """(..., 3, 3) rotation of the unit quaternion with entries ``w, x, y, z`` (each (...))."""
    return _stack_matrix(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        xp,
    )


def _exp_so3(omega: Any, xp: ModuleType) -> Any:
    """Rodrigues' formula R = I + A [w]x + B [w]x^2 with A = sin(t)/t, B = (1 - cos t)/t^2."""
    wx, wy, wz = omega[..., 0], omega[..., 1], omega[..., 2]
    theta_sq = wx * wx + wy * wy + wz * wz
    a = _sinc_from_sq(theta_sq, xp)
    # (1 - cos t)/t^2 = 0.5 * (sin(t/2)/(t/2))^2 has no cancellation, unlike the textbook form.
    b = 0.5 * _sinc_from_sq(0.25 * theta_sq, xp) ** 2
    cos_t = 1.0 - b * theta_sq
    # Expanded with [w]x^2 = w w^T - t^2 I, written entry by entry so no identity matrix is needed.
    return _stack_matrix(
        [
            [cos_t + b * wx * wx, b * wx * wy - a * wz, b * wx * wz + a * wy],
            [b * wx * wy + a * wz, cos_t + b * wy * wy, b * wy * wz - a * wx],
            [b * wx * wz - a * wy, b * wy * wz + a * wx, cos_t + b * wz * wz],
        ],
        xp,
    )


def _angle_parts(R: Any, xp: ModuleType) -> tuple[Any, Any, Any, Any]:
    """Split R into ``v = sin(t) axis`` (antisymmetric part), ``cos t``, ``|v|^2`` and ``t``.

    ``t = atan2(|v|, cos t)`` is accurate near 0 and near pi, where ``arccos`` of the trace loses half
    the digits, and it is always in [0, pi] even for slightly non-orthonormal R (nothing to clip).
    """
    v = 0.5 * xp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    cos_t = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    sin_sq = (v * v).sum(-1)
    theta = xp.arctan2(_masked_sqrt(sin_sq, xp), cos_t)
    return v, cos_t, sin_sq, theta


def _log_so3(R: Any, xp: ModuleType) -> Any:
    """Axis-angle vector of R (..., 3, 3) with angle in [0, pi]."""
    v, cos_t, sin_sq, theta = _angle_parts(R, xp)

    # t <= pi/2: omega = v * t / sin(t). Here t = asin(|v|), so near 0 use the series of asin(s)/s.
    small = sin_sq < _SMALL_SQ
    sin_t = xp.sqrt(xp.where(small, xp.ones_like(sin_sq), sin_sq))
    ratio = xp.where(small, 1.0 + sin_sq / 6.0 + 0.075 * sin_sq * sin_sq, theta / sin_t)
    omega_v = v * ratio[..., None]

    # t > pi/2: sin(t) -> 0 makes v useless for the axis, but the symmetric part
    # (R + R^T)/2 - cos(t) I = (1 - cos t) a a^T still has it. Its column with the largest diagonal
    # entry is the best-conditioned multiple of a (the diagonal sums to 1 - cos t > 1, so that entry
    # is > 1/3 and normalising it is safe even for slightly non-orthonormal R).
    d0, d1, d2 = R[..., 0, 0] - cos_t, R[..., 1, 1] - cos_t, R[..., 2, 2] - cos_t
    s01 = 0.5 * (R[..., 0, 1] + R[..., 1, 0])
    s02 = 0.5 * (R[..., 0, 2] + R[..., 2, 0])
    s12 = 0.5 * (R[..., 1, 2] + R[..., 2, 1])
    col0, col1, col2 = (
        xp.stack([d0, s01, s02], -1),
        xp.stack([s01, d1, s12], -1),
        xp.stack([s02, s12, d2], -1),
    )
    pick0 = (d0 >= d1) & (d0 >= d2)
    pick1 = ~pick0 & (d1 >= d2)
    col = xp.where(pick0[..., None], col0, xp.where(pick1[..., None], col1, col2))
    near_pi = cos_t < 0
    col_norm = _masked_sqrt((col * col).sum(-1), xp)
    axis = col / xp.where(near_pi, col_norm, xp.ones_like(col_norm))[..., None]
    # a a^T fixes the axis only up to sign; v = sin(t) a (sin t >= 0) supplies it. At exactly pi
    # v = 0 and either sign is the same rotation.
    axis = xp.where(((axis * v).sum(-1) < 0)[..., None], -axis, axis)
    omega_pi = axis * theta[..., None]

    return xp.where(near_pi[..., None], omega_pi, omega_v)


def _rotate(R: Any, vec: Any) -> Any:
    """R (..., 3, 3) applied to vec (..., 3), broadcasting the leading dimensions."""
    return (R @ vec[..., None])[..., 0]


# --------------------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------------------


def axis_angle_to_matrix(omega: ArrayLike) -> np.ndarray:
    """Rotation matrix of an axis-angle vector (Rodrigues' formula).

    Stable for tiny angles (Taylor series of sin(t)/t and (1 - cos t)/t^2 below t = 1e-3) and exact
    at ``omega = 0``. Angles beyond pi are fine (the rotation is periodic).

    Args:
        omega: (..., 3) axis-angle vectors, ``angle * unit_axis`` with the angle in radians.

    Returns:
        (..., 3, 3) rotation matrices.

    Raises:
        ValueError: if ``omega`` is not (..., 3) or not finite.
    """
    return _exp_so3(_as_array(omega, "omega", (3,)), np)


def matrix_to_axis_angle(R: ArrayLike) -> np.ndarray:
    """Axis-angle vector of a rotation matrix, with ``|omega|`` in [0, pi].

    Accurate near 0 (series of asin(s)/s) and near pi (axis from the symmetric part of R). At exactly
    pi the axis sign is arbitrary; either sign maps back to the same R. Slightly non-orthonormal input
    (e.g. a float32 matrix) gives a nearby finite result, never NaN.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3) axis-angle vectors.

    Raises:
        ValueError: if ``R`` is not (..., 3, 3) or not finite.
    """
    return _log_so3(_as_array(R, "R", (3, 3)), np)


def rotation_angle(R: ArrayLike) -> np.ndarray | float:
    """Geodesic angle of rotation matrices, in radians in [0, pi].

    Computed as atan2(|vee(R - R^T)| / 2, (trace R - 1) / 2), which is accurate near 0 and pi and
    cannot leave [0, pi] (no NaN from ``arccos`` of a trace pushed past +-1 by rounding).

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (...) angles in radians (a numpy scalar for a single matrix).

    Raises:
        ValueError: if ``R`` is not (..., 3, 3) or not finite.
    """
    return _angle_parts(_as_array(R, "R", (3, 3)), np)[3]


def rotation_distance_deg(R1: ArrayLike, R2: ArrayLike) -> np.ndarray | float:
    """Geodesic distance between rotations, the angle of ``R1^T R2``, in degrees in [0, 180].

    Args:
        R1: (..., 3, 3) rotation matrices.
        R2: (..., 3, 3) rotation matrices, broadcastable against ``R1``.

    Returns:
        (...) angles in degrees.

    Raises:
        ValueError: if either input is not (..., 3, 3) or not finite.
    """
    R1 = _as_array(R1, "R1", (3, 3))
    R2 = _as_array(R2, "R2", (3, 3))
    return np.degrees(rotation_angle(np.swapaxes(R1, -1, -2) @ R2))


def quat_wxyz_to_matrix(q_wxyz: ArrayLike) -> np.ndarray:
    """Rotation matrix of a scalar-first (MuJoCo order) quaternion; ``q`` is normalised first.

    Args:
        q_wxyz: (..., 4) quaternions ``[w, x, y, z]``, any nonzero norm; ``q`` and ``-q`` agree.

    Returns:
        (..., 3, 3) rotation matrices.

    Raises:
        ValueError: if ``q_wxyz`` is not (..., 4), not finite, or has (near) zero norm.
    """
    q = _as_array(q_wxyz, "q_wxyz", (4,))
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if q.size and norm.min() < 1e-12:
        index = tuple(int(i) for i in np.argwhere(norm[..., 0] < 1e-12)[0])
        raise ValueError(f"q_wxyz has zero norm at index {index}: {q[index]}")
    return _unit_quat_matrix(*np.moveaxis(q / norm, -1, 0), np)


def matrix_to_quat_wxyz(R: ArrayLike) -> np.ndarray:
    """Scalar-first (MuJoCo order) unit quaternion of a rotation matrix, with ``w >= 0``.

    Goes through :func:`matrix_to_axis_angle`, so it inherits its accuracy near 0 and pi:
    ``q = [cos(t/2), sin(t/2) a]`` and ``t <= pi`` gives ``w >= 0``.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) unit quaternions ``[w, x, y, z]``.

    Raises:
        ValueError: if ``R`` is not (..., 3, 3) or not finite.
    """
    omega = matrix_to_axis_angle(R)
    theta_sq = (omega * omega).sum(-1)
    # sin(t/2) / t = 0.5 * sinc(t/2): stable at t = 0.
    xyz = omega * (0.5 * _sinc_from_sq(0.25 * theta_sq, np))[..., None]
    # |omega| can exceed pi by an ulp (unit axis rounding); clamp so that w = cos(t/2) stays >= 0.
    w = np.cos(0.5 * np.minimum(np.sqrt(theta_sq), np.pi))
    q = np.concatenate([w[..., None], xyz], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_xyzw_to_wxyz(q_xyzw: ArrayLike) -> np.ndarray:
    """Reorder scalar-last (robosuite/scipy) quaternions to scalar-first (MuJoCo).

    Args:
        q_xyzw: (..., 4) quaternions ``[x, y, z, w]``.

    Returns:
        (..., 4) quaternions ``[w, x, y, z]`` (not renormalised).
    """
    return np.roll(_as_array(q_xyzw, "q_xyzw", (4,)), 1, axis=-1)


def quat_wxyz_to_xyzw(q_wxyz: ArrayLike) -> np.ndarray:
    """Reorder scalar-first (MuJoCo) quaternions to scalar-last (robosuite/scipy).

    Args:
        q_wxyz: (..., 4) quaternions ``[w, x, y, z]``.

    Returns:
        (..., 4) quaternions ``[x, y, z, w]`` (not renormalised).
    """
    return np.roll(_as_array(q_wxyz, "q_wxyz", (4,)), -1, axis=-1)


def random_rotation(rng: np.random.Generator, size: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Rotations drawn uniformly (Haar measure) on SO(3).

    A normalised 4-D standard normal is uniform on the unit quaternion sphere, which double covers
    SO(3) uniformly.

    Args:
        rng: numpy random generator.
        size: batch shape; ``None`` for a single rotation.

    Returns:
        (*size, 3, 3) rotation matrices.
    """
    _check_generator(rng)
    return quat_wxyz_to_matrix(rng.standard_normal(_batch_shape(size) + (4,)))


def random_rotation_of_angle(
    angle_deg: float, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
) -> np.ndarray:
    """Rotations by exactly ``angle_deg`` about axes drawn uniformly on the unit sphere.

    This is the hand-eye calibration noise model: the geodesic distance of the result from the
    identity is ``angle_deg`` (to rounding), only the axis is random.

    Args:
        angle_deg: rotation angle in degrees, in [0, 180].
        rng: numpy random generator.
        size: batch shape; ``None`` for a single rotation.

    Returns:
        (*size, 3, 3) rotation matrices.

    Raises:
        ValueError: if ``angle_deg`` is not a finite number in [0, 180].
    """
    _check_generator(rng)
    angle = float(_as_array(angle_deg, "angle_deg"))
    if not 0.0 <= angle <= 180.0:
        raise ValueError(f"angle_deg must be in [0, 180] (the geodesic angle of the rotation), got {angle}")
    axis = rng.standard_normal(_batch_shape(size) + (3,))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis_angle_to_matrix(axis * np.radians(angle))


# --------------------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------------------


def make_pose(R_a_b: ArrayLike, t_a_b: ArrayLike) -> np.ndarray:
    """Homogeneous transform ``T_a_b`` from its rotation and translation.

    Args:
        R_a_b: (..., 3, 3) rotation matrices.
        t_a_b: (..., 3) translations (origin of b in a), broadcastable against ``R_a_b``.

    Returns:
        (..., 4, 4) transforms.

    Raises:
        ValueError: on wrong shapes, non-finite input or a ``R_a_b`` that is not a rotation.
    """
    R = _as_rotation(R_a_b, "R_a_b")
    t = _as_array(t_a_b, "t_a_b", (3,))
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_inverse(T_a_b: ArrayLike) -> np.ndarray:
    """Inverse of rigid transforms in closed form: ``T_b_a = [R^T, -R^T t; 0, 1]``.

    Args:
        T_a_b: (..., 4, 4) rigid transforms.

    Returns:
        (..., 4, 4) transforms ``T_b_a``.

    Raises:
        ValueError: on wrong shapes, non-finite input or a transform that is not rigid.
    """
    T = _as_pose(T_a_b, "T_a_b")
    R_b_a = np.swapaxes(T[..., :3, :3], -1, -2)
    T_b_a = np.zeros_like(T)
    T_b_a[..., :3, :3] = R_b_a
    T_b_a[..., :3, 3] = -_rotate(R_b_a, T[..., :3, 3])
    T_b_a[..., 3, 3] = 1.0
    return T_b_a


def transform_points(T_a_b: ArrayLike, p_b: ArrayLike) -> np.ndarray:
    """Map points from frame b to frame a: ``p_a = R_a_b p_b + t_a_b``.

    Args:
        T_a_b: (..., 4, 4) transforms; a single (4, 4) applies to every point.
        p_b: (..., 3) points, e.g. (N, 3); leading dimensions broadcast against those of ``T_a_b``
            (for (B, 4, 4) poses and (B, N, 3) points pass ``T_a_b[:, None]``).

    Returns:
        (..., 3) points in frame a.

    Raises:
        ValueError: on wrong shapes or non-finite input.
    """
    T = _as_array(T_a_b, "T_a_b", (4, 4))
    p = _as_array(p_b, "p_b", (3,))
    return _rotate(T[..., :3, :3], p) + T[..., :3, 3]


def mujoco_to_opencv_rotation(R_world_cam_mujoco: ArrayLike) -> np.ndarray:
    """Camera orientation with MuJoCo axes (-z forward, y up) to OpenCV axes (z forward, y down).

    Args:
        R_world_cam_mujoco: (..., 3, 3) camera orientations (e.g. MuJoCo's ``cam_xmat`` reshaped).

    Returns:
        (..., 3, 3) ``R_world_cam_mujoco @ R_MUJOCO_OPENCV``.
    """
    return _as_array(R_world_cam_mujoco, "R_world_cam_mujoco", (3, 3)) @ R_MUJOCO_OPENCV


def opencv_to_mujoco_rotation(R_world_cam_opencv: ArrayLike) -> np.ndarray:
    """Camera orientation with OpenCV axes to MuJoCo axes (the inverse of, and equal to,
    :func:`mujoco_to_opencv_rotation`, since ``R_MUJOCO_OPENCV`` is an involution).

    Args:
        R_world_cam_opencv: (..., 3, 3) camera orientations.

    Returns:
        (..., 3, 3) ``R_world_cam_opencv @ R_MUJOCO_OPENCV``.
    """
    return _as_array(R_world_cam_opencv, "R_world_cam_opencv", (3, 3)) @ R_MUJOCO_OPENCV


def _flip_camera_axes_pose(T_world_cam: ArrayLike, name: str) -> np.ndarray:
    T = _as_array(T_world_cam, name, (4, 4)).copy()
    T[..., :3, :3] = T[..., :3, :3] @ R_MUJOCO_OPENCV
    return T


def mujoco_to_opencv_pose(T_world_cam_mujoco: ArrayLike) -> np.ndarray:
    """Camera pose ``T_world_cam`` with MuJoCo camera axes to OpenCV axes (position unchanged).

    Args:
        T_world_cam_mujoco: (..., 4, 4) camera poses.

    Returns:
        (..., 4, 4) camera poses with rotation ``R @ R_MUJOCO_OPENCV``.
    """
    return _flip_camera_axes_pose(T_world_cam_mujoco, "T_world_cam_mujoco")


def opencv_to_mujoco_pose(T_world_cam_opencv: ArrayLike) -> np.ndarray:
    """Camera pose ``T_world_cam`` with OpenCV camera axes to MuJoCo axes (position unchanged).

    Args:
        T_world_cam_opencv: (..., 4, 4) camera poses.

    Returns:
        (..., 4, 4) camera poses with rotation ``R @ R_MUJOCO_OPENCV``.
    """
    return _flip_camera_axes_pose(T_world_cam_opencv, "T_world_cam_opencv")


# --------------------------------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------------------------------


def look_at(
    eye: ArrayLike,
    target: ArrayLike,
    up: ArrayLike = (0.0, 0.0, 1.0),
    roll_deg: ArrayLike = 0.0,
) -> np.ndarray:
    """Orientation ``R_world_cam`` (OpenCV axes) of a camera at ``eye`` looking at ``target``.

    The optical axis z points from ``eye`` to ``target``; x = normalise(z x up) is image-right and
    y = z x x is image-down, so ``up`` appears towards the top of the image. ``roll_deg`` then turns
    the camera about its optical axis: positive roll turns the camera clockwise as seen from behind
    it (a right-handed rotation about +z, taking x towards y), so the scene in the image turns
    counter-clockwise by the same angle.

    Args:
        eye: (..., 3) camera positions in the world frame.
        target: (..., 3) points the optical axis passes through, broadcastable against ``eye``.
        up: (3,) or (..., 3) world direction that should point up in the image; need not be unit
            or exactly perpendicular to the viewing direction.
        roll_deg: scalar or (...) roll about the optical axis in degrees.

    Returns:
        (..., 3, 3) rotations ``R_world_cam`` whose columns are the camera x, y, z axes in the world.

    Raises:
        ValueError: if ``eye`` equals ``target``, the viewing direction is parallel to ``up``, or an
            input has a wrong shape or is not finite.
    """
    eye = _as_array(eye, "eye", (3,))
    target = _as_array(target, "target", (3,))
    up = _as_array(up, "up", (3,))
    roll = _as_array(roll_deg, "roll_deg")

    forward = target - eye
    distance = np.linalg.norm(forward, axis=-1, keepdims=True)
    if (distance < 1e-12).any():
        raise ValueError(f"eye and target coincide: eye = {eye.tolist()}, target = {target.tolist()}")
    z_cam = forward / distance
    up_unit = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-300)
    x_cam = np.cross(z_cam, up_unit)
    sin_between = np.linalg.norm(x_cam, axis=-1, keepdims=True)
    if (sin_between < 1e-9).any():
        raise ValueError(
            f"viewing direction {np.broadcast_to(z_cam, x_cam.shape).tolist()} is parallel to "
            f"up {up.tolist()} (or up is zero): the camera's roll is undefined"
        )
    x_cam = x_cam / sin_between
    y_cam = np.cross(z_cam, x_cam)
    R_world_cam = np.stack([x_cam, y_cam, z_cam], axis=-1)
    # Roll about the camera's own z axis, hence right-multiplied.
    R_cam_rolled = axis_angle_to_matrix(np.radians(roll)[..., None] * np.array([0.0, 0.0, 1.0]))
    return R_world_cam @ R_cam_rolled


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole intrinsics that reproduce MuJoCo's rendering of a camera with vertical fov ``fovy_deg``.

    ``f = 0.5 * height / tan(fovy/2)`` for both axes (square pixels) and principal point
    ``(width / 2, height / 2)``, in the continuous, top-left-origin pixel coordinates described in
    the module docstring (pixel centres at ``i + 0.5``).

    Args:
        fovy_deg: MuJoCo ``cam_fovy``, vertical field of view in degrees, in (0, 180).
        width: image width W in pixels.
        height: image height H in pixels.

    Returns:
        (3, 3) intrinsics ``K = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]]``.

    Raises:
        ValueError: if ``fovy_deg`` is not in (0, 180) or a size is not a positive integer.
    """
    fovy = float(_as_array(fovy_deg, "fovy_deg"))
    if not 0.0 < fovy < 180.0:
        raise ValueError(f"fovy_deg must be in (0, 180), got {fovy}")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    f = 0.5 * height / np.tan(0.5 * np.radians(fovy))
    return np.array([[f, 0.0, 0.5 * width], [0.0, f, 0.5 * height], [0.0, 0.0, 1.0]])


def project_points(K: ArrayLike, T_cam_world: ArrayLike, p_world: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to pixels with a pinhole camera (OpenCV camera axes).

    Args:
        K: (3, 3) intrinsics, e.g. from :func:`intrinsics_from_fovy`.
        T_cam_world: (4, 4) world-to-camera transform (the inverse of the camera pose
            ``T_world_cam``), or (..., 4, 4) broadcasting against the points' leading dimensions.
        p_world: (..., 3) points in the world frame, e.g. (N, 3).

    Returns:
        ``(uv, depth)``: (..., 2) pixel coordinates (u = column, v = row, continuous, top-left origin,
        see the module docstring) and (...) depths z along the optical axis. Points with
        ``depth <= 0`` (at or behind the camera) get ``uv = NaN`` rather than a mirrored position;
        check ``depth > 0`` to select visible points.

    Raises:
        ValueError: on wrong shapes or non-finite input.
    """
    K = _as_array(K, "K")
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {K.shape}")
    p_in_cam = transform_points(T_cam_world, p_world)
    depth = p_in_cam[..., 2]
    in_front = depth > 0
    # Divide only where z > 0 so points behind the camera raise no warnings and come out NaN.
    xy_normalised = p_in_cam[..., :2] / np.where(in_front, depth, 1.0)[..., None]
    uv = xy_normalised @ K[:2, :2].T + K[:2, 2]
    uv[~in_front] = np.nan
    return uv, depth


# --------------------------------------------------------------------------------------------------
# CamVLA action-frame conversion
# --------------------------------------------------------------------------------------------------


def bound_preserving_direction(v: ArrayLike, bound: float = 1.0) -> np.ndarray:
    """Scale vectors whose largest component exceeds ``bound`` back onto the box, keeping direction.

    Clipping each component separately would bend the commanded direction; scaling the whole vector
    by ``bound / max_i |v_i|`` keeps it and lands on the box ``[-bound, bound]^n``.

    Args:
        v: (..., n) vectors (the last dimension is the vector).
        bound: positive half-width of the box.

    Returns:
        (..., n) vectors; those already inside the box are returned unchanged.

    Raises:
        ValueError: if ``v`` is not finite or ``bound`` is not a positive finite number.
    """
    v = np.asarray(v, dtype=np.float64)
    if v.ndim == 0 or v.shape[-1] == 0:
        raise ValueError(f"v must have shape (..., n) with n >= 1, got {v.shape}")
    _check_finite(v, "v")
    bound = float(_as_array(bound, "bound"))
    if bound <= 0:
        raise ValueError(f"bound must be positive, got {bound}")
    return _bound_vectors(v, bound)


def _bound_vectors(v: np.ndarray, bound: float) -> np.ndarray:
    largest = np.abs(v).max(axis=-1, keepdims=True)
    # Exactly 1 (bit-identical output) inside the box, bound / largest outside it.
    return v * (bound / np.maximum(largest, bound))


def _validated_action_inputs(
    R_base_cam: ArrayLike, action: ArrayLike, action_name: str
) -> tuple[np.ndarray, np.ndarray]:
    action = _as_array(action, f"action {action_name}", (_ACTION_DIM,))
    R = _as_rotation(R_base_cam, "R_base_cam")
    try:
        np.broadcast_shapes(R.shape[:-2], action.shape[:-1])
    except ValueError:
        raise ValueError(
            f"R_base_cam batch shape {R.shape[:-2]} does not broadcast against action {action_name} "
            f"batch shape {action.shape[:-1]}"
        ) from None
    return R, action


def _rotate_action(R: Any, action: Any, xp: ModuleType) -> tuple[Any, Any, Any]:
    """Rotate the dp and dr parts of 7-D actions by R; returns (dp, dr, gripper) broadcast together."""
    dp, dr = _rotate(R, action[..., 0:3]), _rotate(R, action[..., 3:6])
    # A batch of rotations applied to one action broadcasts the untouched gripper along with it.
    gripper = xp.broadcast_to(action[..., 6:7], dp.shape[:-1] + (1,))
    return dp, dr, gripper


def camera_to_base_action(R_base_cam: ArrayLike, a_cam: ArrayLike, bound: bool = True) -> np.ndarray:
    """Express a camera-frame delta action in the robot base frame (CamVLA's action composition).

    ``a_base = [R dp, R dr, g]``. Rotating a vector inside the unit box can leave it (up to sqrt(3)
    per component), so with ``bound`` the translation and the rotation 3-vectors are each passed
    through :func:`bound_preserving_direction` (bound 1) separately; the gripper is never changed.

    Args:
        R_base_cam: (3, 3) or (..., 3, 3) camera orientation in the base frame (OpenCV axes),
            broadcasting against the action's leading dimensions.
        a_cam: (..., 7) actions ``[dp, dr, g]`` in the camera frame.
        bound: whether to bring the rotated parts back into [-1, 1].

    Returns:
        (..., 7) actions in the base frame.

    Raises:
        ValueError: if ``a_cam`` is not (..., 7) or not finite, or ``R_base_cam`` is not a
            (..., 3, 3) rotation (orthonormal within 1e-4, det > 0).
    """
    R, a_cam = _validated_action_inputs(R_base_cam, a_cam, "a_cam")
    dp, dr, gripper = _rotate_action(R, a_cam, np)
    if bound:
        dp, dr = _bound_vectors(dp, 1.0), _bound_vectors(dr, 1.0)
    return np.concatenate([dp, dr, gripper], axis=-1)


def base_to_camera_action(R_base_cam: ArrayLike, a_base: ArrayLike) -> np.ndarray:
    """Express a base-frame delta action in the camera frame: ``a_cam = [R^T dp, R^T dr, g]``.

    Never bounded: this produces exact training labels, the inverse of unbounded
    :func:`camera_to_base_action`.

    Args:
        R_base_cam: (3, 3) or (..., 3, 3) camera orientation in the base frame (OpenCV axes).
        a_base: (..., 7) actions ``[dp, dr, g]`` in the base frame.

    Returns:
        (..., 7) actions in the camera frame.

    Raises:
        ValueError: as :func:`camera_to_base_action`.
    """
    R, a_base = _validated_action_inputs(R_base_cam, a_base, "a_base")
    return np.concatenate(_rotate_action(np.swapaxes(R, -1, -2), a_base, np), axis=-1)


# --------------------------------------------------------------------------------------------------
# torch versions (for policies; differentiable, dtype/device preserving, no bounding)
# --------------------------------------------------------------------------------------------------


def axis_angle_to_matrix_torch(omega: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`axis_angle_to_matrix`; differentiable, with finite gradients at 0.

    Args:
        omega: (..., 3) axis-angle vectors.

    Returns:
        (..., 3, 3) rotation matrices, same dtype and device.
    """
    import torch

    _check_shape(omega.shape, "omega", (3,))
    return _exp_so3(omega, torch)


def quat_wxyz_to_matrix_torch(q_wxyz: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`quat_wxyz_to_matrix` (``q`` and ``-q`` agree), differentiable.

    A zero quaternion (robosuite reports one for a relative pose it has not computed yet) gives the
    zero matrix rather than NaNs: this runs inside a network's forward pass, where raising is no help.

    Args:
        q_wxyz: (..., 4) quaternions ``[w, x, y, z]``.

    Returns:
        (..., 3, 3) rotation matrices, same dtype and device.
    """
    import torch

    _check_shape(q_wxyz.shape, "q_wxyz", (4,))
    q = q_wxyz / torch.linalg.vector_norm(q_wxyz, dim=-1, keepdim=True).clamp_min(1e-12)
    R = _unit_quat_matrix(*q.unbind(-1), torch)
    zero = (q_wxyz == 0).all(dim=-1)[..., None, None]
    return torch.where(zero, torch.zeros_like(R), R)


def matrix_to_axis_angle_torch(R: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`matrix_to_axis_angle`; differentiable with finite gradients at the
    identity (the map is smooth there) and finite values and gradients near and at pi.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3) axis-angle vectors with norm in [0, pi].
    """
    import torch

    _check_shape(R.shape, "R", (3, 3))
    return _log_so3(R, torch)


def rotation_angle_torch(R: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`rotation_angle` (radians). The angle is not differentiable at the
    identity (like ``|x|`` at 0); there the gradient is 0 rather than NaN.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (...) angles in [0, pi].
    """
    import torch

    _check_shape(R.shape, "R", (3, 3))
    return _angle_parts(R, torch)[3]


def camera_to_base_action_torch(R_base_cam: torch.Tensor, a_cam: torch.Tensor) -> torch.Tensor:
    """Torch version of unbounded :func:`camera_to_base_action`: ``[R dp, R dr, g]``, differentiable.

    Args:
        R_base_cam: (3, 3) or (..., 3, 3) rotations, broadcasting against the action batch.
        a_cam: (..., 7) camera-frame actions.

    Returns:
        (..., 7) base-frame actions.
    """
    import torch

    _check_shape(a_cam.shape, "action a_cam", (_ACTION_DIM,))
    _check_shape(R_base_cam.shape, "R_base_cam", (3, 3))
    return torch.cat(_rotate_action(R_base_cam, a_cam, torch), -1)


def check_rotation(R: ArrayLike, name: str = "R", atol: float = _ROTATION_TOL) -> np.ndarray:
    """``R`` (..., 3, 3) as a float64 array, or ValueError naming ``name`` if it is not a rotation."""
    arr = _as_array(R, name, (3, 3))
    _check_rotation(arr, name, atol)
    return arr
