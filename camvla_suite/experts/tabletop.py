"""Pick-and-place experts: Lift, Stack, PickPlaceCan and NutAssemblySquare.

Each is a short plan over the primitives of :class:`~camvla_suite.experts.base.ScriptedExpert`:
``pick`` (approach above, align the grasp heading, descend, close, lift, retry on a miss), ``carry``
(move the held object to a goal, correcting for where it sits in the hand) and ``release``.
"""

from __future__ import annotations

import functools
from collections.abc import Generator
from typing import Any

import numpy as np

from camvla_suite import geometry
from camvla_suite.experts.base import ScriptedExpert, wrap_angle, yaw_of


class LiftExpert(ScriptedExpert):
    """Lift: grasp the red cube across the pair of faces nearest the hand's heading and raise it.

    robosuite counts a success once the cube's centre is 4 cm above the table.
    """

    task = "Lift"
    #: Hand rise after closing (m), well past the 4 cm success margin.
    lift_height = 0.12

    def _setup(self) -> None:
        self.cube_id = self.adapter.rs_env.cube_body_id

    def _plan(self) -> Generator[np.ndarray, None, Any]:
        cube = self.cube_id

        def grasp():
            return self.topdown_grasp(lambda: self.body_pos(cube), lambda: yaw_of(self.body_pose(cube)[:3, :3]))

        yield from self.pick(grasp, lambda: self.body_pos(cube), self.lift_height)


class StackExpert(ScriptedExpert):
    """Stack: pick the red cube (cubeA), set it on the green cube (cubeB), let go and back off.

    robosuite's success: cubeA lifted, touching cubeB and not grasped.
    """

    task = "Stack"
    #: Hand rise after the grasp (m): cubeA's bottom then clears cubeB's top (5 cm) by a margin.
    lift_height = 0.10
    #: Clearance (m) of cubeA's bottom over cubeB's top at the hover waypoint and at release.
    hover_clearance = 0.035
    release_clearance = 0.006
    #: Centre distance (m) under which cubeB is in the way of a finger.
    neighbour_distance = 0.1

    def _setup(self) -> None:
        rs = self.adapter.rs_env
        self.cube_a, self.cube_b = rs.cubeA_body_id, rs.cubeB_body_id
        # BoxObject sizes are half-extents; the cubes rest flat, so the z half-size is their half height.
        self.stack_height = float(rs.cubeA.size[2] + rs.cubeB.size[2])

    def _plan(self) -> Generator[np.ndarray, None, Any]:
        a, b = self.cube_a, self.cube_b
        cube_a_yaw = lambda: yaw_of(self.body_pose(a)[:3, :3])  # noqa: E731

        def grasp():
            # With the cubes close, a finger closing toward cubeB would land on it: close across.
            offset = self.body_pos(b)[:2] - self.body_pos(a)[:2]
            avoid = (
                float(np.arctan2(offset[1], offset[0])) if np.linalg.norm(offset) < self.neighbour_distance else None
            )
            reference = self.choose_grasp_yaw(cube_a_yaw(), np.pi / 2, self.body_pos(a), avoid=avoid)
            return self.topdown_grasp(lambda: self.body_pos(a), cube_a_yaw, reference=reference)

        def above_b(clearance: float):
            return lambda: self.body_pos(b) + np.array([0.0, 0.0, self.stack_height + clearance])

        held = functools.partial(self.body_pose, a)
        stages = [
            lambda: self.carry(held, above_b(self.hover_clearance), "carry", pos_tol=0.01, max_steps=100),
            lambda: self.carry(held, above_b(self.release_clearance), "place", pos_tol=0.005, max_pos_speed=0.5),
        ]
        yield from self.pick_and_place(grasp, a, self.lift_height, stages)


