"""Shared machinery of the scripted experts: frames, pose servoing, gripper timing, the phase machine.

An expert's plan is a generator (:meth:`ScriptedExpert._plan`) that yields one action per control
step and is written as a sequence of motion primitives (``yield from self.move_to(...)``); each
primitive names its phase in :attr:`ScriptedExpert.phase` and returns whether it reached its goal,
so retries are ordinary loops. Targets are callables re-evaluated every step, which makes every
primitive closed-loop on the privileged object state.

Frames
    Everything is expressed in the robot **base** frame (the frame of the OSC_POSE delta action):
    the end-effector pose comes from ``obs["proprio"]``, object poses from the simulator mapped
    through ``T_world_base``. A base rotated about the world vertical (``base_yaw_deg``) therefore
    changes nothing, and base +z is always the world vertical.
Gripper
    robosuite's grippers (Panda, Rethink, Robotiq 85) close along the end-effector site's x axis
    when the last action component is +1 and open at -1; the site sits between the finger pads, so
    "the grasp point" is the end-effector position. A top-down grasp has the site's z axis pointing
    down; its yaw is the base-frame heading of the closing (x) axis.
Control
    At ``a = 1`` the hand moves ~1.2 cm and turns ~0.065 rad per 20 Hz step (the OSC tracks a goal
    ``output_max`` away, velocity-like) and coasts ~1.5 cm after a stop, so a proportional law with
    a time constant of a few steps, saturated per vector, settles without overshoot.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Generator, Sequence
from typing import Any, ClassVar

import numpy as np

from camvla_suite import geometry

log = logging.getLogger(__name__)

#: A motion primitive: yields (7,) actions, returns whether it reached its goal.
Primitive = Generator[np.ndarray, None, bool]
#: A pose target: a fixed (4, 4) base-frame pose or a callable evaluated every step.
PoseTarget = np.ndarray | Callable[[], np.ndarray]

GRIP_OPEN, GRIP_CLOSE = -1.0, 1.0


def rot_z(angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` (rad) about the base vertical."""
    return geometry.axis_angle_to_matrix(np.array([0.0, 0.0, angle]))


def yaw_of(R: np.ndarray) -> float:
    """Heading (rad) of the x axis of a rotation (3, 3) projected on the horizontal plane."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi)."""
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


def nearest_symmetric_yaw(yaw: float, reference: float, period: float) -> float:
    """The angle ``yaw + k * period`` (integer k) closest to ``reference``, e.g. a cube face nearest the gripper."""
    return reference + ((yaw - reference + period / 2.0) % period) - period / 2.0


