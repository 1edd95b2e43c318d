"""CameraCentricAction around stock robosuite envs: robosuite's own GymWrapper and a raw env.

The physical check: with a moved camera, camera-frame actions composed through the ground-truth
hand-eye drive the arm exactly as the same motion given in the controller's frame does (joint
positions within 1e-9), for an OSC reading deltas in the base frame and, on a robot whose base is
yawed relative to the world, in the world frame (where composing with R_base_cam would be wrong by
the yaw).
"""

from __future__ import annotations

import numpy as np
import pytest

from camvla_suite import geometry

robosuite = pytest.importorskip("robosuite")

from robosuite.wrappers import GymWrapper  # noqa: E402

from wrappers import CameraCentricAction  # noqa: E402

pytestmark = pytest.mark.robosuite

STEPS = 12


def _controller(**right):
    config = robosuite.load_composite_controller_config(controller="BASIC", robot="Panda")
    config["body_parts"]["right"].update(right)
    return config


def _raw_lift(base_yaw_deg: float = 0.0, **kwargs):
    """A stock Lift (no rendering needed: only the hand-eye is used), seeded identically each time."""
    options = dict(
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        hard_reset=False,
        seed=0,
    )
    options.update(kwargs)
    if base_yaw_deg == 0.0:
        return robosuite.make("Lift", **options)
    # robosuite's Lift with the robot base yawed (camvla_suite's subclass edits only the model)
    from camvla_suite.envs import _task_class

    task = robosuite.environments.base.REGISTERED_ENVS["Lift"]
    return _task_class(task, False)(camvla_base_yaw_deg=base_yaw_deg, **options)


def _move_camera(rs_env, azimuth_deg: float = 50.0):
    """Rotate agentview about the world vertical through the robot base (model edit, then forward)."""
    sim = rs_env.sim
    cam = sim.model.camera_name2id("agentview")
    R = geometry.axis_angle_to_matrix([0.0, 0.0, np.deg2rad(azimuth_deg)])
    pivot = sim.data.site_xpos[sim.model.site_name2id("robot0_right_center")]
    sim.model.cam_pos[cam] = pivot + R @ (sim.model.cam_pos[cam] - pivot)
    R_cam = R @ geometry.quat_wxyz_to_matrix(sim.model.cam_quat[cam])
    sim.model.cam_quat[cam] = geometry.matrix_to_quat_wxyz(R_cam)
    sim.forward()


def _R_ref_cam(rs_env, ref_frame: str) -> np.ndarray:
    """Ground truth computed here from MuJoCo directly (not through the code under test)."""
    sim = rs_env.sim
    R_world_cam = sim.data.cam_xmat[sim.model.camera_name2id("agentview")].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    if ref_frame == "world":
        return R_world_cam
    R_world_base = sim.data.site_xmat[sim.model.site_name2id("robot0_right_center")].reshape(3, 3)
    return R_world_base.T @ R_world_cam