class PickPlaceCanExpert(ScriptedExpert):
    """PickPlaceCan: take the can out of the left bin and set it down in its quadrant of the right bin.

    The goal is the point of the can's target quadrant nearest the robot base, a margin inside its
    walls: the quadrant's centre (where robosuite draws the visual can) is at the edge of the
    Panda's reach. robosuite's success also needs the hand more than ~4 cm from the can, hence the
    retreat after letting go.
    """

    task = "PickPlaceCan"
    #: Grasp point above the can's centre (m): lower, the fingertips touch the bin floor first.
    grasp_height = 0.015
    #: Hand rise after the grasp (m): the can's bottom clears the 10 cm bin walls.
    lift_height = 0.17
    #: Height (m) of the can's centre above its resting height during transport (clears the walls).
    transit_height = 0.12
    #: Height (m) above its resting height at which the can is let go.
    drop_height = 0.015
    #: Distance (m) of the goal from the quadrant's walls: can radius + wall half-thickness + slack.
    wall_margin = 0.06

    def _setup(self) -> None:
        rs = self.adapter.rs_env
        self.can_id = rs.obj_body_id["Can"]
        # Resting height of the can's centre: the visual can sits at it, in the target quadrant.
        rest_z = float(self.sim.data.body_xpos[rs.obj_body_id["VisualCan"]][2])
        # The quadrant of object `object_id` in bin 2, exactly as robosuite's `not_in_bin` tests it.
        low = np.array(rs.bin2_pos[:2], dtype=np.float64)
        if rs.object_id in (0, 2):
            low[0] -= rs.bin_size[0] / 2
        if rs.object_id < 2:
            low[1] -= rs.bin_size[1] / 2
        high = low + np.asarray(rs.bin_size[:2]) / 2
        base_xy = self.adapter.T_world_base()[:2, 3]
        goal_xy = np.clip(base_xy, low + self.wall_margin, high - self.wall_margin)
        self.goal = geometry.transform_points(self.T_base_world(), np.array([*goal_xy, rest_z]))

    def _plan(self) -> Generator[np.ndarray, None, Any]:
        can = self.can_id

        def grasp():
            # A can is round: keep the hand's heading.
            return self.topdown_grasp(lambda: self.body_pos(can) + np.array([0.0, 0.0, self.grasp_height]))

        def above_goal(height: float):
            return lambda: self.goal + np.array([0.0, 0.0, height])

        held = functools.partial(self.body_pose, can)
        stages = [
            lambda: self.carry(held, above_goal(self.transit_height), "carry", pos_tol=0.02, max_steps=120),
            lambda: self.carry(held, above_goal(self.drop_height), "lower", pos_tol=0.01, max_pos_speed=0.6),
        ]
        yield from self.pick_and_place(grasp, can, self.lift_height, stages, retreat=0.12)


