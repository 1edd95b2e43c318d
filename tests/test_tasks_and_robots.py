"""Every supported task keeps its objects and the gripper in frame on the whole test grid; every robot runs."""

import numpy as np
import pytest

import camvla_suite
from camvla_suite import geometry
from camvla_suite.views import ViewGrid

pytestmark = pytest.mark.robosuite

TASKS = ["Lift", "Stack", "PickPlaceCan", "Door", "NutAssemblySquare", "Wipe"]
#: The off-orbit grids of the ``off_orbit`` ablation (experiments/conf/ablation/off_orbit.yaml):
#: lower and higher elevation, 90% and 125% of the canonical distance.
OFF_ORBIT = ["train15_el25", "train15_el60", "train15_r0.9", "train15_r1.25"]
#: Door's gripper is near the image edge on the orbit already: 90% of the radius crops it at -15 deg.
TOO_CLOSE = {"Door": {"train15_r0.9"}}


def _points_of_interest(adapter):
    """World points that must be visible: the task's objects in play and the gripper's grip site."""
    sim, rs = adapter.sim, adapter.rs_env
    points = {}
    for obj in rs.model.mujoco_objects:
        if getattr(rs, "obj_to_use", None) not in (None, obj.name) and obj.joints:
            continue  # PickPlace/NutAssembly single-object modes move the other objects out of the scene
        points[obj.name] = sim.data.body_xpos[sim.model.body_name2id(obj.root_body)].copy()
    if not rs.model.mujoco_objects:  # Wipe: the table area to wipe
        points["table_centre"] = np.asarray(rs.table_offset, dtype=np.float64)
    site = rs.robots[0].eef_site_id[rs.robots[0].arms[0]]
    points["grip_site"] = sim.data.site_xpos[site].copy()
    return points


@pytest.mark.parametrize("task", TASKS)
def test_test_grids_keep_objects_and_gripper_in_frame(task):
    """The 5-deg test grid and the off-orbit grids (other elevation, other radius)."""
    env = camvla_suite.make_env(task, image_size=84)
    env.reset(seed=0)
    adapter = env.unwrapped
    orbit = camvla_suite.make_orbit(env)
    points = _points_of_interest(adapter)
    names, world = list(points), np.array(list(points.values()))
    margin = 2.0  # pixels
    views = [v for grid in ["test", *OFF_ORBIT] if grid not in TOO_CLOSE.get(task, ()) for v in ViewGrid.named(grid)]
    for view in views:
        T_world_cam, fovy = orbit.camera_pose(view)
        K = geometry.intrinsics_from_fovy(fovy, 84, 84)
        uv, depth = geometry.project_points(K, geometry.pose_inverse(T_world_cam), world)
        inside = (depth > 0) & np.all((uv >= margin) & (uv <= 84 - margin), axis=1)
        missing = [n for n, i in zip(names, inside, strict=True) if not i]
        assert not missing, f"{task} {view}: out of frame: {missing}"
    env.close()


@pytest.mark.parametrize("robot", camvla_suite.SUPPORTED_ROBOTS)
def test_every_supported_robot_steps(robot):
    env = camvla_suite.make_env("Lift", robot=robot, image_size=32, horizon=5)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    for _ in range(2):
        obs, *_ = env.step(env.action_space.sample())
    assert obs in env.observation_space
    env.close()
