"""experiments/failure_modes.py's classes on real envs: which task's object it probes and when a
failure counts as placed-but-not-released (the end-to-end replay is tested in test_ppo)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from camvla_suite.data.demos import EnvSpec
from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "experiments"))
import failure_modes  # noqa: E402

pytestmark = pytest.mark.robosuite


def probe_after_a_lift(task: str, final_pos) -> failure_modes.GraspProbe:
    env = EnvSpec(task).make(camera=None)
    env.reset(seed=0)
    probe = failure_modes.GraspProbe(env)
    probe.min_dist, probe.max_rise = 0.01, 0.15  # reached and lifted the object
    probe.final_pos = np.asarray(final_pos, dtype=np.float64)
    env.close()
    return probe


def test_pickplacecan_can_left_in_its_quadrant_is_not_released():
    probe = probe_after_a_lift("PickPlaceCan", [0.0, 0.0, 0.0])
    rs = probe.rs
    assert probe.body == rs.obj_body_id["Can"]
    # the can's quadrant of the second bin, exactly as robosuite's success tests it
    low = np.array(rs.bin2_pos[:2], dtype=np.float64)
    if rs.object_id in (0, 2):
        low[0] -= rs.bin_size[0] / 2
    if rs.object_id < 2:
        low[1] -= rs.bin_size[1] / 2
    centre = np.r_[low + np.asarray(rs.bin_size[:2]) / 4, rs.bin2_pos[2] + 0.05]
    probe.final_pos = centre
    assert probe.classify(success=False) == "not_released"
    probe.final_pos, probe.final_dist = centre + np.array([0.0, 0.0, 0.08]), 0.02  # held above the bin
    assert probe.classify(success=False) == "held"
    probe.final_pos, probe.final_dist = np.r_[rs.bin1_pos[:2], rs.bin1_pos[2] + 0.05], 0.3  # back in bin 1
    assert probe.classify(success=False) == "dropped"
    assert probe.classify(success=True) == "success"


def test_lift_has_no_placement_class():
    probe = probe_after_a_lift("Lift", [0.0, 0.0, 0.9])
    assert probe.body == probe.rs.cube_body_id
    assert probe.classify(success=False) == "slipped"
    probe.max_rise = 0.001
    assert probe.classify(success=False) == "missed"
    probe.min_dist = 0.2
    assert probe.classify(success=False) == "never_reached"


def test_a_task_without_a_grasped_object_is_an_error():
    env = EnvSpec("Door").make(camera=None)
    with pytest.raises(ValueError, match="Door"):
        failure_modes.GraspProbe(env)
    env.close()


def test_hand_turn_is_measured_from_the_first_grasp():
    env = EnvSpec("Lift").make(camera="agentview", image_size=32)
    env.reset(seed=0)
    probe = failure_modes.GraspProbe(env)
    close, turn = np.r_[np.zeros(6), 1.0], np.r_[np.zeros(5), 0.4, 1.0]  # yaw at 0.2 rad per step
    probe(env, close, *env.step(close)[::4])
    assert probe.R_grasp is not None and probe.hand_turn == 0.0
    for _ in range(5):
        obs, _, _, _, info = env.step(turn)
        probe(env, turn, obs, info)
    assert 5.0 < probe.hand_turn < 60.0  # up to 5 x 0.2 rad (57 deg), the controller lagging behind
    env.close()


class BiasedHead:
    """A stand-in for a policy with an object head: the simulator's object state, 2 cm off in x, read
    on every other step (a chunk of 2)."""

    object_head = True

    def __init__(self, env):
        self.env, self.calls = env, 0

    def reads_next_image(self) -> bool:
        self.calls += 1
        return self.calls % 2 == 0

    def predict_object_state(self, obs) -> np.ndarray:
        state = self.env.unwrapped.object_state().copy()
        layout = self.env.unwrapped.object_layout()
        state[layout["gripper_to_cube_pos"].start] += 0.02
        state[layout["cube_pos"].start] += 0.02
        return state


def test_perception_compares_the_head_with_the_simulator_at_each_chunk_before_the_grasp():
    env = EnvSpec("Lift").make(camera="agentview", image_size=32)
    env.reset(seed=0)
    probe = failure_modes.GraspProbe(env, BiasedHead(env))
    move, close = np.r_[0.3, np.zeros(6)], np.r_[np.zeros(6), 1.0]
    for action in [move] * 5 + [close]:
        probe(env, action, *env.step(action)[::4])
    summary = probe.perception_summary()
    assert [p["step"] for p in summary["trace"]] == [2, 4, 6]
    assert summary["at_grasp"]["step"] == 4  # the last chunk decided before the grasp at step 6
    assert summary["approach_rel_err_cm"] == pytest.approx(2.0) and summary["approach_pos_err_cm"] == pytest.approx(2.0)
    rs = env.unwrapped.rs_env  # the true distance is the hand's to the cube, as the probe measures it
    eef, cube = rs.sim.data.site_xpos[probe.site], rs.sim.data.body_xpos[rs.cube_body_id]
    assert summary["trace"][-1]["dist_cm"] == pytest.approx(100 * np.linalg.norm(eef - cube), abs=1e-3)
    assert failure_modes.GraspProbe(env).perception_summary() is None  # no head, no perception
    env.close()


def test_nut_over_its_peg_but_not_down_is_at_peg_and_its_heading_error_folds_at_90_deg():
    env = EnvSpec("NutAssemblySquare").make(camera=None)
    env.reset(seed=0)
    probe = failure_modes.GraspProbe(env)
    rs = probe.rs
    nut = rs.nuts[rs.nut_id]
    assert probe.body == rs.obj_body_id[nut.name]
    assert probe.reach_site == rs.sim.model.site_name2id(nut.important_sites["handle"])
    probe.min_dist, probe.max_rise = 0.01, 0.15  # reached and lifted the nut
    peg = np.array(rs.sim.data.body_xpos[rs.peg1_body_id])
    probe.final_pos, probe.final_dist = peg + np.array([0.02, -0.02, 0.10]), 0.02  # on the peg's top, held
    assert probe.classify(success=False) == "at_peg"
    probe.final_pos = peg + np.array([0.04, 0.0, 0.10])  # 4 cm off in x: beside the peg
    assert probe.classify(success=False) == "held"

    # the nut moved by hand: 7 cm beside the peg, turned 100 deg from the peg's heading (= 10 deg)
    joint = rs.sim.model.get_joint_qpos_addr(nut.joints[0])[0]
    peg_yaw = np.arctan2(*np.array(rs.sim.data.body_xmat[rs.peg1_body_id]).reshape(3, 3)[[1, 0], 0])
    yaw = peg_yaw + np.radians(100.0)
    rs.sim.data.qpos[joint : joint + 3] = peg + np.array([0.07, 0.0, 0.2])
    rs.sim.data.qpos[joint + 3 : joint + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]  # wxyz about z
    rs.sim.forward()
    measures = failure_modes.peg_errors(rs, probe.body)
    assert measures["peg_xy_cm"] == pytest.approx(7.0, abs=1e-6)
    assert measures["yaw_err_deg"] == pytest.approx(10.0, abs=1e-6)
    env.close()


def test_the_nuts_first_grasp_offset_is_to_its_handle():
    env = EnvSpec("NutAssemblySquare").make(camera="agentview", image_size=32)
    env.reset(seed=0)
    probe = failure_modes.GraspProbe(env)
    close = np.r_[np.zeros(6), 1.0]
    obs, _, _, _, info = env.step(close)
    probe(env, close, obs, info)
    rs = probe.rs
    eef = np.array(rs.sim.data.site_xpos[probe.site])
    handle = np.array(rs.sim.data.site_xpos[probe.reach_site])
    centre = np.array(rs.sim.data.body_xpos[probe.body])
    assert probe.grasp["dist_cm"] == pytest.approx(100 * np.linalg.norm(eef - handle), abs=1e-6)
    assert abs(np.linalg.norm(eef - handle) - np.linalg.norm(eef - centre)) > 0.005  # the two differ here
    env.close()
