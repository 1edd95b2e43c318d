"""Express the proprio state in the observing camera's frame (the paper's calibrated-state variants).

Changes: ``obs["proprio"]``'s end-effector pose, from the robot base frame to the camera frame
(OpenCV axes), using the ground-truth hand-eye of the camera that took the observation:
``p_in_cam = R_base_cam^T (p_in_base - t_base_cam)`` and ``R_cam_eef = R_base_cam^T R_base_eef``
(stored as axis-angle). The gripper entries are unchanged, and so are the spaces. This needs a
calibrated camera; it is what CamVLA-star / CamVLA-ddagger see.

Needs: a Dict observation with ``"proprio"`` laid out as the adapter's ``proprio_slices``
(``eef_pos`` 0:3, ``eef_axis_angle`` 3:6, ``gripper`` 6:) and ``info["T_base_cam"]``.

Example:
    >>> import numpy as np, camvla_suite
    >>> from wrappers import CameraFrameProprio
    >>> env = CameraFrameProprio(camvla_suite.make_env("Lift", image_size=64))
    >>> obs, info = env.reset(seed=0)
    >>> p_cam = obs["proprio"][:3]            # gripper position in the camera frame
    >>> bool(p_cam[2] > 0)                     # in front of the camera
    True
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from camvla_suite import geometry
from wrappers.hand_eye import ground_truth_rotation


class CameraFrameProprio(gym.Wrapper):
    """Proprio end-effector pose in the camera frame (see the module docstring).

    Raises:
        ValueError: the observation space has no 3+3+n ``"proprio"`` Box.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict) or "proprio" not in space.spaces:
            raise ValueError(f"CameraFrameProprio needs a Dict observation with 'proprio', got {space}")
        if space["proprio"].shape[0] < 6:
            raise ValueError(
                f"'proprio' must start with eef position and axis-angle (>= 6 dims), got {space['proprio'].shape}"
            )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._to_camera(obs, info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._to_camera(obs, info), reward, terminated, truncated, info

    @staticmethod
    def _to_camera(obs: dict[str, np.ndarray], info: dict[str, Any]) -> dict[str, np.ndarray]:
        R_base_cam = ground_truth_rotation(info)
        t_base_cam = np.asarray(info["T_base_cam"], dtype=np.float64)[:3, 3]
        proprio = np.asarray(obs["proprio"], dtype=np.float64)
        p_in_cam = R_base_cam.T @ (proprio[:3] - t_base_cam)
        R_cam_eef = R_base_cam.T @ geometry.axis_angle_to_matrix(proprio[3:6])
        out = dict(obs)
        out["proprio"] = np.concatenate([p_in_cam, geometry.matrix_to_axis_angle(R_cam_eef), proprio[6:]]).astype(
            obs["proprio"].dtype
        )
        return out
