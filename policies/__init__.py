"""CamVLA-lite policies (image + language + proprio, behaviour cloning) and the SB3 bridge.

The policies arrive with the behaviour-cloning issue; the environments they act in are in
:mod:`camvla_suite` and :mod:`wrappers`.

- :class:`PolicyConfig`: every option, validated; presets ``baseline``, ``camvla``,
  ``camvla_dagger``, ``camvla_star``, ``camvla_ddagger`` (DESIGN.md's variants table).
- :class:`CamVLALite`: the network; ``forward(batch) -> (loss, metrics)``, ``reset``,
  ``select_action(obs)``, ``predict_hand_eye(obs)`` (for :class:`wrappers.PredictedHandEye`),
  ``save``/``load``, ``set_normalization``.
- :func:`compute_normalization`: action/proprio mean and std from arrays.
- :func:`seeded_policy`: a new policy whose initial weights are a function of the training seed.
"""

import camvla_suite  # noqa: F401  (first: its process-wide settings must precede torch's import)
from policies.camvla_lite import CamVLALite, compute_normalization
from policies.config import PRESETS, PolicyConfig
from policies.training import TrainConfig, lr_schedule, seeded_policy, train

__all__ = [
    "PRESETS",
    "CamVLALite",
    "PolicyConfig",
    "TrainConfig",
    "compute_normalization",
    "lr_schedule",
    "seeded_policy",
    "train",
]
