"""Hand-eye sources for :class:`wrappers.CameraCentricAction`: where ``R_base_cam`` comes from.

A source turns the current observation and ``info`` into the rotation used to compose a
camera-frame action into the base frame:

- :class:`GroundTruthHandEye`: ``info["T_base_cam"]`` of the camera that took the observation;
- :class:`NoisyHandEye`: the ground truth rotated by exactly ``noise_deg`` about a random axis,
  re-sampled every step (the paper's robustness ablation);
- :class:`PredictedHandEye`: a predictor called on the observation, e.g. a policy's geometric
  head. A policy that predicts action and hand-eye in one forward pass caches its prediction for
  the observation it acted on and returns it here, so no second forward pass is needed.

Only the rotation matters: for delta actions the hand-eye translation cancels (paper, supplement A).

Example:
    >>> import numpy as np
    >>> source = NoisyHandEye(noise_deg=5.0)
    >>> R = source.rotation({}, {"T_base_cam": np.eye(4)}, np.random.default_rng(0))
    >>> round(float(np.degrees(np.arccos((np.trace(R) - 1) / 2))), 6)
    5.0
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from camvla_suite import geometry

#: The one vocabulary of hand-eye sources, used by the wrappers, the policy configs, the evaluation and
#: PPO (each accepts the subset that makes sense for it): ``"predicted"`` (a policy's geometric head),
#: ``"ground_truth"`` (``info["T_base_cam"]``), ``"noisy"`` (the ground truth turned by ``noise_deg``),
#: ``"none"`` (base-frame actions: no rotation is composed).
HAND_EYE_SOURCES = ("predicted", "ground_truth", "noisy", "none")


class HandEyeSource(Protocol):
    """Anything with ``rotation(obs, info, rng) -> R_base_cam (3, 3)``."""

    def rotation(self, obs: Any, info: dict[str, Any], rng: np.random.Generator) -> np.ndarray: ...


def ground_truth_rotation(info: dict[str, Any]) -> np.ndarray:
    """``R_base_cam`` from ``info["T_base_cam"]``, with a clear error when it is missing or bad."""
    if "T_base_cam" not in info:
        raise KeyError("info has no 'T_base_cam': the env below must report the observing camera's hand-eye")
    T_base_cam = np.asarray(info["T_base_cam"], dtype=np.float64)
    if T_base_cam.shape != (4, 4):
        raise ValueError(f"info['T_base_cam'] must be (4, 4), got {T_base_cam.shape}")
    return geometry.check_rotation(T_base_cam[:3, :3], "info['T_base_cam'] rotation")


class GroundTruthHandEye:
    """The true rotation of the camera that took the observation."""

    def rotation(self, obs: Any, info: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return ground_truth_rotation(info)

    def __repr__(self) -> str:
        return "GroundTruthHandEye()"


class NoisyHandEye:
    """Ground truth rotated by exactly ``noise_deg`` about a uniformly random axis, new every call.

    The noise multiplies on the right (``R_gt @ R_noise``: a perturbation of the camera frame);
    the geodesic error to the ground truth is ``noise_deg`` either way.
    """

    def __init__(self, noise_deg: float):
        if not np.isfinite(noise_deg) or not 0.0 <= float(noise_deg) <= 180.0:
            raise ValueError(f"noise_deg must be in [0, 180], got {noise_deg}")
        self.noise_deg = float(noise_deg)

    def rotation(self, obs: Any, info: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return ground_truth_rotation(info) @ geometry.random_rotation_of_angle(self.noise_deg, rng)

    def __repr__(self) -> str:
        return f"NoisyHandEye(noise_deg={self.noise_deg})"


class PredictedHandEye:
    """A predictor's rotation for the current observation.

    Args:
        predictor: ``predictor(obs)`` returning ``R_base_cam`` (3, 3), ``T_base_cam`` (4, 4) or the
            axis-angle ``omega`` (3,).
    """

    def __init__(self, predictor: Callable[[Any], np.ndarray]):
        if not callable(predictor):
            raise TypeError(f"predictor must be callable, got {type(predictor).__name__}")
        self.predictor = predictor

    def rotation(self, obs: Any, info: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        out = np.asarray(self.predictor(obs), dtype=np.float64)
        if not np.all(np.isfinite(out)):
            raise ValueError(f"the hand-eye predictor returned non-finite values: {out}")
        if out.shape == (3,):
            return geometry.axis_angle_to_matrix(out)
        if out.shape in ((3, 3), (4, 4)):
            return geometry.check_rotation(out[:3, :3], "predicted R_base_cam", atol=1e-3)
        raise ValueError(f"the hand-eye predictor must return (3,), (3, 3) or (4, 4), got {out.shape}")

    def __repr__(self) -> str:
        return f"PredictedHandEye({self.predictor!r})"


def make_hand_eye_source(hand_eye: str | HandEyeSource | Callable, noise_deg: float | None = None) -> HandEyeSource:
    """Resolve ``"ground_truth"``, ``"noisy"`` (with ``noise_deg``), a source, or a predictor callable."""
    if isinstance(hand_eye, str):
        if hand_eye == "ground_truth":
            if noise_deg:
                raise ValueError("noise_deg is set but hand_eye='ground_truth'; use hand_eye='noisy'")
            return GroundTruthHandEye()
        if hand_eye == "noisy":
            if noise_deg is None:
                raise ValueError("hand_eye='noisy' needs noise_deg (degrees)")
            return NoisyHandEye(noise_deg)
        raise ValueError(f"hand_eye must be 'ground_truth', 'noisy', a HandEyeSource or a predictor; got {hand_eye!r}")
    if noise_deg is not None:
        raise ValueError("noise_deg only applies to hand_eye='noisy'")
    if hasattr(hand_eye, "rotation"):
        return hand_eye
    if callable(hand_eye):
        return PredictedHandEye(hand_eye)
    raise TypeError(f"hand_eye must be a string, a HandEyeSource or a callable, got {type(hand_eye).__name__}")
