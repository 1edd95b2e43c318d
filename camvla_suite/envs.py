"""Build robosuite tasks as gymnasium environments.

:func:`make_env` is the one entry point: it creates the robosuite task with the settings this
project relies on (no robosuite-side camera observations, soft resets, no ``done`` on the
horizon), optionally rotates the robot base about the world vertical (to test frames with a base
that is not aligned with the world) and decimates the visual meshes for fast offscreen rendering,
then wraps it in :class:`camvla_suite.adapter.RobosuiteAdapter`.

Example:
    >>> import camvla_suite
    >>> env = camvla_suite.make_env("Lift", robot="Panda", camera="agentview", image_size=84)
    >>> obs, info = env.reset(seed=0)
    >>> obs["image"].shape, obs["image"].dtype
    ((84, 84, 3), dtype('uint8'))
    >>> env.close()
"""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first mujoco import

from camvla_suite.adapter import RobosuiteAdapter, controller_base_pose  # noqa: E402

#: The single-arm robots whose default arm controller is OSC_POSE with delta input in the base frame.
SUPPORTED_ROBOTS = ("Panda", "Sawyer", "UR5e", "IIWA", "Jaco", "Kinova3")

#: Render qualities: "fast" decimates visual-only meshes and turns off floor reflection.
RENDER_QUALITIES = ("fast", "full")


def make_env(
    task: str,
    robot: str = "Panda",
    camera: str | Sequence[str] | None = "agentview",
    image_size: int | tuple[int, int] = 84,
    *,
    render_quality: str = "fast",
    hard_reset: bool = False,
    horizon: int | None = None,
    control_freq: float = 20,
    terminate_on_success: bool = False,
    object_obs: bool = False,
    base_yaw_deg: float = 0.0,
    render_size: int | tuple[int, int] | None = None,
    seed: int | None = None,
    **robosuite_kwargs: Any,
):
    """Create a robosuite manipulation task wrapped as a gymnasium environment.

    Args:
        task: robosuite environment name, e.g. ``"Lift"``, ``"Stack"``, ``"PickPlaceCan"``.
        robot: a single-arm robot, one of :data:`SUPPORTED_ROBOTS` (others may work if their arm
            runs OSC_POSE with delta input in the base frame; the adapter checks it).
        camera: the observing camera (``obs["image"]``), or a sequence whose first entry is the
            observing camera and whose others appear as ``obs["image_<name>"]``; None for no
            images at all (privileged-state rollouts, e.g. collecting demonstrations whose images
            are rendered later from the saved states).
        image_size: image side in pixels, or ``(height, width)``.
        render_quality: ``"fast"`` (decimated visual meshes, no floor reflection, no
            multisampling; physics is untouched) or ``"full"`` (stock robosuite visuals).
        hard_reset: rebuild the simulation on every reset, as stock robosuite does (~1.8 s per reset
            here instead of ~70 ms). Off by default; note that Lift re-samples its cube size only on a
            hard reset.
        horizon: episode length in control steps after which ``truncated`` is set; robosuite's task
            default when None.
        control_freq: control steps per simulated second.
        terminate_on_success: set ``terminated`` when the task succeeds.
        object_obs: add ``obs["object"]``, the task's privileged object state (float32).
        base_yaw_deg: rotate the robot base about the world vertical by this angle (degrees).
        render_size: size of ``env.render()`` frames; the image size when None.
        seed: seed of robosuite's RNG before the first ``reset``; ``reset(seed=...)`` re-seeds it.
        **robosuite_kwargs: forwarded to ``robosuite.make`` (e.g. ``controller_configs``).

    Returns:
        A :class:`camvla_suite.adapter.RobosuiteAdapter`.

    Raises:
        ValueError: unknown task, render quality or bad sizes; a robot/controller that is not a
            single arm with delta OSC_POSE in the base frame.
    """
    import robosuite
    from robosuite.environments.manipulation.two_arm_env import TwoArmEnv

    if render_quality not in RENDER_QUALITIES:
        raise ValueError(f"render_quality must be one of {RENDER_QUALITIES}, got {render_quality!r}")
    if task not in robosuite.ALL_ENVIRONMENTS or _is_internal_task(task):
        known = sorted(name for name in robosuite.ALL_ENVIRONMENTS if not _is_internal_task(name))
        raise ValueError(f"unknown robosuite task {task!r}; known: {known}")
    if not isinstance(robot, str):
        raise ValueError(f"robot must be the name of one single-arm robot, got {robot!r}")
    if robot not in robosuite.ALL_ROBOTS:
        raise ValueError(
            f"unknown robot {robot!r}; the supported single-arm robots are {list(SUPPORTED_ROBOTS)} "
            f"(robosuite knows {sorted(robosuite.ALL_ROBOTS)})"
        )
    if not np.isfinite(base_yaw_deg):
        raise ValueError(f"base_yaw_deg must be finite, got {base_yaw_deg}")
    cameras = [] if camera is None else [camera] if isinstance(camera, str) else list(camera)
    height, width = _size_pair(image_size, "image_size")
    render_hw = _size_pair(render_size, "render_size") if render_size is not None else (height, width)
    for key in ("use_camera_obs", "has_renderer", "has_offscreen_renderer", "ignore_done"):
        if key in robosuite_kwargs:
            raise ValueError(f"{key} is managed by make_env and cannot be overridden")
    if horizon is not None:
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        robosuite_kwargs["horizon"] = int(horizon)

    task_cls = robosuite.environments.base.REGISTERED_ENVS[task]
    if issubclass(task_cls, TwoArmEnv):
        raise ValueError(f"{task} is a two-arm task; camvla_suite supports single-arm tasks (one hand-eye, one base)")
    env_cls = _task_class(task_cls, render_quality == "fast")
    rs_env = env_cls(
        robots=robot,
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=False,  # the adapter renders itself, after the step, from a consistent state
        use_object_obs=True,
        ignore_done=True,  # the adapter reports the horizon as `truncated`
        hard_reset=hard_reset,
        control_freq=control_freq,
        seed=seed,
        camvla_base_yaw_deg=float(base_yaw_deg),
        **robosuite_kwargs,
    )
    return RobosuiteAdapter(
        rs_env,
        cameras=cameras,
        image_size=(height, width),
        render_size=render_hw,
        terminate_on_success=terminate_on_success,
        object_obs=object_obs,
    )


