"""Residual PPO pieces without robosuite: the residual starts exactly at the BC policy (its chunks),
its observation, the clipping, the warm-up's bit-identical actor, and clear errors."""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from policies import CamVLALite, PolicyConfig
from policies.residual import ResidualActorCritic, ResidualEnv, ResidualInputs, ResidualPolicy, residual_policy_kwargs
from tests.fakes import rollouts_with_and_without_skipped_renders, tiny_policy_options

INSTRUCTION = "lift the red cube"
TINY = tiny_policy_options()


class ObjectEnv(gym.Env):
    """32 px random images, random proprio and object state; records the executed actions."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (32, 32, 3), np.uint8),
                "proprio": gym.spaces.Box(-np.inf, np.inf, (8,), np.float32),
                "object": gym.spaces.Box(-np.inf, np.inf, (10,), np.float32),
            }
        )
        self.actions = []

    def _obs(self):
        self.last = {
            "image": self.rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
            "proprio": self.rng.normal(0, 0.1, 8).astype(np.float32),
            "object": self.rng.normal(0, 0.1, 10).astype(np.float32),
        }
        return dict(self.last)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.actions = []
        return self._obs(), {}

    def step(self, action):
        self.actions.append(np.array(action))
        reward = float(self.last["object"][0] > 0)  # a return the critic can learn from the object state
        return self._obs(), reward, False, len(self.actions) >= 20, {"is_success": reward > 0}


@pytest.fixture(scope="module")
def bc():
    torch.manual_seed(0)
    policy = CamVLALite(PolicyConfig.preset("camvla", **TINY))
    rng = np.random.default_rng(1)
    policy.set_normalization(
        {
            # wide enough that some BC actions leave [-1, 1]: they must reach the env unclipped, as
            # BC executes them (a camera-frame wrapper rotates before the controller clips)
            "action": {"mean": [1.2, -1.2, 0, 0, 0, 0, 0] + rng.normal(0, 0.1, 7), "std": rng.uniform(0.2, 1.0, 7)},
            "proprio": {"mean": rng.normal(0, 0.1, 8), "std": rng.uniform(0.1, 1.0, 8)},
            "object": {"mean": np.zeros(10), "std": np.ones(10)},
        }
    )
    return policy.eval()


def _actor(env: ResidualEnv, seed: int = 0) -> ResidualActorCritic:
    torch.manual_seed(seed)
    return ResidualActorCritic(env.observation_space, env.action_space, lambda _: 3e-4, **residual_policy_kwargs(-1.0))


def test_untrained_residual_executes_exactly_the_bc_chunks(bc):
    env = ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, scale=0.1, horizon=20)
    actor = _actor(env)
    reference, solo = ObjectEnv(), copy.deepcopy(bc)  # the same observation stream, driven by BC alone
    obs, _ = env.reset(seed=3)
    ref_obs, _ = reference.reset(seed=3)
    solo.reset(INSTRUCTION)
    for _ in range(7):  # several chunks of n_action_steps=2
        action, _ = actor.predict(obs, deterministic=True)
        assert np.array_equal(action, np.zeros(7, np.float32))  # the zero-initialised last layer
        obs, *_ = env.step(action)
        ref_obs, *_ = reference.step(solo.select_action(ref_obs))
    np.testing.assert_allclose(np.array(env.env.actions), np.array(reference.actions), atol=1e-5)
    assert np.abs(np.array(reference.actions)).max() > 1.0  # the unclipped case is covered
    # ... and so does the evaluation's policy object
    policy, reference = ResidualPolicy(bc, actor, 0.1, 20, "start"), ObjectEnv()
    ref_obs, _ = reference.reset(seed=3)
    solo.reset(INSTRUCTION)
    policy.reset(INSTRUCTION)
    for _ in range(7):
        obs = ref_obs
        expected = solo.select_action(obs)
        np.testing.assert_allclose(policy.select_action(obs), expected, atol=1e-5)
        ref_obs, *_ = reference.step(expected)


@pytest.mark.robosuite
def test_an_evaluation_renders_only_the_frames_the_tuned_policy_reads(bc):
    from camvla_suite.data.demos import EnvSpec
    from evaluation.harness import EvalConfig, make_eval_env

    actor = _actor(ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, scale=0.1, horizon=20))
    with torch.no_grad():
        actor.action_net.weight.normal_(0.0, 1.0)  # a residual that changes the actions
    policy = ResidualPolicy(bc, actor, 0.1, 20, "tuned")
    cfg = EvalConfig(views=[30], episodes=1, horizon=10, workers=1, progress=False)
    env, predictor = make_eval_env(EnvSpec("Lift"), policy, cfg, INSTRUCTION)
    try:
        episodes, actions, renders = rollouts_with_and_without_skipped_renders(
            env, policy, cfg, INSTRUCTION, 10, predictor=predictor
        )
    finally:
        env.close()
    assert predictor is policy and episodes[0] == episodes[1]
    np.testing.assert_array_equal(actions[0], actions[1])
    assert renders == [1 + 10 // 2, 1 + 10]  # chunks of 2: one frame in two


def test_residual_observation_and_scaled_clipped_action(bc):
    inner = ObjectEnv()
    env = ResidualEnv(inner, copy.deepcopy(bc), INSTRUCTION, scale=0.1, horizon=20)
    obs, _ = env.reset(seed=0)
    c = bc.config
    inputs = ResidualInputs(bc, 20)
    assert obs["policy"].shape == (c.hidden[-1] + 7 + 8 + c.n_action_steps + 1,) == (inputs.dim,)
    np.testing.assert_array_equal(obs["critic"], inner.last["object"])
    phase = obs["policy"][-c.n_action_steps - 1 : -1]
    assert phase.tolist() == [1.0, 0.0] and obs["policy"][-1] == 0.0  # first action of a chunk, t = 0
    bc_action = env._bc_action.copy()
    residual = np.array([1, -1, 0.5, 0, 0, 0, 5.0], np.float32)  # 5 is clipped to 1 before scaling
    obs, *_ = env.step(residual)
    expected = bc_action + 0.1 * np.clip(residual, -1, 1)
    np.testing.assert_allclose(inner.actions[-1], expected, atol=1e-7)
    assert obs["policy"][-c.n_action_steps - 1 : -1].tolist() == [0.0, 1.0]
    assert obs["policy"][-1] == pytest.approx(1 / 20)


def test_without_image_features_the_residual_sees_the_rest_unchanged(bc):
    """image_features=False drops the BC pass's fused features and keeps the BC action, proprio, chunk
    position and time exactly as with them; the evaluation object builds the same observation."""
    with_features = ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, scale=0.1, horizon=20)
    without = ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, 0.1, 20, image_features=False)
    full, _ = with_features.reset(seed=3)
    blind, _ = without.reset(seed=3)
    d = bc.config.hidden[-1]
    assert blind["policy"].shape == (without.inputs.dim,) == (full["policy"].size - d,)
    np.testing.assert_array_equal(blind["policy"], full["policy"][d:])
    for _ in range(3):
        residual = np.full(7, 0.5, np.float32)
        full, *_ = with_features.step(residual)
        blind, *_ = without.step(residual)
        np.testing.assert_allclose(blind["policy"], full["policy"][d:], atol=1e-6)


def test_a_base_frame_residual_is_turned_with_the_predicted_rotation(bc):
    """residual_frame="base": the camera-frame action sent on is ``a_bc + 0.1 R^T r`` (position and
    rotation; the gripper as is), R the head's rotation of the chunk's pass, so that the wrapper's
    composition ``R a`` executes ``R a_bc + 0.1 r``; the evaluation object composes the same way."""
    inner = ObjectEnv()
    env = ResidualEnv(inner, copy.deepcopy(bc), INSTRUCTION, scale=0.1, horizon=20, residual_frame="base")
    env.reset(seed=3)
    actor = _actor(env)
    with torch.no_grad():  # a residual that is not zero, the same in training and evaluation
        actor.action_net.bias.uniform_(-1.0, 1.0)
    policy, reference = ResidualPolicy(bc, actor, 0.1, 20, "base residual", "base"), ObjectEnv()
    ref_obs, _ = reference.reset(seed=3)
    policy.reset(INSTRUCTION)
    r = actor.action_net.bias.detach().numpy()
    for _ in range(5):  # several chunks of n_action_steps=2
        R = env.inputs.bc.predict_hand_eye(inner.last)
        _, _, _, _, info = env.step(r)
        delta = inner.actions[-1] - info["bc_action"]
        np.testing.assert_allclose(R @ delta[:3], 0.1 * r[:3], atol=1e-5)
        np.testing.assert_allclose(R @ delta[3:6], 0.1 * r[3:6], atol=1e-5)
        assert delta[6] == pytest.approx(0.1 * r[6], abs=1e-6)
        assert np.abs(delta[:3] - 0.1 * r[:3]).max() > 1e-3  # the rotation is not the identity
        np.testing.assert_allclose(policy.select_action(ref_obs), inner.actions[-1], atol=1e-5)
        ref_obs, *_ = reference.step(inner.actions[-1])
    dagger = CamVLALite(PolicyConfig.preset("camvla_dagger", **TINY))
    with pytest.raises(ValueError, match="hand_eye='ground_truth'"):
        ResidualInputs(dagger, 20, residual_frame="base")
    with pytest.raises(ValueError, match="residual_frame must be one of"):
        ResidualInputs(bc, 20, residual_frame="camera")


def test_ppo_config_names_a_residual_frame_it_cannot_compose(tmp_path):
    from policies.ppo import PPOConfig

    init = tmp_path / "policy.pt"
    init.write_bytes(b"")  # PPOConfig only checks that the file is there
    with pytest.raises(ValueError, match="got 'camera'"):
        PPOConfig(init=str(init), residual_frame="camera")
    with pytest.raises(ValueError, match="hand_eye='ground_truth'"):
        PPOConfig(init=str(init), residual_frame="base", hand_eye="ground_truth")
    PPOConfig(init=str(init), residual_frame="base", action_frame="base", hand_eye="ground_truth")  # a no-op


def test_parameter_groups_cover_the_policy_and_the_actor_starts_at_zero(bc):
    env = ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, scale=0.1, horizon=20)
    actor = _actor(env)
    groups = {g["name"]: g["params"] for g in actor.optimizer.param_groups}
    assert set(groups) == {"actor", "critic"}
    covered = {id(p) for ps in groups.values() for p in ps}
    assert covered == {id(p) for p in actor.parameters()}
    assert not torch.any(actor.action_net.weight) and not torch.any(actor.action_net.bias)
    assert float(actor.log_std.detach().mean()) == pytest.approx(-1.0)


def test_bad_residual_inputs_are_clear_errors(bc):
    with pytest.raises(ValueError, match="residual scale must be > 0"):
        ResidualEnv(ObjectEnv(), bc, INSTRUCTION, scale=0.0, horizon=20)
    with pytest.raises(ValueError, match="object_obs=True"):
        ResidualEnv(_WithoutObject(), bc, INSTRUCTION, scale=0.1, horizon=20)
    state = CamVLALite(PolicyConfig.preset("state", object_dim=10))
    with pytest.raises(ValueError, match="has no image encoder"):
        ResidualInputs(state, 20)
    fresh = copy.deepcopy(bc)
    fresh.reset(INSTRUCTION)
    with pytest.raises(RuntimeError, match="select_action"):
        fresh.chunk_context()


class _WithoutObject(ObjectEnv):
    def __init__(self):
        super().__init__()
        self.observation_space = gym.spaces.Dict(
            {k: v for k, v in self.observation_space.spaces.items() if k != "object"}
        )


def _ppo(bc, tmp_path, **kw):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from policies.ppo import FineTunePPO

    venv = DummyVecEnv([lambda: ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, 0.1, 20)])
    options = dict(n_steps=32, batch_size=16, n_epochs=2, learning_rate=1e-3, critic_learning_rate=1e-2, seed=0)
    options.update(kw)
    return FineTunePPO(
        ResidualActorCritic,
        venv,
        policy_kwargs=residual_policy_kwargs(-1.0),
        train_log=str(tmp_path / "train_log.csv"),
        device="cpu",
        **options,
    )


def _actor_state(model):
    return [p.detach().clone() for p in model.policy.actor_parameters()]


def test_critic_warmup_leaves_the_actor_bit_identical(bc, tmp_path):
    import csv

    model = _ppo(bc, tmp_path, critic_warmup_ev=0.99, critic_warmup_max_steps=10**6)
    actor0 = _actor_state(model)
    critic0 = [p.detach().clone() for p in model.policy.critic_parameters()]
    model.learn(96)
    assert not model.warmup_done
    for a, b in zip(actor0, _actor_state(model), strict=True):
        assert torch.equal(a, b)
    moved = max(
        float((a - b.detach()).abs().max()) for a, b in zip(critic0, model.policy.critic_parameters(), strict=True)
    )
    assert moved > 1e-4
    rows = list(csv.DictReader(open(tmp_path / "train_log.csv")))
    assert [r["phase"] for r in rows] == ["warmup"] * 3 and [int(r["timesteps"]) for r in rows] == [32, 64, 96]
    groups = {g["name"]: g["lr"] for g in model.policy.optimizer.param_groups}
    assert groups == {"actor": 1e-3, "critic": 1e-2}


def test_the_actor_moves_once_the_critic_explains_the_returns(bc, tmp_path):
    model = _ppo(bc, tmp_path, critic_warmup_ev=-1.0, critic_warmup_max_steps=10**6)
    actor0 = _actor_state(model)
    model.learn(64)
    assert model.warmup_done
    assert any(not torch.equal(a, b) for a, b in zip(actor0, _actor_state(model), strict=True))
    # right after an update (SB3 keeps that update's distribution, with autograd history), the
    # evaluation's copy of the actor is made and acts with the updated mean
    policy = ResidualPolicy(bc, model.policy, 0.1, 20, "after")
    obs = ObjectEnv().reset(seed=1)[0]
    policy.reset(INSTRUCTION)
    expected, _ = model.policy.predict(
        ResidualEnv(ObjectEnv(), copy.deepcopy(bc), INSTRUCTION, 0.1, 20).reset(seed=1)[0], deterministic=True
    )
    solo = copy.deepcopy(bc)
    solo.reset(INSTRUCTION)
    np.testing.assert_allclose(policy.select_action(obs), solo.select_action(obs) + 0.1 * expected, atol=1e-6)


class _DenseEnv(gym.Env):
    """Dense reward 0.5 per step; succeeds (and terminates) at step ``succeed_at``, or never."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, succeed_at: int | None, horizon: int = 10):
        self.succeed_at, self.horizon = succeed_at, horizon

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        success = self.t == self.succeed_at
        return (
            np.zeros(1, np.float32),
            1.0 if success else 0.5,
            success,
            self.t >= self.horizon,
            {"is_success": success},
        )


