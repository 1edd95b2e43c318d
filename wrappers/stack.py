"""The env stack every consumer builds (evaluation, PPO, the demo): one function, one order.

``env`` (a :func:`camvla_suite.make_env` env) -> :class:`~wrappers.RandomizeCameraExtrinsics` (a view
per episode, optionally drifting) -> :class:`~wrappers.CameraFrameProprio` (for policies that read
the proprio in the camera frame) -> :class:`~wrappers.CameraCentricAction` (for policies that act in
the camera frame, composed with the given hand-eye source).

Example:
    >>> import camvla_suite
    >>> from wrappers.stack import camera_stack
    >>> env = camera_stack(camvla_suite.make_env("Lift", image_size=32), camvla_suite.ViewGrid.train(45),
    ...                    action_frame="camera", hand_eye="ground_truth")
    >>> type(env).__name__, type(env.env).__name__
    ('CameraCentricAction', 'RandomizeCameraExtrinsics')
    >>> env.close()
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym

from camvla_suite.views import DriftingCamera, View, ViewGrid, ViewSampler
from wrappers.camera_centric_action import CameraCentricAction
from wrappers.camera_extrinsics import RandomizeCameraExtrinsics
from wrappers.camera_frame_proprio import CameraFrameProprio
from wrappers.hand_eye import HandEyeSource

FRAMES = ("base", "camera")


def camera_stack(
    env: gym.Env,
    views: ViewGrid | Sequence[View] | ViewSampler | View,
    *,
    pivot: str | Sequence[float] = "workspace",
    drift: DriftingCamera | None = None,
    state_frame: str = "base",
    action_frame: str = "base",
    hand_eye: str | HandEyeSource | Callable | None = None,
    noise_deg: float | None = None,
) -> gym.Env:
    """Wrap ``env`` for a policy that reads its proprio in ``state_frame`` and acts in ``action_frame``.

    Args:
        env: the task env (its ``unwrapped`` a :class:`~camvla_suite.adapter.RobosuiteAdapter`).
        views, pivot, drift: the camera's views (see :class:`~wrappers.RandomizeCameraExtrinsics`).
        state_frame: ``"base"`` or ``"camera"`` (adds :class:`~wrappers.CameraFrameProprio`).
        action_frame: ``"base"`` or ``"camera"`` (adds :class:`~wrappers.CameraCentricAction`).
        hand_eye, noise_deg: the rotation camera-frame actions are composed with (``"ground_truth"``,
            ``"noisy"`` with ``noise_deg``, a source or a predictor); only for ``action_frame="camera"``.

    Raises:
        ValueError: an unknown frame, or a hand-eye source given for base-frame actions (nothing
            would use it) or missing for camera-frame ones.
    """
    for name, frame in (("state_frame", state_frame), ("action_frame", action_frame)):
        if frame not in FRAMES:
            raise ValueError(f"{name} must be one of {FRAMES}, got {frame!r}")
    if action_frame == "base" and (hand_eye is not None or noise_deg is not None):
        raise ValueError(f"hand_eye={hand_eye!r} is for camera-frame actions; action_frame='base' composes nothing")
    if action_frame == "camera" and hand_eye is None:
        raise ValueError("action_frame='camera' needs a hand-eye source: 'ground_truth', 'noisy' or a predictor")
    env = RandomizeCameraExtrinsics(env, views, pivot=pivot, drift=drift)
    if state_frame == "camera":
        env = CameraFrameProprio(env)
    if action_frame == "camera":
        env = CameraCentricAction(env, hand_eye=hand_eye, noise_deg=noise_deg)
    return env
