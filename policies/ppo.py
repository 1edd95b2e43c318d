"""PPO fine-tuning of a behaviour-cloned CamVLA-lite policy with Stable-Baselines3.

``finetune(PPOConfig(...))`` builds ``n_envs`` randomised-camera envs in ``SubprocVecEnv`` workers
(a view re-sampled from the training grid every episode: uniformly, or with ``view_sampling="failures"``
more often the views that worker's policy fails on, :class:`wrappers.hard_views.HardViewCurriculum`)
and runs PPO with one of two actors:

- ``actor="residual"`` (default; :mod:`policies.residual`): the BC policy is frozen and keeps
  executing its chunks; PPO learns a zero-initialised per-step residual on top (scale
  ``residual_scale``), from the BC pass's features, the BC action and the proprio. Before any update
  it acts exactly as BC does. The critic also reads the privileged object state.
- ``actor="full"`` (:mod:`policies.sb3`): the whole BC network is the Gaussian actor's mean, one
  action per step (the chunk's first). Kept as the from-scratch reference (``init=None``) and as the
  measured negative result (re-planning every step costs CamVLA ~17 points before any update).

Both frames:

- ``action_frame="camera"``: the env is wrapped in :class:`wrappers.CameraCentricAction`; the
  rotation is the BC policy's geometric head (``hand_eye="predicted"``; each env worker holds a
  frozen copy of the BC policy and asks its head about the current image) or the ground truth.
- ``action_frame="base"``: the actions go straight to the OSC controller.

PPO itself (:class:`FineTunePPO`, SB3's PPO with two additions):

- the actor and the critic have their own learning rates (``learning_rate``, ``critic_learning_rate``);
- critic warm-up: while the critic's explained variance on a *fresh* rollout (measured before it
  is fitted on it) is <= ``critic_warmup_ev``, only the critic learns and the actor stays
  bit-identical; the first rollout on which it predicts the returns is the first actor update
  (``critic_warmup_max_steps`` caps the warm-up, logged if reached);
- rewards: success only (``reward_shaping=False``, 1 at success, episodes end there) or robosuite's
  dense reward (at most 1 per step) with an absorbing success: the episode still ends at success, and
  that step is paid what staying successful to the horizon would have earned,
  ``sum_{k=0}^{H-t-1} gamma^k`` (:class:`AbsorbingSuccess`; without it, ending the episode forfeits
  the dense reward of the remaining steps, so grasping without lifting out-earns success). Rewards
  are normalised by a running return std (``normalize_reward``); advantages per minibatch (SB3).

Outputs in ``out_dir``: ``ppo.zip`` (+ ``vecnormalize.pkl``, + ``view_curriculum.json``) every
``checkpoint_every`` env steps, written atomically (``resume=True`` continues from them with the step counter kept);
``train_log.csv`` (per update: warm-up or PPO, explained variance, value loss, KL, clip fraction,
std); ``learning_curve.csv`` (training episodes' return and success); ``eval_curve.csv``
(deterministic rollouts every ``eval_every`` env steps by the caller's ``evaluate_fn``, e.g. on
training views and on unseen views: the layer above owns the evaluation harness); ``tb/``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F

from camvla_suite.logs import write_json
from policies.residual import RESIDUAL_FRAMES
from wrappers.hand_eye import HAND_EYE_SOURCES

__all__ = ["AbsorbingSuccess", "FineTunePPO", "PPOConfig", "finetune", "finetuned_policy", "make_env_fn"]

log = logging.getLogger(__name__)

FRAMES = ("camera", "base")
ACTORS = ("residual", "full")
HAND_EYE = tuple(s for s in HAND_EYE_SOURCES if s in ("predicted", "ground_truth"))  # camera-frame fine-tuning
CHECKPOINT = "ppo.zip"
VECNORMALIZE = "vecnormalize.pkl"
CURRICULUM = "view_curriculum.json"  # view_sampling="failures": every worker's counts, with the checkpoint
VIEW_SAMPLING = ("uniform", "failures")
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
#: SB3 logger keys copied into train_log.csv after every update
TRAIN_LOG_KEYS = (
    "explained_variance",
    "value_loss",
    "policy_gradient_loss",
    "approx_kl",
    "clip_fraction",
    "entropy_loss",
    "std",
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
    actor: str = "residual"  # residual (on the frozen BC policy, its chunks) or full (see the docstring)
    residual_scale: float = 0.1  # a = a_bc + scale * r, r in [-1, 1] (ResiP's 0.1)
    residual_frame: str = "action"  # the BC action's frame, or "base" (a diagnostic: policies.residual)
    residual_image_features: bool = True  # the residual reads the BC pass's fused features (policies.residual)
    privileged_critic: bool = True  # residual: the critic also reads the object state
    action_frame: str = "camera"
    hand_eye: str = "predicted"  # camera frame: the BC head's rotation, or ground_truth
    instruction: str | None = None  # default: the task's registered instruction
    views: str = "train15"  # episodes draw a view from this grid
    # "uniform", or "failures": more often the views the policy fails on (wrappers.hard_views)
    view_sampling: str = "uniform"
    view_uniform_mix: float = 0.5  # view_sampling="failures": the uniform draw's share
    image_size: int = 84
    reward_shaping: bool = False  # False: success only (1, then the episode ends); True: robosuite's dense reward
    normalize_reward: bool = True  # divide rewards by a running std of the discounted return
    n_envs: int = 2
    total_timesteps: int = 100_000  # ~35 min on 2 cores (see reports/ppo.md)
    n_steps: int = 1024  # per env per rollout
    batch_size: int = 256
    n_epochs: int = 10
    # the actor's; 3e-4 (ResiP's, with ~700k samples per update) moved too far per update of 2,048
    # samples in the pilot: clip fraction 0.3-0.37 and training-view success falling after 50k steps
    learning_rate: float = 1e-4
    critic_learning_rate: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.02  # SB3 stops an update's epochs at 1.5 x this
    # residual: the SB3 action's std; executed noise is residual_scale * exp(log_std) = 0.037 in
    # action units. full: the action's own std (-3.5: 0.03; -2 already broke every grasp).
    log_std_init: float = -1.0
    critic_warmup_ev: float = 0.5  # the actor waits until the critic explains this much return variance
    critic_warmup_max_steps: int = 100_000  # env steps; 0 = no warm-up
    checkpoint_every: int = 16_384
    eval_every: int = 25_000  # env steps between evaluate_fn calls (and at the start and the end)
    seed: int = 0
    device: str = "auto"
    resume: bool = False
    progress_bar: bool = True
    out_dir: str = "outputs/ppo"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.action_frame not in FRAMES:
            raise ValueError(f"PPOConfig.action_frame must be one of {FRAMES}, got {self.action_frame!r}")
        if self.actor not in ACTORS:
            raise ValueError(f"PPOConfig.actor must be one of {ACTORS}, got {self.actor!r}")
        if self.hand_eye not in HAND_EYE:
            raise ValueError(f"PPOConfig.hand_eye must be one of {HAND_EYE}, got {self.hand_eye!r}")
        if self.init is None and self.policy is None:
            raise ValueError("PPOConfig: init=None (from scratch) needs policy (a PolicyConfig dict)")
        if self.init is None and self.actor == "residual":
            raise ValueError("PPOConfig.actor='residual' adds to a BC policy: give init, or use actor='full'")
        if self.init is not None and not Path(self.init).is_file():
            raise FileNotFoundError(f"PPOConfig.init={self.init!r}: no such BC checkpoint")
        if self.init is None and self.action_frame == "camera" and self.hand_eye == "predicted":
            raise ValueError("init=None has no trained geometric head: use hand_eye=ground_truth for camera actions")
        if self.residual_frame not in RESIDUAL_FRAMES:
            raise ValueError(f"PPOConfig.residual_frame must be one of {RESIDUAL_FRAMES}, got {self.residual_frame!r}")
        turned = self.residual_frame == "base" and self.action_frame == "camera"
        if turned and (self.actor != "residual" or self.hand_eye != "predicted"):
            raise ValueError(
                "PPOConfig.residual_frame='base' turns a residual with the BC head's rotation: it needs "
                f"actor='residual' and hand_eye='predicted', got actor={self.actor!r}, hand_eye={self.hand_eye!r}"
            )
        if not (np.isfinite(self.residual_scale) and self.residual_scale > 0):
            raise ValueError(f"PPOConfig.residual_scale must be > 0, got {self.residual_scale}")
        for name in ("n_envs", "total_timesteps", "n_steps", "batch_size", "n_epochs"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(
                f"PPOConfig: n_steps * n_envs = {self.n_steps * self.n_envs} must be a multiple of "
                f"batch_size = {self.batch_size}"
            )
        for name in ("learning_rate", "critic_learning_rate"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} must be in (0, 1), got {getattr(self, name)}")
        for name in ("critic_warmup_max_steps", "checkpoint_every", "eval_every"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"PPOConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.view_sampling not in VIEW_SAMPLING:
            raise ValueError(f"PPOConfig.view_sampling must be one of {VIEW_SAMPLING}, got {self.view_sampling!r}")
        if not 0 <= self.view_uniform_mix <= 1:
            raise ValueError(f"PPOConfig.view_uniform_mix must be in [0, 1], got {self.view_uniform_mix}")
        if not -1 <= self.critic_warmup_ev < 1:
            raise ValueError(f"PPOConfig.critic_warmup_ev must be in [-1, 1), got {self.critic_warmup_ev}")


# ----------------------------------------------------------------------------------------------
# Envs (built inside SubprocVecEnv workers: everything here must pickle)
# ----------------------------------------------------------------------------------------------
class AbsorbingSuccess(gym.Wrapper):
    """Dense reward with success as an absorbing state: a step that ends the episode in success is
    paid ``max_reward * sum_{k=0}^{H-t-1} gamma^k``, the discounted reward of staying successful to
    the horizon ``H`` (t = steps taken, that one included), so reaching success sooner is always worth more."""

    def __init__(self, env: gym.Env, gamma: float, horizon: int, max_reward: float = 1.0):
        super().__init__(env)
        if not 0 < gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        self.gamma, self.horizon, self.max_reward = float(gamma), int(horizon), float(max_reward)
        self.t = 0

    def reset(self, **kwargs):
        self.t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if terminated and info.get("is_success"):
            remaining = max(self.horizon - self.t, 0) + 1  # this step and those it would have stayed
            reward = self.max_reward * (
                remaining if self.gamma == 1 else (1 - self.gamma**remaining) / (1 - self.gamma)
            )
        return obs, reward, terminated, truncated, info


class _EnvFactory:
    def __init__(self, cfg: PPOConfig, rank: int, instruction: str, train_frame: str):
        self.cfg, self.rank, self.instruction, self.train_frame = cfg, rank, instruction, train_frame

    def __call__(self):
        os.environ.setdefault("MUJOCO_GL", "egl")
        from stable_baselines3.common.monitor import Monitor

        from camvla_suite.logs import exit_with_parent

        exit_with_parent()  # a SubprocVecEnv worker (no-op in-process): gone with a killed run

        from camvla_suite.envs import make_env
        from camvla_suite.views import ViewGrid
        from policies.camvla_lite import CamVLALite
        from policies.residual import ResidualEnv
        from wrappers.hard_views import HardViewCurriculum
        from wrappers.stack import camera_stack

        torch.set_num_threads(1)
        c = self.cfg
        residual = c.actor == "residual"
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
            object_obs=residual and c.privileged_critic,
        )
        bc = CamVLALite.load(c.init).eval() if c.init is not None else None  # frozen: see the docstrings
        hand_eye = None
        if c.action_frame == "camera":
            hand_eye = "ground_truth"
            if c.hand_eye == "predicted":
                bc.reset(self.instruction)
                hand_eye = bc.predict_hand_eye  # the residual env's own BC copy: its cached pass
        # the proprio frame is the policy's (the star variants read it in the camera frame)
        env = camera_stack(
            env, ViewGrid.named(c.views), state_frame=self.train_frame, action_frame=c.action_frame, hand_eye=hand_eye
        )
        if c.view_sampling == "failures":
            env = HardViewCurriculum(env, c.view_uniform_mix)
        if c.reward_shaping:  # robosuite's dense reward, at most 1 per step (reward_scale 1)
            env = AbsorbingSuccess(env, c.gamma, c.horizon)
        if residual:
            env = ResidualEnv(
                env,
                bc,
                self.instruction,
                c.residual_scale,
                c.horizon,
                c.privileged_critic,
                c.residual_frame,
                c.residual_image_features,
            )
        env = Monitor(env)
        env.reset(seed=c.seed * 1000 + self.rank)
        return env


def make_env_fn(cfg: PPOConfig, rank: int, instruction: str, state_frame: str = "base"):
    """A picklable ``() -> env`` for ``SubprocVecEnv`` (see :class:`_EnvFactory`)."""
    return _EnvFactory(cfg, rank, instruction, state_frame)


# ----------------------------------------------------------------------------------------------
# PPO with actor / critic learning rates and a critic warm-up
# ----------------------------------------------------------------------------------------------
def _append_row(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def _read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _truncate_rows(path: Path, timesteps: int) -> None:
    """Drop the rows logged after ``timesteps`` (a killed run's steps past its last checkpoint,
    which the resumed run collects again)."""
    rows = _read_rows(path)
    kept = [r for r in rows if int(r["timesteps"]) <= timesteps]
    if len(kept) == len(rows):
        return
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(kept)
    os.replace(tmp, path)
    log.info("%s: dropped %d rows past the checkpoint at %d env steps", path.name, len(rows) - len(kept), timesteps)


class FineTunePPO(PPO):
    """SB3 PPO with per-group learning rates and a critic-only warm-up (module docstring).

    The policy must offer ``parameter_groups(lr)`` (groups named ``actor`` / ``critic``) and
    ``critic_parameters()``.
    """

    def __init__(
        self,
        *args,
        critic_learning_rate: float = 1e-3,
        critic_warmup_ev: float = 0.5,
        critic_warmup_max_steps: int = 0,
        train_log: str | None = None,
        **kwargs,
    ):
        self.critic_learning_rate = float(critic_learning_rate)
        self.critic_warmup_ev = float(critic_warmup_ev)
        self.critic_warmup_max_steps = int(critic_warmup_max_steps)
        self.warmup_done = self.critic_warmup_max_steps == 0
        self.train_log = train_log
        self.wall_seconds = 0.0  # time in learn() over every session of the run (saved, resumed)
        super().__init__(*args, **kwargs)

    def _update_learning_rate(self, optimizers) -> None:
        actor_lr = self.lr_schedule(self._current_progress_remaining)
        for group in self.policy.optimizer.param_groups:
            group["lr"] = self.critic_learning_rate if group.get("name") == "critic" else actor_lr
        self.logger.record("train/learning_rate", actor_lr)
        self.logger.record("train/critic_learning_rate", self.critic_learning_rate)

    def train(self) -> None:
        buffer = self.rollout_buffer
        # the critic's values were predicted before it saw this rollout: an honest fit measure
        ev = float(explained_variance(buffer.values.flatten(), buffer.returns.flatten()))
        phase = "ppo"
        if not self.warmup_done:
            if ev > self.critic_warmup_ev:
                self.warmup_done = True
                log.info("critic warm-up done at %d env steps: explained variance %.3f", self.num_timesteps, ev)
            elif self.num_timesteps >= self.critic_warmup_max_steps:
                self.warmup_done = True
                log.warning(
                    "critic warm-up stopped at critic_warmup_max_steps=%d with explained variance %.3f <= %.2f",
                    self.critic_warmup_max_steps,
                    ev,
                    self.critic_warmup_ev,
                )
            else:
                phase = "warmup"
        if phase == "warmup":
            self._train_critic()
        else:
            super().train()
        self._log_update(phase, ev)

    def _train_critic(self) -> None:
        """``n_epochs`` of the value loss alone; the actor's parameters get no gradient and
        no optimizer step (bit-identical, also with a shared features extractor)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        critic = self.policy.critic_parameters()
        critic_ids = {id(p) for p in critic}
        others = [p for g in self.policy.optimizer.param_groups for p in g["params"] if id(p) not in critic_ids]
        losses = []
        for _ in range(self.n_epochs):
            for data in self.rollout_buffer.get(self.batch_size):
                values = self.policy.predict_values(data.observations).flatten()
                loss = F.mse_loss(data.returns, values)
                self.policy.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                for p in others:
                    p.grad = None
                torch.nn.utils.clip_grad_norm_(critic, self.max_grad_norm)
                self.policy.optimizer.step()
                losses.append(loss.item())
        self.logger.record("train/value_loss", float(np.mean(losses)))
        self.logger.record("train/critic_warmup", 1)

    def _log_update(self, phase: str, ev_rollout: float) -> None:
        values = self.logger.name_to_value
        row = {"timesteps": self.num_timesteps, "phase": phase, "ev_rollout": ev_rollout}
        row.update({k: values.get(f"train/{k}", "") for k in TRAIN_LOG_KEYS})
        if phase == "warmup":
            row["explained_variance"] = ev_rollout
        if self.train_log:
            _append_row(Path(self.train_log), row)
        self.logger.record("train/ev_rollout", ev_rollout)


