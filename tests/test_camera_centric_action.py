"""CameraCentricAction against a fake env that records what reached the controller."""

import numpy as np
import pytest

from camvla_suite import geometry
from tests.fakes import RecordingEnv
from wrappers import CameraCentricAction, NoisyHandEye, PredictedHandEye


def _pose(rng):
    return geometry.make_pose(geometry.random_rotation(rng), rng.normal(size=3))


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _wrapped(T_base_cam, **kwargs):
    env = CameraCentricAction(RecordingEnv(T_base_cam), **kwargs)
    env.reset(seed=0)
    return env


def test_composition_rotates_translation_and_rotation(rng):
    for _ in range(50):
        T = _pose(rng)
        env = _wrapped(T)
        a_cam = np.concatenate([rng.uniform(-0.5, 0.5, 6), [0.3]])  # |R v|_inf <= |v|_2 < 1: no bounding
        env.step(a_cam)
        executed = env.unwrapped.actions[-1]
        R = T[:3, :3]
        np.testing.assert_allclose(executed[:3], R @ a_cam[:3], atol=1e-12)
        np.testing.assert_allclose(executed[3:6], R @ a_cam[3:6], atol=1e-12)
        assert executed[6] == a_cam[6]


def test_translation_of_hand_eye_changes_nothing(rng):
    R = geometry.random_rotation(rng)
    a_cam = np.array([0.2, -0.1, 0.4, 0.05, 0.0, -0.3, 1.0])
    executed = []
    for t in (np.zeros(3), np.array([5.0, -3.0, 2.0])):
        env = _wrapped(geometry.make_pose(R, t))
        env.step(a_cam)
        executed.append(env.unwrapped.actions[-1])
    np.testing.assert_array_equal(executed[0], executed[1])


def test_bounding_keeps_direction_and_box(rng):
    for _ in range(50):
        T = _pose(rng)
        env = _wrapped(T)
        a_cam = np.concatenate([rng.uniform(-1, 1, 6), [rng.uniform(-1, 1)]])
        env.step(a_cam)
        executed = env.unwrapped.actions[-1]
        assert np.all(np.abs(executed) <= 1.0 + 1e-12)
        for part in (slice(0, 3), slice(3, 6)):
            composed = T[:3, :3] @ a_cam[part]
            cosine = executed[part] @ composed / (np.linalg.norm(executed[part]) * np.linalg.norm(composed))
            assert cosine == pytest.approx(1.0, abs=1e-12)
            if np.max(np.abs(composed)) > 1.0:  # bounded: the largest component lands exactly on the box
                assert np.max(np.abs(executed[part])) == pytest.approx(1.0, abs=1e-12)
            else:
                np.testing.assert_allclose(executed[part], composed, atol=1e-12)


def test_per_axis_clipping_would_bend_direction():
    # A hand-eye rotation that maps the camera action (1, 0.4, 1) onto (1.4, 0.45, 0) in the base frame.
    a_cam = np.array([1.0, 0.4, 1.0, 0, 0, 0, -1.0])
    target = np.array([1.4, 0.45, 0.0])
    target *= np.linalg.norm(a_cam[:3]) / np.linalg.norm(target)  # same length: a rotation can map one onto the other
    u, v = a_cam[:3] / np.linalg.norm(a_cam[:3]), target / np.linalg.norm(target)
    axis = np.cross(u, v)
    R = geometry.axis_angle_to_matrix(axis / np.linalg.norm(axis) * np.arccos(u @ v))
    env = _wrapped(geometry.make_pose(R, np.zeros(3)))
    env.step(a_cam)
    executed = env.unwrapped.actions[-1][:3]
    composed = R @ a_cam[:3]
    np.testing.assert_allclose(composed, target, atol=1e-9)
    clipped = np.clip(composed, -1, 1)
    assert np.degrees(np.arccos(clipped @ composed / np.linalg.norm(clipped) / np.linalg.norm(composed))) > 5
    np.testing.assert_allclose(executed / np.linalg.norm(executed), composed / np.linalg.norm(composed), atol=1e-12)
    np.testing.assert_allclose(executed, composed / composed[0], atol=1e-12)


def test_gripper_untouched_even_when_translation_bounded(rng):
    env = _wrapped(_pose(rng))
    for g in (-1.0, -0.25, 0.0, 0.7, 1.0):
        env.step(np.array([1, 1, 1, 1, 1, 1, g]))
        assert env.unwrapped.actions[-1][6] == g


@pytest.mark.parametrize("noise_deg", [0.0, 1.0, 5.0, 20.0, 45.0])
def test_noise_angle_exactly_as_asked_and_resampled(noise_deg, rng):
    T = _pose(rng)
    env = _wrapped(T, hand_eye="noisy", noise_deg=noise_deg)
    used = []
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0.1, 0.2, 0.3, 0, 0, 0, 0]))
        used.append(info["R_base_cam_used"])
        assert geometry.rotation_distance_deg(T[:3, :3], used[-1]) == pytest.approx(noise_deg, abs=1e-7)
    if noise_deg > 0:  # a new random axis every step
        assert geometry.rotation_distance_deg(used[0], used[1]) > 1e-6


