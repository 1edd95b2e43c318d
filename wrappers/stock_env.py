"""Stock robosuite envs (a raw ``robosuite.make`` env, or robosuite's own ``GymWrapper``) under our wrappers.

Our :class:`~camvla_suite.adapter.RobosuiteAdapter` reports the observing camera's hand-eye in ``info``; a
stock env does not. :class:`LiveFrames` computes it from the live simulation exactly as the
adapter does (the controller's base site, the camera's ``cam_xmat`` in OpenCV axes), and says in
which frame the arm's OSC reads delta actions (``input_ref_frame``: base or world), so a
camera-frame action can be composed with ``R_base_cam`` or ``R_world_cam``.

Example:
    >>> import robosuite
    >>> from robosuite.wrappers import GymWrapper
    >>> from wrappers import CameraCentricAction
    >>> raw = robosuite.make("Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
    ...                      use_camera_obs=True, camera_names="agentview", camera_heights=64, camera_widths=64)
    >>> env = CameraCentricAction(GymWrapper(raw))   # or CameraCentricAction(raw)
    >>> obs, info = env.reset(seed=0)
    >>> info["T_base_cam"].shape
    (4, 4)
    >>> env.close()
"""

from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np

from camvla_suite import geometry
from camvla_suite.adapter import (
    camera_pose,
    check_supported,
    controller_base_pose,
    guard_render_context_teardown,
    input_ref_frame,
)

log = logging.getLogger(__name__)


def is_robosuite_env(env) -> bool:
    from robosuite.environments.base import MujocoEnv

    return isinstance(env, MujocoEnv)


def as_gymnasium(env) -> gym.Env:
    """A gymnasium env as it is; a raw robosuite env in robosuite's ``GymWrapper`` (logged)."""
    if isinstance(env, gym.Env):
        return env
    if is_robosuite_env(env):
        from robosuite.wrappers import GymWrapper

        name = type(env).__name__
        log.info("%s is a raw robosuite env: adapted to gymnasium with robosuite.wrappers.GymWrapper", name)
        return GymWrapper(env)
    raise TypeError(f"expected a gymnasium env or a robosuite env, got {type(env).__name__}")


def find_robosuite_env(env):
    """The robosuite env at the bottom of a wrapper stack, or None (a non-robosuite gymnasium env)."""
    seen = 0
    while env is not None and seen < 64:  # wrapper chains are short; the bound guards against cycles
        if is_robosuite_env(env):
            return env
        env = getattr(env, "env", None)
        seen += 1
    return None


class LiveFrames:
    """Hand-eye of one camera of a stock robosuite env, read from the live simulation.

    Args:
        rs_env: the robosuite env (single arm, delta OSC_POSE in the base or world frame).
        camera: the observing camera; default the env's first camera (``camera_names[0]``).

    Raises:
        ValueError: an unsupported robot/controller (two arms, absolute input, another
            controller), or an unknown camera.
    """

    def __init__(self, rs_env, camera: str | None = None):
        check_supported(rs_env, ref_frames=("base", "world"))
        guard_render_context_teardown()
        self.rs_env = rs_env
        names = list(getattr(rs_env, "camera_names", None) or [])
        self.camera = camera or (names[0] if names else "agentview")
        camera_pose(rs_env.sim, self.camera)  # fails now, naming the cameras, if it does not exist
        #: ``"base"`` or ``"world"``: the frame the OSC reads delta actions in.
        self.ref_frame = input_ref_frame(rs_env)

    def T_world_base(self) -> np.ndarray:
        return controller_base_pose(self.rs_env)

    def T_base_cam(self) -> np.ndarray:
        """``p_base = T_base_cam @ p_cam`` (4, 4), OpenCV camera axes, from the current state."""
        return geometry.pose_inverse(self.T_world_base()) @ camera_pose(self.rs_env.sim, self.camera)

    def R_ref_base(self) -> np.ndarray:
        """Rotation taking base-frame vectors into the controller's input frame (identity for base)."""
        return np.eye(3) if self.ref_frame == "base" else self.T_world_base()[:3, :3]

    def __repr__(self) -> str:
        return f"LiveFrames({type(self.rs_env).__name__}, camera={self.camera!r}, input_ref_frame={self.ref_frame!r})"
