"""PPO fine-tuning of a behaviour-cloned CamVLA-lite policy with Stable-Baselines3.

``finetune(PPOConfig(...))`` builds ``n_envs`` randomised-camera envs in ``SubprocVecEnv`` workers
(a view re-sampled from the training grid every episode), the SB3 actor-critic of
:mod:`policies.sb3` from the BC weights (or a random init), and runs PPO:

- ``action_frame="camera"``: the env is wrapped in :class:`wrappers.CameraCentricAction`; the
  rotation is the BC policy's geometric head (``hand_eye="predicted"``: each env worker holds a
  frozen copy of the BC policy and asks its head about the current image) or the ground truth.
  The head is frozen on purpose: PPO's loss says nothing about the hand-eye, and letting the
  shared encoder drift would make the executed rotation drift with it.
- ``action_frame="base"``: the policy's actions go straight to the OSC controller.
- value warm-up: for the first ``value_warmup_steps`` env steps only the value head learns (the
  features, the actor mean and ``log_std`` are frozen), so the first actor updates use advantages
  from a critic that already fits the BC policy's returns instead of a random one;
- checkpoints every ``checkpoint_every`` env steps, written atomically (``ppo.zip``), and
  ``resume=True`` continues from the last one with the step counter kept;
- ``learning_curve.csv`` (env steps, episode return and success over the last rollouts) and
  TensorBoard (``tb/``); SB3's progress bar.

The final policy's mean action is exported as a :class:`PPOActor` that evaluates with the same
harness as BC (:func:`evaluation.harness.evaluate` needs a CamVLA-lite checkpoint, so the
fine-tuned weights are written back into one: ``policy.pt``, chunk of the first action repeated).
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wrappers.hand_eye import HAND_EYE_SOURCES

__all__ = ["PPOConfig", "finetune", "make_env_fn"]

log = logging.getLogger(__name__)

FRAMES = ("camera", "base")
HAND_EYE = tuple(s for s in HAND_EYE_SOURCES if s in ("predicted", "ground_truth"))  # camera-frame fine-tuning
CHECKPOINT = "ppo.zip"
#: PPOConfig fields passed to ``stable_baselines3.PPO`` as they are.
SB3_PPO_ARGS = (
    "n_steps",
    "batch_size",
    "n_epochs",
    "learning_rate",
    "gamma",
    "gae_lambda",
    "clip_range",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "target_kl",
    "seed",
)


@dataclass
class PPOConfig:
    """Options of :func:`finetune`, validated on construction (errors name the field and value)."""

    task: str = "Lift"
    robot: str = "Panda"
    horizon: int = 150
    base_yaw_deg: float = 0.0
    env_seed: int = 0  # the model seed of the demos the BC policy saw (same cube size)
    init: str | None = None  # BC checkpoint (policy.pt), or None for from-scratch PPO
    policy: dict[str, Any] | None = None  # architecture for init=None (a PolicyConfig dict)
    action_frame: str = "camera"
    hand_eye: str = "predicted"  # camera frame: the BC head's rotation, or ground_truth
    instruction: str | None = None  # default: the task's registered instruction
    views: str = "train15"  # episodes draw a view from this grid
    image_size: int = 84
    reward_shaping: bool = True  # robosuite's dense reward (success alone is very sparse)
    n_envs: int = 2
    total_timesteps: int = 20_000
    n_steps: int = 256  # per env per rollout
    batch_size: int = 64
    n_epochs: int = 4
    learning_rate: float = 3e-5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.05
    # std 0.03 in action units, 1.5 mm per step (SB3's std 1 would swamp the BC actions; -2, std 0.14,
    # already broke every grasp: 0/12 successes before any update)
    log_std_init: float = -3.5
    value_warmup_steps: int = 2048
    checkpoint_every: int = 4096
    seed: int = 0
    device: str = "auto"
    resume: bool = False
    progress_bar: bool = True
    out_dir: str = "outputs/ppo"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.action_frame not in FRAMES:
            raise ValueError(f"PPOConfig.action_frame must be one of {FRAMES}, got {self.action_frame!r}")
        if self.hand_eye not in HAND_EYE:
            raise ValueError(f"PPOConfig.hand_eye must be one of {HAND_EYE}, got {self.hand_eye!r}")
        if self.init is None and self.policy is None:
            raise ValueError("PPOConfig: init=None (from scratch) needs policy (a PolicyConfig dict)")
        if self.init is not None and not Path(self.init).is_file():
            raise FileNotFoundError(f"PPOConfig.init={self.init!r}: no such BC checkpoint")
        if self.init is None and self.action_frame == "camera" and self.hand_eye == "predicted":
            raise ValueError("init=None has no trained geometric head: use hand_eye=ground_truth for camera actions")
        for name in ("n_envs", "total_timesteps", "n_steps", "batch_size", "n_epochs"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(
                f"PPOConfig: n_steps * n_envs = {self.n_steps * self.n_envs} must be a multiple of "
                f"batch_size = {self.batch_size}"
            )
        if not 0 < self.learning_rate < 1:
            raise ValueError(f"PPOConfig.learning_rate must be in (0, 1), got {self.learning_rate}")
        if self.value_warmup_steps < 0 or self.checkpoint_every < 0:
            raise ValueError("PPOConfig.value_warmup_steps and checkpoint_every must be >= 0")


# ----------------------------------------------------------------------------------------------
# Envs (built inside SubprocVecEnv workers: everything here must pickle)
# ----------------------------------------------------------------------------------------------
class _EnvFactory:
    def __init__(self, cfg: PPOConfig, rank: int, instruction: str, train_frame: str):
        self.cfg, self.rank, self.instruction, self.train_frame = cfg, rank, instruction, train_frame

    def __call__(self):
        os.environ.setdefault("MUJOCO_GL", "egl")
        import torch
        from stable_baselines3.common.monitor import Monitor

        from camvla_suite.envs import make_env
        from camvla_suite.views import ViewGrid
        from wrappers.stack import camera_stack

        torch.set_num_threads(1)
        c = self.cfg
        env = make_env(
            c.task,
            robot=c.robot,
            camera="agentview",
            image_size=c.image_size,
            horizon=c.horizon,
            terminate_on_success=True,
            base_yaw_deg=c.base_yaw_deg,
            seed=c.env_seed,
            reward_shaping=c.reward_shaping,
        )
        hand_eye = None
        if c.action_frame == "camera":
            hand_eye = "ground_truth"
            if c.hand_eye == "predicted":
                from policies.camvla_lite import CamVLALite

                head = CamVLALite.load(c.init).eval()  # frozen: see the module docstring
                head.reset(self.instruction)
                hand_eye = head.predict_hand_eye
        # the proprio frame is the policy's (the star variants read it in the camera frame)
        env = camera_stack(
            env, ViewGrid.named(c.views), state_frame=self.train_frame, action_frame=c.action_frame, hand_eye=hand_eye
        )
        env = Monitor(env)
        env.reset(seed=c.seed * 1000 + self.rank)
        return env


def make_env_fn(cfg: PPOConfig, rank: int, instruction: str, state_frame: str = "base"):
    """A picklable ``() -> env`` for ``SubprocVecEnv`` (see :class:`_EnvFactory`)."""
    return _EnvFactory(cfg, rank, instruction, state_frame)


# ----------------------------------------------------------------------------------------------
# Callbacks
# ----------------------------------------------------------------------------------------------
def _callbacks(cfg: PPOConfig, out_dir: Path):
    from stable_baselines3.common.callbacks import BaseCallback

    class ValueWarmup(BaseCallback):
        """Freeze everything but the value head for the first ``value_warmup_steps`` env steps."""

        def _on_training_start(self) -> None:
            self._set(self.num_timesteps < cfg.value_warmup_steps)

        def _set(self, frozen: bool) -> None:
            for p in self.model.policy.actor_parameters():
                p.requires_grad_(not frozen)
            self.frozen = frozen
            log.info("value warm-up: actor %s at %d env steps", "frozen" if frozen else "training", self.num_timesteps)

        def _on_rollout_start(self) -> None:
            if self.frozen and self.num_timesteps >= cfg.value_warmup_steps:
                self._set(False)

        def _on_step(self) -> bool:
            return True

    class Checkpoint(BaseCallback):
        """Atomic ``ppo.zip`` every ``checkpoint_every`` env steps and the learning curve."""

        def _on_training_start(self) -> None:
            self.last = self.num_timesteps
            self.curve = out_dir / "learning_curve.csv"
            if not self.curve.exists():
                self.curve.write_text("timesteps,ep_return_mean,ep_length_mean,success_rate,episodes\n")

        def _on_rollout_end(self) -> None:
            buf, succ = self.model.ep_info_buffer, self.model.ep_success_buffer
            if buf:
                with open(self.curve, "a", newline="") as f:
                    csv.writer(f).writerow(
                        [
                            self.num_timesteps,
                            float(np.mean([e["r"] for e in buf])),
                            float(np.mean([e["l"] for e in buf])),
                            float(np.mean(succ)) if succ else "",
                            len(buf),
                        ]
                    )
            if cfg.checkpoint_every and self.num_timesteps - self.last >= cfg.checkpoint_every:
                save_atomic(self.model, out_dir / CHECKPOINT)
                self.last = self.num_timesteps

        def _on_step(self) -> bool:
            return True

    return [ValueWarmup(), Checkpoint()]


def save_atomic(model, path: Path) -> None:
    tmp = path.with_name(path.stem + ".tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)
    log.info("checkpoint at %d env steps: %s", model.num_timesteps, path)


# ----------------------------------------------------------------------------------------------
# Export back to a CamVLA-lite checkpoint (for the evaluation harness)
# ----------------------------------------------------------------------------------------------
def export_policy(model, source_path: str | None, policy_config: dict | None, path: Path) -> Path:
    """Write the fine-tuned encoder/trunk/actor into a CamVLA-lite checkpoint.

    The actor mean is the first action of the BC chunk head, so the exported head is the fine-tuned
    head: its first action is what PPO trained; the rest of the chunk is BC's (untouched by PPO's
    loss except through the shared features). Evaluate it with ``n_action_steps=1`` to execute only
    the trained first action (``finetune`` does).
    """
    from policies.sb3 import load_source_policy

    policy = load_source_policy(source_path, policy_config)
    fx, actor = model.policy.features_extractor, model.policy.action_net
    policy.encoder.load_state_dict(fx.encoder.state_dict())
    policy.pool.load_state_dict(fx.pool.state_dict())
    policy.trunk.load_state_dict(fx.trunk.state_dict())
    policy.action_head.load_state_dict(actor.head.state_dict())
    policy.config = dataclasses.replace(policy.config, n_action_steps=1, variant=f"{policy.config.variant}+ppo")
    return policy.save(path)


# ----------------------------------------------------------------------------------------------
# Entry point
# ----------------------------------------------------------------------------------------------
def finetune(cfg: PPOConfig) -> dict[str, Any]:
    """Run PPO (see the module docstring); returns paths and the final curve point."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecTransposeImage

    from camvla_suite.tasks import get_task
    from policies.sb3 import CamVLAActorCritic, load_source_policy, policy_kwargs

    out_dir = Path(cfg.out_dir)
    ckpt = out_dir / CHECKPOINT
    if ckpt.exists() and not cfg.resume:
        raise FileExistsError(f"{ckpt} exists: pass resume=true to continue that run, or use another out_dir")
    if cfg.resume and not ckpt.exists():
        raise FileNotFoundError(f"resume=true but there is no checkpoint at {ckpt}")
    out_dir.mkdir(parents=True, exist_ok=True)
    source = load_source_policy(cfg.init, cfg.policy)
    if source.config.action_frame != cfg.action_frame:
        raise ValueError(
            f"action_frame={cfg.action_frame!r} but the init policy {cfg.init} predicts {source.config.action_frame!r}-"
            f"frame actions ({source.config.variant}); fine-tune a baseline BC policy for base-frame actions and a "
            f"CamVLA one for camera-frame actions"
        )
    instruction = cfg.instruction or get_task(cfg.task).instruction
    fns = [make_env_fn(cfg, i, instruction, source.config.state_frame) for i in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if cfg.n_envs > 1 else DummyVecEnv(fns)
    venv = VecTransposeImage(venv)
    device = ("cuda" if torch.cuda.is_available() else "cpu") if cfg.device == "auto" else cfg.device
    try:
        if cfg.resume:
            model = PPO.load(ckpt, env=venv, device=device)
            log.info("resumed %s at %d env steps", ckpt, model.num_timesteps)
        else:
            model = PPO(
                CamVLAActorCritic,
                venv,
                **{name: getattr(cfg, name) for name in SB3_PPO_ARGS},
                device=device,
                tensorboard_log=str(out_dir / "tb"),
                policy_kwargs=policy_kwargs(
                    cfg.init,
                    instruction,
                    policy_config=None if cfg.init else source.config,
                    log_std_init=cfg.log_std_init,
                ),
            )
        remaining = cfg.total_timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(
                remaining,
                callback=_callbacks(cfg, out_dir),
                progress_bar=cfg.progress_bar,
                reset_num_timesteps=not cfg.resume,
                tb_log_name="ppo",
            )
        save_atomic(model, ckpt)
        policy_path = export_policy(
            model, cfg.init, None if cfg.init else source.config.to_dict(), out_dir / "policy.pt"
        )
    finally:
        venv.close()
    return {"checkpoint": str(ckpt), "policy": str(policy_path), "timesteps": int(model.num_timesteps)}
