"""Gymnasium wrappers of camvla_suite, one job per file.

- :class:`RobosuiteAdapter` (defined in :mod:`camvla_suite.adapter`, the layer below): robosuite task ->
  gymnasium (seeding, truncation, uint8 images).
- :class:`RandomizeCameraExtrinsics`: a new camera view per episode, or a drifting camera.
- :class:`CameraCentricAction`: the policy acts in the camera frame; composed with a hand-eye source.
- :class:`CameraFrameProprio`: end-effector proprio expressed in the camera frame.
- :func:`wrappers.stack.camera_stack`: the stack evaluation, PPO and the demo build, in one order.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

from camvla_suite.adapter import RobosuiteAdapter  # noqa: E402
from wrappers.camera_centric_action import CameraCentricAction  # noqa: E402
from wrappers.camera_extrinsics import RandomizeCameraExtrinsics  # noqa: E402
from wrappers.camera_frame_proprio import CameraFrameProprio  # noqa: E402
from wrappers.hand_eye import GroundTruthHandEye, HandEyeSource, NoisyHandEye, PredictedHandEye  # noqa: E402

__all__ = [
    "CameraCentricAction",
    "CameraFrameProprio",
    "GroundTruthHandEye",
    "HandEyeSource",
    "NoisyHandEye",
    "PredictedHandEye",
    "RandomizeCameraExtrinsics",
    "RobosuiteAdapter",
]
