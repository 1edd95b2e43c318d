"""SB3 bridge and PPO fine-tuning: the BC-initialised actor equals the BC policy; smoke runs, resume."""

import csv

import numpy as np
import pytest
import torch

from policies import CamVLALite, PolicyConfig
from policies.ppo import PPOConfig, finetune
from tests.fakes import tiny_policy_options

INSTRUCTION = "lift the red cube"
TINY = tiny_policy_options()

pytestmark = pytest.mark.robosuite


@pytest.fixture(scope="module")
def bc_policies(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bc")
    rng = np.random.default_rng(0)
    paths = {}
    for name in ("baseline", "camvla"):
        policy = CamVLALite(PolicyConfig.preset(name, **TINY))
        # non-trivial normalisation: the SB3 actor must de-normalise exactly like the BC policy
        policy.set_normalization(
            {
                "action": {"mean": rng.normal(0, 0.1, 7), "std": rng.uniform(0.2, 1.0, 7)},
                "proprio": {"mean": rng.normal(0, 0.1, 8), "std": rng.uniform(0.1, 1.0, 8)},
                # the auxiliary object head of the default recipe (unused by PPO)
                "object": {
                    "mean": rng.normal(0, 0.1, TINY["object_dim"]),
                    "std": rng.uniform(0.1, 1.0, TINY["object_dim"]),
                },
            }
        )
        paths[name] = str(policy.save(folder / f"{name}.pt"))
    return paths


def _config(tmp_path, init, frame, **kw):
    base = dict(
        init=init,
        action_frame=frame,
        image_size=32,
        n_envs=1,
        total_timesteps=32,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        value_warmup_steps=0,
        checkpoint_every=32,
        progress_bar=False,
        out_dir=str(tmp_path / frame),
        device="cpu",
    )
    return PPOConfig(**{**base, **kw})


def test_bc_initialised_actor_mean_is_the_bc_policys_first_action(bc_policies):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecTransposeImage

    from policies.ppo import make_env_fn
    from policies.sb3 import CamVLAActorCritic, policy_kwargs

    cfg = PPOConfig(init=bc_policies["camvla"], image_size=32, n_envs=1, device="cpu")
    venv = VecTransposeImage(DummyVecEnv([make_env_fn(cfg, 0, INSTRUCTION)]))
    try:
        model = PPO(
            CamVLAActorCritic,
            venv,
            n_steps=32,
            batch_size=32,
            device="cpu",
            policy_kwargs=policy_kwargs(cfg.init, INSTRUCTION, log_std_init=-2.0),
        )
        obs = venv.reset()
        for _ in range(3):  # a few different observations
            obs_t, _ = model.policy.obs_to_tensor(obs)
            with torch.no_grad():
                dist = model.policy.get_distribution(obs_t)
            sb3_mean = dist.distribution.mean[0].numpy()
            bc = CamVLALite.load(cfg.init)
            bc.reset(INSTRUCTION)
            raw = {"image": obs["image"][0].transpose(1, 2, 0), "proprio": obs["proprio"][0]}
            np.testing.assert_allclose(sb3_mean, bc.select_action(raw), atol=1e-5)
            np.testing.assert_allclose(dist.distribution.stddev[0].numpy(), np.exp(-2.0), rtol=1e-6)
            obs, *_ = venv.step(np.clip(sb3_mean[None], -1, 1))
    finally:
        venv.close()


@pytest.mark.parametrize("frame", ["camera", "base"])
def test_ppo_smoke_run_both_frames_resumes(bc_policies, tmp_path, frame):
    init = bc_policies["camvla" if frame == "camera" else "baseline"]
    out = finetune(_config(tmp_path, init, frame))
    assert out["timesteps"] == 32
    rows = list(csv.DictReader(open(tmp_path / frame / "learning_curve.csv")))
    assert rows == [] or int(rows[-1]["timesteps"]) == 32
    exported = CamVLALite.load(out["policy"])
    assert exported.config.n_action_steps == 1 and exported.config.action_frame == frame
    with pytest.raises(FileExistsError, match="resume=true"):
        finetune(_config(tmp_path, init, frame))
    again = finetune(_config(tmp_path, init, frame, total_timesteps=64, resume=True))
    assert again["timesteps"] == 64


def test_value_warmup_moves_only_the_value_head(bc_policies, tmp_path):
    from stable_baselines3 import PPO

    cfg = _config(tmp_path, bc_policies["camvla"], "camera", value_warmup_steps=10_000, learning_rate=1e-3)
    out = finetune(cfg)
    model = PPO.load(out["checkpoint"], device="cpu")
    bc = CamVLALite.load(cfg.init)
    fx = model.policy.features_extractor
    for name, p in bc.encoder.state_dict().items():
        torch.testing.assert_close(fx.encoder.state_dict()[name], p, rtol=0, atol=0)
    for name, p in bc.action_head.state_dict().items():
        torch.testing.assert_close(model.policy.action_net.head.state_dict()[name], p, rtol=0, atol=0)
    assert float(model.policy.log_std.detach().mean()) == pytest.approx(cfg.log_std_init)
    # the value head did learn: rebuild its initial weights (same seed, same construction order)
    from stable_baselines3.common.utils import set_random_seed

    set_random_seed(cfg.seed)
    initial = type(model.policy)(model.observation_space, model.action_space, lambda _: 1e-3, **model.policy_kwargs)

    def value_params(policy):
        return [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]

    moved = [
        float((a - b).detach().abs().max())
        for a, b in zip(value_params(initial), value_params(model.policy), strict=True)
    ]
    assert max(moved) > 1e-4


def test_action_frame_must_match_the_bc_policy(bc_policies, tmp_path):
    with pytest.raises(ValueError, match="predicts 'camera'-frame actions"):
        finetune(_config(tmp_path, bc_policies["camvla"], "base"))
    with pytest.raises(ValueError, match="hand_eye=ground_truth"):
        PPOConfig(init=None, policy=PolicyConfig.camvla(**TINY).to_dict(), action_frame="camera")
