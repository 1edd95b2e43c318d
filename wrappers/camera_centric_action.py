"""Let the policy act in the observing camera's frame (CamVLA's camera-centric action).

Changes: the meaning of the action. The policy's action is ``a_c = [dp_c (3), dr_c (3), g]`` in
the camera frame (OpenCV axes: x right, y down, z forward), each component in ``[-1, 1]``. It is
composed into the base frame as ``a_b = [R dp_c, R dr_c, g]`` with ``R = R_base_cam`` from a
hand-eye source (ground truth, noisy ground truth, or a predictor), then each 3-vector is bounded
*as a whole*: if a component of ``R dp_c`` exceeds 1, the vector is scaled down until it fits,
keeping its direction. (Clipping per axis after composition, as robosuite would, bends the
direction of motion.) The gripper command is passed through untouched. Translation and
axis-angle rotation deltas are free vectors, so only the rotation of the hand-eye matters.

The rotation used is the one of the camera that took the observation the policy acted on
(``info["T_base_cam"]`` of the previous ``reset``/``step``), so a drifting camera is handled.
``info`` gains ``action_camera`` (the action received), ``action_base`` (the action executed) and
``R_base_cam_used``.

Wraps: our env (:func:`camvla_suite.make_env`, whose ``info`` reports ``T_base_cam``), robosuite's
own ``GymWrapper``, or a raw robosuite env (put in a ``GymWrapper`` automatically, with a log line).
For the stock ones the hand-eye of the observing camera (``camera``, default the env's first) is
computed from the live simulation as the adapter does (:class:`~wrappers.stock_env.LiveFrames`) and
added to ``info``; an arm whose OSC reads deltas in the world frame (``input_ref_frame="world"``) is
driven with ``R_world_cam = R_world_base R_base_cam``, so ``info["action_base"]`` is then in the
world frame. Any gymnasium env with a 7-D Box action in ``[-1, 1]`` that reports
``info["T_base_cam"]`` works too.

Example:
    >>> import numpy as np, camvla_suite
    >>> from wrappers import CameraCentricAction
    >>> env = CameraCentricAction(camvla_suite.make_env("Lift", image_size=64), hand_eye="ground_truth")
    >>> obs, info = env.reset(seed=0)
    >>> a_cam = np.array([0, 0, 0.5, 0, 0, 0, -1.0])      # move along the optical axis
    >>> obs, r, term, trunc, info = env.step(a_cam)
    >>> bool(np.allclose(info["action_base"][:3], info["T_base_cam"][:3, :3] @ a_cam[:3]))
    True
    >>> env.close()
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from camvla_suite import geometry
from camvla_suite.adapter import RobosuiteAdapter
from wrappers.hand_eye import HandEyeSource, make_hand_eye_source
from wrappers.stock_env import LiveFrames, as_gymnasium, find_robosuite_env

ACTION_DIM = 7


class CameraCentricAction(gym.ActionWrapper):
    """Camera-frame actions composed into the base frame (see the module docstring).

    Args:
        env: our env, robosuite's ``GymWrapper``, a raw robosuite env, or any env with a 7-D Box
            action in [-1, 1] whose info carries ``T_base_cam``.
        hand_eye: ``"ground_truth"``, ``"noisy"`` (with ``noise_deg``), a
            :class:`~wrappers.hand_eye.HandEyeSource`, or a predictor ``obs -> R/T/omega``.
        noise_deg: rotation noise (degrees) about a random axis, re-sampled every step, for
            ``hand_eye="noisy"``.
        camera: for a stock robosuite env, the observing camera whose hand-eye is used (default:
            its first camera). Our env reports its own observing camera's.

    Raises:
        TypeError: ``env`` is neither a gymnasium nor a robosuite env.
        ValueError: the action space is not a 7-D Box in [-1, 1]; a stock env whose arm is not
            a single delta OSC_POSE in the base or world frame, or an unknown camera; a bad
            hand-eye spec; at ``step``, an action of the wrong shape or with NaN/inf.
    """

    def __init__(
        self,
        env,
        hand_eye: str | HandEyeSource | Callable = "ground_truth",
        noise_deg: float | None = None,
        camera: str | None = None,
    ):
        env = as_gymnasium(env)
        super().__init__(env)
        rs_env = None if isinstance(env.unwrapped, RobosuiteAdapter) else find_robosuite_env(env)
        if camera is not None and rs_env is None:
            raise ValueError(
                f"camera={camera!r} picks the camera of a stock robosuite env; this env reports its own hand-eye "
                "(for our env, choose the observing camera in make_env)"
            )
        #: The live hand-eye of a stock robosuite env (None when the env reports ``T_base_cam``).
        self.frames = LiveFrames(rs_env, camera) if rs_env is not None else None
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or space.shape != (ACTION_DIM,):
            raise ValueError(f"CameraCentricAction needs a Box action space of shape (7,), got {space}")
        if not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
            raise ValueError(f"CameraCentricAction needs actions in [-1, 1], got low={space.low}, high={space.high}")
        self.hand_eye = make_hand_eye_source(hand_eye, noise_deg)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self._rng = np.random.default_rng()
        self._obs = None
        self._info: dict[str, Any] = {}
        self._last: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, 0xAC7])
        self._obs, self._info = self.env.reset(seed=seed, options=options)
        return self._obs, self._with_hand_eye(self._info)

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a_base = self.action(action)
        obs, reward, terminated, truncated, info = self.env.step(a_base)
        self._obs, self._info = obs, info
        info = self._with_hand_eye(info)
        info.update(self._last)
        return obs, reward, terminated, truncated, info

    def _with_hand_eye(self, info: dict[str, Any]) -> dict[str, Any]:
        """``info`` with the live ``T_base_cam`` of a stock env added (a copy)."""
        info = dict(info)
        if self.frames is not None and "T_base_cam" not in info:
            info["T_base_cam"] = self.frames.T_base_cam()
        return info

    def action(self, action) -> np.ndarray:
        """Compose one camera-frame action (7,) into the base frame, bounded, direction kept."""
        a_cam = np.asarray(action, dtype=np.float64)
        if a_cam.shape != (ACTION_DIM,):
            raise ValueError(f"camera-frame action must have shape (7,), got {a_cam.shape}")
        if not np.all(np.isfinite(a_cam)):
            raise ValueError(f"camera-frame action must be finite, got {a_cam}")
        info = self._info
        if self.frames is not None and "T_base_cam" not in info:  # a stock env: read now, from the live state
            info = {**info, "T_base_cam": self.frames.T_base_cam()}
        R_base_cam = self.hand_eye.rotation(self._obs, info, self._rng)
        R_ref_cam = R_base_cam if self.frames is None else self.frames.R_ref_base() @ R_base_cam
        a_base = geometry.camera_to_base_action(R_ref_cam, a_cam, bound=True)
        self._last = {"action_camera": a_cam, "action_base": a_base, "R_base_cam_used": R_base_cam}
        return a_base  # float64: a float32 cast would perturb the executed action by ~1e-8
