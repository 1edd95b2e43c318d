"""CamVLA-lite: a small image + language + proprio policy with CamVLA's geometric head.

Architecture (paper section 3, supplement "Implementation details", scaled down)::

    image (B, 3, H, W) uint8 -> resize to S, /255, [random shift in training] -> image encoder
        -> feature map (B, C, h, w) --spatial softmax / mean--> (B, F) --+
    instruction -> language embedding (B, L) ----------------------------+-> trunk MLP -> fused (B, D)
    proprio (B, P), normalised ------------------------------------------+
    fused -> action head -> chunk (B, H, 7), normalised           ("mse" or pi0-style "flow")
    mean_pool(feature map) (or fused) -> geometric head -> tau (B, 3), omega (B, 3)

The geometric head is the paper's: a 3-layer MLP, GELU, hidden 1024, on mean-pooled image-encoder
features (options: the fused trunk features, a stop-gradient, rotation only). The loss is
``L = L_act + lambda * L_ext`` with ``L_act`` the masked MSE over non-pad steps of the normalised
chunk (or the flow-matching loss) and ``L_ext = mean_b(|tau - tau*|^2 + |omega - omega*|^2)``
(rotation only: the omega term). ``geo_rot_loss="chordal"`` replaces the omega term by
``|exp(omega) - R*|_F^2``: axis-angle labels jump where the camera's rotation angle passes pi (the
regressed target flips to ``-omega``), and this project's orbit reaches 180 deg at one end of the
-90..90 azimuth range; the chordal loss is continuous there.

Frames. Actions come out in ``config.action_frame``: for the CamVLA variants the camera frame of
the observing camera, composed into the base frame by :class:`wrappers.CameraCentricAction` with a
hand-eye source. ``obs["proprio"]`` must already be in ``config.state_frame`` (the star variants
use :class:`wrappers.CameraFrameProprio`). The policy never converts frames itself.

Hand-eye and action chunks. The network runs once every ``k = n_action_steps`` steps; in between
:meth:`CamVLALite.select_action` returns queued actions of the last chunk. :meth:`predict_hand_eye`
returns the rotation predicted *in the pass that produced the current chunk* when ``obs`` is that
pass's observation (compared by content, so copies match), and, with
``hand_eye_refresh="chunk"`` (default), also for the later observations of the chunk: the camera
is static within an episode, so that rotation is the best estimate and no second pass is needed.
Caveat, drifting (hand-held) cameras: the dataset labels step ``t + j`` with the camera rotation
at ``t + j``, so the chunk's later actions are meant for a camera that has moved since the pass;
``hand_eye_refresh="step"`` then reruns the network on every new observation for its rotation
(``k`` times the compute), which tracks the drift, though the actions themselves still came from
the older image. ``hand_eye_refresh="episode"`` keeps the rotation of the episode's *first* pass for
the whole episode: for a static camera, the first frame shows the arm at its start pose as in every
demo, while later frames show states the expert never visited, where the head can be worse.

Example:
    >>> import numpy as np, torch
    >>> from policies import CamVLALite, PolicyConfig
    >>> cfg = PolicyConfig.camvla(language="learned", instructions=("lift the cube",), image_size=32,
    ...                           encoder_channels=(8, 8), hidden=(32,), geo_hidden=32, crop=0,
    ...                           object_dim=10)  # the auxiliary object head's width (the data's object state)
    >>> policy = CamVLALite(cfg)
    >>> policy.reset(instruction="lift the cube")
    >>> obs = {"image": np.zeros((48, 48, 3), np.uint8), "proprio": np.zeros(8, np.float32)}
    >>> policy.select_action(obs).shape, policy.predict_hand_eye(obs).shape
    ((7,), (3, 3))

    Wiring the predicted hand-eye into the env (one forward pass per chunk)::

        env = CameraCentricAction(env, hand_eye=PredictedHandEye(policy.predict_hand_eye))
"""

from __future__ import annotations

import collections
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import ArrayLike
from torch import nn

from camvla_suite.geometry import (
    axis_angle_to_matrix_torch,
    matrix_to_axis_angle_torch,
    quat_wxyz_to_matrix_torch,
    rotation_angle_torch,
)
from camvla_suite.geometry import check_rotation as geometry_check_rotation
from policies.config import PolicyConfig
from policies.encoders import (
    InstructionEmbedding,
    MeanPool,
    SpatialSoftmax,
    TextEncoder,
    atomic_torch_save,
    build_image_encoder,
    mlp,
    random_shift,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "CamVLALite",
    "FlowActionHead",
    "GeometricHead",
    "MSEActionHead",
    "compute_normalization",
]

ACTION_DIM = 7
#: Stored in every checkpoint; :meth:`CamVLALite.load` refuses other files.
CHECKPOINT_FORMAT = "camvla_lite/1"
#: Floor of the normalisation std: a constant action dimension (e.g. no rotation in a demo set)
#: would otherwise turn numerical noise into huge normalised targets.
MIN_STD = 1e-2


# --------------------------------------------------------------------------------------------------
# Heads
# --------------------------------------------------------------------------------------------------