def topdown_rotation(yaw: float) -> np.ndarray:
    """End-effector orientation (3, 3) pointing straight down with its closing (x) axis at heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    # columns: x = closing axis, y = z cross x, z = approach axis (down)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def translated(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Pose (4, 4) ``T`` moved by ``offset`` (3,) in the base frame."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] += offset
    return out


class ScriptedExpert:
    """Base class: a privileged-state waypoint expert acting in the robot base frame.

    Subclasses set :attr:`task` and write :meth:`_plan`. Call :meth:`reset` after each
    ``env.reset`` (``act`` resets lazily the first time), then ``act(obs)`` once per step.

    Args:
        env: the env of :func:`camvla_suite.make_env` (or any wrapper of its adapter) for this task.
        noise: standard deviation of Gaussian noise added to the translation and rotation parts of
            each action (before the final clip to [-1, 1]); 0 for none.
        rng: generator of that noise; a fresh unseeded one when None.

    Attributes:
        phase: name of the primitive running now (``"done"`` when the plan has finished).
        done: the plan has finished; ``act`` then holds the last pose.
        steps: actions returned since :meth:`reset`.

    Raises:
        ValueError: negative or non-finite noise, or an env whose action is not 7-D.
    """

    #: robosuite task this expert solves.
    task: ClassVar[str] = ""
    #: Proportional gains: action per metre of position error and per radian of rotation error.
    kp_pos: ClassVar[float] = 18.0
    kp_rot: ClassVar[float] = 3.0
    #: Default speed limits (largest action component) of the translation and rotation parts.
    max_pos_speed: ClassVar[float] = 1.0
    max_rot_speed: ClassVar[float] = 0.6
    #: Height (m) of the pre-grasp waypoint above a top-down grasp.
    approach_height: ClassVar[float] = 0.08
    #: Whole pick-and-place cycles a plan tries before giving up.
    attempts: ClassVar[int] = 3

    def __init__(self, env: Any, noise: float = 0.0, rng: np.random.Generator | None = None):
        if not (np.isfinite(noise) and noise >= 0.0):
            raise ValueError(f"noise must be a finite standard deviation >= 0, got {noise}")
        self.env = env
        self.adapter = env.unwrapped
        if tuple(self.adapter.action_space.shape) != (7,):
            raise ValueError(f"experts drive 7-D OSC_POSE actions, got action shape {self.adapter.action_space.shape}")
        self.noise = float(noise)
        self.rng = rng if rng is not None else np.random.default_rng()
        self._plan_iter: Generator[np.ndarray, None, Any] | None = None
        self.phase = "reset"
        self.done = False
        self.steps = 0
        self._obs: dict[str, np.ndarray] | None = None
        self._grip = GRIP_OPEN
        self._hold: np.ndarray | None = None

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Start a new episode's plan (call after ``env.reset``: object ids may change on a hard reset)."""
        self._plan_iter = self._plan()
        self.phase = "start"
        self.done = False
        self.steps = 0
        self._grip = GRIP_OPEN
        self._hold = None
        self._setup()

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action for this step.

        Args:
            obs: the env's observation; only ``obs["proprio"]`` (base-frame end-effector pose and
                gripper joints) is read, objects come from the simulator.

        Returns:
            (7,) float32 ``[dp, dr, g]`` in [-1, 1], base frame.
        """
        if self._plan_iter is None:
            self.reset()
        self._obs = obs
        action = None
        if not self.done:
            try:
                action = next(self._plan_iter)
            except StopIteration:
                self.done, self.phase = True, "done"
        if action is None:
            # Plan finished: keep the last target pose (or the current one) and the gripper state.
            action = self.servo(self._hold if self._hold is not None else self.eef_pose())
        action = np.asarray(action, dtype=np.float64).copy()
        if self.noise > 0.0:
            action[:6] += self.rng.normal(0.0, self.noise, size=6)
        self.steps += 1
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    # ------------------------------------------------------------------ to implement
    def _setup(self) -> None:
        """Look up task objects after a reset (ids change when robosuite rebuilds the model)."""

    def _plan(self) -> Generator[np.ndarray, None, Any]:
        """The episode's plan: yields one (7,) action per step."""
        raise NotImplementedError

    # ------------------------------------------------------------------ frames (base frame)
    @property
    def sim(self):
        """The adapter's current ``MjSim`` (read each time: a hard reset replaces it)."""
        return self.adapter.sim

    def eef_pose(self) -> np.ndarray:
        """End-effector pose ``T_base_eef`` (4, 4) from the latest observation."""
        proprio = np.asarray(self._obs["proprio"], dtype=np.float64)
        return geometry.make_pose(geometry.axis_angle_to_matrix(proprio[3:6]), proprio[:3])

    def gripper_qpos(self) -> np.ndarray:
        """Gripper joint positions (n,) from the latest observation."""
        return np.asarray(self._obs["proprio"][6:], dtype=np.float64)

    def T_base_world(self) -> np.ndarray:
        """World-to-base transform (4, 4): maps simulator (world) coordinates into the action frame."""
        return geometry.pose_inverse(self.adapter.T_world_base())

    def body_pose(self, body_id: int) -> np.ndarray:
        """Pose ``T_base_body`` (4, 4) of a simulator body."""
        data = self.sim.data
        return self.T_base_world() @ geometry.make_pose(data.body_xmat[body_id].reshape(3, 3), data.body_xpos[body_id])

    def body_pos(self, body_id: int) -> np.ndarray:
        """Position (3,) of a simulator body in the base frame."""
        return geometry.transform_points(self.T_base_world(), self.sim.data.body_xpos[body_id])

    def site_pos(self, site_id: int) -> np.ndarray:
        """Position (3,) of a simulator site in the base frame."""
        return geometry.transform_points(self.T_base_world(), self.sim.data.site_xpos[site_id])

    def choose_grasp_yaw(self, object_yaw: float, period: float, at: np.ndarray, avoid: float | None = None) -> float:
        """The closing-axis heading ``object_yaw + k * period`` to grasp with.

        Candidates over a full turn are kept if the wrist reaches them (:meth:`wrist_yaw_range`,
        with a margin, by the shortest turn the servo will take) and ranked by how far the wrist
        turns, plus a penalty for closing toward ``avoid``.

        Args:
            object_yaw: heading (rad) of an object axis the fingers may close along.
            period: the object's symmetry about the vertical (pi/2 for a cube).
            at: base-frame grasp position (3,) (where the wrist's range is evaluated).
            avoid: a heading (rad) to keep the fingers off, e.g. toward a neighbouring object the
                outer finger would land on; None for none.

        Returns:
            Heading (rad), expressed within a half turn of the hand's current heading.
        """
        hand = yaw_of(self.eef_pose()[:3, :3])
        low, high = self.wrist_yaw_range(at)
        margin = 0.25
        best, best_cost = None, np.inf
        for k in range(int(round(2 * np.pi / period))):
            turn = wrap_angle(object_yaw + k * period - hand)
            feasible = low + margin < turn < high - margin and abs(turn) < 0.8 * np.pi
            cost = abs(turn) + (0.0 if feasible else 10.0)
            if avoid is not None:
                cost += 2.0 * abs(np.cos(hand + turn - avoid))
            if cost < best_cost:
                best, best_cost = hand + turn, cost
        return float(best)

    def wrist_yaw_range(self, at: np.ndarray | None = None) -> tuple[float, float]:
        """How far (rad) the hand can turn about the base vertical on its last arm joint, (low, high).

        For a hand pointing down the last joint (Panda joint 7, Sawyer j6, UR5e wrist 3) turns it
        about the vertical; its limits bound the reachable headings, asymmetrically from the home
        pose (the Panda's joint 7 starts ~2.1 rad from one limit and ~3.7 rad from the other).
        Moving the hand round the base swings the arm's first (vertical) joint, which turns the
        hand too and so shifts the range by the change of azimuth.

        Args:
            at: base-frame position (3,) the hand will be at; None for where it is.

        Returns:
            ``(low, high)`` turns from the current heading; ``(-inf, inf)`` when the last joint is
            unlimited or not vertical.
        """
        robot = self.adapter.rs_env.robots[0]
        model, data = self.sim.model, self.sim.data
        joint = robot._ref_joint_indexes[-1]  # robosuite's arm joint ids, base to wrist
        axis_z = float((self.T_base_world()[:3, :3] @ data.xaxis[joint])[2])
        if not model.jnt_limited[joint] or abs(axis_z) < 0.9:
            return -np.inf, np.inf
        q = float(data.qpos[model.jnt_qposadr[joint]])
        low, high = sorted((model.jnt_range[joint] - q) * np.sign(axis_z))
        shift = 0.0
        if at is not None:
            here = self.eef_pose()[:3, 3]
            shift = wrap_angle(np.arctan2(at[1], at[0]) - np.arctan2(here[1], here[0]))
        return float(low + shift), float(high + shift)

    # ------------------------------------------------------------------ control
    def servo(
        self,
        T_target: np.ndarray,
        max_pos_speed: float | None = None,
        max_rot_speed: float | None = None,
    ) -> np.ndarray:
        """Proportional, saturated step toward a base-frame pose, with the current gripper command.

        Args:
            T_target: (4, 4) target ``T_base_eef``.
            max_pos_speed: largest translation action component (default :attr:`max_pos_speed`).
            max_rot_speed: largest rotation action component (default :attr:`max_rot_speed`).

        Returns:
            (7,) action ``[dp, dr, g]``.
        """
        T = self.eef_pose()
        dp = self.kp_pos * (T_target[:3, 3] - T[:3, 3])
        # The OSC applies rotation deltas on the left in the base frame: R_new = exp(dr) R.
        dr = self.kp_rot * geometry.matrix_to_axis_angle(T_target[:3, :3] @ T[:3, :3].T)
        dp = geometry.bound_preserving_direction(dp, max_pos_speed or self.max_pos_speed)
        dr = geometry.bound_preserving_direction(dr, max_rot_speed or self.max_rot_speed)
        return np.concatenate([dp, dr, [self._grip]])

    @staticmethod
    def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
        """(position error in m, rotation error in rad) between two (4, 4) poses."""
        return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), float(
            geometry.rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])
        )

    # ------------------------------------------------------------------ primitives
    def move_to(
        self,
        target: PoseTarget,
        phase: str,
        pos_tol: float = 0.01,
        rot_tol: float = 0.08,
        max_steps: int = 60,
        max_pos_speed: float | None = None,
        error: Callable[[], tuple[float, float]] | None = None,
    ) -> Primitive:
        """Servo the hand to a pose until within tolerance.

        Args:
            target: (4, 4) base-frame pose, or a callable returning it (re-evaluated each step).
            phase: name shown in :attr:`phase`.
            pos_tol, rot_tol: success tolerances (m, rad).
            max_steps: give up after this many steps.
            max_pos_speed: translation speed limit for this move.
            error: ``() -> (pos_err, rot_err)`` to test instead of the hand's error (e.g. a held
                object's error to its goal).

        Returns:
            Whether the tolerance was met (the last action is not yielded then: the next primitive
            takes over on the same step).
        """
        self.phase = phase
        for _ in range(max_steps):
            T_target = target() if callable(target) else target
            self._hold = T_target
            pos_err, rot_err = error() if error is not None else self.pose_error(T_target, self.eef_pose())
            if pos_err < pos_tol and rot_err < rot_tol:
                return True
            yield self.servo(T_target, max_pos_speed)
        log.debug("%s: phase %r timed out", type(self).__name__, phase)
        return False

    def actuate_gripper(self, close: bool, phase: str, min_steps: int = 4, max_steps: int = 25) -> Primitive:
        """Open or close the gripper, holding the pose, until the fingers stop moving.

        Waiting on the finger joints rather than a fixed count adapts to each gripper's speed
        (the Robotiq 85 travels much further than the Panda's fingers).

        Returns:
            Always True (a grasp is verified by the object's motion, not by the fingers).
        """
        self.phase = phase
        self._grip = GRIP_CLOSE if close else GRIP_OPEN
        hold = self._hold if self._hold is not None else self.eef_pose()
        self._hold = hold
        previous = self.gripper_qpos()
        for step in range(max_steps):
            yield self.servo(hold)
            current = self.gripper_qpos()
            if step + 1 >= min_steps and np.max(np.abs(current - previous), initial=0.0) < 2e-4:
                break
            previous = current
        return True

    def wait(self, steps: int, phase: str) -> Primitive:
        """Hold the current target pose for ``steps`` steps."""
        self.phase = phase
        hold = self._hold if self._hold is not None else self.eef_pose()
        for _ in range(steps):
            yield self.servo(hold)
        return True

    def retreat_up(self, height: float, phase: str = "retreat", max_steps: int = 40) -> Primitive:
        """Move straight up by ``height`` (m) from the current pose, keeping the orientation."""
        target = translated(self.eef_pose(), np.array([0.0, 0.0, height]))
        if self._hold is not None:
            target[:3, :3] = self._hold[:3, :3]
        return (yield from self.move_to(target, phase, pos_tol=0.02, max_steps=max_steps))

    # ------------------------------------------------------------------ grasping and transport
    def topdown_grasp(
        self,
        position: Callable[[], np.ndarray],
        object_yaw: Callable[[], float] | None = None,
        period: float = np.pi / 2,
        yaw_offset: float = 0.0,
        reference: float | None = None,
    ) -> Callable[[], np.ndarray]:
        """A top-down grasp pose target that follows an object.

        Args:
            position: ``() -> (3,)`` base-frame grasp point (the end-effector site goes there).
            object_yaw: ``() -> float``, the object's heading; None for a yaw-free object (a
                can): the hand keeps its current heading.
            period: the object's symmetry about the vertical (pi/2 for a cube, pi for a bar).
            yaw_offset: closing-axis heading relative to the object's x axis (pi/2 to close across
                a handle that runs along the object's x).
            reference: the grasp heading is the symmetric one nearest this heading (rad); default:
                :meth:`choose_grasp_yaw` when this is called (so the choice never flips
                mid-approach).

        Returns:
            ``() -> (4, 4)`` target ``T_base_eef``.
        """
        if object_yaw is None:
            reference = yaw_of(self.eef_pose()[:3, :3])
        elif reference is None:
            reference = self.choose_grasp_yaw(object_yaw() + yaw_offset, period, position())

        def target() -> np.ndarray:
            # Track the object's heading from the chosen grasp heading (it may be nudged on the way).
            yaw = (
                reference if object_yaw is None else nearest_symmetric_yaw(object_yaw() + yaw_offset, reference, period)
            )
            return geometry.make_pose(topdown_rotation(yaw), position())

        return target

    def pick(
        self,
        grasp: Callable[[], Callable[[], np.ndarray]],
        object_pos: Callable[[], np.ndarray],
        lift: float,
    ) -> Primitive:
        """Approach from above, descend, close, lift; retry (:attr:`attempts` in all) if the object did not come along.

        Args:
            grasp: ``() -> target``: makes a fresh grasp target (see :meth:`topdown_grasp`) for
                each attempt.
            object_pos: ``() -> (3,)`` base-frame position of the object.
            lift: height (m) to raise the hand after closing.

        Returns:
            Whether the object rose with the hand.
        """
        for attempt in range(self.attempts):
            if self._grip == GRIP_CLOSE:
                yield from self.actuate_gripper(False, "release")
                yield from self.retreat_up(self.approach_height, "back_off", max_steps=20)
            target = grasp()
            yield from self.move_to(
                lambda target=target: translated(target(), np.array([0.0, 0.0, self.approach_height])),
                "approach",
                pos_tol=0.012,
                rot_tol=0.06,
                max_steps=90,
            )
            yield from self.move_to(target, "descend", pos_tol=0.006, rot_tol=0.06, max_steps=50, max_pos_speed=0.6)
            yield from self.actuate_gripper(True, "grasp")
            z_obj, z_eef = object_pos()[2], self.eef_pose()[2, 3]
            yield from self.retreat_up(lift, "lift")
            if object_pos()[2] - z_obj > 0.5 * (self.eef_pose()[2, 3] - z_eef):
                return True
            log.debug("%s: grasp attempt %d failed", type(self).__name__, attempt + 1)
        return False

    def carry(
        self,
        object_pose: Callable[[], np.ndarray],
        goal: Callable[[], np.ndarray],
        phase: str,
        goal_yaw: Callable[[], float] | None = None,
        period: float = np.pi / 2,
        turn_sign: float = 0.0,
        pos_tol: float = 0.01,
        yaw_tol: float = 0.05,
        max_steps: int = 80,
        max_pos_speed: float | None = None,
    ) -> Primitive:
        """Move a held object (rigidly, top-down hand) until its origin reaches a goal.

        The hand target is computed from where the object actually sits in the hand each step, so
        slip during transport is corrected. With ``goal_yaw`` the object is also turned about the
        vertical to the nearest symmetric heading (e.g. a square nut onto a square peg).

        Args:
            object_pose: ``() -> (4, 4)`` ``T_base_object``.
            goal: ``() -> (3,)`` base-frame goal of the object's origin.
            phase: phase name.
            goal_yaw: ``() -> float``, the goal heading of the object's x axis; None to keep it.
            period: symmetry of the object about the vertical, for ``goal_yaw``.
            turn_sign: +1 or -1 to turn the object that way whenever more than a quarter turn
                remains (so a planned turn of up to 3/2 pi, e.g. one chosen to respect the wrist's
                joint limits, is not short-cut the other way); 0 for the shortest turn.
            pos_tol, yaw_tol: success tolerances (m, rad) on the object.
            max_steps: give up after this many steps.
            max_pos_speed: translation speed limit.

        Returns:
            Whether the object reached the goal.
        """
        hold_yaw = yaw_of(self._hold[:3, :3]) if self._hold is not None else yaw_of(self.eef_pose()[:3, :3])

        def yaw_error(T_obj: np.ndarray) -> float:
            if goal_yaw is None:
                return 0.0
            yaw = yaw_of(T_obj[:3, :3])
            error = wrap_angle(nearest_symmetric_yaw(goal_yaw(), yaw, period) - yaw)
            if turn_sign and abs(error) > np.pi / 2 and np.sign(error) != np.sign(turn_sign):
                error += np.sign(turn_sign) * 2.0 * np.pi
            return error

        def target() -> np.ndarray:
            T_obj, T_eef = object_pose(), self.eef_pose()
            # Lead by at most a quarter turn: the servo takes the shortest way to its target.
            d_yaw = float(np.clip(yaw_error(T_obj), -np.pi / 4, np.pi / 4))
            # Without a yaw goal the heading is anchored to the grasp's, so noise cannot make it drift.
            yaw = yaw_of(T_eef[:3, :3]) + d_yaw if goal_yaw is not None else hold_yaw
            p_eef = goal() + rot_z(d_yaw) @ (T_eef[:3, 3] - T_obj[:3, 3])
            return geometry.make_pose(topdown_rotation(yaw), p_eef)

        def error() -> tuple[float, float]:
            T_obj = object_pose()
            return float(np.linalg.norm(goal() - T_obj[:3, 3])), abs(yaw_error(T_obj))

        return (
            yield from self.move_to(
                target,
                phase,
                pos_tol=pos_tol,
                rot_tol=yaw_tol,
                max_steps=max_steps,
                max_pos_speed=max_pos_speed,
                error=error,
            )
        )

    def pick_and_place(
        self,
        grasp: Callable[[], Callable[[], np.ndarray]],
        object_id: int,
        lift: float,
        stages: Sequence[Callable[[], Primitive]],
        retreat: float = 0.08,
    ) -> Primitive:
        """Pick an object, take it through ``stages``, let go and move up; re-pick if the last stage misses.

        Args:
            grasp: as for :meth:`pick`.
            object_id: simulator body id of the object.
            lift: as for :meth:`pick`.
            stages: ``() -> primitive`` each (typically :meth:`carry` moves), started in order once
                the object is held, so each can read the state it starts from; the last one's
                result says whether the object is in place. A miss (the object slipped, or was
                knocked askew) starts over from the pick, :attr:`attempts` times in all.
            retreat: height (m) of the move up after letting go.

        Returns:
            Whether the object was picked and placed.
        """
        for _ in range(self.attempts):
            if not (yield from self.pick(grasp, lambda: self.body_pos(object_id), lift)):
                return False
            placed = False
            for stage in stages:
                placed = yield from stage()
            if placed:
                break
        yield from self.release(retreat)
        return placed

    def release(self, retreat: float = 0.08) -> Primitive:
        """Open the gripper and move straight up by ``retreat`` (m)."""
        yield from self.actuate_gripper(False, "release")
        return (yield from self.retreat_up(retreat))
