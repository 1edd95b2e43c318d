"""The scripted experts solve their tasks in the robot base frame, with bounded actions, for other robots too."""

import numpy as np
import pytest

import camvla_suite
from camvla_suite import geometry
from camvla_suite.experts import make_expert
from camvla_suite.experts.base import nearest_symmetric_yaw, topdown_rotation, wrap_angle, yaw_of
from camvla_suite.tasks import TASKS, Task, get_task, register

SOLVED_TASKS = ["Lift", "Stack", "PickPlaceCan", "Door"]


# ---------------------------------------------------------------------- helpers (no simulator)
def test_registry_and_instructions_cover_the_same_tasks():
    assert list(TASKS) == ["Lift", "Stack", "PickPlaceCan", "Door", "NutAssemblySquare"]
    assert all(t.expert.task == name for name, t in TASKS.items())
    assert get_task("Stack").instruction == "stack the red cube on the green cube"
    with pytest.raises(ValueError, match="expert LiftExpert is for 'Lift'"):
        register(Task("Stack", TASKS["Lift"].expert, "x", 10, "y"))
    for bad in (-0.1, float("nan"), True):
        with pytest.raises(ValueError, match=f"demo_noise must be a finite std >= 0, got {bad}"):
            Task("Lift", TASKS["Lift"].expert, "x", 10, "y", demo_noise=bad)
    with pytest.raises(ValueError, match="unknown task 'Reach'; registered tasks"):
        make_expert("Reach", None)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, 3.1])
def test_topdown_rotation_points_down_with_closing_axis_at_heading(yaw):
    R = topdown_rotation(yaw)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0])
    assert wrap_angle(yaw_of(R) - yaw) == pytest.approx(0.0, abs=1e-12)


def test_nearest_symmetric_yaw_picks_the_closest_face():
    quarter = np.pi / 2
    # A cube at 80 deg seen from a hand at 0 deg: its face at -10 deg is nearest.
    assert nearest_symmetric_yaw(np.deg2rad(80), 0.0, quarter) == pytest.approx(np.deg2rad(-10))
    assert nearest_symmetric_yaw(np.deg2rad(30), np.deg2rad(170), quarter) == pytest.approx(np.deg2rad(210))
    for reference in np.linspace(-4, 4, 17):
        yaw = nearest_symmetric_yaw(1.0, reference, quarter)
        assert abs(yaw - reference) <= quarter / 2 + 1e-12
        steps = (yaw - 1.0) / quarter
        assert steps == pytest.approx(round(steps))


# ---------------------------------------------------------------------- rollouts
@pytest.fixture(scope="module")
def envs():
    """One env per (task, robot, base yaw), built on first use and shared by the module's tests."""
    cache = {}

    def get(task, robot="Panda", base_yaw_deg=0.0):
        key = (task, robot, base_yaw_deg)
        if key not in cache:
            cache[key] = camvla_suite.make_env(
                task,
                robot=robot,
                camera=None,
                render_quality="full",
                horizon=get_task(task).horizon,
                base_yaw_deg=base_yaw_deg,
            )
        return cache[key]

    yield get
    for env in cache.values():
        env.close()


def rollout(env, expert, seed, extra_steps=3):
    """Run one episode to a few steps past the first success; check every action on the way."""
    obs, _ = env.reset(seed=seed)
    expert.reset()
    first, actions = None, []
    for t in range(get_task(expert.task).horizon):
        action = expert.act(obs)
        assert action.shape == (7,) and action.dtype == np.float32
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0), action
        actions.append(action)
        obs, _, _, _, info = env.step(action)
        if info["success"] and first is None:
            first = t
        if first is not None and t >= first + extra_steps:
            break
    return bool(info["success"]), np.array(actions)


@pytest.mark.robosuite
@pytest.mark.parametrize("task", SOLVED_TASKS)
def test_expert_solves_seeded_episodes(envs, task):
    env = envs(task)
    expert = make_expert(task, env)
    for seed in (3, 4):
        success, actions = rollout(env, expert, seed)
        assert success, f"{task} seed {seed}: ended in phase {expert.phase!r} after {len(actions)} steps"
        # The gripper really was used: open at first, closed at some point.
        assert actions[0, 6] == -1.0 and (actions[:, 6] == 1.0).any()


