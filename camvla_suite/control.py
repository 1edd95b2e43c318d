"""robosuite's control step without its per-substep bookkeeping, bit for bit.

A robosuite ``env.step`` runs the controllers at the simulation rate: 25 substeps per action at
20 Hz, and in each one robosuite's Python controller stack looks up site names, builds every
Jacobian twice (once for the pose, once for the velocity), recomputes the action limits three
times, concatenates, copies and asserts: of robosuite's 10 ms Lift step, MuJoCo's physics is
1.4 ms. :class:`ControlLoop` takes it to 6.7 ms (1.5x; docs/measurements.md, "Physics step") by
running the same loop with the same floating-point operations in the same order, and leaves the
controllers in the same state, so a trajectory is identical to the last bit (``tests/test_control.py``):

- the first substep of an action is robosuite's own (``env._pre_action(action, policy_step=True)``:
  goals, impedance, the robot's history buffers);
- the other substeps recompute what robosuite recomputes from the simulator (the controller's
  origin, reference pose and velocity, Jacobians, joint state and mass matrix) with cached ids and
  one ``mj_jacSite`` per site, then robosuite's own OSC formulae (``orientation_error``,
  ``opspace_matrices``, ``nullspace_torques``) and the gripper's constant command;
- observables are updated every substep and the reward, success and ``done`` come from
  ``env._post_action``, as in ``MujocoEnv.step``. Only the observation dict robosuite would build
  at the end (which :class:`camvla_suite.adapter.RobosuiteAdapter` never reads) is skipped.

Anything else (an interpolator, another controller, a mobile robot, full physics instead of
``lite_physics``) makes :meth:`ControlLoop.supports` false and the adapter calls ``env.step``.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["ControlLoop"]


class ControlLoop:
    """``step(action) -> (reward, done, info)``: ``rs_env.step`` minus the final observation dict.

    Args:
        rs_env: a robosuite env for which :meth:`supports` is true.
    """

    def __init__(self, rs_env):
        reason = self.unsupported(rs_env)
        if reason:
            raise ValueError(f"ControlLoop cannot run {type(rs_env).__name__}: {reason}")
        self.rs_env = rs_env
        self._parts = None  # rebuilt whenever robosuite builds new controllers (every reset)

    @staticmethod
    def unsupported(rs_env) -> str | None:
        """Why the loop cannot reproduce this env's ``step`` exactly, or None if it can."""
        from robosuite.controllers.composite.composite_controller import CompositeController
        from robosuite.controllers.parts.arm.osc import OperationalSpaceController
        from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
        from robosuite.environments.robot_env import RobotEnv
        from robosuite.robots.fixed_base_robot import FixedBaseRobot

        if type(rs_env)._pre_action is not RobotEnv._pre_action or type(rs_env).step is not RobotEnv.step:
            return "the task overrides step or _pre_action"
        if rs_env.has_renderer:
            return "an on-screen viewer (MujocoEnv.step updates it)"
        if not rs_env.lite_physics:
            return "lite_physics=False (each substep runs mj_forward)"
        if len(rs_env.robots) != 1 or not isinstance(rs_env.robots[0], FixedBaseRobot):
            return "only one fixed-base robot is supported"
        robot = rs_env.robots[0]
        composite = robot.composite_controller
        if type(composite).run_controller is not CompositeController.run_controller:
            return f"composite controller {type(composite).__name__} overrides run_controller"
        for name, controller in robot.part_controllers.items():
            if type(controller) is OperationalSpaceController:
                if controller.interpolator_pos is not None or controller.interpolator_ori is not None:
                    return f"{name}: OSC with an interpolator"
                if controller.input_ref_frame not in ("base", "world") or controller.num_ref_sites != 1:
                    return f"{name}: OSC input_ref_frame={controller.input_ref_frame!r}"
            elif type(controller) is SimpleGripController:
                if controller.interpolator is not None:
                    return f"{name}: gripper with an interpolator"
            else:
                return f"{name}: controller {type(controller).__name__}"
        return None

    @classmethod
    def supports(cls, rs_env) -> bool:
        return cls.unsupported(rs_env) is None

    # ------------------------------------------------------------------------------------------
    def step(self, action: np.ndarray):
        """One control step: robosuite's ``MujocoEnv.step`` without building its observations."""
        rs = self.rs_env
        if rs.done:
            raise ValueError("executing action in terminated episode")
        rs.timestep += 1
        sim = rs.sim
        model, data = sim.model._model, sim.data._data
        for substep in range(int(rs.control_timestep / rs.model_timestep)):
            mujoco.mj_step1(model, data)
            if substep == 0:
                rs._pre_action(action, True)  # robosuite's own: goals and the robot's history buffers
                self._parts = self._bind()
            else:
                self._control(model, data)
            mujoco.mj_step2(model, data)
            rs._update_observables()
        rs.cur_time += rs.control_timestep
        return rs._post_action(action)

    # ------------------------------------------------------------------------------------------
    def _bind(self) -> list[_Part]:
        """What a substep needs per enabled part, cached while robosuite keeps its controllers
        (it builds new ones at every reset); the gripper's command, fixed for the whole action."""
        robot = self.rs_env.robots[0]
        parts = self._parts
        if parts is None or parts[0].controller is not robot.part_controllers[parts[0].name]:
            model = self.rs_env.sim.model
            parts = [
                _Part(name, controller, robot._ref_actuators_indexes_dict[name], model)
                for name, controller in robot.part_controllers.items()
                if robot._enabled_parts.get(name, False)
            ]
        for part in parts:
            if part.sites is None:
                part.command = _grip_command(part.controller)
        return parts

    def _control(self, model, data) -> None:
        """``robot.control(action, policy_step=False)`` for the cached parts."""
        nv = model.nv
        full_mass = np.ndarray(shape=(nv, nv), dtype=np.float64, order="C")
        mujoco.mj_fullM(model, full_mass, data.qM)
        for part in self._parts:
            c = part.controller
            c.joint_pos = data.qpos[part.qpos]
            c.joint_vel = data.qvel[part.qvel]
            c.mass_matrix = full_mass[part.qvel, :][:, part.qvel]  # robosuite's expression: its memory layout too
            if part.sites is not None:
                torques = _osc_torques(c, model, data, part)
            else:  # SimpleGripController.run_controller: its update, then the action's constant command
                c.vels = part.command.copy()
                c.new_update = True
                torques = c.vels
            # robot.control's np.clip to the actuators' ctrlrange (the same min/max, without clip's dispatch)
            data.ctrl[part.actuators] = np.minimum(np.maximum(torques, part.low), part.high)