def _size_pair(size: int | tuple[int, int], name: str) -> tuple[int, int]:
    pair = (size, size) if np.isscalar(size) else tuple(size)
    if len(pair) != 2 or any(int(s) != s or int(s) < 8 for s in pair):
        raise ValueError(f"{name} must be an int >= 8 or (height, width) of such ints, got {size!r}")
    return int(pair[0]), int(pair[1])


def _is_internal_task(name: str) -> bool:
    """The subclasses :func:`_task_class` registers in robosuite (``Lift_CamvlaFast``), not tasks of their own."""
    return name.endswith(("_CamvlaFast", "_CamvlaFull"))


@functools.cache
def _task_class(base_cls: type, fast_render: bool) -> type:
    """A subclass of a robosuite task that edits its model before every compile.

    robosuite rebuilds the model from ``_load_model`` on each hard reset, so model edits (base
    rotation, decimated meshes) must live there to survive it. The subclass is cached per task so
    robosuite's registry gains one entry per task, not one per env.
    """

    def __init__(self, *args, camvla_base_yaw_deg: float = 0.0, **kwargs):
        self._camvla_base_yaw_deg = camvla_base_yaw_deg
        base_cls.__init__(self, *args, **kwargs)

    def _load_model(self):
        base_cls._load_model(self)
        for robot in self.robots:
            _exclude_first_link_contact(self.model, robot.robot_model)
            if self._camvla_base_yaw_deg != 0.0:
                robot.robot_model.set_base_ori(np.array([0.0, 0.0, np.deg2rad(self._camvla_base_yaw_deg)]))
        if fast_render:
            from camvla_suite.rendering import apply_fast_rendering

            # No MSAA: it is half the cost of a small frame on a software rasteriser (~6.5 -> ~3 ms
            # at 84x84 here); edges alias a little, masks are unchanged (tests/test_rendering.py).
            self._camvla_render_report = apply_fast_rendering(self.model, multisample=False)

    suffix = "Fast" if fast_render else "Full"
    return type(f"{base_cls.__name__}_Camvla{suffix}", (base_cls,), {"__init__": __init__, "_load_model": _load_model})


