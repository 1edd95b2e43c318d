"""Scripted experts: privileged-state waypoint policies acting in the robot base frame.

One expert per task, each a phase machine over shared primitives (servo to a pose, open/close the
gripper until the fingers settle, pick with retries, carry a held object, follow a hinge joint),
reading the end-effector pose from ``obs["proprio"]`` and object poses from the simulator. Actions
are 7-D base-frame OSC_POSE deltas in [-1, 1], so the experts work for any supported robot and for
a robot base rotated about the vertical.

Example:
    >>> import camvla_suite
    >>> from camvla_suite.experts import make_expert
    >>> env = camvla_suite.make_env("Lift", camera=None, horizon=150)
    >>> expert = make_expert("Lift", env)
    >>> obs, info = env.reset(seed=0)
    >>> expert.reset()
    >>> for _ in range(150):
    ...     obs, reward, terminated, truncated, info = env.step(expert.act(obs))
    ...     if info["success"]:
    ...         break
    >>> info["success"]
    True
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

import numpy as np

from camvla_suite.experts.base import ScriptedExpert
from camvla_suite.experts.door import DoorExpert
from camvla_suite.experts.tabletop import LiftExpert, NutAssemblySquareExpert, PickPlaceCanExpert, StackExpert

__all__ = [
    "DoorExpert",
    "LiftExpert",
    "NutAssemblySquareExpert",
    "PickPlaceCanExpert",
    "ScriptedExpert",
    "StackExpert",
    "make_expert",
]


def make_expert(task: str, env: Any, noise: float = 0.0, rng: np.random.Generator | None = None) -> ScriptedExpert:
    """The scripted expert of a task (:data:`camvla_suite.tasks.TASKS` says which).

    Args:
        task: a registered robosuite task name.
        env: that task's env from :func:`camvla_suite.make_env` (any robot, any base yaw).
        noise: std of Gaussian noise added to the translation and rotation action components.
        rng: generator of that noise.

    Returns:
        The expert; call ``reset()`` after each ``env.reset`` and ``act(obs)`` each step.

    Raises:
        ValueError: unknown task, or an env made for another task.
    """
    from camvla_suite.tasks import get_task  # the registry imports the expert classes from here

    expert = get_task(task).expert
    # make_env subclasses the task class (base rotation, fast rendering): look through the MRO.
    if not any(cls.__name__ == task for cls in type(env.unwrapped.rs_env).__mro__):
        raise ValueError(f"the {task} expert needs a {task} env, got {type(env.unwrapped.rs_env).__name__}")
    return expert(env, noise=noise, rng=rng)