def masked_mse(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the valid steps.

    Args:
        pred: (B, H, 7) predictions.
        target: (B, H, 7) targets.
        valid: (B, H) bool, False on padded steps.

    Returns:
        scalar: sum of squared errors over valid steps / (valid steps * 7).
    """
    weight = valid.to(pred.dtype)[..., None]
    return ((pred - target) ** 2 * weight).sum() / (weight.sum() * pred.shape[-1]).clamp(min=1.0)


class MSEActionHead(nn.Module):
    """Regresses the normalised chunk (B, H, 7) from the fused features.

    Args:
        cond_dim: width of the fused features.
        chunk: chunk length H.
        hidden: hidden widths of the MLP.
    """

    def __init__(self, cond_dim: int, chunk: int, hidden: Sequence[int]):
        super().__init__()
        self.chunk = chunk
        self.net = mlp(cond_dim, hidden, chunk * ACTION_DIM)

    def sample(self, cond: torch.Tensor) -> torch.Tensor:
        """(B, D) -> (B, H, 7) normalised actions."""
        return self.net(cond).view(-1, self.chunk, ACTION_DIM)

    def loss(self, cond: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Masked MSE of :meth:`sample` against the (B, H, 7) normalised target."""
        return masked_mse(self.sample(cond), target, valid)


class FlowActionHead(nn.Module):
    """pi0-style flow matching over the normalised chunk.

    ``x_t = t * noise + (1 - t) * a`` with ``t ~ Beta(1.5, 1)`` rescaled to [0.001, 1] (pi0's
    schedule, which favours noisy times); the network regresses the velocity ``u = noise - a``.
    Sampling integrates ``dx/dt = v`` with Euler steps from pure noise at ``t = 1`` to ``t = 0``.

    Args:
        cond_dim: width of the fused features.
        chunk: chunk length H.
        hidden: hidden widths of the velocity MLP.
        steps: Euler steps at inference.
        time_dim: width of the sinusoidal time features.
    """

    def __init__(self, cond_dim: int, chunk: int, hidden: Sequence[int], steps: int, time_dim: int = 32):
        super().__init__()
        self.chunk, self.steps, self.time_dim = chunk, steps, time_dim
        self.net = mlp(chunk * ACTION_DIM + time_dim + cond_dim, hidden, chunk * ACTION_DIM, activation=nn.GELU)
        self._beta = torch.distributions.Beta(torch.tensor(1.5), torch.tensor(1.0))

    def _time_features(self, t: torch.Tensor) -> torch.Tensor:
        half = self.time_dim // 2
        freqs = torch.exp(torch.linspace(0.0, math.log(1000.0), half, device=t.device, dtype=t.dtype))
        angles = t[:, None] * freqs * (2 * math.pi)
        return torch.cat([angles.sin(), angles.cos()], dim=-1)

    def velocity(self, x_t: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Velocity (B, H, 7) at noisy chunk ``x_t`` (B, H, 7), times ``t`` (B,), features (B, D)."""
        inputs = torch.cat([x_t.flatten(1), self._time_features(t), cond], dim=-1)
        return self.net(inputs).view(-1, self.chunk, ACTION_DIM)

    def loss(self, cond: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Masked MSE between predicted and true velocity."""
        b = target.shape[0]
        t = (self._beta.sample((b,)) * 0.999 + 0.001).to(target.device, target.dtype)
        noise = torch.randn_like(target)
        x_t = t[:, None, None] * noise + (1.0 - t[:, None, None]) * target
        return masked_mse(self.velocity(x_t, t, cond), noise - target, valid)

    def sample(self, cond: torch.Tensor) -> torch.Tensor:
        """(B, D) -> (B, H, 7) normalised actions (random: uses torch's global generator)."""
        x = torch.randn(cond.shape[0], self.chunk, ACTION_DIM, device=cond.device, dtype=cond.dtype)
        dt = 1.0 / self.steps
        for i in range(self.steps):
            t = torch.full((cond.shape[0],), 1.0 - i * dt, device=cond.device, dtype=cond.dtype)
            x = x - dt * self.velocity(x, t, cond)
        return x


class GeometricHead(nn.Module):
    """The paper's hand-eye regressor: ``layers`` linear layers with GELU, hidden ``hidden``.

    Args:
        in_dim: input feature width.
        hidden: hidden width (paper: 1024).
        layers: number of linear layers (paper: 3).
        rotation_only: predict omega (3,) only instead of [tau, omega] (6,).
    """

    def __init__(self, in_dim: int, hidden: int, layers: int, rotation_only: bool):
        super().__init__()
        self.rotation_only = rotation_only
        self.net = mlp(in_dim, [hidden] * (layers - 1), 3 if rotation_only else 6, activation=nn.GELU)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor]:
        """(B, in_dim) -> (tau (B, 3) or None when rotation-only, omega (B, 3) axis-angle)."""
        out = self.net(features)
        if self.rotation_only:
            return None, out
        return out[:, :3], out[:, 3:]


# --------------------------------------------------------------------------------------------------
# Normalisation
# --------------------------------------------------------------------------------------------------


def compute_normalization(
    action: ArrayLike,
    proprio: ArrayLike,
    action_is_pad: ArrayLike | None = None,
    T_base_cam: ArrayLike | None = None,
    object_state: ArrayLike | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Mean and std of actions and proprio, in the format of :meth:`CamVLALite.set_normalization`.

    Args:
        action: (N, 7) or (N, H, 7) actions, in the policy's action frame.
        proprio: (N, P) proprio, in the policy's state frame.
        action_is_pad: (N, H) bool for chunked actions: padded steps are left out.
        T_base_cam: (N, 4, 4) hand-eye labels: adds the geometric head's reference pose, the
            mean translation and the chordal mean rotation (the mean matrix projected onto SO(3)).
        object_state: (N, d) privileged object state (the state policy): adds ``"object"``.

    Returns:
        ``{"action": {"mean": (7,), "std": (7,)}, "proprio": {"mean": (P,), "std": (P,)}}`` and,
        with ``T_base_cam``, ``"hand_eye": {"rotation": (3, 3), "translation": (3,)}``.
    """
    action = np.asarray(action, dtype=np.float64)
    if action_is_pad is not None:
        action = action[~np.asarray(action_is_pad, dtype=bool)]
    action = action.reshape(-1, ACTION_DIM)
    proprio = np.asarray(proprio, dtype=np.float64)
    stats = {
        "action": {"mean": action.mean(0), "std": action.std(0)},
        "proprio": {"mean": proprio.mean(0), "std": proprio.std(0)},
    }
    if object_state is not None:
        obj = np.asarray(object_state, dtype=np.float64)
        stats["object"] = {"mean": obj.mean(0), "std": obj.std(0)}
    if T_base_cam is not None:
        T = np.asarray(T_base_cam, dtype=np.float64).reshape(-1, 4, 4)
        u, _, vt = np.linalg.svd(T[:, :3, :3].mean(0))
        rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
        stats["hand_eye"] = {"rotation": rotation, "translation": T[:, :3, 3].mean(0)}
    return stats


# --------------------------------------------------------------------------------------------------
# Policy
# --------------------------------------------------------------------------------------------------


class CamVLALite(nn.Module):
    """CamVLA-lite policy (see the module docstring for the architecture and the API).

    Args:
        config: the options; a preset such as ``PolicyConfig.camvla()``.
        text_encoder: replaces all-MiniLM-L6-v2 for ``language="minilm"`` (``texts -> (N, 384)``).
        instruction_cache: instruction -> (384,) embeddings already computed (checkpoints).

    Attributes:
        instruction: the instruction :meth:`select_action` conditions on (set by :meth:`reset`).
    """

    def __init__(
        self,
        config: PolicyConfig,
        text_encoder: TextEncoder | None = None,
        instruction_cache: dict[str, torch.Tensor] | None = None,
    ):
        super().__init__()
        if not isinstance(config, PolicyConfig):
            raise TypeError(f"config must be a PolicyConfig, got {type(config).__name__}")
        self.config = config
        c = config
        self.encoder: nn.Module | None = None
        if c.aux_object > 0 and c.object_dim < 1:
            raise ValueError(
                f"PolicyConfig.aux_object={c.aux_object} regresses the object state from the image: it needs "
                "object_dim >= 1 (the length of the data's object state: DemoDataset(..., object_state=True)."
                f"object_dim), got {c.object_dim}; aux_object=0 trains with the paper's losses only"
            )
        self.pool: nn.Module | None = None
        if c.observation == "image":
            self.encoder = build_image_encoder(c.encoder, c.encoder_channels, c.coord_conv)
            channels = self.encoder.out_channels
            self.pool = (
                SpatialSoftmax(channels, c.num_keypoints, c.keypoint_temperature, c.learn_temperature)
                if c.pool == "spatial_softmax"
                else MeanPool(channels)
            )
            observation_dim = self.pool.out_dim
        else:  # the privileged state bound: normalised object state in place of the image features
            if c.object_rotation == "matrix" and not c.object_quat_slots:
                raise ValueError(
                    "PolicyConfig.object_rotation='matrix' needs object_quat_slots (where obs['object'] holds "
                    "quaternions: the env's object_slices named *_quat), got ()"
                )
            # "matrix": each quaternion's 4 values become its rotation matrix's first two columns (6)
            observation_dim = c.object_dim + (2 * len(c.object_quat_slots) if c.object_rotation == "matrix" else 0)
        self.language = InstructionEmbedding(
            c.language, c.language_dim, c.instructions, text_encoder, instruction_cache
        )
        fused_dim = c.hidden[-1]
        trunk_in = observation_dim + c.language_dim + c.proprio_dim + (3 if c.proprio_rotation == "matrix" else 0)
        self.trunk = mlp(trunk_in, c.hidden[:-1], fused_dim, final_activation=True)
        if c.action_head == "mse":
            self.action_head: nn.Module = MSEActionHead(fused_dim, c.chunk, c.head_hidden)
        else:
            self.action_head = FlowActionHead(fused_dim, c.chunk, c.head_hidden, c.flow_steps)
        geo_in = self.encoder.out_channels if c.geo_features == "encoder" and self.encoder else fused_dim
        self.geometric_head = (
            GeometricHead(geo_in, c.geo_hidden, c.geo_layers, c.geo_rotation_only) if c.geometric_head else None
        )
        # Buffers, so they follow .to(device) and live in the state dict (checkpoints round-trip).
        self.register_buffer("action_mean", torch.zeros(ACTION_DIM))
        self.register_buffer("action_std", torch.ones(ACTION_DIM))
        self.register_buffer("proprio_mean", torch.zeros(c.proprio_dim))
        self.register_buffer("proprio_std", torch.ones(c.proprio_dim))
        if self.reads_object_state:
            self.register_buffer("object_mean", torch.zeros(c.object_dim))
            self.register_buffer("object_std", torch.ones(c.object_dim))
        # Auxiliary supervision (beyond the paper): the normalised object state regressed from the
        # pooled image features alone, so that the image pathway must localise the objects.
        self.object_head = mlp(observation_dim, [256], c.object_dim) if c.aux_object > 0 else None
        # With geo_reference="mean" the geometric head predicts T_base_cam relative to this
        # reference pose (the training labels' mean, set with the normalisation): R = R_ref exp(omega),
        # tau = t_ref + d_tau, keeping residual angles away from 180 deg where axis-angle folds.
        # "identity" (default, the paper's) leaves it at identity / zero.
        self.register_buffer("hand_eye_rotation", torch.eye(3))
        self.register_buffer("hand_eye_translation", torch.zeros(3))
        self.instruction: str | None = None
        self._queue: collections.deque[np.ndarray] = collections.deque()
        self._last_pass: dict[str, Any] | None = None
        self._episode_pass: dict[str, Any] | None = None  # hand_eye_refresh="episode": the first pass
        self._chunk_features: np.ndarray | None = None  # the fused features of the queued chunk

    # ------------------------------------------------------------------------------------------
    # Normalisation
    # ------------------------------------------------------------------------------------------
    def set_normalization(self, stats: Mapping[str, Mapping[str, ArrayLike]]) -> None:
        """Set action and proprio mean/std (e.g. from :func:`compute_normalization`).

        Args:
            stats: ``{"action": {"mean": (7,), "std": (7,)}, "proprio": {"mean": (P,), "std": (P,)}}``;
                stds are floored at ``MIN_STD``.

        Raises:
            ValueError: on missing keys, wrong shapes, or non-finite values.
        """
        values = {}
        for key, dim in self._normalized_inputs():
            if key not in stats or "mean" not in stats[key] or "std" not in stats[key]:
                raise ValueError(f"normalisation stats need stats[{key!r}]['mean'] and ['std'], got {dict(stats)}")
            for part in ("mean", "std"):
                value = torch.as_tensor(np.asarray(stats[key][part], dtype=np.float32))
                if value.shape != (dim,) or not torch.isfinite(value).all():
                    raise ValueError(f"stats[{key!r}][{part!r}] must be {dim} finite numbers, got {value.tolist()}")
                values[f"{key}_{part}"] = value.clamp(min=MIN_STD) if part == "std" else value
        if "hand_eye" in stats and self.config.geo_reference == "mean":  # "identity": the paper's output
            he = stats["hand_eye"]
            R = geometry_check_rotation(np.asarray(he["rotation"], dtype=np.float64), "stats['hand_eye']['rotation']")
            t = np.asarray(he["translation"], dtype=np.float64)
            if t.shape != (3,) or not np.all(np.isfinite(t)):
                raise ValueError(f"stats['hand_eye']['translation'] must be 3 finite numbers, got {t.tolist()}")
            values["hand_eye_rotation"] = torch.as_tensor(R, dtype=torch.float32)
            values["hand_eye_translation"] = torch.as_tensor(t, dtype=torch.float32)
        for name, value in values.items():  # all checked first: a bad proprio entry leaves the action stats alone
            getattr(self, name).copy_(value)

    @property
    def reads_object_state(self) -> bool:
        """Whether training batches need ``object``: the state policy's input or the auxiliary target."""
        return self.config.observation == "state" or self.config.aux_object > 0

    def _normalized_inputs(self) -> list[tuple[str, int]]:
        """(key, width) of every normalised quantity: action, proprio and, for the state policy or
        the auxiliary object loss, object."""
        keys = [("action", ACTION_DIM), ("proprio", self.config.proprio_dim)]
        return keys + [("object", self.config.object_dim)] if self.reads_object_state else keys

    def normalization(self) -> dict[str, dict[str, np.ndarray]]:
        """The current stats, in :meth:`set_normalization`'s format."""
        stats = {
            key: {part: getattr(self, f"{key}_{part}").detach().cpu().numpy().copy() for part in ("mean", "std")}
            for key, _ in self._normalized_inputs()
        }
        stats["hand_eye"] = {
            "rotation": self.hand_eye_rotation.detach().cpu().double().numpy().copy(),
            "translation": self.hand_eye_translation.detach().cpu().double().numpy().copy(),
        }
        return stats

    # ------------------------------------------------------------------------------------------
    # Network
    # ------------------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return self.action_mean.device

    def _prepare_images(self, image: torch.Tensor, augment: bool) -> torch.Tensor:
        """uint8 (B, 3, H, W) -> float (B, 3, S, S): resized, [shifted], roughly zero-mean."""
        if image.dtype != torch.uint8 or image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"image must be uint8 (B, 3, H, W), got {image.dtype} {tuple(image.shape)}")
        x = image.to(self.device).float().div_(255.0)
        size = self.config.image_size
        if x.shape[-2:] != (size, size):
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        if augment:
            x = random_shift(x, self.config.crop)
        return (x - 0.5) / 0.25

    def _instructions(self, batch: Mapping[str, Any], b: int) -> list[str]:
        instruction = batch.get("instruction")
        if isinstance(instruction, str):
            return [instruction] * b
        if instruction is None or len(instruction) != b:
            raise ValueError(f"batch['instruction'] must be a string or {b} strings, got {instruction!r}")
        return list(instruction)

    def _object_state(self, batch: Mapping[str, Any], b: int) -> torch.Tensor:
        if "object" not in batch:
            raise KeyError("batch has no 'object' (the task's object state): the state policy and aux_object need it")
        obj = torch.as_tensor(batch["object"], dtype=torch.float32).to(self.device)
        if obj.shape != (b, self.config.object_dim):
            raise ValueError(f"object must be (B, {self.config.object_dim}) = ({b}, ...), got {tuple(obj.shape)}")
        return obj

    def _object_features(self, batch: Mapping[str, Any], b: int) -> torch.Tensor:
        """The normalised object state (the auxiliary loss's target, and the state policy's input
        unless ``object_rotation="matrix"``, see :meth:`_object_input`)."""
        return (self._object_state(batch, b) - self.object_mean) / self.object_std

    def _object_input(self, batch: Mapping[str, Any], b: int) -> torch.Tensor:
        """The state policy's object features: normalised, each quaternion (x, y, z, w at
        ``object_quat_slots``) replaced by its rotation matrix's first two columns for
        ``object_rotation="matrix"``."""
        obj = self._object_state(batch, b)
        features = (obj - self.object_mean) / self.object_std
        if self.config.object_rotation == "quat":
            return features
        parts, end = [], 0
        for start in sorted(self.config.object_quat_slots):
            R = quat_wxyz_to_matrix_torch(obj[:, [start + 3, start, start + 1, start + 2]])
            parts += [features[:, end:start], R[:, :, 0], R[:, :, 1]]
            end = start + 4
        return torch.cat([*parts, features[:, end:]], dim=-1)

    def _proprio_features(self, proprio: torch.Tensor) -> torch.Tensor:
        """(B, P) proprio -> the trunk's proprio features: normalised, the hand's axis-angle (3:6)
        replaced by its rotation matrix's first two columns for ``proprio_rotation="matrix"``."""
        features = (proprio - self.proprio_mean) / self.proprio_std
        if self.config.proprio_rotation == "axis_angle":
            return features
        R = axis_angle_to_matrix_torch(proprio[:, 3:6])
        return torch.cat([features[:, :3], R[:, :, 0], R[:, :, 1], features[:, 6:]], dim=-1)

    def _network(self, batch: Mapping[str, Any], augment: bool) -> dict[str, torch.Tensor | None]:
        """One forward pass: normalised chunk, hand-eye, and the features that produced them.

        Returns:
            ``fused`` (B, D) trunk features and ``tau`` (B, 3) / ``omega`` (B, 3) (None without a
            geometric head; ``tau`` None when rotation-only).
        """
        proprio = torch.as_tensor(batch["proprio"], dtype=torch.float32).to(self.device)
        b = proprio.shape[0]
        image = torch.as_tensor(batch["image"]) if self.encoder is not None else None
        if proprio.shape != (b, self.config.proprio_dim):
            raise ValueError(f"proprio must be (B, {self.config.proprio_dim}) = ({b}, ...), got {tuple(proprio.shape)}")
        fmap = None
        if self.encoder is not None:
            fmap = self.encoder(self._prepare_images(image, augment))
            observation = self.pool(fmap)
        else:
            observation = self._object_input(batch, b)
        fused = self.trunk(
            torch.cat(
                [
                    observation,
                    self.language(self._instructions(batch, b)),
                    self._proprio_features(proprio),
                ],
                dim=-1,
            )
        )
        tau = omega = None
        if self.geometric_head is not None:
            geo_in = fmap.mean(dim=(2, 3)) if self.config.geo_features == "encoder" else fused
            tau, omega = self.geometric_head(geo_in.detach() if self.config.geo_detach else geo_in)
            if tau is not None:
                tau = tau.float() + self.hand_eye_translation
        # float32 out of the network whatever autocast computed it in: the losses and Rodrigues need it
        fused = fused.float()
        tau = None if tau is None else tau.float()
        omega = None if omega is None else omega.float()
        object_pred = None
        if self.object_head is not None:
            object_pred = self.object_head(observation).float()
        # omega: the residual rotation about the reference, R_base_cam = R_ref exp(omega)
        return {"fused": fused, "tau": tau, "omega": omega, "object": object_pred}

    def _absolute_rotation(self, omega_residual: torch.Tensor) -> torch.Tensor:
        """``R_ref exp(omega)`` in omega's dtype (just ``exp(omega)`` with the identity reference)."""
        R = axis_angle_to_matrix_torch(omega_residual)
        if self.config.geo_reference == "identity":
            return R
        return self.hand_eye_rotation.to(omega_residual.dtype) @ R

    def compute_losses(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """Loss terms and errors as tensors (``loss``, ``loss_act`` and, with a geometric head,
        ``loss_ext``, ``rot_err_deg``, ``trans_err_cm``); :meth:`forward` reports them as floats.

        Args:
            batch: a collated :class:`camvla_suite.data.dataset.DemoDataset` batch: ``image``
                (B, 3, H, W) uint8, ``proprio`` (B, P), ``action`` (B, H, 7), ``action_is_pad``
                (B, H), ``instruction``; with a geometric head also ``tau`` (B, 3), ``omega``
                (B, 3) and optionally ``T_base_cam`` (B, 4, 4) (the rotation error's reference).
        """
        out = self._network(batch, augment=self.training)
        action = torch.as_tensor(batch["action"], dtype=torch.float32).to(self.device)
        b, h = action.shape[0], self.config.chunk
        if action.shape != (b, h, ACTION_DIM):
            raise ValueError(f"action must be (B, {h}, 7) (chunk={h}), got {tuple(action.shape)}")
        pad = batch.get("action_is_pad")
        valid = torch.ones(b, h, dtype=torch.bool) if pad is None else ~torch.as_tensor(pad, dtype=torch.bool)
        target = (action - self.action_mean) / self.action_std
        terms = {"loss_act": self.action_head.loss(out["fused"], target, valid.to(self.device))}
        terms["loss"] = terms["loss_act"]
        if self.geometric_head is not None:
            terms.update(self._hand_eye_terms(out["tau"], out["omega"], batch))
            terms["loss"] = terms["loss_act"] + self.config.lambda_ext * terms["loss_ext"]
        if out["object"] is not None:
            target = self._object_features(batch, b)
            terms["loss_obj"] = ((out["object"] - target) ** 2).mean()
            terms["loss"] = terms["loss"] + self.config.aux_object * terms["loss_obj"]
        return terms

    def _hand_eye_terms(
        self, tau: torch.Tensor | None, omega: torch.Tensor, batch: Mapping[str, Any]
    ) -> dict[str, torch.Tensor]:
        """``loss_ext`` and the (detached) rotation and translation errors."""
        for key in ("omega",) if tau is None else ("tau", "omega"):
            if key not in batch:
                raise KeyError(f"batch has no {key!r}: the geometric head needs hand-eye labels (tau, omega)")
        omega_gt = torch.as_tensor(batch["omega"], dtype=torch.float32).to(self.device)
        if "T_base_cam" in batch:
            R_gt = torch.as_tensor(batch["T_base_cam"], dtype=torch.float32).to(self.device)[:, :3, :3]
        else:
            R_gt = axis_angle_to_matrix_torch(omega_gt)
        R_pred = self._absolute_rotation(omega)
        if self.config.geo_rot_loss == "axis_angle":
            # the paper's |omega - omega*|^2, on the residual about the reference (identity: the paper's)
            if self.config.geo_reference == "identity":
                omega_target = omega_gt
            else:
                omega_target = matrix_to_axis_angle_torch(self.hand_eye_rotation.transpose(0, 1) @ R_gt)
            rot_term = ((omega - omega_target) ** 2).sum(-1)
        else:
            rot_term = ((R_pred - R_gt) ** 2).sum(dim=(-2, -1))
        terms = {"rot_err_deg": torch.rad2deg(rotation_angle_torch(R_pred.transpose(-1, -2) @ R_gt)).mean().detach()}
        if tau is not None:
            tau_gt = torch.as_tensor(batch["tau"], dtype=torch.float32).to(self.device)
            rot_term = rot_term + ((tau - tau_gt) ** 2).sum(-1)
            terms["trans_err_cm"] = (100.0 * (tau - tau_gt).norm(dim=-1)).mean().detach()
        terms["loss_ext"] = rot_term.mean()
        return terms

    def forward(self, batch: Mapping[str, Any], prefix: str | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """Training/validation loss of a batch (lerobot style).

        Args:
            batch: see :meth:`compute_losses`.
            prefix: metric namespace; None: ``"train"`` in training mode, ``"valid"`` otherwise.

        Returns:
            ``(loss, metrics)``: the scalar ``L_act + lambda * L_ext`` to back-propagate, and floats
            ``{prefix}/loss``, ``/loss_act``, ``/loss_ext``, ``/rot_err_deg``, ``/trans_err_cm``
            (the last three only with a geometric head; no translation when rotation-only).
        """
        terms = self.compute_losses(batch)
        prefix = prefix if prefix is not None else ("train" if self.training else "valid")
        return terms["loss"], {f"{prefix}/{k}": float(v.detach()) for k, v in terms.items()}

    @torch.no_grad()
    def predict(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """Inference on a batch (no augmentation in any mode, no gradients).

        Args:
            batch: ``image`` (B, 3, H, W) uint8, ``proprio`` (B, P), ``instruction``.

        Returns:
            ``action`` (B, H, 7) in ``config.action_frame`` (de-normalised), ``features`` (B, D) the
            trunk's fused features the chunk was decoded from, and with a geometric
            head ``omega`` (B, 3), ``R_base_cam`` (B, 3, 3) float64, ``tau`` (B, 3) unless rotation-only.
        """
        out = self._network(batch, augment=False)
        result = {
            "action": self.action_head.sample(out["fused"]) * self.action_std + self.action_mean,
            "features": out["fused"],
        }
        if out["omega"] is not None:
            # float64 Rodrigues: orthonormal to ~1e-16, whatever the network's precision.
            result["R_base_cam"] = self._absolute_rotation(out["omega"].double())
            result["omega"] = matrix_to_axis_angle_torch(result["R_base_cam"]).float()
            if out["tau"] is not None:
                result["tau"] = out["tau"]
        return result

    # ------------------------------------------------------------------------------------------
    # Acting in an env
    # ------------------------------------------------------------------------------------------
    def reset(self, instruction: str | None = None) -> None:
        """Start an episode: clear the action queue and the cached pass; optionally set the instruction."""
        self._queue.clear()
        self._last_pass = None
        self._episode_pass = None
        self._chunk_features = None
        if instruction is not None:
            if not isinstance(instruction, str) or not instruction:
                raise ValueError(f"instruction must be a non-empty string, got {instruction!r}")
            self.instruction = instruction

    def _observation(self, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The inputs this policy reads from an env observation, checked: proprio, and the image
        (or, for the state policy, the object state)."""
        needed = ("object", "proprio") if self.encoder is None else ("image", "proprio")
        missing = [k for k in needed if k not in obs]
        if missing:
            raise KeyError(f"obs needs {list(needed)}, got keys {sorted(obs)} (missing {missing})")
        out = {"proprio": np.asarray(obs["proprio"], dtype=np.float32)}
        if out["proprio"].shape != (self.config.proprio_dim,):
            raise ValueError(f"obs['proprio'] must be ({self.config.proprio_dim},), got {out['proprio'].shape}")
        if self.encoder is None:
            out["object"] = np.asarray(obs["object"], dtype=np.float32)
            if out["object"].shape != (self.config.object_dim,):
                raise ValueError(f"obs['object'] must be ({self.config.object_dim},), got {out['object'].shape}")
        else:
            out["image"] = np.asarray(obs["image"])
            if out["image"].dtype != np.uint8 or out["image"].ndim != 3 or out["image"].shape[2] != 3:
                raise ValueError(f"obs['image'] must be uint8 (H, W, 3), got {out['image'].dtype} {out['image'].shape}")
        return out

    def _batch_of_one(self, inputs: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """A batch of one from :meth:`_observation`'s inputs and the current instruction."""
        if self.instruction is None:
            raise RuntimeError("no instruction: call reset(instruction=...) or set policy.instruction first")
        batch: dict[str, Any] = {k: torch.from_numpy(v)[None] for k, v in inputs.items() if k != "image"}
        if "image" in inputs:
            batch["image"] = torch.from_numpy(np.ascontiguousarray(inputs["image"].transpose(2, 0, 1)))[None]
        return {**batch, "instruction": [self.instruction]}

    @torch.no_grad()
    def predict_object_state(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The auxiliary head's estimate (``policy.aux_object``) of the task's object state, in
        robosuite's ``object-state`` layout, from an env observation: float64 (object_dim,).

        A diagnostic of what the image features know (``experiments/failure_modes.py`` compares it
        with the simulator along closed-loop episodes); the actions do not read it, and calling it
        changes nothing of the policy's state.

        Raises:
            RuntimeError: the policy has no auxiliary object head.
        """
        self._require_object_head()  # before the observation's checks: the head is what is missing
        return self.predict_object(self._batch_of_one(self._observation(obs)))[0].double().cpu().numpy()

    def _require_object_head(self) -> None:
        if self.object_head is None:
            raise RuntimeError(f"the policy has no auxiliary object head (config.aux_object={self.config.aux_object})")

    @torch.no_grad()
    def predict_object(self, batch: Mapping[str, Any]) -> torch.Tensor:
        """The auxiliary head's de-normalised object-state estimate for a batch (as :meth:`predict`
        takes it, no augmentation): (B, object_dim) float32.

        Raises:
            RuntimeError: the policy has no auxiliary object head.
        """
        self._require_object_head()
        return self._network(batch, augment=False)["object"] * self.object_std + self.object_mean

    def _pass_for(self, obs: Mapping[str, Any], new_chunk: bool = False) -> dict[str, Any]:
        """The network's outputs for ``obs``: the cached pass if it was run on this very
        observation (same image and proprio bytes, same instruction), else a new pass, cached.

        Args:
            obs: the env observation.
            new_chunk: the caller queues the chunk: a cached pass whose chunk was already queued
                is not reused (an env that returns the same observation twice still gets a new
                inference every k steps, which matters for the sampling flow head).
        """
        inputs = self._observation(obs)
        last = self._last_pass
        if (
            last is not None
            and not (new_chunk and last["queued"])
            and last["instruction"] == self.instruction
            and all(np.array_equal(last["inputs"][k], v) for k, v in inputs.items())
        ):
            return last
        out = self.predict(self._batch_of_one(inputs))
        # Copies: an env may reuse its observation buffers in place.
        self._last_pass = {
            "inputs": {k: v.copy() for k, v in inputs.items()},
            "instruction": self.instruction,
            "queued": False,
            "action": out["action"][0].cpu().numpy().astype(np.float32),
            "features": out["features"][0].cpu().numpy().astype(np.float32),
            "R_base_cam": out["R_base_cam"][0].cpu().numpy() if "R_base_cam" in out else None,
            "tau": out["tau"][0].double().cpu().numpy() if "tau" in out else None,
        }
        return self._last_pass

    def select_action(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The next action for a single env observation.

        Runs the network when the queue is empty (every ``n_action_steps`` calls) and queues the
        first ``n_action_steps`` actions of the chunk; returns queued actions in between.

        Args:
            obs: ``obs["image"]`` (H, W, 3) uint8 top-down, ``obs["proprio"]`` (P,) in ``config.state_frame``.

        Returns:
            (7,) float32 action ``[dp, dr, g]`` in ``config.action_frame`` (for the CamVLA variants
            the camera frame: wrap the env in :class:`wrappers.CameraCentricAction`).
        """
        if not self._queue:
            last = self._pass_for(obs, new_chunk=True)
            last["queued"] = True
            self._chunk_features = last["features"]  # kept: a hand-eye pass may replace _last_pass
            self._queue.extend(last["action"][: self.config.n_action_steps])
        return self._queue.popleft().copy()

    def reads_next_image(self) -> bool:
        """Whether the next :meth:`select_action` or hand-eye call may run the network on a new
        observation (and so read its image): when the queued chunk is spent, or on every step for
        ``hand_eye_refresh="step"``. False for the state policy, which reads no image.

        A rollout may skip rendering the next frame when this is False
        (:meth:`camvla_suite.RobosuiteAdapter.reuse_images_next_step`): the actions are the same.
        """
        if self.encoder is None:
            return False
        return not self._queue or self.config.hand_eye_refresh == "step"

    def chunk_context(self) -> tuple[np.ndarray, int]:
        """Where :meth:`select_action` is in the current chunk: the fused features (D,) of the pass
        that produced the chunk and the index (0 .. n_action_steps-1) of the action it last returned.

        A residual policy (:mod:`policies.residual`) reads these instead of running the network
        again every step.

        Raises:
            RuntimeError: no action was selected since :meth:`reset`.
        """
        if self._chunk_features is None:
            raise RuntimeError("chunk_context() needs a select_action() call first (since reset())")
        return self._chunk_features.copy(), self.config.n_action_steps - len(self._queue) - 1

    def predict_hand_eye(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Predicted ``R_base_cam`` (3, 3) float64 for :class:`wrappers.PredictedHandEye`.

        The rotation of the pass that produced the current chunk when ``obs`` is that pass's
        observation, and (``hand_eye_refresh="chunk"``) for the rest of the chunk too; otherwise,
        or before any pass this episode, the network runs on ``obs`` (see the module docstring).

        Raises:
            RuntimeError: the policy has no geometric head.
        """
        if self.geometric_head is None:
            raise RuntimeError(f"variant {self.config.variant!r} has no geometric head (config.geometric_head=False)")
        return self._hand_eye_pass(obs)["R_base_cam"].copy()

    def _hand_eye_pass(self, obs: Mapping[str, Any]) -> dict[str, Any]:
        """The pass whose hand-eye applies to ``obs`` under ``config.hand_eye_refresh``."""
        refresh = self.config.hand_eye_refresh
        if refresh == "episode":  # the episode's first pass, kept: a static camera does not move
            if self._episode_pass is None:
                self._episode_pass = self._last_pass if self._last_pass is not None else self._pass_for(obs)
            return self._episode_pass
        if self._last_pass is not None and refresh == "chunk":
            return self._last_pass
        return self._pass_for(obs)

    def predict_T_base_cam(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Predicted hand-eye ``T_base_cam`` (4, 4) float64, from the same pass as
        :meth:`predict_hand_eye`; its translation is NaN for a rotation-only head (the evaluation
        reports translation errors from it).

        Raises:
            RuntimeError: the policy has no geometric head.
        """
        if self.geometric_head is None:
            raise RuntimeError(f"variant {self.config.variant!r} has no geometric head (config.geometric_head=False)")
        chosen = self._hand_eye_pass(obs)
        T = np.eye(4)
        T[:3, :3] = chosen["R_base_cam"]
        tau = chosen["tau"]
        T[:3, 3] = tau if tau is not None else np.nan
        return T

    # ------------------------------------------------------------------------------------------
    # Sizes
    # ------------------------------------------------------------------------------------------
    def parameter_counts(self) -> dict[str, int]:
        """Parameters per component and in total (the frozen sentence encoder is not part of the
        policy: only its cached outputs are)."""
        parts = {
            "encoder": self.encoder,
            "pool": self.pool,
            "language": self.language,
            "trunk": self.trunk,
            "action_head": self.action_head,
            "geometric_head": self.geometric_head,
            "object_head": self.object_head,
        }
        counts = {k: sum(p.numel() for p in m.parameters()) if m is not None else 0 for k, m in parts.items()}
        counts["total"] = sum(p.numel() for p in self.parameters())
        return counts

    def geometric_head_fraction(self) -> float:
        """Share of the policy's parameters in the geometric head (the paper reports 0.19% on a
        3B-parameter VLA; on a network this small the 1024-wide head dominates)."""
        counts = self.parameter_counts()
        return counts["geometric_head"] / counts["total"]

    # ------------------------------------------------------------------------------------------
    # Checkpoints
    # ------------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write config, weights, normalisation and the instruction cache, atomically.

        A temporary file in the same folder is written, flushed to disk and renamed over ``path``,
        so a crash leaves either the old checkpoint or the new one, never half a file.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        checkpoint = {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
            "instruction_cache": self.language.cache_state(),
        }
        atomic_torch_save(checkpoint, path)
        return path

    @classmethod
    def load(
        cls, path: str | os.PathLike, map_location: str | torch.device = "cpu", text_encoder: TextEncoder | None = None
    ) -> CamVLALite:
        """A policy from :meth:`save`; needs the sentence encoder only for instructions it has not cached.

        Raises:
            ValueError: the file is not a CamVLA-lite checkpoint.
        """
        checkpoint = torch.load(Path(path), map_location=map_location, weights_only=True)
        if not isinstance(checkpoint, dict) or checkpoint.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a CamVLA-lite checkpoint (format {CHECKPOINT_FORMAT!r})")
        config = dict(checkpoint["config"])
        state = checkpoint["state_dict"]
        if "keypoint_temperature" not in config:  # saved before the option: the fixed temperature 1 it had
            config.update(keypoint_temperature=1.0, learn_temperature=False)
        if "geo_reference" not in config and "hand_eye_rotation" in state:
            # saved while the reference pose was always on (before geo_reference existed)
            identity = torch.equal(state["hand_eye_rotation"], torch.eye(3)) and not state["hand_eye_translation"].any()
            config["geo_reference"] = "identity" if identity else "mean"
        policy = cls(
            PolicyConfig.from_saved(config),
            text_encoder=text_encoder,
            instruction_cache=InstructionEmbedding.cache_from_state(checkpoint["instruction_cache"]),
        )
        state = dict(checkpoint["state_dict"])
        for name in ("hand_eye_rotation", "hand_eye_translation"):  # saved before the reference existed
            state.setdefault(name, getattr(policy, name).detach().clone())
        policy.load_state_dict(state)
        return policy.to(map_location)
