"""Residual PPO on a frozen behaviour-cloned policy (after ResiP, Ankile et al. 2024).

The BC policy keeps acting as it was trained: it runs its network once per chunk and executes the
chunk's ``n_action_steps`` actions. PPO learns a small per-step correction on top::

    a = a_bc + scale * clip(r, -1, 1),      r ~ N(mu(o), sigma),   mu's last layer initialised at zero

so before any update the deterministic actor *is* the BC policy, executed with its chunks (the
form it is good at), and the exploration noise is ``scale * sigma`` in action units.

The residual is in the BC action's frame (``residual_frame="action"``). For a camera-frame policy
``residual_frame="base"`` reads ``r`` in the robot base frame instead: it is turned into the camera
frame with the rotation the camera-frame wrapper composes that step with (the BC head's prediction),
``a_c = a_bc + scale * [R^T r_pos, R^T r_rot, r_grip]``, so the executed base-frame action is
``R a_bc + scale * r``: a diagnostic that separates what the camera frame does to the residual's
learning from what it does to the BC policy underneath.

The residual does not look at pixels again. Its observation (``obs["policy"]``) is what the BC pass
already computed plus what changes every step:

- the fused trunk features (D,) of the pass that produced the current chunk (``image_features=False``
  leaves them out: the residual then sees the image only through the BC action, so it cannot key its
  corrections to the look of the views it trains on),
- the BC action for this step, normalised with the BC action statistics (7,),
- the current proprio, normalised with the BC proprio statistics (P,),
- the position in the chunk, one-hot (``n_action_steps``,), and the episode time t / horizon (1,).

So the image encoder runs once per chunk in training as at deployment, and PPO updates an MLP on
~280 numbers instead of back-propagating through a CNN. The critic additionally reads the
privileged object state (``obs["critic"]``, an asymmetric actor-critic): it is never needed to act,
only to fit the returns before the actor moves.

Classes:
    :class:`ResidualInputs`  the residual observation from a BC policy's chunk state.
    :class:`ResidualEnv`     gym wrapper: BC action + scaled residual into the wrapped env.
    :class:`ResidualActorCritic`  SB3 policy: zero-initialised residual actor, critic on actor + privileged inputs.
    :class:`ResidualPolicy`  BC + a trained residual as one policy object for :func:`evaluation.evaluate`.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from camvla_suite import geometry
from policies.camvla_lite import ACTION_DIM, CamVLALite
from policies.sb3 import ActorCriticGroups

__all__ = ["ResidualActorCritic", "ResidualEnv", "ResidualInputs", "ResidualPolicy", "residual_policy_kwargs"]

#: the frames a residual can be read in: the BC action's own, or the robot base frame
RESIDUAL_FRAMES = ("action", "base")

#: observation keys, in the order the features extractor concatenates them (actor inputs first)
POLICY_KEY, CRITIC_KEY = "policy", "critic"


def _check_scale(scale: float) -> float:
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"residual scale must be > 0 (the residual's reach in action units), got {scale}")
    return scale


class ResidualInputs:
    """The residual's observation, built from a BC policy as it acts (see the module docstring).

    Args:
        bc: the frozen BC policy (its ``select_action`` runs the chunks).
        horizon: the episode length that ``t / horizon`` is measured against.
        residual_frame: ``"action"`` or ``"base"`` (see the module docstring; :meth:`compose`).
        image_features: include the BC pass's fused features (see the module docstring).
    """

    def __init__(self, bc: CamVLALite, horizon: int, residual_frame: str = "action", image_features: bool = True):
        if bc.encoder is None:
            raise ValueError(f"residual PPO fine-tunes image policies; {bc.config.variant!r} has no image encoder")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if residual_frame not in RESIDUAL_FRAMES:
            raise ValueError(f"residual_frame must be one of {RESIDUAL_FRAMES}, got {residual_frame!r}")
        c = bc.config
        # a camera-frame policy's base-frame residual needs the rotation the wrapper will use
        self.rotate = residual_frame == "base" and c.action_frame == "camera"
        if self.rotate and (not c.geometric_head or c.hand_eye != "predicted"):
            raise ValueError(
                "residual_frame='base' on a camera-frame policy turns the residual with the policy's own "
                f"predicted hand-eye; {c.variant!r} executes with hand_eye={c.hand_eye!r}"
            )
        self.bc, self.horizon = bc.eval(), int(horizon)
        self.k = c.n_action_steps
        self.image_features = bool(image_features)
        self.dim = c.hidden[-1] * self.image_features + ACTION_DIM + c.proprio_dim + self.k + 1
        self._stats = {
            name: (getattr(bc, f"{name}_mean").cpu().numpy().copy(), getattr(bc, f"{name}_std").cpu().numpy().copy())
            for name in ("action", "proprio")
        }
        self.t = 0
        self._obs: dict[str, np.ndarray] | None = None

    def reset(self, instruction: str) -> None:
        self.bc.reset(instruction)
        self.t = 0

    def needs_image_next(self) -> bool:
        """Whether the next :meth:`step` may read the observation's image: the BC chunk is used up,
        or BC's hand-eye is refreshed every step (:meth:`CamVLALite.reads_next_image`)."""
        return self.bc.reads_next_image()

    def step(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The BC action (7,) for ``obs`` and the residual observation (``dim``,), float32."""
        self._obs = obs
        action = self.bc.select_action(obs)
        features, position = self.bc.chunk_context()
        phase = np.zeros(self.k, np.float32)
        phase[position] = 1.0
        (a_mean, a_std), (p_mean, p_std) = self._stats["action"], self._stats["proprio"]
        vector = np.concatenate(
            [
                features if self.image_features else np.zeros(0, np.float32),
                (action - a_mean) / a_std,
                (np.asarray(obs["proprio"], np.float32) - p_mean) / p_std,
                phase,
                [min(self.t / self.horizon, 1.0)],
            ]
        ).astype(np.float32)
        self.t += 1
        return action, vector

    def compose(self, bc_action: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
        """The executed action (float32, in the BC action's frame) for the last :meth:`step`:
        ``bc_action + scale * clip(residual)``, the residual first turned from the base frame into the
        camera frame with the predicted ``R_base_cam`` when ``residual_frame="base"``."""
        r = scale * np.clip(np.asarray(residual, np.float64), -1.0, 1.0)
        if self.rotate:  # R: the chunk's pass, what the wrapper composes with
            r = geometry.base_to_camera_action(self.bc.predict_hand_eye(self._obs), r)
        # not clipped to the action space: the BC action goes to the env as BC executes it (the
        # camera-frame wrapper rotates, then the controller clips; clipping before would differ)
        return (bc_action + r).astype(np.float32)


class ResidualEnv(gym.Wrapper):
    """``env`` driven by a frozen BC policy plus the residual action (see the module docstring).

    The wrapped env is the stack the BC policy was trained on (camera-frame actions and proprio for
    the CamVLA variants); the residual lives in the same action frame as the BC action.

    Args:
        env: the env stack; its observation has ``image`` and ``proprio`` (and ``object`` with
            ``privileged_critic``).
        bc: the BC policy, frozen. For camera-frame actions with the predicted hand-eye, build the
            env's :class:`~wrappers.CameraCentricAction` on ``bc.predict_hand_eye`` (its cached pass).
        instruction: the task instruction.
        scale: the residual's reach: ``a = a_bc + scale * r`` with ``r`` in [-1, 1].
        horizon: the episode horizon (the residual observation's time feature).
        privileged_critic: add ``obs["critic"]``, the object state, for the critic.
        residual_frame: the residual's frame (see the module docstring).
        image_features: whether the residual reads the BC pass's fused features (:class:`ResidualInputs`).
    """

    def __init__(
        self,
        env: gym.Env,
        bc: CamVLALite,
        instruction: str,
        scale: float,
        horizon: int,
        privileged_critic: bool = True,
        residual_frame: str = "action",
        image_features: bool = True,
    ):
        super().__init__(env)
        self.scale = _check_scale(scale)
        self.inputs = ResidualInputs(bc, horizon, residual_frame, image_features)
        self.instruction = instruction
        self.privileged_critic = bool(privileged_critic)
        spaces = {POLICY_KEY: gym.spaces.Box(-np.inf, np.inf, (self.inputs.dim,), np.float32)}
        if self.privileged_critic:
            inner = env.observation_space
            if "object" not in getattr(inner, "spaces", {}):
                raise ValueError("privileged_critic=True needs obs['object']: build the env with object_obs=True")
            spaces[CRITIC_KEY] = gym.spaces.Box(-np.inf, np.inf, inner["object"].shape, np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self._bc_action: np.ndarray | None = None
        # Rendering is a large part of a step; BC reads a frame once per chunk (its hand-eye too,
        # unless it refreshes every step), so the frames in between need not be drawn.
        self._skip_render = hasattr(env.unwrapped, "reuse_images_next_step")

    def _observe(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self._bc_action, vector = self.inputs.step(obs)
        out = {POLICY_KEY: vector}
        if self.privileged_critic:
            out[CRITIC_KEY] = np.asarray(obs["object"], np.float32)
        return out

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.inputs.reset(self.instruction)
        return self._observe(obs), info

    def step(self, residual):
        action = self.inputs.compose(self._bc_action, residual, self.scale)
        if self._skip_render and not self.inputs.needs_image_next():
            self.env.unwrapped.reuse_images_next_step()  # the next observation's image goes unread
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["bc_action"] = self._bc_action
        return self._observe(obs), reward, terminated, truncated, info


class ConcatKeys(BaseFeaturesExtractor):
    """Concatenates ``obs["policy"]`` then (if present) ``obs["critic"]``: no parameters."""

    def __init__(self, observation_space: gym.spaces.Dict):
        self.keys = [k for k in (POLICY_KEY, CRITIC_KEY) if k in observation_space.spaces]
        super().__init__(observation_space, sum(observation_space[k].shape[0] for k in self.keys))

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([observations[k].float() for k in self.keys], dim=-1)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.Tanh()]
    return nn.Sequential(*layers)


class SplitExtractor(nn.Module):
    """SB3 ``mlp_extractor``: the actor reads the first ``policy_dim`` features, the critic all."""

    def __init__(self, policy_dim: int, features_dim: int, pi: list[int], vf: list[int]):
        super().__init__()
        self.policy_dim = policy_dim
        self.policy_net = _mlp([policy_dim, *pi])
        self.value_net = _mlp([features_dim, *vf])
        self.latent_dim_pi, self.latent_dim_vf = pi[-1], vf[-1]

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.policy_net(features[..., : self.policy_dim])

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.value_net(features)


class ResidualActorCritic(ActorCriticGroups, MultiInputActorCriticPolicy):
    """SB3 actor-critic of the residual (see the module docstring).

    The actor's last layer is zero (weights and bias), so its mean is exactly 0 until PPO moves it;
    ``parameter_groups()`` (:class:`~policies.sb3.ActorCriticGroups`) gives the actor and the critic
    their own learning rates.
    """

    def __init__(self, *args, actor_hidden=(256, 256), critic_hidden=(256, 256), **kwargs):
        self.actor_hidden, self.critic_hidden = list(actor_hidden), list(critic_hidden)
        kwargs.setdefault("features_extractor_class", ConcatKeys)
        kwargs.setdefault("ortho_init", False)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        policy_dim = self.observation_space[POLICY_KEY].shape[0]
        self.mlp_extractor = SplitExtractor(policy_dim, self.features_dim, self.actor_hidden, self.critic_hidden)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        nn.init.zeros_(self.action_net.weight)
        nn.init.zeros_(self.action_net.bias)
        self.optimizer = self.optimizer_class(self.parameter_groups(lr_schedule(1)), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(actor_hidden=self.actor_hidden, critic_hidden=self.critic_hidden)
        return data

    def actor_parameters(self) -> list[nn.Parameter]:
        return [*self.mlp_extractor.policy_net.parameters(), *self.action_net.parameters(), self.log_std]


def residual_policy_kwargs(log_std_init: float, actor_hidden=(256, 256), critic_hidden=(256, 256)) -> dict:
    """``policy_kwargs`` for ``PPO(ResidualActorCritic, ...)``."""
    return {
        "log_std_init": float(log_std_init),
        "actor_hidden": list(actor_hidden),
        "critic_hidden": list(critic_hidden),
    }


class ResidualPolicy:
    """A BC policy plus a trained residual, as one policy for :func:`evaluation.evaluate`.

    Acts deterministically (the residual's mean), composed like :class:`ResidualEnv`. With an
    untrained residual it returns exactly the BC policy's actions.

    Args:
        bc: the BC policy (a copy is kept).
        actor: the :class:`ResidualActorCritic` (a frozen copy of its mean network is kept).
        scale, horizon, residual_frame, image_features: as in training (:class:`ResidualEnv`).
        label: the name in result tables.
    """

    def __init__(
        self,
        bc: CamVLALite,
        actor: ResidualActorCritic,
        scale: float,
        horizon: int,
        label: str,
        residual_frame: str = "action",
        image_features: bool = True,
    ):
        self.inputs = ResidualInputs(copy.deepcopy(bc).cpu(), horizon, residual_frame, image_features)
        # the deterministic actor alone (the SB3 policy also holds its last distribution, whose
        # tensors after an update carry autograd history and cannot be copied)
        self.actor = copy.deepcopy(nn.Sequential(actor.mlp_extractor.policy_net, actor.action_net)).cpu().eval()
        self.scale = _check_scale(scale)
        self.label = label
        c = bc.config
        self.action_frame, self.state_frame, self.image_size, self.hand_eye = (
            c.action_frame,
            c.state_frame,
            c.image_size,
            c.hand_eye,
        )
        if c.geometric_head:
            self.predict_hand_eye = self.inputs.bc.predict_hand_eye
            self.predict_T_base_cam = self.inputs.bc.predict_T_base_cam

    def reset(self, instruction: str) -> None:
        self.inputs.reset(instruction)

    def reads_next_image(self) -> bool:
        """False while BC executes its chunk: an evaluation need not render that frame."""
        return self.inputs.needs_image_next()

    def select_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        action, vector = self.inputs.step(obs)
        with torch.no_grad():
            residual = self.actor(torch.from_numpy(vector)[None])[0].numpy()
        return self.inputs.compose(action, residual, self.scale)