@pytest.mark.parametrize(
    "wrap, ref_frame, base_yaw_deg",
    [("gym_wrapper", "base", 0.0), ("raw", "base", 0.0), ("raw", "world", 35.0), ("gym_wrapper", "world", 35.0)],
)
def test_camera_frame_actions_reproduce_base_frame_motion(wrap, ref_frame, base_yaw_deg):
    controller = _controller(input_ref_frame=ref_frame)
    reference = GymWrapper(_raw_lift(base_yaw_deg, controller_configs=controller))
    raw = _raw_lift(base_yaw_deg, controller_configs=controller)
    env = CameraCentricAction(GymWrapper(raw) if wrap == "gym_wrapper" else raw, hand_eye="ground_truth")
    assert env.frames.ref_frame == ref_frame
    reference.reset()
    env.reset()
    before = _R_ref_cam(raw, ref_frame)
    _move_camera(raw, azimuth_deg=50.0)
    R = _R_ref_cam(raw, ref_frame)
    assert geometry.rotation_distance_deg(before, R) == pytest.approx(50.0, abs=1e-6)
    # in the world frame, R_base_cam is off by the base's yaw: composing with it would be wrong
    assert geometry.rotation_distance_deg(_R_ref_cam(raw, "base"), R) == pytest.approx(
        base_yaw_deg if ref_frame == "world" else 0.0, abs=1e-3
    )
    rng = np.random.default_rng(3)
    for _ in range(STEPS):
        a_ref = np.concatenate([rng.uniform(-0.4, 0.4, 6), [rng.choice([-1.0, 1.0])]])
        a_cam = np.concatenate([R.T @ a_ref[:3], R.T @ a_ref[3:6], a_ref[6:]])
        reference.step(a_ref)
        _, _, _, _, info = env.step(a_cam)
        np.testing.assert_allclose(info["action_base"], a_ref, atol=1e-12)
        np.testing.assert_allclose(raw.sim.data.qpos, reference.env.sim.data.qpos, rtol=0, atol=1e-9)
    # the hand-eye reported in info is the one of the moved camera, base frame
    T = info["T_base_cam"]
    np.testing.assert_allclose(T[:3, :3], _R_ref_cam(raw, "base"), atol=1e-9)
    env.close()
    reference.close()


def test_raw_env_is_adapted_with_a_log_line(caplog):
    raw = _raw_lift()
    with caplog.at_level("INFO", logger="wrappers.stock_env"):
        env = CameraCentricAction(raw)
    assert isinstance(env.env, GymWrapper)
    assert "adapted to gymnasium with robosuite.wrappers.GymWrapper" in caplog.text
    obs, info = env.reset()
    assert info["T_base_cam"].shape == (4, 4)
    env.close()


def test_stock_env_camera_choice():
    raw = _raw_lift()
    assert CameraCentricAction(raw, camera="frontview").frames.camera == "frontview"
    with pytest.raises(ValueError, match=r"unknown camera 'nope'.*agentview"):
        CameraCentricAction(raw, camera="nope")


def test_camera_argument_is_refused_for_our_env():
    import camvla_suite

    env = camvla_suite.make_env("Lift", camera="agentview", image_size=16)
    with pytest.raises(ValueError, match="camera='frontview' picks the camera of a stock robosuite env"):
        CameraCentricAction(env, camera="frontview")
    env.close()


@pytest.mark.parametrize(
    "controller, match",
    [
        (dict(input_type="absolute"), "input_type='absolute'; only 'delta'"),
        (dict(type="JOINT_POSITION"), "camera-frame actions need OSC_POSE"),
    ],
)
def test_unsupported_controllers_are_refused_with_the_reason(controller, match):
    raw = _raw_lift(controller_configs=_controller(**controller))
    with pytest.raises(ValueError, match=match):
        CameraCentricAction(GymWrapper(raw))


def test_two_arm_env_is_refused():
    raw = robosuite.make(
        "TwoArmLift",
        robots=["Panda", "Panda"],
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
    )
    with pytest.raises(ValueError, match="has 2 robots; only single-arm tasks"):
        CameraCentricAction(raw)


# ------------------------------------------------------------------ RandomizeCameraExtrinsics
def _rendering_lift(base_yaw_deg: float = 0.0, **kwargs):
    """A stock Lift that renders agentview at 48 px, with robosuite's default hard resets."""
    return _raw_lift(
        base_yaw_deg,
        has_offscreen_renderer=True,
        use_camera_obs=True,
        camera_names="agentview",
        camera_heights=48,
        camera_widths=48,
        hard_reset=True,
        **kwargs,
    )


