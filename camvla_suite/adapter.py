"""A gymnasium adapter for single-arm robosuite manipulation tasks.

robosuite's own ``GymWrapper`` fails gymnasium's and SB3's checkers, seeds the global RNG (so
``reset(seed=s)`` does not reproduce), reports the horizon as ``terminated`` and flattens images
into float boxes. This adapter fixes each of those:

- ``reset(seed=s)`` re-seeds robosuite's own generator (shared, in place, by the robot's
  initial-joint noise and the object placement samplers), so two resets with the same seed give
  identical observations;
- the horizon is reported as ``truncated``; success terminates only if asked;
- observations are a ``Dict`` with uint8 HWC top-down image(s) and float32 proprio in the robot
  **base** frame (``[eef_pos (3), eef_axis_angle (3), gripper_qpos (n)]``), plus, optionally,
  the task's object state;
- images are rendered by the adapter after the control step, from the post-step state (``forward``
  first), so an image can be reproduced exactly by replaying the saved simulator state;
- cameras can be moved in place (:meth:`set_camera_pose`, :class:`CameraRig`); the move survives hard resets;
- ``info`` carries ``T_base_cam`` (4x4, OpenCV camera axes) and ``intrinsics`` (3x3) of the
  observing camera, ``success`` and ``is_success`` (the key SB3 reads).

The action is robosuite's 7-D ``[dp (3), dr (3, axis-angle), g]`` in ``[-1, 1]``, in the base frame
(OSC_POSE, delta input). Tasks whose tool has no gripper dof (Wipe) keep the same 7-D layout, so
one policy can serve every task; their ``g`` is ignored. Anything else (another controller,
absolute input, several arms) is rejected in ``__init__`` with the reason.

Example:
    >>> import camvla_suite
    >>> env = camvla_suite.make_env("Lift", image_size=64)   # returns a RobosuiteAdapter
    >>> obs, info = env.reset(seed=1)
    >>> sorted(obs), info["T_base_cam"].shape
    (['image', 'proprio'], (4, 4))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> env.close()
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from camvla_suite import geometry
from camvla_suite.control import ControlLoop

#: Keys of ``obs`` (besides extra cameras' ``image_<name>``).
IMAGE_KEY, PROPRIO_KEY, OBJECT_KEY = "image", "proprio", "object"


class RobosuiteAdapter(gym.Env):
    """Gymnasium view of a robosuite single-arm task (see the module docstring).

    Args:
        rs_env: a robosuite env created with ``use_camera_obs=False``, ``ignore_done=True`` and an
            offscreen renderer (what :func:`camvla_suite.make_env` does).
        cameras: camera names; the first is the observing camera (``obs["image"]``). Empty for
            an env without images (then ``info`` has no hand-eye either).
        image_size: ``(height, width)`` of observation images.
        render_size: ``(height, width)`` of ``render()`` frames.
        terminate_on_success: set ``terminated`` when the task succeeds.
        object_obs: add ``obs["object"]``.

    Raises:
        TypeError: ``rs_env`` is not a robosuite environment.
        ValueError: unsupported robot/controller, unknown camera, or env flags this adapter needs.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        rs_env,
        cameras: Sequence[str] = ("agentview",),
        image_size: tuple[int, int] = (84, 84),
        render_size: tuple[int, int] | None = None,
        terminate_on_success: bool = False,
        object_obs: bool = False,
    ):
        from robosuite.environments.base import MujocoEnv

        if not isinstance(rs_env, MujocoEnv):
            raise TypeError(f"rs_env must be a robosuite environment, got {type(rs_env).__name__}")
        check_supported(rs_env)
        if getattr(rs_env, "use_camera_obs", False):
            raise ValueError("create the robosuite env with use_camera_obs=False: the adapter renders images itself")
        if not rs_env.ignore_done:
            raise ValueError("create the robosuite env with ignore_done=True: the adapter handles the horizon")
        if not rs_env.has_offscreen_renderer:
            raise ValueError("create the robosuite env with has_offscreen_renderer=True")
        self.rs_env = rs_env
        # robosuite's step, bit for bit, at ~1.35x the speed (camvla_suite.control); env.step otherwise
        self._control = ControlLoop(rs_env) if ControlLoop.supports(rs_env) else None
        self._live_sim = LiveSim(rs_env)
        self.cameras = list(cameras)
        known = set(rs_env.sim.model.camera_names)
        for name in self.cameras:
            if name not in known:
                raise ValueError(f"unknown camera {name!r}; this model has {sorted(known)}")
        self.camera = self.cameras[0] if self.cameras else None
        self.image_size = tuple(int(s) for s in image_size)
        self.render_size = tuple(int(s) for s in (render_size or image_size))
        self.terminate_on_success = bool(terminate_on_success)
        self.object_obs = bool(object_obs)
        self.render_mode = "rgb_array"
        self.metadata = {**self.metadata, "render_fps": float(rs_env.control_freq)}
        self._arm = rs_env.robots[0].arms[0]
        #: Moves world-fixed cameras and keeps them moved across resets.
        self.rig = CameraRig(rs_env)
        self._step_count = 0
        self._last_images: dict[str, np.ndarray] = {}
        self._reuse_images = False  # see reuse_images_next_step

        n_grip = len(self._gripper_qpos())
        #: Named slices of ``obs["proprio"]``.
        self.proprio_slices = {"eef_pos": slice(0, 3), "eef_axis_angle": slice(3, 6), "gripper": slice(6, 6 + n_grip)}
        spaces = {IMAGE_KEY: _image_space(self.image_size)} if self.cameras else {}
        spaces.update({f"{IMAGE_KEY}_{name}": _image_space(self.image_size) for name in self.cameras[1:]})
        spaces[PROPRIO_KEY] = gym.spaces.Box(-np.inf, np.inf, (6 + n_grip,), np.float32)
        #: Named slices of ``obs["object"]`` (robosuite's object observables, e.g. ``SquareNut_quat``:
        #: quaternions are x, y, z, w); empty without ``object_obs``.
        self.object_slices: dict[str, slice] = self.object_layout() if self.object_obs else {}
        if self.object_obs:
            spaces[OBJECT_KEY] = gym.spaces.Box(-np.inf, np.inf, self.object_state().shape, np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        #: False for a tool without gripper dof (Wipe): the action's last entry is then ignored.
        self.has_gripper_action = rs_env.action_dim == 7
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            # robosuite shares one Generator between the robot and the placement samplers: set its
            # state in place so every holder of the reference is re-seeded.
            self.rs_env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        self.rs_env.reset()
        self.rig.apply()  # a hard reset rebuilt the model and lost the moves
        self._step_count = 0
        self._reuse_images = False
        return self._observe(), self._info(success=bool(self.rs_env._check_success()))

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        action = action if self.has_gripper_action else action[:6]
        reward = self._control.step(action)[0] if self._control is not None else self.rs_env.step(action)[1]
        self._step_count += 1
        success = bool(self.rs_env._check_success())
        terminated = self.terminate_on_success and success
        truncated = self._step_count >= self.rs_env.horizon
        return self._observe(), float(reward), terminated, truncated, self._info(success)

    def reuse_images_next_step(self) -> None:
        """Let the next :meth:`step` return the current frames instead of rendering new ones.

        For a caller that reads images only now and then (a policy executing action chunks looks at
        a frame once per chunk): rendering is most of a step's cost. One step only; resets always
        render. The proprio, object state, reward and info are computed as usual.
        """
        self._reuse_images = bool(self._last_images)

    def render(self) -> np.ndarray:
        """RGB frame (H, W, 3) uint8, top-down, of the observing camera at ``render_size``."""
        if self.camera is None:
            raise RuntimeError("this env was made without a camera (camera=None): nothing to render")
        if self.render_size == self.image_size and self.camera in self._last_images:
            return self._last_images[self.camera].copy()
        return self.render_camera(self.camera, self.render_size)

    def close(self):
        self.rs_env.close()

    # ------------------------------------------------------------------ frames and cameras
    @property
    def _robot(self):
        return self.rs_env.robots[0]

    @property
    def sim(self) -> LiveSim:
        """A handle on the simulation that stays valid across hard resets.

        robosuite's hard reset builds a new ``MjSim``; this handle forwards every attribute to the
        current one, so ``sim = env.unwrapped.sim`` can be cached. (Objects fetched from it, such
        as ``sim.data``, belong to the simulation of that moment.)
        """
        return self._live_sim

    def T_world_base(self) -> np.ndarray:
        """Pose of the controller's base frame in the world, (4, 4).

        This is the frame robosuite's OSC interprets ``input_ref_frame="base"`` actions in: the
        ``<robot>_<arm>_center`` site, read exactly as the controller reads it.
        """
        return controller_base_pose(self.rs_env)

    def T_world_cam(self, camera: str | None = None) -> np.ndarray:
        """Current pose of a camera in the world, OpenCV axes, (4, 4)."""
        return camera_pose(self.sim, camera or self.camera)

    def T_base_cam(self, camera: str | None = None) -> np.ndarray:
        """Hand-eye transform of a camera (OpenCV axes), (4, 4): ``p_base = T_base_cam @ p_cam``."""
        return geometry.pose_inverse(self.T_world_base()) @ self.T_world_cam(camera)

    def T_base_eef(self) -> np.ndarray:
        """End-effector (OSC reference site) pose in the base frame, (4, 4)."""
        site = self._robot.eef_site_id[self._arm]
        T_world_eef = geometry.make_pose(self.sim.data.site_xmat[site].reshape(3, 3), self.sim.data.site_xpos[site])
        return geometry.pose_inverse(self.T_world_base()) @ T_world_eef

    def fovy_deg(self, camera: str | None = None) -> float:
        return float(self.sim.model.cam_fovy[self.sim.model.camera_name2id(camera or self.camera)])

    def intrinsics(self, camera: str | None = None, size: tuple[int, int] | None = None) -> np.ndarray:
        """Pinhole matrix K (3, 3) of a camera for images of ``size`` (default: the observation size)."""
        height, width = size or self.image_size
        return geometry.intrinsics_from_fovy(self.fovy_deg(camera), width, height)

    def canonical_camera_pose(self, camera: str | None = None) -> tuple[np.ndarray, float]:
        """The camera's pose as the task built it (before any move): ``(T_world_cam, fovy_deg)``."""
        return self.rig.canonical_pose(camera or self.camera)

    def set_camera_pose(self, T_world_cam: np.ndarray, fovy_deg: float | None = None, camera: str | None = None):
        """Move a world-fixed camera in place (:meth:`CameraRig.set_pose`); the move survives resets.

        Args:
            T_world_cam: (4, 4) camera pose in the world, OpenCV axes.
            fovy_deg: vertical field of view; unchanged when None.
            camera: camera name (default: the observing camera).
        """
        self.rig.set_pose(camera or self.camera, T_world_cam, fovy_deg)

    def restore_camera(self, camera: str | None = None):
        """Put a moved camera back where the task built it."""
        self.rig.restore(camera or self.camera)

    def render_camera(self, camera: str, size: tuple[int, int] | None = None, segmentation: bool = False):
        """Render a camera now: uint8 (H, W, 3) RGB, top-down rows (the one place images are flipped).

        With ``segmentation=True`` returns int32 (H, W, 2): MuJoCo (object type, object id) per pixel.
        """
        height, width = size or self.image_size
        context = self.sim._render_context_offscreen
        if context is not None:
            # robosuite does not make its GL context current before rendering: with several envs
            # in one process, the last-created context would draw this scene with its own state.
            context.gl_ctx.make_current()
        image = self.sim.render(width=width, height=height, camera_name=camera, segmentation=segmentation)
        return np.ascontiguousarray(image[::-1])  # MuJoCo's framebuffer is bottom-up

    # ------------------------------------------------------------------ internals
    def _observe(self) -> dict[str, np.ndarray]:
        # Derived quantities (xpos, cam_xpos, site poses) after mj_step still belong to the
        # pre-integration state; forward once so images and proprio describe the saved state.
        self.sim.forward()
        obs = {}
        reuse, self._reuse_images = self._reuse_images, False
        if not reuse:
            self._last_images = {name: self.render_camera(name) for name in self.cameras}
        for i, name in enumerate(self.cameras):
            obs[IMAGE_KEY if i == 0 else f"{IMAGE_KEY}_{name}"] = self._last_images[name]
        obs[PROPRIO_KEY] = self._proprio()
        if self.object_obs:
            obs[OBJECT_KEY] = self.object_state().astype(np.float32)
        return obs

    def _proprio(self) -> np.ndarray:
        T_base_eef = self.T_base_eef()
        omega = geometry.matrix_to_axis_angle(T_base_eef[:3, :3])
        return np.concatenate([T_base_eef[:3, 3], omega, self._gripper_qpos()]).astype(np.float32)

    def _gripper_qpos(self) -> np.ndarray:
        idx = self._robot._ref_gripper_joint_pos_indexes.get(self._arm)
        return np.array(self.sim.data.qpos[idx] if idx is not None else [], dtype=np.float64)

    def object_state(self) -> np.ndarray:
        """The task's privileged object state now, float64 in robosuite's ``object-state`` layout
        (:meth:`object_layout`), whether or not ``obs`` carries it."""
        # Recomputed from the current (forwarded) state, like the images; no cameras are involved.
        rs_obs = self.rs_env._get_observations(force_update=True)
        return np.asarray(rs_obs.get("object-state", np.zeros(0)), dtype=np.float64)

    def object_layout(self) -> dict[str, slice]:
        """Where each object observable sits in robosuite's ``object-state``: the enabled, active
        observables of modality "object", in the order robosuite concatenates them."""
        rs = self.rs_env
        rs_obs = rs._get_observations(force_update=True)
        slices, start = {}, 0
        for name, observable in rs._observables.items():
            if observable.modality == "object" and observable.is_enabled() and observable.is_active():
                size = int(np.asarray(rs_obs[name]).size)
                slices[name] = slice(start, start + size)
                start += size
        total = int(np.asarray(rs_obs.get("object-state", np.zeros(0))).size)
        if start != total:
            raise RuntimeError(f"object observables {list(slices)} span {start} values, object-state has {total}")
        return slices

    def _info(self, success: bool) -> dict[str, Any]:
        info = {"success": success, "is_success": success}
        if self.camera is not None:
            info["T_base_cam"] = self.T_base_cam()
            info["intrinsics"] = self.intrinsics()
        return info


def guard_render_context_teardown() -> None:
    """Make robosuite free a GL render context *in that context* (idempotent; patches robosuite 1.5).

    robosuite's ``MjRenderContext.__del__`` frees its ``MjrContext`` (framebuffers, textures) in
    whichever GL context is current, not its own. With two envs in one process, dropping or
    hard-resetting one deletes the GL objects of the other by name: the survivor then renders
    near-white frames and all-background segmentation, silently
    (``tests/test_envs.py::test_freeing_one_env_leaves_the_other_rendering``). The replacement makes
    its own context current to free it, then makes the previously current EGL context current again.
    """
    from robosuite.utils.binding_utils import MjRenderContext

    if getattr(MjRenderContext.__del__, "_camvla_guard", False):
        return

    def free_in_own_context(self):
        gl_ctx = getattr(self, "gl_ctx", None)
        con = getattr(self, "con", None)
        if gl_ctx is None or con is None:
            return
        restore = _current_egl_context_restorer(gl_ctx)
        try:
            gl_ctx.make_current()
            con.free()
            gl_ctx.free()
        except Exception:  # like robosuite: a finaliser must not raise (e.g. at interpreter exit)
            pass
        finally:
            restore()

    free_in_own_context._camvla_guard = True
    MjRenderContext.__del__ = free_in_own_context


def _current_egl_context_restorer(freed_gl_ctx):
    """A callable that makes the EGL context current before the free current again (no-op otherwise)."""
    import sys

    egl_module = sys.modules.get("robosuite.renderers.context.egl_context")
    freed = getattr(freed_gl_ctx, "_context", None)
    if egl_module is None or freed is None:
        return lambda: None
    EGL = egl_module.EGL
    previous = EGL.eglGetCurrentContext()
    if not previous or previous.address == freed.address:
        return lambda: None
    return lambda: EGL.eglMakeCurrent(egl_module.EGL_DISPLAY, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, previous)


class CameraRig:
    """The world-fixed cameras of a robosuite env, movable in place and kept moved across resets.

    A move writes the model's ``cam_pos`` / ``cam_quat`` / ``cam_fovy`` (then ``forward``). robosuite's
    hard reset rebuilds the model from XML and loses it: :class:`RobosuiteAdapter` calls :meth:`apply`
    after each reset; for a stock env (robosuite's ``GymWrapper`` or a raw env, whose reset renders the
    first observation itself) :meth:`keep_across_resets` re-applies the moves inside robosuite's reset,
    after the model is rebuilt and before the observation is rendered.

    Args:
        rs_env: the robosuite env.
    """

    def __init__(self, rs_env):
        guard_render_context_teardown()
        self.rs_env = rs_env
        model = rs_env.sim.model
        #: ``name -> (cam_pos, R_mujoco, fovy)`` as the task built each camera.
        self._canonical = {name: self._read(name) for name in model.camera_names}
        self._moves: dict[str, tuple[np.ndarray, np.ndarray, float | None]] = {}
        self._hooked = False

    def canonical_pose(self, camera: str) -> tuple[np.ndarray, float]:
        """``(T_world_cam, fovy_deg)`` of a camera as the task built it (OpenCV axes).

        Raises:
            ValueError: an unknown camera.
        """
        pos, R_mj, fovy = self._canonical[self._known(camera)]
        return geometry.make_pose(geometry.mujoco_to_opencv_rotation(R_mj), pos), fovy

    def set_pose(self, camera: str, T_world_cam: np.ndarray, fovy_deg: float | None = None) -> None:
        """Move ``camera`` to ``T_world_cam`` (4, 4, OpenCV axes) and, if given, ``fovy_deg``.

        Raises:
            ValueError: an unknown camera, a bad pose, fovy outside (0, 180), or a camera attached
                to a moving body.
        """
        name = self._known(camera)
        T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        if T_world_cam.shape != (4, 4) or not np.all(np.isfinite(T_world_cam)):
            raise ValueError(f"T_world_cam must be a finite (4, 4) array, got shape {T_world_cam.shape}")
        geometry.check_rotation(T_world_cam[:3, :3], "T_world_cam rotation")
        if fovy_deg is not None and not 0.0 < float(fovy_deg) < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180), got {fovy_deg}")
        R_mj = geometry.opencv_to_mujoco_rotation(T_world_cam[:3, :3])
        self._moves[name] = (T_world_cam[:3, 3].copy(), R_mj, None if fovy_deg is None else float(fovy_deg))
        self._write(name, *self._moves[name])

    def restore(self, camera: str) -> None:
        """Put a moved camera back where the task built it."""
        name = self._known(camera)
        self._moves.pop(name, None)
        self._write(name, *self._canonical[name])

    def apply(self) -> None:
        """Write every move into the current model again (after a hard reset rebuilt it)."""
        for name, move in self._moves.items():
            self._write(name, *move)

    def keep_across_resets(self) -> None:
        """Re-apply the moves inside every ``rs_env.reset()``, right after robosuite's
        ``_reset_internal`` (the model is rebuilt by then; the observation is not rendered yet)."""
        if self._hooked:
            return
        reset_internal = self.rs_env._reset_internal

        def reset_internal_then_move_cameras():
            reset_internal()
            self.apply()

        self.rs_env._reset_internal = reset_internal_then_move_cameras
        self._hooked = True

    def _known(self, camera: str) -> str:
        if camera not in self._canonical:
            raise ValueError(f"unknown camera {camera!r}; this model has {sorted(self._canonical)}")
        return camera

    def _read(self, name: str) -> tuple[np.ndarray, np.ndarray, float]:
        model = self.rs_env.sim.model
        cam_id = model.camera_name2id(name)
        R_mj = geometry.quat_wxyz_to_matrix(model.cam_quat[cam_id])
        return model.cam_pos[cam_id].copy(), R_mj, float(model.cam_fovy[cam_id])

    def _write(self, name: str, pos: np.ndarray, R_mj: np.ndarray, fovy: float | None) -> None:
        sim = self.rs_env.sim
        model = sim.model
        cam_id = model.camera_name2id(name)
        if model.cam_bodyid[cam_id] != 0 or model.cam_mode[cam_id] != 0:
            body = model.body_id2name(model.cam_bodyid[cam_id])
            raise ValueError(
                f"camera {name!r} is attached to body {body!r} or tracks one; only fixed world cameras move"
            )
        model.cam_pos[cam_id] = pos
        model.cam_quat[cam_id] = geometry.matrix_to_quat_wxyz(R_mj)
        if fovy is not None:
            model.cam_fovy[cam_id] = fovy
        sim.forward()