class NutAssemblySquareExpert(ScriptedExpert):
    """NutAssemblySquare: grasp the square nut by its handle, turn it square to the peg, slide it on.

    The nut's handle runs along the nut's x axis, so the fingers close across it (heading + 90 deg,
    symmetric under a half turn). Of the peg's four symmetric headings the nut is turned to one that
    points its handle back toward the robot (with the handle outward the hand would have to be ~5 cm
    beyond the peg, past the Panda's reach at that height) and that the wrist can reach within its
    joint limits, using the grasp's half-turn symmetry to split the turn (:meth:`plan_headings`).
    The nut is turned right after the lift, carried over the peg, lowered until it engages and let
    go: it slides down to the table.
    """

    task = "NutAssemblySquare"
    lift_height = 0.15
    #: Heights (m) of the nut's origin above the peg's top: hover, then where it is let go.
    hover_clearance = 0.04
    release_depth = -0.02

    def _setup(self) -> None:
        rs = self.adapter.rs_env
        nut = rs.nuts[rs.nut_id]
        self.nut_id = rs.obj_body_id[nut.name]
        self.handle_id = self.sim.model.site_name2id(nut.important_sites["handle"])
        self.peg_id = rs.peg1_body_id
        peg_geom = self.sim.model.body_geomadr[self.peg_id]
        self.peg_half_height = float(self.sim.model.geom_size[peg_geom][2])
        self.goal_yaw, self.turn_sign = 0.0, 0.0

    def plan_headings(self) -> float:
        """Choose the nut's goal heading (stored in :attr:`goal_yaw`) and return the grasp heading.

        Candidates: the two grasp headings across the handle, times the peg's four symmetric goal
        headings, times the two ways to turn there (stored in :attr:`turn_sign`). The wrist turns
        to grasp, then by the carry turn: a candidate is feasible if the hand's heading stays
        inside :meth:`wrist_yaw_range` (with a margin) all along. Among feasible ones the handle
        should point back toward the robot (reach), then the wrist should turn least.

        Returns:
            The closing-axis heading (rad) of the grasp.
        """
        nut_yaw = yaw_of(self.body_pose(self.nut_id)[:3, :3])
        peg = self.body_pose(self.peg_id)
        toward_robot = float(np.arctan2(-peg[1, 3], -peg[0, 3]))  # the base origin seen from the peg
        hand_yaw = yaw_of(self.eef_pose()[:3, :3])
        # The turn happens over the nut, then the hand keeps its heading on the way to the peg.
        at_nut, at_peg = self.wrist_yaw_range(self.body_pos(self.nut_id)), self.wrist_yaw_range(peg[:3, 3])
        low, high = max(at_nut[0], at_peg[0]), min(at_nut[1], at_peg[1])
        margin = 0.25
        best = None
        for grasp_yaw in (nut_yaw + np.pi / 2, nut_yaw - np.pi / 2):
            turn_to_grasp = wrap_angle(grasp_yaw - hand_yaw)
            if abs(turn_to_grasp) > 0.8 * np.pi:
                continue  # a near half turn: the servo could go either way
            for k in range(4):
                goal_yaw = yaw_of(peg[:3, :3]) + k * np.pi / 2
                short = wrap_angle(goal_yaw - nut_yaw)
                for carry_turn in (short, short - np.sign(short) * 2.0 * np.pi):
                    path = (turn_to_grasp, turn_to_grasp + carry_turn)
                    feasible = min(path) > low + margin and max(path) < high - margin
                    reach_cost = abs(wrap_angle(goal_yaw - toward_robot))
                    key = (not feasible, reach_cost > np.pi / 4 + 1e-6, max(map(abs, path)), abs(carry_turn))
                    if best is None or key < best[0]:
                        best = (key, grasp_yaw, goal_yaw, carry_turn)
        _, grasp_yaw, self.goal_yaw, carry_turn = best
        self.turn_sign = float(np.sign(carry_turn))
        return grasp_yaw

    def _plan(self) -> Generator[np.ndarray, None, Any]:
        nut, peg = self.nut_id, self.peg_id

        def grasp():
            return self.topdown_grasp(
                lambda: self.site_pos(self.handle_id),
                lambda: yaw_of(self.body_pose(nut)[:3, :3]),
                period=np.pi,
                yaw_offset=np.pi / 2,
                reference=self.plan_headings(),
            )

        def over_peg(clearance: float):
            return lambda: self.body_pos(peg) + np.array([0.0, 0.0, self.peg_half_height + clearance])

        held = functools.partial(self.body_pose, nut)

        def turned(**options):
            # period 2 pi: turn to exactly the planned heading (set by the grasp), the planned way round.
            return {"goal_yaw": lambda: self.goal_yaw, "period": 2 * np.pi, "turn_sign": self.turn_sign, **options}

        def turn_in_place():
            # Turn first, where the nut was lifted: turning on the way would swing the hand (5 cm
            # off the nut's centre) out past the peg and stretch the arm into its singularity.
            lifted = functools.partial(np.copy, self.body_pos(nut))
            return self.carry(held, lifted, "turn", **turned(pos_tol=0.03, yaw_tol=0.1, max_steps=80))

        stages = [
            turn_in_place,
            lambda: self.carry(held, over_peg(self.hover_clearance), "carry", **turned(max_steps=120)),
            lambda: self.carry(
                held, over_peg(self.hover_clearance), "align", **turned(pos_tol=0.004, yaw_tol=0.03, max_steps=40)
            ),
            lambda: self.carry(
                held, over_peg(self.release_depth), "insert", **turned(pos_tol=0.006, max_pos_speed=0.4)
            ),
        ]
        yield from self.pick_and_place(grasp, nut, self.lift_height, stages, retreat=0.1)
