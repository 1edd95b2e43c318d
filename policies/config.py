"""Configuration of CamVLA-lite: one dataclass, validated on construction, with the paper's variants.

The five variants of DESIGN.md's table (paper Table 5 and the baseline of Table 1):

==============  ===========  ============  ======================  ===============
preset          state_frame  action_frame  hand_eye at execution   geometric head
==============  ===========  ============  ======================  ===============
baseline        base         base          none                    no
camvla          base         camera        predicted               yes
camvla_dagger   base         camera        ground_truth            yes
camvla_star     camera       camera        predicted               yes
camvla_ddagger  camera       camera        ground_truth            yes
==============  ===========  ============  ======================  ===============

A sixth preset, ``state``, is the privileged upper bound of the BC tables: no image at all, the
proprio plus the task's object state (``obs["object"]``: object poses, as robosuite's
``object-state``), base-frame actions. It tells how well the demos can be imitated at all, so that
a gap to it is the image pathway's.

The ground-truth variants keep the geometric head: it is trained either way (its loss shapes the
encoder), and only the source of the execution rotation differs, so a dagger policy and a camvla
policy with the same seed are the same network evaluated two ways.

Example:
    >>> cfg = PolicyConfig.camvla(image_size=64)
    >>> cfg.action_frame, cfg.hand_eye, cfg.geometric_head
    ('camera', 'predicted', True)
    >>> PolicyConfig.from_dict(cfg.to_dict()) == cfg
    True
    >>> PolicyConfig(action_frame="camera", hand_eye="none")
    Traceback (most recent call last):
    ...
    ValueError: PolicyConfig.hand_eye='none' needs action_frame='base' ... got action_frame='camera'
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from wrappers.hand_eye import HAND_EYE_SOURCES as SOURCES

FRAMES = ("base", "camera")
OBSERVATIONS = ("image", "state")
HAND_EYE_SOURCES = tuple(s for s in SOURCES if s != "noisy")  # a trained policy's own (noise is an evaluation)
GEO_FEATURES = ("encoder", "fused")
GEO_ROT_LOSSES = ("axis_angle", "chordal")
GEO_REFERENCES = ("identity", "mean")
ENCODERS = ("small_conv", "resnet18")
POOLS = ("spatial_softmax", "mean")
LANGUAGES = ("minilm", "learned")
ACTION_HEADS = ("mse", "flow")
HAND_EYE_REFRESH = ("chunk", "step", "episode")
PROPRIO_ROTATIONS = ("axis_angle", "matrix")
OBJECT_ROTATIONS = ("quat", "matrix")

#: Keyword arguments of the five variants; everything else takes the dataclass defaults.
PRESETS: dict[str, dict[str, Any]] = {
    "baseline": {"action_frame": "base", "state_frame": "base", "hand_eye": "none", "geometric_head": False},
    "camvla": {"action_frame": "camera", "state_frame": "base", "hand_eye": "predicted", "geometric_head": True},
    "camvla_dagger": {
        "action_frame": "camera",
        "state_frame": "base",
        "hand_eye": "ground_truth",
        "geometric_head": True,
    },
    "camvla_star": {"action_frame": "camera", "state_frame": "camera", "hand_eye": "predicted", "geometric_head": True},
    "camvla_ddagger": {
        "action_frame": "camera",
        "state_frame": "camera",
        "hand_eye": "ground_truth",
        "geometric_head": True,
    },
    "state": {
        "observation": "state",
        "action_frame": "base",
        "state_frame": "base",
        "hand_eye": "none",
        "geometric_head": False,
        "aux_object": 0.0,  # no image to regress the object state from
    },
}

#: Variants that are another variant's network executed with the ground-truth rotation: they
#: evaluate that variant's weights (bc.py ``weights=<run>``; the ablations' ``${trained_run:...}``).
TRAINED_AS: dict[str, str] = {"camvla_dagger": "camvla", "camvla_ddagger": "camvla_star"}

#: Values of fields added after some runs were saved: what a saved config without the field was
#: trained with (:meth:`PolicyConfig.from_saved`), where it differs from today's default.
SAVED_BEFORE_FIELD: dict[str, Any] = {"aux_object": 0.0, "geo_rot_loss": "axis_angle", "proprio_rotation": "axis_angle"}

_TUPLE_FIELDS = ("encoder_channels", "hidden", "head_hidden", "instructions", "object_quat_slots")

#: Fields that say how a trained network is *executed* (its label, the rotation source composing its
#: camera-frame actions, when the hand-eye is re-predicted, the actions run per chunk), not what it
#: is: weights trained under one value serve every other (:meth:`PolicyConfig.executed_as`).
EXECUTION_FIELDS = ("variant", "hand_eye", "hand_eye_refresh", "n_action_steps")


@dataclass
class PolicyConfig:
    """Every option of :class:`policies.camvla_lite.CamVLALite` (defaults: the ``camvla`` variant, with
    the competent recipe's choices; the command line's defaults are these, experiments/defaults.py).

    What the network is (:meth:`network`) and how it is executed (:data:`EXECUTION_FIELDS`:
    ``variant``, ``hand_eye``, ``hand_eye_refresh``, ``n_action_steps``; :meth:`executed_as`) are kept
    apart: a trained run's weights are evaluated under other execution options with bc.py's
    ``weights=<run>``.

    Raises:
        ValueError: on construction, for any bad value or inconsistent combination; the message
            names the field and the value.
    """

    # --- variant --------------------------------------------------------------------------------
    variant: str = "camvla"  # label for logs and checkpoints (a preset name, or anything for custom runs)
    action_frame: str = "camera"  # frame of the predicted delta actions: "base" or "camera"
    state_frame: str = "base"  # frame of obs["proprio"] the policy is trained on: "base" or "camera"
    hand_eye: str = "predicted"  # rotation that composes camera actions: "predicted", "ground_truth", "none"
    # hand-eye between passes: "episode" keeps the first pass's (static cameras; the first frame shows the
    # arm at its start pose, as every demo does: closed-loop error 4.9 -> 2.2 deg on seen views, success
    # unchanged, McNemar p = 0.63); "chunk" re-predicts every chunk (the paper's; a moving camera needs
    # it); "step" every step
    hand_eye_refresh: str = "episode"
    # --- geometric head (paper section 3.3 and supplement) ---------------------------------------
    geometric_head: bool = True  # regress T_base_cam (tau, omega) from the image; required for "predicted"
    geo_features: str = "encoder"  # head input: mean-pooled image-encoder features, or the "fused" trunk output
    geo_detach: bool = False  # stop L_ext's gradient at the head's input (paper ablation; hurts there)
    geo_rotation_only: bool = False  # predict only omega (3,) instead of tau and omega (6,)
    # rotation term: "chordal" |R - R*|_F^2, or the paper's "axis_angle" |omega - omega*|^2. Our orbit
    # reaches R_base_cam near 180 deg at one end, where axis-angle labels jump (omega and -omega); the
    # chordal loss is continuous there (10.1 vs 16.0 deg on the synthetic set)
    geo_rot_loss: str = "chordal"
    # "identity": predict T_base_cam as is (the paper); "mean": relative to the training labels' mean pose
    # (tried on Lift: 30.5% vs 52.2% success, 12.3 vs 10.8 deg closed-loop error, one run each)
    geo_reference: str = "identity"
    geo_hidden: int = 1024  # hidden width of the head MLP (paper: 1024)
    geo_layers: int = 3  # number of linear layers of the head MLP, GELU between them (paper: 3)
    lambda_ext: float = 0.1  # weight of L_ext in L = L_act + lambda * L_ext (paper: 0.1)
    # --- observation -----------------------------------------------------------------------------
    observation: str = "image"  # "image" (RGB + proprio) or "state" (privileged: proprio + obs["object"], no image)
    object_dim: int = 0  # length of obs["object"] for observation="state" or aux_object > 0 (set from the data)
    # how the state policy sees the object state's quaternions: "quat" as robosuite gives them
    # (normalised), or "matrix": each one's rotation matrix, first two columns (continuous; q and -q
    # are one rotation). NutAssemblySquare's nut-to-hand quaternion sits near 180 deg and changes
    # sign 1,172 times in 100 demos
    object_rotation: str = "quat"
    object_quat_slots: tuple[int, ...] = ()  # where each x, y, z, w quaternion starts in obs["object"] (from the env)
    # weight of an auxiliary loss regressing the object state from the image features (beyond the paper;
    # training only: 72 -> 95% seen for the baseline on Lift, docs/competence.md); 0 = the paper's losses
    aux_object: float = 1.0
    # --- image ---------------------------------------------------------------------------------
    encoder: str = "small_conv"  # image encoder: "small_conv" (fast on CPU) or "resnet18" (random init)
    encoder_channels: tuple[int, ...] = (32, 64, 64, 128)  # small_conv widths; the first two convs stride 2
    coord_conv: bool = True  # append pixel-coordinate channels so pooled features can tell where things are
    pool: str = "spatial_softmax"  # image features for the trunk: "spatial_softmax" keypoints or "mean"
    num_keypoints: int = 32  # spatial-softmax keypoints (the trunk gets 2 per keypoint)
    keypoint_temperature: float = 0.1  # spatial-softmax temperature (initial value if learned); see SpatialSoftmax
    learn_temperature: bool = True  # learn log(temperature)
    image_size: int = 84  # images are resized (bilinear, antialiased) to image_size x image_size
    crop: int = 4  # random-shift augmentation in training: replicate-pad by `crop` px, crop back; 0 = off
    # --- language and state --------------------------------------------------------------------
    language: str = "minilm"  # "minilm" (frozen all-MiniLM-L6-v2, cached) or "learned" (one vector per instruction)
    language_dim: int = 64  # width of the language features entering the trunk
    instructions: tuple[str, ...] = ()  # instructions known at construction ("learned": the whole vocabulary)
    proprio_dim: int = 8  # length of obs["proprio"]: eef position (3), axis-angle (3), gripper qpos
    # how the trunk sees the proprio's hand orientation: "axis_angle" as it comes (normalised), or
    # "matrix": the first two columns of its rotation matrix (continuous). A top-down hand is ~180 deg
    # from the base, where axis-angle folds (omega -> -omega): 850 sign jumps in 100 PickPlaceCan demos
    proprio_rotation: str = "axis_angle"
    # --- trunk and action head -----------------------------------------------------------------
    hidden: tuple[int, ...] = (256, 256)  # widths of the fusion MLP (image + language + proprio)
    action_head: str = "mse"  # "mse" regression of the chunk, or "flow" (pi0-style flow matching)
    head_hidden: tuple[int, ...] = (256,)  # hidden widths of the action head (mse: chunk MLP; flow: velocity net)
    flow_steps: int = 10  # Euler integration steps of the flow head at inference
    chunk: int = 10  # predicted action chunk length H
    n_action_steps: int = 5  # actions of each chunk executed before the next inference (k <= H)

    def __post_init__(self):
        for name in _TUPLE_FIELDS:  # YAML and JSON give lists; tuples keep the config hashable and comparable
            value = getattr(self, name)
            if isinstance(value, str) or not hasattr(value, "__iter__"):
                raise ValueError(f"PolicyConfig.{name} must be a sequence, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        self._validate()

    # ------------------------------------------------------------------------------------------
    def _validate(self) -> None:
        if not isinstance(self.variant, str) or not self.variant:
            raise ValueError(f"PolicyConfig.variant must be a non-empty string, got {self.variant!r}")
        _choice("observation", self.observation, OBSERVATIONS)
        _choice("action_frame", self.action_frame, FRAMES)
        _choice("state_frame", self.state_frame, FRAMES)
        _choice("hand_eye", self.hand_eye, HAND_EYE_SOURCES)
        _choice("hand_eye_refresh", self.hand_eye_refresh, HAND_EYE_REFRESH)
        _choice("geo_features", self.geo_features, GEO_FEATURES)
        _choice("geo_rot_loss", self.geo_rot_loss, GEO_ROT_LOSSES)
        _choice("geo_reference", self.geo_reference, GEO_REFERENCES)
        _choice("encoder", self.encoder, ENCODERS)
        _choice("pool", self.pool, POOLS)
        _choice("language", self.language, LANGUAGES)
        _choice("action_head", self.action_head, ACTION_HEADS)
        _choice("proprio_rotation", self.proprio_rotation, PROPRIO_ROTATIONS)
        _choice("object_rotation", self.object_rotation, OBJECT_ROTATIONS)
        for name in ("geometric_head", "geo_detach", "geo_rotation_only", "coord_conv", "learn_temperature"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"PolicyConfig.{name} must be a bool, got {getattr(self, name)!r}")
        for name, minimum in (
            ("geo_hidden", 1),
            ("geo_layers", 1),
            ("num_keypoints", 1),
            ("image_size", 16),
            ("crop", 0),
            ("language_dim", 1),
            ("proprio_dim", 1),
            ("flow_steps", 1),
            ("object_dim", 0),
            ("chunk", 1),
            ("n_action_steps", 1),
        ):
            _integer(name, getattr(self, name), minimum)
        for name, minimum in (("encoder_channels", 1), ("hidden", 1)):
            values = getattr(self, name)
            if not values:
                raise ValueError(f"PolicyConfig.{name} must not be empty, got {values!r}")
            for v in values:
                _integer(name, v, minimum, whole=values)
        for v in self.head_hidden:
            _integer("head_hidden", v, 1, whole=self.head_hidden)
        if self.encoder == "small_conv" and len(self.encoder_channels) < 2:
            raise ValueError(
                f"PolicyConfig.encoder_channels needs >= 2 layers for small_conv, got {self.encoder_channels}"
            )

        t = self.keypoint_temperature
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
            raise ValueError(f"PolicyConfig.keypoint_temperature must be a finite number > 0, got {t!r}")
        for name in ("lambda_ext", "aux_object"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"PolicyConfig.{name} must be a finite number >= 0, got {value!r}")
        if self.aux_object > 0 and self.observation != "image":
            raise ValueError(
                f"PolicyConfig.aux_object={self.aux_object} regresses the object state from the image: it needs "
                f"observation='image', got {self.observation!r} (set aux_object=0)"
            )  # object_dim comes from the data (the trainer sets it); CamVLALite checks it is set
        if self.object_rotation != "quat" and self.observation != "state":
            raise ValueError(
                f"PolicyConfig.object_rotation={self.object_rotation!r} changes the state policy's input: it needs "
                f"observation='state', got {self.observation!r}"
            )
        for start in self.object_quat_slots:
            _integer("object_quat_slots", start, 0, whole=self.object_quat_slots)
            if self.object_dim and start + 4 > self.object_dim:
                raise ValueError(
                    f"PolicyConfig.object_quat_slots={self.object_quat_slots}: a quaternion at {start} runs past "
                    f"object_dim={self.object_dim}"
                )
        ordered = sorted(self.object_quat_slots)
        if any(b < a + 4 for a, b in zip(ordered, ordered[1:], strict=False)):
            raise ValueError(f"PolicyConfig.object_quat_slots={self.object_quat_slots} overlap (4 values each)")
        if self.crop >= self.image_size // 2:
            raise ValueError(f"PolicyConfig.crop={self.crop} must be < image_size // 2 = {self.image_size // 2}")
        if self.n_action_steps > self.chunk:
            raise ValueError(
                f"PolicyConfig.n_action_steps={self.n_action_steps} must be <= chunk={self.chunk} "
                "(a chunk cannot supply more actions than it holds)"
            )

        if any(not isinstance(s, str) or not s for s in self.instructions):
            raise ValueError(f"PolicyConfig.instructions must be non-empty strings, got {self.instructions!r}")
        if len(set(self.instructions)) != len(self.instructions):
            dup = sorted({s for s in self.instructions if self.instructions.count(s) > 1})
            raise ValueError(f"PolicyConfig.instructions has duplicates: {dup}")
        if self.language == "learned" and not self.instructions:
            raise ValueError(
                "PolicyConfig.instructions=() but language='learned' needs its vocabulary at construction: "
                "pass instructions=(...), e.g. the datasets' instructions"
            )

        # Cross-field rules: the variant must be executable as configured.
        if self.observation == "state":
            if self.object_dim < 1:
                raise ValueError(
                    f"PolicyConfig.observation='state' needs object_dim >= 1 (the length of obs['object']), "
                    f"got object_dim={self.object_dim}"
                )
            if self.geometric_head or self.action_frame != "base" or self.state_frame != "base":
                raise ValueError(
                    "PolicyConfig.observation='state' has no image to predict a camera from: it needs "
                    "geometric_head=False, action_frame='base', state_frame='base', got "
                    f"geometric_head={self.geometric_head}, action_frame={self.action_frame!r}, "
                    f"state_frame={self.state_frame!r}"
                )
        if self.hand_eye == "none" and self.action_frame != "base":
            raise ValueError(
                "PolicyConfig.hand_eye='none' needs action_frame='base' (a camera-frame action must be "
                f"composed with a rotation), got action_frame={self.action_frame!r}"
            )
        if self.action_frame == "base" and self.hand_eye != "none":
            raise ValueError(
                f"PolicyConfig.hand_eye={self.hand_eye!r} with action_frame='base': base-frame actions are "
                "executed as they are; use hand_eye='none' (geometric_head=True still trains the head)"
            )
        if self.hand_eye == "predicted" and not self.geometric_head:
            raise ValueError(
                "PolicyConfig.geometric_head=False but hand_eye='predicted' needs the geometric head to "
                "predict the rotation"
            )

    # ------------------------------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str, **overrides: Any) -> PolicyConfig:
        """One of the five variants (:data:`PRESETS`), with ``overrides`` applied on top.

        Raises:
            ValueError: for an unknown preset name or a bad override.
        """
        if name not in PRESETS:
            raise ValueError(f"unknown PolicyConfig preset {name!r}; choose one of {sorted(PRESETS)}")
        return cls(**{"variant": name, **PRESETS[name], **overrides})

    @classmethod
    def baseline(cls, **overrides: Any) -> PolicyConfig:
        """Base-frame state and actions, no geometric head (the standard policy)."""
        return cls.preset("baseline", **overrides)

    @classmethod
    def camvla(cls, **overrides: Any) -> PolicyConfig:
        """Base-frame state, camera-frame actions, composed with the geometric head's rotation."""
        return cls.preset("camvla", **overrides)

    @classmethod
    def camvla_dagger(cls, **overrides: Any) -> PolicyConfig:
        """CamVLA-dagger: as ``camvla`` but executed with the ground-truth hand-eye."""
        return cls.preset("camvla_dagger", **overrides)

    @classmethod
    def camvla_star(cls, **overrides: Any) -> PolicyConfig:
        """CamVLA-star: camera-frame state and actions, composed with the predicted rotation."""
        return cls.preset("camvla_star", **overrides)

    @classmethod
    def camvla_ddagger(cls, **overrides: Any) -> PolicyConfig:
        """CamVLA-double-dagger: camera-frame state and actions, ground-truth hand-eye."""
        return cls.preset("camvla_ddagger", **overrides)

    # ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists); :meth:`from_dict` inverts it."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PolicyConfig:
        """Config from :meth:`to_dict` output (or a Hydra/YAML mapping).

        Raises:
            ValueError: on unknown keys (named) or bad values.
        """
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown PolicyConfig keys {unknown}; known keys: {sorted(known)}")
        return cls(**dict(data))

    @classmethod
    def from_saved(cls, data: dict[str, Any]) -> PolicyConfig:
        """Config of a saved policy or run: as :meth:`from_dict`, with the fields it predates set to
        what it was trained with (:data:`SAVED_BEFORE_FIELD`) rather than today's defaults."""
        return cls.from_dict({**{k: v for k, v in SAVED_BEFORE_FIELD.items() if k not in data}, **data})

    def replace(self, **changes: Any) -> PolicyConfig:
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)

    def network(self) -> dict[str, Any]:
        """What the network *is* (:meth:`to_dict` without :data:`EXECUTION_FIELDS`): two configs with
        the same network can share weights."""
        return {k: v for k, v in self.to_dict().items() if k not in EXECUTION_FIELDS}

    def executed_as(self, **execution: Any) -> PolicyConfig:
        """The same network executed differently: only :data:`EXECUTION_FIELDS` may change
        (CamVLA-dagger is ``PolicyConfig.camvla().executed_as(variant="camvla_dagger", hand_eye="ground_truth")``).

        Raises:
            ValueError: a field that changes the network, or a bad value.
        """
        network = sorted(set(execution) - set(EXECUTION_FIELDS))
        if network:
            raise ValueError(f"executed_as() changes only {EXECUTION_FIELDS}; {network} change the network")
        return self.replace(**execution)


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"PolicyConfig.{name} must be one of {choices}, got {value!r}")


def _integer(name: str, value: Any, minimum: int, whole: Any = None) -> None:
    """Raise unless ``value`` is an int >= minimum (bools are refused: ``True`` is not a size)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        shown = value if whole is None else whole
        raise ValueError(f"PolicyConfig.{name} must be an integer >= {minimum}, got {shown!r}")