def test_noise_is_seeded():
    runs = []
    for _ in range(2):
        env = CameraCentricAction(RecordingEnv(), hand_eye=NoisyHandEye(10.0))
        env.reset(seed=3)
        runs.append([env.step(np.full(7, 0.1))[4]["R_base_cam_used"] for _ in range(3)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))


def test_predictor_gets_current_observation_and_its_rotation_is_used(rng):
    R_pred = geometry.random_rotation(rng)
    seen = []

    def predictor(obs):
        seen.append(obs["proprio"].copy())
        return geometry.matrix_to_axis_angle(R_pred)

    base = RecordingEnv(_pose(rng))
    env = CameraCentricAction(base, hand_eye=predictor)
    env.reset(seed=0)
    base.proprio[:] = 4.0  # the next observation differs from the reset one
    a_cam = np.array([0.1, 0.0, 0.2, 0.0, 0.1, 0.0, 1.0])
    env.step(a_cam)
    env.step(a_cam)
    np.testing.assert_array_equal(seen[0], np.zeros(8))  # the reset observation
    np.testing.assert_array_equal(seen[1], np.full(8, 4.0))  # then the step's
    np.testing.assert_allclose(base.actions[-1][:3], R_pred @ a_cam[:3], atol=1e-12)
    assert isinstance(env.hand_eye, PredictedHandEye)


def test_info_records_both_actions(rng):
    env = _wrapped(_pose(rng))
    a_cam = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.1, -1.0])
    _, _, _, _, info = env.step(a_cam)
    np.testing.assert_array_equal(info["action_camera"], a_cam)
    np.testing.assert_array_equal(info["action_base"], env.unwrapped.actions[-1])


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(6), r"shape \(7,\), got \(6,\)"),
        (np.zeros((1, 7)), r"shape \(7,\), got \(1, 7\)"),
        (np.array([0, 0, np.nan, 0, 0, 0, 0]), "finite.*nan"),
        (np.array([0, 0, 0, np.inf, 0, 0, 0]), "finite.*inf"),
    ],
)
def test_bad_actions_rejected(action, match):
    env = _wrapped(np.eye(4))
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert env.unwrapped.actions == []  # nothing reached the controller


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"hand_eye": "calibrated"}, ValueError, "calibrated"),
        ({"hand_eye": "noisy"}, ValueError, "noise_deg"),
        ({"hand_eye": "noisy", "noise_deg": -1.0}, ValueError, "-1.0"),
        ({"hand_eye": "ground_truth", "noise_deg": 5.0}, ValueError, "noisy"),
        ({"hand_eye": 3}, TypeError, "int"),
    ],
)
def test_bad_hand_eye_specs(kwargs, error, match):
    with pytest.raises(error, match=match):
        CameraCentricAction(RecordingEnv(), **kwargs)


def test_bad_predictions_rejected():
    for bad, match in ((np.zeros(5), r"\(5,\)"), (np.full(3, np.nan), "non-finite"), (2 * np.eye(3), "rotation")):
        env = CameraCentricAction(RecordingEnv(), hand_eye=lambda obs, bad=bad: bad)
        env.reset(seed=0)
        with pytest.raises(ValueError, match=match):
            env.step(np.zeros(7))


def test_rejects_wrong_action_space():
    import gymnasium as gym

    env = RecordingEnv()
    env.action_space = gym.spaces.Box(-2.0, 2.0, (7,), np.float32)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        CameraCentricAction(env)
    env.action_space = gym.spaces.Box(-1.0, 1.0, (8,), np.float32)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        CameraCentricAction(env)


@pytest.mark.robosuite
def test_camera_stack_order_and_refusals():
    import camvla_suite
    from wrappers import CameraCentricAction, CameraFrameProprio, RandomizeCameraExtrinsics
    from wrappers.stack import camera_stack

    grid = camvla_suite.ViewGrid.train(45)
    env = camvla_suite.make_env("Lift", image_size=16)
    stacked = camera_stack(env, grid, state_frame="camera", action_frame="camera", hand_eye="noisy", noise_deg=5.0)
    layers = [type(stacked), type(stacked.env), type(stacked.env.env)]
    assert layers == [CameraCentricAction, CameraFrameProprio, RandomizeCameraExtrinsics]
    assert stacked.hand_eye.noise_deg == 5.0
    with pytest.raises(ValueError, match="hand_eye='ground_truth' is for camera-frame actions"):
        camera_stack(env, grid, hand_eye="ground_truth")
    with pytest.raises(ValueError, match="action_frame='camera' needs a hand-eye source"):
        camera_stack(env, grid, action_frame="camera")
    with pytest.raises(ValueError, match="state_frame must be one of"):
        camera_stack(env, grid, state_frame="world")
    env.close()