def _discounted_return(env, gamma: float) -> float:
    env.reset()
    total, k, done = 0.0, 0, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        total, k, done = total + gamma**k * reward, k + 1, terminated or truncated
    return total


def test_absorbing_success_pays_the_rest_of_the_horizon_so_success_beats_lingering():
    from policies.ppo import AbsorbingSuccess

    gamma, horizon = 0.9, 10
    env = AbsorbingSuccess(_DenseEnv(succeed_at=4, horizon=horizon), gamma, horizon)
    env.reset()
    rewards = [env.step(np.zeros(1, np.float32))[1] for _ in range(4)]
    assert rewards[:3] == [0.5, 0.5, 0.5]
    assert rewards[3] == pytest.approx(sum(gamma**k for k in range(7)))  # steps 4..10 at 1 each
    # success sooner earns more than later, and more than collecting the dense reward to the end
    returns = [_discounted_return(AbsorbingSuccess(_DenseEnv(t), gamma, horizon), gamma) for t in (3, 6, None)]
    assert returns[0] > returns[1] > returns[2]
    # without it, ending at success forfeits the dense reward and lingering wins: the reason for the wrapper
    assert _discounted_return(_DenseEnv(3), gamma) < _discounted_return(_DenseEnv(None), gamma)
    with pytest.raises(ValueError, match="gamma must be in"):
        AbsorbingSuccess(_DenseEnv(3), 0.0, horizon)