class _Part:
    """One enabled controller of the robot, with its indices resolved once."""

    __slots__ = ("name", "controller", "actuators", "low", "high", "qpos", "qvel", "sites", "command")

    def __init__(self, name: str, controller, actuators, model):
        from robosuite.controllers.parts.arm.osc import OperationalSpaceController

        self.name, self.controller = name, controller
        self.actuators = np.asarray(actuators, dtype=np.intp)
        self.low = model.actuator_ctrlrange[self.actuators, 0]
        self.high = model.actuator_ctrlrange[self.actuators, 1]
        # fancy indices: copies, like robosuite's np.array(data.qpos[index])
        self.qpos = np.asarray(controller.qpos_index, dtype=np.intp)
        self.qvel = np.asarray(controller.qvel_index, dtype=np.intp)
        self.sites = None
        if type(controller) is OperationalSpaceController:
            center = f"{controller.naming_prefix}{controller.part_name}_center"
            self.sites = (model.site_name2id(controller.ref_name), model.site_name2id(center))
        self.command = None


def _osc_torques(c, model, data, part: _Part) -> np.ndarray:
    """``OperationalSpaceController.update`` + ``run_controller`` (no interpolators), same operations."""
    from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

    ref_site, center_site = part.sites
    nv = model.nv
    # the composite controller's update_state: the controller's origin is its *_center site
    c.origin_pos = data.site_xpos[center_site].copy()
    c.origin_ori = data.site_xmat[center_site].reshape([3, 3]).copy()
    # update_reference_data, with one mj_jacSite where robosuite makes four
    # the reference site's jacp and jacr, then the centre's: fresh C arrays like robosuite's (BLAS
    # rounding depends on memory layout: robosuite's F-ordered mass matrix block is kept above too)
    jac = [np.zeros((3, nv)) for _ in range(4)]
    mujoco.mj_jacSite(model, data, jac[0], jac[1], ref_site)
    mujoco.mj_jacSite(model, data, jac[2], jac[3], center_site)
    c.ref_pos[:] = data.site_xpos[ref_site]
    c.ref_ori_mat[:, :] = data.site_xmat[ref_site].reshape([3, 3])
    c.ref_pos_vel[:] = np.dot(jac[0], data.qvel)
    c.ref_ori_vel[:] = np.dot(jac[1], data.qvel)
    c.J_pos[:, :] = jac[0][:, part.qvel]
    c.J_ori[:, :] = jac[1][:, part.qvel]
    c.J_full[:3] = c.J_pos
    c.J_full[3:] = c.J_ori

    if c.input_ref_frame == "base":
        desired_world_pos = c.origin_pos + np.dot(c.origin_ori, c.goal_pos)
        desired_world_ori = np.dot(c.origin_ori, c.goal_ori)
    else:
        desired_world_pos, desired_world_ori = c.goal_pos, c.goal_ori
    ori_error = orientation_error(desired_world_ori, c.ref_ori_mat)

    position_error = desired_world_pos - c.ref_pos
    vel_pos_error = -(c.ref_pos_vel - np.dot(jac[2], data.qvel))
    desired_force = np.multiply(position_error, c.kp[0:3]) + np.multiply(vel_pos_error, c.kd[0:3])
    vel_ori_error = -(c.ref_ori_vel - np.dot(jac[3], data.qvel))
    desired_torque = np.multiply(ori_error, c.kp[3:6]) + np.multiply(vel_ori_error, c.kd[3:6])

    lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(c.mass_matrix, c.J_full, c.J_pos, c.J_ori)
    if c.uncoupling:
        decoupled_wrench = np.concatenate([np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)])
    else:
        decoupled_wrench = np.dot(lambda_full, np.concatenate([desired_force, desired_torque]))
    c.torques = np.dot(c.J_full.T, decoupled_wrench) + data.qfrc_bias[part.qvel]
    c.torques += nullspace_torques(c.mass_matrix, nullspace_matrix, c.initial_joint, c.joint_pos, c.joint_vel)
    c.new_update = True  # Controller.run_controller's cleanup
    return c.torques


def _grip_command(c) -> np.ndarray:
    """``SimpleGripController.run_controller``'s command without an interpolator: the goal mapped to
    the actuator range (the same for every substep of an action)."""
    desired_qvel = np.array(c.goal_qvel)
    if not c.use_action_scaling:
        return desired_qvel
    ctrl_range = np.stack([c.actuator_min, c.actuator_max], axis=-1)
    bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
    weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
    return bias + weight * desired_qvel
