"""Door expert: grasp the lever handle, turn it up past the latch, pull the door open.

robosuite's Door has a latched door (``use_latch=True``): the lever (``latch_joint``, axis along
the door's normal) must be turned by more than ~1 rad before the hinge moves; success is a hinge
angle above 0.3 rad (its limit is 0.4). The lever is a horizontal bar 10 cm in front of the panel,
4 cm tall, so the hand grasps it "handshake" style: approach axis into the door, fingers closing
vertically above and below the bar. That keeps the wide hand housing out of the panel and turns
the lever by rolling the wrist about its own axis.
"""

from __future__ import annotations

import functools
from collections.abc import Generator
from typing import Any

import numpy as np

from camvla_suite import geometry
from camvla_suite.experts.base import Primitive, ScriptedExpert


class DoorExpert(ScriptedExpert):
    """Door: reach the handle, grasp it, turn it up to unlatch, pull the door open along its arc.

    Works with ``use_latch=False`` too (then there is no lever to turn).
    """

    task = "Door"
    max_rot_speed = 1.0
    #: Grasp point on the lever in the latch body frame (m): along the bar, toward its free end.
    grasp_in_latch = np.array([0.10, -0.10, 0.0])
    #: Stand-off (m) of the pre-grasp waypoint in front of the lever.
    standoff = 0.12
    #: Joint targets and the angles that count as reached (rad): the lever is driven toward its
    #: limit (-1.57) and counts as turned past the latch (which frees the door beyond ~1.1 rad either
    #: way; up, i.e. negative, rolls the Panda's wrist away from its joint-7 limit in this grasp) at
    #: -1.2; the hinge is driven to its 0.4 limit and counts as open (robosuite: > 0.3) at 0.35.
    latch_goal, latch_reached = -1.45, -1.2
    hinge_goal, hinge_reached = 0.4, 0.35
    #: How far (rad) the hand target leads the joint while following it: enough push to keep the
    #: lever turning when the fingers slip a little on it (action noise makes them).
    lead = 0.25

    def _setup(self) -> None:
        rs = self.adapter.rs_env
        model = self.sim.model
        self.latch_body = rs.object_body_ids["latch"]
        self.door_body = rs.object_body_ids["door"]
        self.hinge_joint = model.joint_name2id(rs.door.joints[0])
        self.latch_joint = model.joint_name2id(rs.door.joints[1]) if rs.use_latch else None

    # ------------------------------------------------------------------ geometry
    def grasp_pose(self, sign: float = 1.0) -> np.ndarray:
        """Handshake grasp of the lever, (4, 4) ``T_base_eef``.

        Args:
            sign: +1 or -1: the closing axis is ``sign`` times the latch's z (vertical); the two
                grasps are a half turn apart about the approach axis (the latch's +y, into the door).
        """
        T_latch = self.body_pose(self.latch_body)
        approach, closing = T_latch[:3, 1], sign * T_latch[:3, 2]
        R = np.stack([closing, np.cross(approach, closing), approach], axis=1)
        return geometry.make_pose(R, geometry.transform_points(T_latch, self.grasp_in_latch))

    def nearest_grasp_sign(self) -> float:
        """The sign of :meth:`grasp_pose` that needs the smaller wrist rotation from the current pose
        (from the home pose one is a quarter turn, the other a half turn that runs into joint limits)."""
        R = self.eef_pose()[:3, :3]
        return min((1.0, -1.0), key=lambda s: geometry.rotation_angle(self.grasp_pose(s)[:3, :3].T @ R))

    def joint_frame(self, joint_id: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(anchor (3,), unit axis (3,), angle) of a hinge joint, base frame."""
        data = self.sim.data
        R_base_world = self.T_base_world()[:3, :3]
        anchor = geometry.transform_points(self.T_base_world(), data.xanchor[joint_id])
        qpos = float(data.qpos[self.sim.model.jnt_qposadr[joint_id]])
        return anchor, R_base_world @ data.xaxis[joint_id], qpos

    # ------------------------------------------------------------------ primitives
    def follow_joint(
        self, joint_id: int, body_id: int, goal: float, reached: float, phase: str, max_steps: int = 80
    ) -> Primitive:
        """Drive a hinge joint toward ``goal`` through the grasp: the hand's target is its pose on
        ``body_id`` (recorded now), turned up to ``lead`` rad further about the joint axis each step.

        Args:
            joint_id, body_id: the joint and a body it moves (the grasp is held relative to it).
            goal: joint angle (rad) to drive toward.
            reached: angle (rad, between the start and ``goal``) past which the move counts as done.
            phase: phase name.
            max_steps: give up after this many steps.

        Returns:
            Whether the joint got past ``reached``.
        """
        self.phase = phase
        T_body_eef = geometry.pose_inverse(self.body_pose(body_id)) @ self.eef_pose()
        direction = np.sign(goal - reached)
        for _ in range(max_steps):
            anchor, axis, q = self.joint_frame(joint_id)
            if direction * (q - reached) > 0:
                return True
            R = geometry.axis_angle_to_matrix(axis * np.clip(goal - q, -self.lead, self.lead))
            turn = geometry.make_pose(R, anchor - R @ anchor)
            self._hold = turn @ self.body_pose(body_id) @ T_body_eef
            yield self.servo(self._hold)
        return False

    def _plan(self) -> Generator[np.ndarray, None, Any]:
        def standoff(sign: float) -> np.ndarray:
            T = self.grasp_pose(sign)
            return geometry.make_pose(T[:3, :3], T[:3, 3] - self.standoff * T[:3, 2])

        for _ in range(self.attempts):
            sign = self.nearest_grasp_sign()
            before = functools.partial(standoff, sign)
            yield from self.move_to(before, "approach", pos_tol=0.015, rot_tol=0.08, max_steps=90)
            grasp = functools.partial(self.grasp_pose, sign)
            yield from self.move_to(grasp, "reach", pos_tol=0.008, rot_tol=0.06, max_pos_speed=0.5)
            yield from self.actuate_gripper(True, "grasp")
            latch = (self.latch_joint, self.latch_body, self.latch_goal, self.latch_reached)
            if self.latch_joint is None or (yield from self.follow_joint(*latch, "turn_handle")):
                # Hold the lever turned while the door swings: follow the door panel, not the lever.
                hinge = (self.hinge_joint, self.door_body, self.hinge_goal, self.hinge_reached)
                if (yield from self.follow_joint(*hinge, "pull")):
                    break
            yield from self.actuate_gripper(False, "release")
            yield from self.move_to(before, "back_off", pos_tol=0.03, max_steps=30)
        yield from self.wait(10, "hold")