def _exclude_first_link_contact(model, robot_model) -> None:
    """Exclude contacts between the arm's first moving link and the body it hangs from.

    MuJoCo filters parent-child contacts except when the parent is welded to the world, which an
    arm's base always is. robosuite 1.5.2's Sawyer has its ``right_l0`` link resting on the arm
    base's collision geom, and that contact's friction locks joint ``right_j0`` (the arm cannot
    swing sideways at all). Robots without such a contact are unaffected.
    """
    first_joint = robot_model.joints[0]
    parents = {child: parent for parent in model.worldbody.iter("body") for child in parent}
    for joint in model.worldbody.iter("joint"):
        if joint.get("name") == first_joint:
            body = parents.get(joint)
            parent = parents.get(body)
            if body is not None and parent is not None and parent.tag == "body":
                model.contact.append(ET.Element("exclude", body1=parent.get("name"), body2=body.get("name")))
            return


#: Pivot choices of :func:`make_orbit`.
PIVOTS = ("workspace", "optical_axis", "base")

#: The workspace pivot sits this far above the work surface: the middle of the volume the hand
#: works in (objects on the table, the gripper above them), so both stay in frame at every azimuth.
WORKSPACE_PIVOT_HEIGHT = 0.1


def work_surface_centre(rs_env) -> np.ndarray:
    """World point at the centre of the task's work surface: the table top, or between PickPlace's bins."""
    if hasattr(rs_env, "bin1_pos") and hasattr(rs_env, "bin2_pos"):
        return (np.asarray(rs_env.bin1_pos, dtype=np.float64) + np.asarray(rs_env.bin2_pos, dtype=np.float64)) / 2
    if hasattr(rs_env, "table_offset"):
        return np.asarray(rs_env.table_offset, dtype=np.float64).copy()
    raise ValueError(f"{type(rs_env).__name__} has no table or bins; pass an explicit pivot (3 numbers)")


def workspace_centre(rs_env) -> np.ndarray:
    """The default orbit pivot: :data:`WORKSPACE_PIVOT_HEIGHT` above the work surface's centre."""
    return work_surface_centre(rs_env) + np.array([0.0, 0.0, WORKSPACE_PIVOT_HEIGHT])


def make_orbit(env, camera: str | None = None, pivot: str | Sequence[float] = "workspace"):
    """The :class:`~camvla_suite.views.Orbit` of a camera of a :class:`~camvla_suite.adapter.RobosuiteAdapter`.

    Azimuth 0 is always the canonical camera's position; the camera looks at the pivot.

    Args:
        env: the adapter (or any wrapper around it).
        camera: camera name (default: the observing camera).
        pivot: ``"workspace"`` (10 cm above the centre of the table top, or between PickPlace's
            bins: objects and gripper stay in frame on every azimuth), ``"optical_axis"`` (where the canonical camera's
            optical axis meets the work surface: azimuth 0 is then exactly the canonical camera),
            ``"base"`` (the robot base, the paper's choice) or a world point (3,).
    """
    adapter = env.unwrapped
    T_world_cam, fovy = adapter.canonical_camera_pose(camera)
    return orbit_around(adapter.rs_env, T_world_cam, fovy, pivot)


def orbit_around(rs_env, T_world_cam: np.ndarray, fovy: float, pivot: str | Sequence[float] = "workspace"):
    """The :class:`~camvla_suite.views.Orbit` of a camera whose canonical pose is ``(T_world_cam, fovy)``
    in robosuite env ``rs_env`` (ours or a stock one); ``pivot`` as for :func:`make_orbit`."""
    from camvla_suite.views import Orbit

    if isinstance(pivot, str):
        if pivot == "workspace":
            return Orbit.from_camera(T_world_cam, fovy, pivot=workspace_centre(rs_env))
        if pivot == "optical_axis":
            surface = work_surface_centre(rs_env)[2]
            return Orbit.from_camera(T_world_cam, fovy, surface_height=surface)
        if pivot == "base":
            return Orbit.from_camera(T_world_cam, fovy, pivot=controller_base_pose(rs_env)[:3, 3])
        raise ValueError(f"pivot must be one of {PIVOTS} or a world point (3,), got {pivot!r}")
    point = np.asarray(pivot, dtype=np.float64)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"pivot must be one of {PIVOTS} or 3 finite numbers, got {pivot!r}")
    return Orbit.from_camera(T_world_cam, fovy, pivot=point)