@pytest.mark.parametrize("wrap", ["gym_wrapper", "raw"])
def test_randomize_camera_extrinsics_moves_a_stock_env_camera_across_hard_resets(wrap):
    from camvla_suite import View
    from wrappers import RandomizeCameraExtrinsics

    raw = _rendering_lift(base_yaw_deg=35.0)
    stock = GymWrapper(raw, keys=["agentview_image"], flatten_obs=False) if wrap == "gym_wrapper" else raw
    env = RandomizeCameraExtrinsics(stock, views=[View(azimuth_deg=-60.0), View(azimuth_deg=60.0)])
    canonical = raw.sim.data.cam_xpos[raw.sim.model.camera_name2id("agentview")].copy()
    gym_wrapper = env.env  # the user's GymWrapper, or the one the raw env was adapted with
    images = {}
    for azimuth in (60.0, -60.0, 60.0):  # a stock env's placements do not repeat with the seed: poses are compared
        obs, info = env.reset(seed=0, options={"view": View(azimuth_deg=azimuth)})
        T_expected, _ = env.orbit.camera_pose(View(azimuth_deg=azimuth))
        # where the (rebuilt) model's camera is, read from MuJoCo here
        cam = raw.sim.model.camera_name2id("agentview")
        np.testing.assert_allclose(raw.sim.data.cam_xpos[cam], T_expected[:3, 3], atol=1e-9)
        np.testing.assert_allclose(info["T_world_cam"], T_expected, atol=1e-9)
        # the hand-eye in info is the moved camera's in the yawed base frame
        np.testing.assert_allclose(info["T_base_cam"][:3, :3], _R_ref_cam(raw, "base"), atol=1e-9)
        # the first observation was rendered from the moved camera (after robosuite rebuilt the model)
        now = raw._get_observations(force_update=True)
        if gym_wrapper.flatten_obs:
            np.testing.assert_array_equal(obs, gym_wrapper._flatten_obs(now))
        else:
            np.testing.assert_array_equal(obs["agentview_image"], now["agentview_image"])
        images[azimuth] = now["agentview_image"]
    assert np.linalg.norm(canonical - T_expected[:3, 3]) > 0.3
    assert not np.array_equal(images[60.0], images[-60.0])
    env.close()


def test_camera_frame_actions_through_randomized_stock_camera_reproduce_world_frame_motion():
    """CameraCentricAction(RandomizeCameraExtrinsics(GymWrapper(raw))): an OSC reading world-frame
    deltas on a yawed base, driven in the frame of a camera moved by the randomiser."""
    from camvla_suite import View
    from wrappers import RandomizeCameraExtrinsics

    controller = _controller(input_ref_frame="world")
    reference = GymWrapper(_raw_lift(35.0, controller_configs=controller))
    raw = _raw_lift(35.0, controller_configs=controller)
    env = CameraCentricAction(
        RandomizeCameraExtrinsics(GymWrapper(raw), views=View(azimuth_deg=70.0, elevation_deg=10.0)),
        hand_eye="ground_truth",
    )
    reference.reset()
    env.reset(seed=0)
    R = _R_ref_cam(raw, "world")
    rng = np.random.default_rng(4)
    for _ in range(STEPS):
        a_ref = np.concatenate([rng.uniform(-0.4, 0.4, 6), [rng.choice([-1.0, 1.0])]])
        reference.step(a_ref)
        _, _, _, _, info = env.step(np.concatenate([R.T @ a_ref[:3], R.T @ a_ref[3:6], a_ref[6:]]))
        np.testing.assert_allclose(raw.sim.data.qpos, reference.env.sim.data.qpos, rtol=0, atol=1e-9)
    assert info["view"]["azimuth_deg"] == 70.0
    env.close()
    reference.close()


def test_randomize_camera_extrinsics_refuses_a_non_robosuite_env():
    import gymnasium as gym

    from camvla_suite import View
    from wrappers import RandomizeCameraExtrinsics

    with pytest.raises(TypeError, match="needs our env \\(make_env\\), robosuite's GymWrapper or a robosuite env"):
        RandomizeCameraExtrinsics(gym.make("CartPole-v1"), views=View(azimuth_deg=0.0))