@pytest.mark.robosuite
def test_lift_with_rotated_base(envs):
    env = envs("Lift", base_yaw_deg=30.0)
    adapter = env.unwrapped
    assert np.degrees(abs(yaw_of(adapter.T_world_base()[:3, :3]))) == pytest.approx(30.0, abs=0.5)
    obs, _ = env.reset(seed=5)
    expert = make_expert("Lift", env)
    expert.reset()
    # The first move heads for the cube in the base frame: a world-frame action would be 30 deg off.
    cube_in_base = geometry.transform_points(
        geometry.pose_inverse(adapter.T_world_base()), adapter.sim.data.body_xpos[adapter.rs_env.cube_body_id]
    )
    to_cube, dp = cube_in_base[:2] - obs["proprio"][:2], expert.act(obs)[:2]
    assert np.dot(to_cube, dp) / (np.linalg.norm(to_cube) * np.linalg.norm(dp)) > 0.97
    success, _ = rollout(env, expert, seed=5)
    assert success


@pytest.mark.robosuite
def test_lift_with_sawyer(envs):
    env = envs("Lift", robot="Sawyer")
    success, _ = rollout(env, make_expert("Lift", env), seed=6)
    assert success


@pytest.mark.robosuite
def test_sawyer_first_joint_is_not_locked_by_a_self_contact():
    """robosuite 1.5.2's Sawyer rests right_l0 on its base geom; make_env excludes that contact."""
    env = camvla_suite.make_env("Lift", robot="Sawyer", camera=None, horizon=20)
    env.reset(seed=0)
    sim, robot = env.unwrapped.sim, env.unwrapped.rs_env.robots[0]
    q0 = sim.data.qpos[robot._ref_joint_pos_indexes[0]]
    for _ in range(15):
        env.step(np.array([0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0]))
    moved = abs(sim.data.qpos[robot._ref_joint_pos_indexes[0]] - q0)
    env.close()
    assert moved > 0.02  # a lateral move must swing the base joint


@pytest.mark.robosuite
def test_noise_changes_actions_but_lift_still_succeeds(envs):
    env = envs("Lift")
    obs, _ = env.reset(seed=7)
    clean = make_expert("Lift", env)
    noisy = make_expert("Lift", env, noise=0.1, rng=np.random.default_rng(0))
    clean.reset(), noisy.reset()
    a_clean, a_noisy = clean.act(obs), noisy.act(obs)
    assert not np.allclose(a_clean[:6], a_noisy[:6])
    assert a_clean[6] == a_noisy[6]  # the gripper command carries no noise
    # Same generator seed, same noise.
    again = make_expert("Lift", env, noise=0.1, rng=np.random.default_rng(0))
    again.reset()
    np.testing.assert_array_equal(again.act(obs), a_noisy)
    success, _ = rollout(env, make_expert("Lift", env, noise=0.1, rng=np.random.default_rng(1)), seed=7)
    assert success


@pytest.mark.robosuite
def test_unknown_task_or_wrong_env_is_rejected(envs):
    env = envs("Lift")
    with pytest.raises(ValueError, match=r"unknown task 'Wipe'; registered tasks: \[.*'Lift'.*\]"):
        make_expert("Wipe", env)
    with pytest.raises(ValueError, match="Stack expert needs a Stack env"):
        make_expert("Stack", env)
    with pytest.raises(ValueError, match="noise"):
        make_expert("Lift", env, noise=-0.1)


@pytest.mark.robosuite
def test_expert_reports_done_after_its_plan(envs):
    env = envs("Lift")
    expert = make_expert("Lift", env)
    obs, _ = env.reset(seed=8)
    expert.reset()
    phases = []
    for _ in range(get_task("Lift").horizon):
        obs, *_ = env.step(expert.act(obs))
        phases.append(expert.phase)
        if expert.done:
            break
    assert expert.done and expert.phase == "done"
    assert phases.index("approach") < phases.index("descend") < phases.index("grasp") < phases.index("lift")
    # Done: the expert holds still (no drift) and keeps the cube gripped.
    z = obs["proprio"][2]
    for _ in range(5):
        action = expert.act(obs)
        obs, *_ = env.step(action)
    assert action[6] == 1.0 and abs(obs["proprio"][2] - z) < 0.01
