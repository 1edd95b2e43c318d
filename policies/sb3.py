"""Stable-Baselines3 bridge: a PPO actor-critic built from a behaviour-cloned CamVLA-lite policy.

- :class:`CamVLAFeatures` (a ``BaseFeaturesExtractor``) holds the BC network up to its fused
  features: image encoder + pooling, the instruction's cached sentence embedding (a fixed
  buffer: one task per env), proprio normalisation, the fusion trunk.
- :class:`FirstActionMean` is the actor mean: the BC action head restricted to the first action
  of its chunk, de-normalised with the BC action statistics; so at initialisation the SB3
  policy's mean action *is* the BC policy's first action on the same observation (tested).
- :class:`CamVLAActorCritic` (a ``MultiInputActorCriticPolicy``) wires them with a small state-
  independent ``log_std`` (``log_std_init``, default -3.5: std 0.03 in action units; SB3's default
  std of 1 would bury the BC policy's actions in noise) and a fresh value head on the same features.
  SB3's orthogonal re-initialisation is off (it would overwrite the BC weights).

With ``bc_checkpoint=None`` the same architecture starts from a random init (from-scratch PPO).

Observations are SB3's transposed images (B, 3, H, W) as float 0..255 (``normalize_images=False``:
the BC encoder normalises itself) and the proprio (B, P).

Example:
    >>> from policies import PolicyConfig
    >>> cfg = PolicyConfig.camvla(language="learned", instructions=("lift the red cube",), image_size=32)
    >>> kwargs = policy_kwargs(None, "lift the red cube", policy_config=cfg)
    >>> kwargs["net_arch"], kwargs["log_std_init"], kwargs["ortho_init"]
    ({'pi': [], 'vf': [256]}, -3.5, False)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from policies.camvla_lite import CamVLALite
from policies.config import PolicyConfig

__all__ = [
    "ActorCriticGroups",
    "CamVLAActorCritic",
    "CamVLAFeatures",
    "FirstActionMean",
    "load_source_policy",
    "policy_kwargs",
]

ACTION_DIM = 7


def load_source_policy(bc_checkpoint: str | None, policy_config: dict | PolicyConfig | None) -> CamVLALite:
    """The BC policy (``bc_checkpoint``) or, without one, a randomly initialised ``policy_config``."""
    if bc_checkpoint is not None:
        return CamVLALite.load(bc_checkpoint)
    if policy_config is None:
        raise ValueError("give bc_checkpoint (BC init) or policy_config (from-scratch init)")
    if isinstance(policy_config, dict):
        policy_config = PolicyConfig.from_dict(policy_config)
    return CamVLALite(policy_config)


class CamVLAFeatures(BaseFeaturesExtractor):
    """The BC network's fused features for SB3 (see the module docstring).

    Args:
        observation_space: Dict with ``image`` (3, H, W) and ``proprio`` (P,).
        bc_checkpoint: a :meth:`CamVLALite.save` file, or None for a random init of ``policy_config``.
        instruction: the task instruction (embedded once).
        policy_config: the architecture for ``bc_checkpoint=None``.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        bc_checkpoint: str | None,
        instruction: str,
        policy_config: dict | None = None,
    ):
        source = load_source_policy(bc_checkpoint, policy_config)
        super().__init__(observation_space, features_dim=source.config.hidden[-1])
        spaces = observation_space.spaces
        if "image" not in spaces or "proprio" not in spaces:
            raise ValueError(f"CamVLAFeatures needs 'image' and 'proprio' observations, got {sorted(spaces)}")
        if spaces["proprio"].shape != (source.config.proprio_dim,):
            raise ValueError(
                f"proprio has shape {spaces['proprio'].shape}, the policy expects ({source.config.proprio_dim},)"
            )
        self.config = source.config
        if source.encoder is None:
            raise ValueError(
                f"PPO fine-tunes image policies; {source.config.variant!r} (observation="
                f"{source.config.observation!r}) has no image encoder"
            )
        self.encoder, self.pool, self.trunk = source.encoder, source.pool, source.trunk
        with torch.no_grad():
            self.register_buffer("instruction_features", source.language([instruction]).detach().clone())
        self.register_buffer("proprio_mean", source.proprio_mean.clone())
        self.register_buffer("proprio_std", source.proprio_std.clone())
        self.register_buffer("action_mean", source.action_mean.clone())
        self.register_buffer("action_std", source.action_std.clone())
        # Handed to the actor by CamVLAActorCritic; a list so it is not registered twice.
        self.source_action_head = [source.action_head]
        self._prepare_images = source._prepare_images

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        image = observations["image"]
        if image.dtype != torch.uint8:
            image = image.round().clamp_(0, 255).to(torch.uint8)
        x = self._prepare_images(image, augment=False)
        fmap = self.encoder(x)
        b = fmap.shape[0]
        proprio = (observations["proprio"].float() - self.proprio_mean) / self.proprio_std
        language = self.instruction_features.expand(b, -1)
        return self.trunk(torch.cat([self.pool(fmap), language, proprio], dim=-1))