# ----------------------------------------------------------------------------------------------
# Callbacks: checkpoints, the training-episode curve, the evaluation curve
# ----------------------------------------------------------------------------------------------
def save_atomic(model, path: Path, curriculum: bool = False) -> None:
    """``ppo.zip`` and, with reward normalisation, its running statistics (and with ``curriculum``
    the view curriculum's counts), each written atomically (the state first: a checkpoint never has
    older state than its weights)."""
    venv = model.get_env()
    from stable_baselines3.common.vec_env import VecNormalize

    if curriculum:
        write_json(path.with_name(CURRICULUM), {"workers": venv.env_method("curriculum_state")})

    if isinstance(venv, VecNormalize):
        stats = path.with_name(VECNORMALIZE)
        tmp_stats = stats.with_name(stats.name + ".tmp")
        venv.save(str(tmp_stats))
        os.replace(tmp_stats, stats)
    tmp = path.with_name(path.stem + ".tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)
    log.info("checkpoint at %d env steps: %s", model.num_timesteps, path)


def _callbacks(cfg: PPOConfig, out_dir: Path, evaluate_now: Callable[[Any], None] | None):
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoint(BaseCallback):
        """Atomic ``ppo.zip`` every ``checkpoint_every`` env steps and the training-episode curve."""

        def _on_training_start(self) -> None:
            self.last = self.num_timesteps
            self.curve = out_dir / "learning_curve.csv"
            self.started, self.before = time.time(), self.model.wall_seconds

        def _on_rollout_end(self) -> None:
            buf, succ = self.model.ep_info_buffer, self.model.ep_success_buffer
            if buf:
                _append_row(
                    self.curve,
                    {
                        "timesteps": self.num_timesteps,
                        "ep_return_mean": float(np.mean([e["r"] for e in buf])),
                        "ep_length_mean": float(np.mean([e["l"] for e in buf])),
                        "success_rate": float(np.mean(succ)) if succ else "",
                        "episodes": len(buf),
                    },
                )
            self.model.wall_seconds = self.before + time.time() - self.started
            if cfg.checkpoint_every and self.num_timesteps - self.last >= cfg.checkpoint_every:
                save_atomic(self.model, out_dir / CHECKPOINT, cfg.view_sampling == "failures")
                self.last = self.num_timesteps

        def _on_step(self) -> bool:
            return True

    class EvalCurve(BaseCallback):
        """``evaluate_now(model)`` each time the env steps cross a multiple of ``eval_every`` (so the
        seeds of a sweep, and a resumed run, are evaluated at the same steps)."""

        def _on_rollout_end(self) -> None:
            # rollout_end comes before the update of that rollout: evaluate the weights as they
            # are, which is what every env step so far was collected with
            if self.num_timesteps // cfg.eval_every > getattr(self, "last", self.num_timesteps) // cfg.eval_every:
                evaluate_now(self.model)
            self.last = self.num_timesteps

        def _on_training_start(self) -> None:
            self.last = self.num_timesteps

        def _on_step(self) -> bool:
            return True

    callbacks = [Checkpoint()]
    if evaluate_now is not None and cfg.eval_every:
        callbacks.append(EvalCurve())
    return callbacks


# ----------------------------------------------------------------------------------------------
# The fine-tuned policy as a policy object (for the evaluation harness)
# ----------------------------------------------------------------------------------------------
def _full_policy(model, init: str | None, policy_config: dict | None, variant: str):
    """actor="full": the fine-tuned encoder/trunk/actor in a CamVLA-lite policy.

    The actor mean is the first action of the BC chunk head, so the policy's first action is what PPO
    trained; it executes with ``n_action_steps=1`` (re-planning every step, as trained).
    """
    from policies.sb3 import load_source_policy

    policy = load_source_policy(init, policy_config)
    fx, actor = model.policy.features_extractor, model.policy.action_net
    for name in ("encoder", "pool", "trunk"):
        getattr(policy, name).load_state_dict(getattr(fx, name).state_dict())
    policy.action_head.load_state_dict(actor.head.state_dict())
    policy.config = dataclasses.replace(policy.config, n_action_steps=1, variant=variant)
    return policy


def current_policy(cfg: PPOConfig, model, label: str):
    """The policy ``model`` acts with now, deterministic, as an object :func:`evaluation.evaluate` takes."""
    from policies.camvla_lite import CamVLALite
    from policies.residual import ResidualPolicy

    if cfg.actor == "residual":
        bc = CamVLALite.load(cfg.init)
        return ResidualPolicy(
            bc, model.policy, cfg.residual_scale, cfg.horizon, label, cfg.residual_frame, cfg.residual_image_features
        )
    return _full_policy(model, cfg.init, cfg.policy, label)


def finetuned_policy(cfg: PPOConfig, label: str = "after PPO"):
    """The policy of the run in ``cfg.out_dir`` (its last checkpoint), as :func:`current_policy`."""
    path = Path(cfg.out_dir) / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"no PPO checkpoint at {path}: run finetune first")
    model = FineTunePPO.load(path, device="cpu")
    return current_policy(cfg, model, label)