class LiveSim:
    """Forwards attribute access to ``rs_env.sim`` of the moment (see :attr:`RobosuiteAdapter.sim`)."""

    __slots__ = ("_rs_env",)

    def __init__(self, rs_env):
        self._rs_env = rs_env

    def __getattr__(self, name: str):
        return getattr(self._rs_env.sim, name)

    def __repr__(self) -> str:
        return f"LiveSim({self._rs_env.sim!r})"


def _image_space(size: tuple[int, int]) -> gym.spaces.Box:
    return gym.spaces.Box(0, 255, (size[0], size[1], 3), np.uint8)


def controller_base_pose(rs_env) -> np.ndarray:
    """``T_world_base`` (4, 4): the frame robosuite's OSC reads ``input_ref_frame="base"`` actions in
    (the ``<robot>_<arm>_center`` site of the single arm), read exactly as the controller reads it."""
    robot = rs_env.robots[0]
    pos, R = robot.composite_controller.get_controller_base_pose(robot.arms[0])
    return geometry.make_pose(R, pos)


def camera_pose(sim, camera: str) -> np.ndarray:
    """``T_world_cam`` (4, 4) of a camera in OpenCV axes (x right, y down, z forward), from the live state."""
    known = sim.model.camera_names
    if camera not in known:
        raise ValueError(f"unknown camera {camera!r}; this model has {sorted(known)}")
    cam_id = sim.model.camera_name2id(camera)
    R_world_cam_mj = sim.data.cam_xmat[cam_id].reshape(3, 3)
    return geometry.make_pose(geometry.mujoco_to_opencv_rotation(R_world_cam_mj), sim.data.cam_xpos[cam_id])


