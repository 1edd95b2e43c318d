"""robosuite integration: the adapter, seeding, frames, projection and the wrapper stack."""

import gymnasium as gym
import numpy as np
import pytest

import camvla_suite
from camvla_suite import geometry
from camvla_suite.views import View, ViewGrid
from wrappers import CameraCentricAction, CameraFrameProprio, RandomizeCameraExtrinsics

pytestmark = pytest.mark.robosuite

MJOBJ_GEOM, MJOBJ_SITE = 5, 6


@pytest.fixture(scope="module")
def lift():
    env = camvla_suite.make_env("Lift", robot="Panda", image_size=84, horizon=40)
    yield env
    env.close()


@pytest.fixture(scope="module")
def lift_rotated_base():
    env = camvla_suite.make_env("Lift", robot="Panda", image_size=84, base_yaw_deg=35.0, horizon=40)
    yield env
    env.close()


def _scripted_base_actions(n=25):
    t = np.arange(n)[:, None]
    a = np.hstack(
        [
            0.6 * np.sin(0.3 * t + np.array([0.0, 1.0, 2.0])),
            0.3 * np.cos(0.2 * t + np.array([0.5, 1.5, 2.5])),
            np.sign(np.sin(0.4 * t)),
        ]
    )
    return a


def _rollout(env, actions, seed=0, options=None):
    env.reset(seed=seed, options=options)
    qpos = []
    for a in actions:
        env.step(a)
        qpos.append(env.unwrapped.sim.data.qpos.copy())
    return np.array(qpos)


@pytest.mark.parametrize("env_name", ["lift", "lift_rotated_base"])
def test_observation_layout(env_name, request):
    lift = request.getfixturevalue(env_name)
    obs, info = lift.reset(seed=0)
    assert set(obs) == {"image", "proprio"}
    assert obs["image"].shape == (84, 84, 3) and obs["image"].dtype == np.uint8
    assert obs["proprio"].dtype == np.float32 and obs["proprio"].shape == (8,)
    assert obs in lift.observation_space
    # proprio is the base-frame eef pose: compare with robosuite's world-frame eef position
    T_world_base = lift.unwrapped.T_world_base()
    rs_obs = lift.unwrapped.rs_env._get_observations(force_update=True)
    p_world = geometry.transform_points(T_world_base, obs["proprio"][:3].astype(np.float64))
    np.testing.assert_allclose(p_world, rs_obs["robot0_eef_pos"], atol=1e-5)
    assert info["T_base_cam"].shape == (4, 4) and info["intrinsics"].shape == (3, 3)
    frame = lift.render()
    assert frame.shape == (84, 84, 3) and frame.dtype == np.uint8


def test_image_is_top_down(lift):
    obs, _ = lift.reset(seed=0)
    # agentview looks at the table from above the robot's front: the floor/table occupy the
    # bottom rows, the background the top rows; in a bottom-up image it is the opposite.
    seg = lift.unwrapped.render_camera("agentview", segmentation=True)
    table = [
        i for i in range(lift.unwrapped.sim.model.ngeom) if "table" in (lift.unwrapped.sim.model.geom_id2name(i) or "")
    ]
    is_table = np.isin(seg[..., 1], table) & (seg[..., 0] == MJOBJ_GEOM)
    rows = np.nonzero(is_table)[0]
    assert rows.mean() > 84 / 2


def test_gymnasium_and_sb3_checkers():
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = camvla_suite.make_env("Lift", image_size=64, horizon=20)
    gym_check_env(env, skip_render_check=False)
    sb3_check_env(env, warn=True)
    stack = CameraCentricAction(RandomizeCameraExtrinsics(env, views=ViewGrid.train(30)), hand_eye="ground_truth")
    gym_check_env(stack, skip_render_check=True)
    sb3_check_env(stack, warn=True)
    env.close()


def test_seeded_resets_reproduce(lift):
    randomised = RandomizeCameraExtrinsics(lift, views=ViewGrid.train(15))
    first, info_a = randomised.reset(seed=11)
    randomised.step(np.full(7, 0.3))
    second, info_b = randomised.reset(seed=11)
    np.testing.assert_array_equal(first["image"], second["image"])
    np.testing.assert_array_equal(first["proprio"], second["proprio"])
    assert info_a["view"] == info_b["view"]
    third, _ = randomised.reset(seed=12)
    assert not np.array_equal(first["image"], third["image"])


