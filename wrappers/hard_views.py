"""A training curriculum over a view grid: draw the views the policy fails on more often.

Changes: which view of a :class:`~wrappers.RandomizeCameraExtrinsics` grid an episode gets (it
passes ``options["view_index"]`` down at reset). Spaces, observations and rewards are unchanged.

Each view keeps a count of finished episodes ``n_i`` and failures ``f_i`` (``info["success"]``
never true). The failure rate's posterior mean under a uniform prior, ``r_i = (f_i + 1) / (n_i + 2)``,
weights the draw, mixed with the uniform draw so that no view is abandoned::

    p_i = uniform_mix / N + (1 - uniform_mix) * r_i / sum_j r_j

Before any episode every ``r_i`` is 1/2: the draw starts uniform. An episode cut short by a reset
before it ended (no ``terminated`` / ``truncated``) is not counted.

Why: a fine-tuned policy that already succeeds on most training views learns only from its few
failures; where they sit on a handful of views (a camera-frame policy misjudging depth from side
views), a uniform draw spends most of the env steps on views it has nothing to learn from.

The counts are the wrapper's state (:meth:`curriculum_state` / :meth:`load_curriculum_state`): a resumed training run
restores them, so it continues the same curriculum. Every vector-env worker keeps its own counts.

Example:
    >>> import camvla_suite
    >>> from wrappers import RandomizeCameraExtrinsics
    >>> from wrappers.hard_views import HardViewCurriculum
    >>> env = camvla_suite.make_env("Lift", image_size=32, horizon=2)
    >>> env = HardViewCurriculum(RandomizeCameraExtrinsics(env, camvla_suite.ViewGrid.train(interval_deg=45)))
    >>> env.probabilities().round(2).tolist()
    [0.2, 0.2, 0.2, 0.2, 0.2]
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from camvla_suite.views import ViewGrid
from wrappers.camera_extrinsics import RandomizeCameraExtrinsics

__all__ = ["HardViewCurriculum"]


def _grid_below(env: gym.Env) -> ViewGrid:
    cameras = env
    while not isinstance(cameras, RandomizeCameraExtrinsics):
        if not isinstance(cameras, gym.Wrapper):
            raise TypeError("HardViewCurriculum needs a RandomizeCameraExtrinsics below it (or n_views)")
        cameras = cameras.env
    if not isinstance(cameras.views, ViewGrid):
        raise TypeError(f"HardViewCurriculum draws from a view grid, not a {type(cameras.views).__name__}")
    return cameras.views


class HardViewCurriculum(gym.Wrapper):
    """Draw each episode's view with probability rising with its failure rate (module docstring).

    Args:
        env: an env with a :class:`~wrappers.RandomizeCameraExtrinsics` over a :class:`ViewGrid`
            somewhere below (or any env whose reset takes ``options["view_index"]``, with ``n_views``).
        uniform_mix: the uniform draw's share of the probability, in [0, 1] (1: uniform).
        n_views: the number of views (default: the grid's, found below ``env``).

    Raises:
        TypeError: without ``n_views``, no camera randomisation below, or one over a continuous sampler.
        ValueError: ``uniform_mix`` outside [0, 1], ``n_views`` < 1.
    """

    def __init__(self, env: gym.Env, uniform_mix: float = 0.5, n_views: int | None = None):
        super().__init__(env)
        if not 0.0 <= float(uniform_mix) <= 1.0:
            raise ValueError(f"uniform_mix must be in [0, 1], got {uniform_mix!r}")
        if n_views is None:
            n_views = len(_grid_below(env))
        if int(n_views) < 1:
            raise ValueError(f"n_views must be >= 1, got {n_views!r}")
        self.uniform_mix = float(uniform_mix)
        self.n_views = int(n_views)
        self.episodes = np.zeros(self.n_views, np.int64)
        self.failures = np.zeros(self.n_views, np.int64)
        self._rng = np.random.default_rng()
        self._view: int | None = None
        self._success = False

    def probabilities(self) -> np.ndarray:
        """The draw's probability per view (sums to 1)."""
        rate = (self.failures + 1.0) / (self.episodes + 2.0)
        return self.uniform_mix / self.n_views + (1.0 - self.uniform_mix) * rate / rate.sum()

    def curriculum_state(self) -> dict[str, list[int]]:
        """The counts, as JSON-able lists (what a checkpoint stores)."""
        return {"episodes": self.episodes.tolist(), "failures": self.failures.tolist()}

    def load_curriculum_state(self, state: dict[str, list[int]]) -> None:
        """Restore :meth:`curriculum_state`'s counts; a different number of views is an error."""
        episodes, failures = (np.asarray(state[k], np.int64) for k in ("episodes", "failures"))
        if episodes.shape != (self.n_views,) or failures.shape != (self.n_views,):
            raise ValueError(
                f"curriculum state has {episodes.shape} / {failures.shape} views, this grid {self.n_views}"
            )
        if (failures > episodes).any() or (failures < 0).any():
            raise ValueError(f"curriculum state has failures outside [0, episodes]: {state}")
        self.episodes, self.failures = episodes, failures

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, 0x4A2D])
        options = dict(options or {})
        if "view" in options or "view_index" in options:  # a caller's explicit choice wins (evaluation)
            self._view = options.get("view_index")
        else:
            self._view = int(self._rng.choice(self.n_views, p=self.probabilities()))
            options["view_index"] = self._view
        self._success = False
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._success = self._success or bool(info.get("success", False))
        if (terminated or truncated) and self._view is not None:
            self.episodes[self._view] += 1
            self.failures[self._view] += not self._success
            self._view = None  # counted once
        return obs, reward, terminated, truncated, info