def input_ref_frame(rs_env) -> str:
    """The frame the single arm's OSC reads delta actions in: ``"base"`` or ``"world"``."""
    robot = rs_env.robots[0]
    return robot.part_controllers[robot.arms[0]].input_ref_frame


def check_supported(rs_env, ref_frames: Sequence[str] = ("base",)) -> None:
    """Reject envs whose action is not one arm's delta OSC_POSE in one of ``ref_frames`` (and a gripper).

    Raises:
        ValueError: naming what is unsupported (several robots or arms, another controller,
            absolute input, another reference frame, extra action dofs).
    """
    from robosuite.controllers.parts.arm.osc import OperationalSpaceController

    name = type(rs_env).__name__
    if len(rs_env.robots) != 1:
        raise ValueError(f"{name} has {len(rs_env.robots)} robots; only single-arm tasks are supported")
    robot = rs_env.robots[0]
    if len(robot.arms) != 1:
        raise ValueError(f"{robot.name} has arms {robot.arms}; only single-arm robots are supported")
    arm = robot.arms[0]
    controller = robot.part_controllers.get(arm)
    if not isinstance(controller, OperationalSpaceController):
        raise ValueError(
            f"{robot.name}'s arm runs {type(controller).__name__}; camera-frame actions need OSC_POSE "
            "(their translation and axis-angle rotation rotate as vectors only under OSC)"
        )
    if not controller.use_ori:
        raise ValueError(f"{robot.name}'s arm runs OSC_POSITION; OSC_POSE (with orientation) is required")
    if controller.input_type != "delta":
        raise ValueError(
            f"{robot.name}'s OSC has input_type={controller.input_type!r}; only 'delta' actions are frame-free "
            "(an absolute target would depend on the hand-eye translation)"
        )
    if controller.input_ref_frame not in ref_frames:
        raise ValueError(
            f"{robot.name}'s OSC has input_ref_frame={controller.input_ref_frame!r}; "
            f"{' or '.join(repr(f) for f in ref_frames)} is required"
        )
    low, high = rs_env.action_spec
    if rs_env.action_dim not in (6, 7) or not (np.all(low == -1.0) and np.all(high == 1.0)):
        raise ValueError(
            f"{name}/{robot.name} has a {rs_env.action_dim}-D action in [{low.min()}, {high.max()}]; expected "
            "OSC_POSE (6) plus at most one gripper dof, in [-1, 1]. Mobile bases, torsos and multi-dof grippers "
            "are not supported"
        )