def test_horizon_is_truncation_and_success_can_terminate():
    env = camvla_suite.make_env("Lift", image_size=32, horizon=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(7))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    env.close()
    env = camvla_suite.make_env("Lift", image_size=32, horizon=50, terminate_on_success=True)
    env.reset(seed=0)
    rs = env.unwrapped.rs_env
    # put the cube in the air: the next step succeeds and terminates
    rs.sim.data.set_joint_qpos(rs.cube.joints[0], np.r_[rs.sim.data.body_xpos[rs.cube_body_id][:2], 1.2, 1, 0, 0, 0])
    _, _, terminated, truncated, info = env.step(np.zeros(7))
    assert terminated and info["success"] and info["is_success"] and not truncated
    env.close()


@pytest.mark.parametrize("env_name", ["lift", "lift_rotated_base"])
def test_camera_frame_motion_matches_base_frame_motion(env_name, request):
    """Same motion, issued in the base frame or in the camera frame through ground truth."""
    env = request.getfixturevalue(env_name)
    view = View(azimuth_deg=55.0, elevation_deg=40.0, roll_deg=12.0)
    randomised = RandomizeCameraExtrinsics(env, views=view)
    a_base = _scripted_base_actions()
    direct = _rollout(randomised, a_base)
    _, info = randomised.reset(seed=0)
    R = info["T_base_cam"][:3, :3]
    assert geometry.rotation_angle(R) > 0.5  # a genuinely rotated camera
    a_cam = np.array([geometry.base_to_camera_action(R, a) for a in a_base])
    via_camera = _rollout(CameraCentricAction(randomised, hand_eye="ground_truth"), a_cam)
    assert np.max(np.abs(direct - via_camera)) <= 1e-9
    assert np.max(np.abs(direct[-1] - direct[0])) > 0.05  # the arm did move


def _base_frame_displacements(env, steps=8):
    """Per base axis: the eef displacement (base frame) after pushing +0.5 along that axis."""
    out = []
    for axis in range(3):
        obs, _ = env.reset(seed=0)
        a = np.zeros(7)
        a[axis] = 0.5
        p0 = obs["proprio"][:3].astype(np.float64)
        for _ in range(steps):
            obs, *_ = env.step(a)
        out.append(obs["proprio"][:3].astype(np.float64) - p0)
    return np.array(out)


def test_rotated_base_frame_is_the_controller_frame(lift, lift_rotated_base):
    env = lift_rotated_base
    env.reset(seed=0)
    R_world_base = env.unwrapped.T_world_base()[:3, :3]
    assert np.degrees(np.arctan2(R_world_base[1, 0], R_world_base[0, 0])) == pytest.approx(35.0, abs=1e-6)
    rotated = _base_frame_displacements(env)
    upright = _base_frame_displacements(lift)
    # Gravity is vertical, so yawing the whole robot changes nothing in its own base frame.
    assert np.max(np.abs(rotated - upright)) < 2e-3  # metres
    for axis, moved in enumerate(rotated):
        assert np.linalg.norm(moved) > 0.03
        angle = np.degrees(np.arccos(min(moved[axis] / np.linalg.norm(moved), 1.0)))
        assert angle < 8.0, f"base axis {axis} moved along {moved}"  # OSC tracks the commanded direction


def test_camera_frame_axes_move_the_gripper_in_the_image(lift_rotated_base):
    """+x_cam moves the gripper right in the image, +y_cam down, +z_cam away from the camera."""
    env = CameraCentricAction(RandomizeCameraExtrinsics(lift_rotated_base, views=View(azimuth_deg=-40.0)))
    adapter = lift_rotated_base.unwrapped
    for axis in range(3):
        obs, info = env.reset(seed=0)
        p_cam0 = geometry.transform_points(
            geometry.pose_inverse(info["T_base_cam"]), obs["proprio"][:3].astype(np.float64)
        )
        a = np.zeros(7)
        a[axis] = 0.6
        for _ in range(8):
            obs, _, _, _, info = env.step(a)
        p_cam1 = geometry.transform_points(
            geometry.pose_inverse(info["T_base_cam"]), obs["proprio"][:3].astype(np.float64)
        )
        moved = p_cam1 - p_cam0
        assert np.degrees(np.arccos(moved[axis] / np.linalg.norm(moved))) < 6.0, f"camera axis {axis}: {moved}"
    assert adapter.camera == "agentview"


