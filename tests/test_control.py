"""camvla_suite.control.ControlLoop: robosuite's control step, bit for bit, on every task and robot."""

import numpy as np
import pytest

import camvla_suite
from camvla_suite.control import ControlLoop

pytestmark = pytest.mark.robosuite

CASES = [
    ("Lift", "Panda", 0.0),
    ("Lift", "Panda", "hard reset"),  # robosuite builds a new MjSim (and model) at every reset
    ("Stack", "Panda", 90.0),  # a base turned against the world: the OSC's origin is the turned *_center site
    ("PickPlaceCan", "Sawyer", 0.0),
    ("Door", "Jaco", 0.0),  # a three-finger gripper
    ("NutAssemblySquare", "IIWA", -45.0),
    ("Wipe", "UR5e", 0.0),  # no gripper dof
    ("Lift", "Kinova3", 0.0),
]


def _pair(task, robot, base_yaw_deg):
    """Two identical envs (same model seed); the first steps with robosuite's env.step."""
    hard = base_yaw_deg == "hard reset"
    options = {"hard_reset": True} if hard else {"base_yaw_deg": base_yaw_deg}
    envs = [camvla_suite.make_env(task, robot=robot, image_size=16, seed=3, **options) for _ in range(2)]
    assert all(env._control is not None for env in envs), ControlLoop.unsupported(envs[0].rs_env)
    envs[0]._control = None
    return envs


@pytest.mark.parametrize(("task", "robot", "base_yaw_deg"), CASES)
def test_trajectories_and_controllers_match_robosuites_step_exactly(task, robot, base_yaw_deg):
    stock, fast = _pair(task, robot, base_yaw_deg)
    rng = np.random.default_rng(0)
    try:
        for episode in range(2):  # the second episode runs on controllers robosuite rebuilt at reset
            for env in (stock, fast):
                env.reset(seed=episode)
            for t in range(12):
                action = rng.uniform(-1, 1, 7)
                out_stock, out_fast = stock.step(action), fast.step(action)
                where = f"{task}/{robot} episode {episode} step {t}"
                for key in ("qpos", "qvel", "qacc_warmstart", "ctrl", "act", "time"):
                    np.testing.assert_array_equal(
                        getattr(stock.sim.data, key), getattr(fast.sim.data, key), err_msg=f"{key}, {where}"
                    )
                assert out_stock[1:4] == out_fast[1:4], where  # reward, terminated, truncated
                np.testing.assert_array_equal(out_stock[0]["proprio"], out_fast[0]["proprio"])
                np.testing.assert_array_equal(out_stock[0]["image"], out_fast[0]["image"])
                for name, ctrl in stock.rs_env.robots[0].part_controllers.items():
                    other = fast.rs_env.robots[0].part_controllers[name]
                    for attr in ("ref_pos", "ref_ori_mat", "ref_pos_vel", "ref_ori_vel", "J_full", "origin_ori"):
                        if getattr(ctrl, attr, None) is not None:
                            np.testing.assert_array_equal(getattr(ctrl, attr), getattr(other, attr), err_msg=attr)
                    for attr in ("joint_pos", "joint_vel", "mass_matrix", "torques", "vels", "new_update"):
                        if hasattr(ctrl, attr):
                            np.testing.assert_array_equal(getattr(ctrl, attr), getattr(other, attr), err_msg=attr)
            assert stock.rs_env.timestep == fast.rs_env.timestep == 12
            assert stock.rs_env.cur_time == fast.rs_env.cur_time
    finally:
        stock.close()
        fast.close()


def test_unsupported_setups_fall_back_to_robosuites_step_and_say_why():
    env = camvla_suite.make_env("Lift", image_size=16, lite_physics=False)
    try:
        assert ControlLoop.unsupported(env.rs_env) == "lite_physics=False (each substep runs mj_forward)"
        assert env._control is None
        env.reset(seed=0)
        env.step(np.zeros(7))
        with pytest.raises(ValueError, match=r"ControlLoop cannot run Lift\w*: lite_physics=False"):
            ControlLoop(env.rs_env)
    finally:
        env.close()