# ----------------------------------------------------------------------------------------------
# Entry point
# ----------------------------------------------------------------------------------------------
def finetune(cfg: PPOConfig, evaluate_fn: Callable[[Any, int], list[dict]] | None = None) -> dict[str, Any]:
    """Run PPO (see the module docstring); returns the checkpoint path and the env steps done.

    Args:
        cfg: the options.
        evaluate_fn: ``(policy, env_steps) -> rows``: deterministic rollouts of ``policy`` (a policy
            object for :func:`evaluation.evaluate`), called at the start, every ``eval_every`` env
            steps and at the end; each row (a dict) is appended to ``eval_curve.csv`` with the step.
            Steps already in the file (a resumed run) are not evaluated again.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize, VecTransposeImage

    from camvla_suite.tasks import get_task
    from policies.residual import ResidualActorCritic, residual_policy_kwargs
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
    if cfg.actor == "residual" and source.encoder is None:
        raise ValueError(f"PPO fine-tunes image policies; {source.config.variant!r} has no image encoder")
    instruction = cfg.instruction or get_task(cfg.task).instruction
    fns = [make_env_fn(cfg, i, instruction, source.config.state_frame) for i in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if cfg.n_envs > 1 else DummyVecEnv(fns)
    residual = cfg.actor == "residual"
    if not residual:
        venv = VecTransposeImage(venv)
    normalize_obs = residual and cfg.privileged_critic  # the object state, for the critic only
    if cfg.resume and (out_dir / VECNORMALIZE).exists():
        venv = VecNormalize.load(str(out_dir / VECNORMALIZE), venv)
    elif normalize_obs or cfg.normalize_reward:
        venv = VecNormalize(
            venv,
            norm_obs=normalize_obs,
            norm_obs_keys=["critic"] if normalize_obs else None,
            norm_reward=cfg.normalize_reward,
            gamma=cfg.gamma,
            clip_reward=100.0,
        )
    device = ("cuda" if torch.cuda.is_available() else "cpu") if cfg.device == "auto" else cfg.device
    warmup = {
        "critic_learning_rate": cfg.critic_learning_rate,
        "critic_warmup_ev": cfg.critic_warmup_ev,
        "critic_warmup_max_steps": cfg.critic_warmup_max_steps,
        "train_log": str(out_dir / "train_log.csv"),
    }
    curve = out_dir / "eval_curve.csv"

    evaluated: set[int] = set()

    def evaluate_now(model) -> None:
        step = int(model.num_timesteps)
        if evaluate_fn is None or step in evaluated:
            return
        for row in evaluate_fn(current_policy(cfg, model, f"PPO {step} steps"), step):
            _append_row(curve, {"timesteps": step, **row})
        evaluated.add(step)

    try:
        if cfg.resume:
            model = FineTunePPO.load(ckpt, env=venv, device=device, custom_objects=warmup)
            log.info("resumed %s at %d env steps", ckpt, model.num_timesteps)
            if cfg.view_sampling == "failures" and (out_dir / CURRICULUM).is_file():
                workers = json.loads((out_dir / CURRICULUM).read_text())["workers"]
                for i, state in enumerate(workers):
                    venv.env_method("load_curriculum_state", state, indices=[i])
            for name in ("train_log.csv", "learning_curve.csv", "eval_curve.csv"):
                _truncate_rows(out_dir / name, model.num_timesteps)
        else:
            if residual:
                policy_class, kwargs = ResidualActorCritic, residual_policy_kwargs(cfg.log_std_init)
            else:
                policy_class = CamVLAActorCritic
                scratch = None if cfg.init else source.config
                kwargs = policy_kwargs(cfg.init, instruction, policy_config=scratch, log_std_init=cfg.log_std_init)
            model = FineTunePPO(
                policy_class,
                venv,
                **{name: getattr(cfg, name) for name in SB3_PPO_ARGS},
                **warmup,
                device=device,
                tensorboard_log=str(out_dir / "tb"),
                policy_kwargs=kwargs,
            )
        evaluated.update(int(r["timesteps"]) for r in _read_rows(curve))
        if model.num_timesteps == 0:
            evaluate_now(model)  # the starting point
        remaining = cfg.total_timesteps - model.num_timesteps
        if remaining > 0:
            started, before = time.time(), model.wall_seconds
            model.learn(
                remaining,
                callback=_callbacks(cfg, out_dir, evaluate_now),
                progress_bar=cfg.progress_bar,
                reset_num_timesteps=not cfg.resume,
                tb_log_name="ppo",
            )
            model.wall_seconds = before + time.time() - started
        save_atomic(model, ckpt, cfg.view_sampling == "failures")
        evaluate_now(model)
        out = {
            "checkpoint": str(ckpt),
            "timesteps": int(model.num_timesteps),
            "warmup_done": model.warmup_done,
            "train_seconds": model.wall_seconds,
        }
        if not residual:
            variant = f"{source.config.variant}+ppo"
            out["policy"] = str(_full_policy(model, cfg.init, cfg.policy, variant).save(out_dir / "policy.pt"))
    finally:
        venv.close()
    return out