def _mask_centroid(mask):
    rows, cols = np.nonzero(mask)
    assert rows.size > 0, "empty mask"
    return np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres at +0.5 (geometry's convention)


@pytest.mark.parametrize("azimuth", [-75.0, -30.0, 0.0, 20.0, 60.0])
def test_projection_lands_on_segmentation_centroid(lift, azimuth):
    size = (128, 128)
    randomised = RandomizeCameraExtrinsics(lift, views=View(azimuth_deg=azimuth))
    _, info = randomised.reset(seed=3)
    adapter = lift.unwrapped
    sim, rs = adapter.sim, adapter.rs_env
    K = adapter.intrinsics(size=size)
    T_cam_world = geometry.pose_inverse(adapter.T_world_base() @ info["T_base_cam"])
    vopt = sim._render_context_offscreen.vopt
    site = sim.model.site_name2id("gripper0_right_grip_site")
    cube_geoms = [sim.model.geom_name2id(n) for n in rs.cube.visual_geoms]
    saved_rgba = sim.model.site_rgba[site].copy()
    groups = vopt.geomgroup.copy()
    try:
        sim.model.site_rgba[site] = [1, 0, 0, 1]
        vopt.geomgroup[0] = 0  # collision geoms off, visuals (incl. the cube) on: the site is unoccluded...
        seg = adapter.render_camera(adapter.camera, size=size, segmentation=True)
        vopt.geomgroup[:] = 0  # ...and with every geom hidden, nothing can occlude the grip site
        seg_sites = adapter.render_camera(adapter.camera, size=size, segmentation=True)
    finally:
        sim.model.site_rgba[site] = saved_rgba
        vopt.geomgroup[:] = groups
    cube_mask = (seg[..., 0] == MJOBJ_GEOM) & np.isin(seg[..., 1], cube_geoms)
    site_mask = (seg_sites[..., 0] == MJOBJ_SITE) & (seg_sites[..., 1] == site)
    for point, mask in ((sim.data.body_xpos[rs.cube_body_id], cube_mask), (sim.data.site_xpos[site], site_mask)):
        uv, depth = geometry.project_points(K, T_cam_world, np.asarray(point)[None])
        assert depth[0] > 0
        error = np.linalg.norm(uv[0] - _mask_centroid(mask))
        assert error <= 1.5, f"azimuth {azimuth}: projection {uv[0]} vs centroid {_mask_centroid(mask)}"


def test_hand_eye_translation_changes_nothing_rotation_does(lift):
    randomised = RandomizeCameraExtrinsics(lift, views=View(azimuth_deg=30.0))
    a_cam = _scripted_base_actions(15)
    _, info = randomised.reset(seed=0)
    T_gt = info["T_base_cam"]
    shifted = T_gt.copy()
    shifted[:3, 3] += [0.4, -0.7, 0.25]
    rotated = T_gt.copy()
    rotated[:3, :3] = T_gt[:3, :3] @ geometry.axis_angle_to_matrix([0.0, np.radians(10.0), 0.0])
    runs = {
        name: _rollout(CameraCentricAction(randomised, hand_eye=lambda obs, T=T: T), a_cam)
        for name, T in (("gt", T_gt), ("shifted", shifted), ("rotated", rotated))
    }
    np.testing.assert_array_equal(runs["gt"], runs["shifted"])
    assert np.max(np.abs(runs["gt"] - runs["rotated"])) > 1e-3


def test_camera_frame_proprio(lift):
    env = CameraFrameProprio(RandomizeCameraExtrinsics(lift, views=View(azimuth_deg=-20.0)))
    obs, info = env.reset(seed=0)
    base_obs = lift.unwrapped._observe()["proprio"].astype(np.float64)
    T_cam_base = geometry.pose_inverse(info["T_base_cam"])
    np.testing.assert_allclose(obs["proprio"][:3], geometry.transform_points(T_cam_base, base_obs[:3]), atol=1e-5)
    R_cam_eef = geometry.axis_angle_to_matrix(obs["proprio"][3:6].astype(np.float64))
    R_base_eef = geometry.axis_angle_to_matrix(base_obs[3:6])
    assert geometry.rotation_distance_deg(info["T_base_cam"][:3, :3] @ R_cam_eef, R_base_eef) < 1e-3
    np.testing.assert_array_equal(obs["proprio"][6:], base_obs[6:].astype(np.float32))


def test_camera_move_survives_hard_reset_and_handles_stay_valid():
    env = camvla_suite.make_env("Lift", image_size=32, hard_reset=True, horizon=10)
    randomised = RandomizeCameraExtrinsics(env, views=View(azimuth_deg=45.0))
    sim_handle = env.unwrapped.sim
    rs_sim_before = env.unwrapped.rs_env.sim
    _, info_a = randomised.reset(seed=0)
    randomised.step(np.full(7, 0.5))
    _, info_b = randomised.reset(seed=0)
    rs_sim = env.unwrapped.rs_env.sim
    assert rs_sim is not rs_sim_before  # robosuite rebuilt the simulation...
    assert sim_handle.model is rs_sim.model and sim_handle.data is rs_sim.data  # ...the cached handle follows
    np.testing.assert_array_equal(sim_handle.data.qpos, rs_sim.data.qpos)
    np.testing.assert_allclose(info_a["T_world_cam"], info_b["T_world_cam"], atol=1e-9)  # the move survived
    expected, _ = randomised.orbit.camera_pose(View(azimuth_deg=45.0))
    np.testing.assert_allclose(info_b["T_world_cam"], expected, atol=1e-6)
    cam_id = rs_sim.model.camera_name2id("agentview")
    np.testing.assert_allclose(rs_sim.data.cam_xpos[cam_id], expected[:3, 3], atol=1e-9)  # in the new model
    env.close()


def test_freeing_one_env_leaves_the_other_rendering():
    """robosuite frees a dropped env's GL objects in the *current* context, which deleted the survivor's
    framebuffer (near-white frames, empty segmentation: a flaky CI failure). Drop one env and
    hard-reset another while the survivor's context is current: its frames stay exactly the same."""
    import gc

    survivor = camvla_suite.make_env("Lift", image_size=48)
    survivor.reset(seed=2)
    adapter = survivor.unwrapped
    reference = adapter.render_camera("agentview"), adapter.render_camera("agentview", segmentation=True)
    assert (reference[1][..., 0] == MJOBJ_GEOM).mean() > 0.5  # a real scene, not a blank frame
    dropped = camvla_suite.make_env("Lift", image_size=48)
    rebuilt = camvla_suite.make_env("Lift", image_size=48, hard_reset=True)
    for env in (dropped, rebuilt):
        env.reset(seed=0)
    adapter.render_camera("agentview")  # the survivor's context is current when the others free theirs
    dropped.close()
    del dropped
    gc.collect()
    rebuilt.reset(seed=1)  # robosuite destroys the old simulation and its render context
    for segmentation, expected in zip((False, True), reference, strict=True):
        np.testing.assert_array_equal(adapter.render_camera("agentview", segmentation=segmentation), expected)
    rebuilt.close()
    survivor.close()


def test_object_state_is_optional_and_hand_eye_never_observed():
    env = camvla_suite.make_env("Lift", image_size=32, object_obs=True)
    obs, info = env.reset(seed=0)
    rs = env.unwrapped.rs_env
    assert obs["object"].dtype == np.float32 and obs in env.observation_space
    np.testing.assert_allclose(obs["object"][:3], env.unwrapped.sim.data.body_xpos[rs.cube_body_id], atol=1e-6)
    assert "T_base_cam" in info and not any("T_" in key or "cam" in key for key in obs)
    env.close()


def test_object_slices_name_the_object_state_and_its_quaternions_are_the_nuts():
    env = camvla_suite.make_env("NutAssemblySquare", camera=None, object_obs=True)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(7))
    adapter = env.unwrapped
    slices = adapter.object_slices
    assert list(slices) == [
        "SquareNut_to_robot0_eef_pos",
        "SquareNut_to_robot0_eef_quat",
        "SquareNut_pos",
        "SquareNut_quat",
    ]
    assert slices["SquareNut_quat"] == slice(10, 14) and len(obs["object"]) == 14
    rs = adapter.rs_env
    nut = rs.obj_body_id[rs.nuts[rs.nut_id].name]
    np.testing.assert_allclose(obs["object"][slices["SquareNut_pos"]], adapter.sim.data.body_xpos[nut], atol=1e-6)
    # robosuite's x, y, z, w; MuJoCo's w, x, y, z: the same rotation up to sign
    q = obs["object"][slices["SquareNut_quat"]].astype(np.float64)
    R = camvla_suite.geometry.quat_wxyz_to_matrix(camvla_suite.geometry.quat_xyzw_to_wxyz(q))
    np.testing.assert_allclose(R, adapter.sim.data.body_xmat[nut].reshape(3, 3), atol=1e-5)
    env.close()