class FirstActionMean(nn.Module):
    """The BC chunk head's first action, de-normalised: the Gaussian actor's mean."""

    def __init__(self, head: nn.Module, action_mean: torch.Tensor, action_std: torch.Tensor):
        super().__init__()
        if not hasattr(head, "net"):
            raise ValueError(f"PPO needs the regression (mse) action head, got {type(head).__name__}")
        self.head = head
        self.register_buffer("action_mean", action_mean.clone())
        self.register_buffer("action_std", action_std.clone())

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        chunk = self.head.net(features)
        return chunk[:, :ACTION_DIM] * self.action_std + self.action_mean


class ActorCriticGroups:
    """Optimizer groups ``actor`` / ``critic`` for :class:`policies.ppo.FineTunePPO` (its two learning
    rates, and the critic-only warm-up): a policy class defines ``actor_parameters()``; the critic is
    SB3's value MLP and head."""

    def critic_parameters(self) -> list[nn.Parameter]:
        """The value MLP and head (a shared features extractor belongs to the actor's group)."""
        return [*self.mlp_extractor.value_net.parameters(), *self.value_net.parameters()]

    def parameter_groups(self, lr: float) -> list[dict[str, Any]]:
        return [
            {"params": self.actor_parameters(), "lr": lr, "name": "actor"},
            {"params": self.critic_parameters(), "lr": lr, "name": "critic"},
        ]


class CamVLAActorCritic(ActorCriticGroups, MultiInputActorCriticPolicy):
    """SB3 actor-critic from a CamVLA-lite policy (see the module docstring)."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        fx = self.features_extractor
        self.action_net = FirstActionMean(fx.source_action_head[0], fx.action_mean, fx.action_std)
        # the optimizer built by super() holds the replaced Linear's parameters, not the head's
        self.optimizer = self.optimizer_class(self.parameter_groups(lr_schedule(1)), **self.optimizer_kwargs)

    def actor_parameters(self) -> list[nn.Parameter]:
        """What PPO's policy loss moves: the shared features, the actor mean and ``log_std``."""
        return [*self.features_extractor.parameters(), *self.action_net.parameters(), self.log_std]


def policy_kwargs(
    bc_checkpoint: str | None,
    instruction: str,
    policy_config: PolicyConfig | dict | None = None,
    log_std_init: float = -3.5,
    value_hidden: tuple[int, ...] = (256,),
) -> dict[str, Any]:
    """``policy_kwargs`` for ``PPO(CamVLAActorCritic, env, policy_kwargs=...)``."""
    if isinstance(policy_config, PolicyConfig):
        policy_config = policy_config.to_dict()
    return {
        "features_extractor_class": CamVLAFeatures,
        "features_extractor_kwargs": {
            "bc_checkpoint": None if bc_checkpoint is None else str(bc_checkpoint),
            "instruction": instruction,
            "policy_config": policy_config,
        },
        "net_arch": {"pi": [], "vf": list(value_hidden)},
        "log_std_init": float(log_std_init),
        "ortho_init": False,
        "normalize_images": False,
    }