def test_drifting_camera_moves_every_step(lift):
    from camvla_suite.views import DriftingCamera

    env = RandomizeCameraExtrinsics(lift, views=View(), drift=DriftingCamera(azimuth_deg=15, period_steps=(20, 40)))
    _, info = env.reset(seed=0)
    poses = [info["T_world_cam"]]
    for _ in range(10):
        poses.append(env.step(np.zeros(7))[4]["T_world_cam"])
    steps = [geometry.rotation_distance_deg(a[:3, :3], b[:3, :3]) for a, b in zip(poses[:-1], poses[1:], strict=True)]
    assert min(steps) > 1e-4 and max(steps) < 5.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"task": "Liftt"}, "unknown robosuite task 'Liftt'"),
        ({"task": "Lift", "render_quality": "ultra"}, "render_quality"),
        ({"task": "Lift", "image_size": 3}, "image_size"),
        ({"task": "Lift", "camera": "nosuchcam"}, "unknown camera 'nosuchcam'"),
        ({"task": "TwoArmLift", "robot": "Panda"}, "TwoArmLift is a two-arm task"),
        ({"task": "Lift", "robot": "Pandaa"}, r"unknown robot 'Pandaa'; the supported single-arm robots are \['Panda'"),
        ({"task": "Lift_CamvlaFast"}, "unknown robosuite task 'Lift_CamvlaFast'"),
    ],
)
def test_bad_env_specs(kwargs, match):
    camvla_suite.make_env("Lift", image_size=8).close()  # registers Lift_CamvlaFast in robosuite
    with pytest.raises(ValueError, match=match) as error:
        camvla_suite.make_env(**kwargs)
    assert "_Camvla" not in str(error.value).split("known:")[-1]  # internal subclasses never listed


@pytest.mark.parametrize(
    "change, match",
    [
        ({"type": "JOINT_POSITION"}, "JointPositionController.*OSC_POSE"),
        ({"type": "OSC_POSITION"}, "OSC_POSITION"),
        ({"input_type": "absolute"}, "input_type='absolute'"),
        ({"input_ref_frame": "world"}, "input_ref_frame='world'"),
    ],
)
def test_unsupported_controllers_rejected(change, match):
    from robosuite.controllers import load_composite_controller_config

    config = load_composite_controller_config(robot="Panda")
    config["body_parts"]["right"].update(change)
    with pytest.raises(ValueError, match=match):
        camvla_suite.make_env("Lift", controller_configs=config)


def test_moving_a_body_camera_is_refused(lift):
    with pytest.raises(ValueError, match="robot0_eye_in_hand"):
        lift.unwrapped.set_camera_pose(np.eye(4), camera="robot0_eye_in_hand")


def test_spaces_are_gymnasium_spaces(lift):
    assert isinstance(lift.observation_space, gym.spaces.Dict)
    assert lift.action_space.shape == (7,)
