"""Test doubles: a tiny fake env that records the action it received (exact unit tests of action
wrappers), and the options of a CamVLA-lite network small enough for CPU rollout tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class RecordingEnv(gym.Env):
    """7-D Box action in [-1, 1]; reports a fixed ``T_base_cam``; records every action it executes."""

    metadata = {"render_modes": []}

    def __init__(self, T_base_cam: np.ndarray | None = None):
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8),
                "proprio": gym.spaces.Box(-np.inf, np.inf, (8,), np.float32),
            }
        )
        self.T_base_cam = np.eye(4) if T_base_cam is None else np.asarray(T_base_cam, dtype=np.float64)
        self.proprio = np.zeros(8, dtype=np.float32)
        self.actions: list[np.ndarray] = []

    def _obs(self):
        return {"image": np.zeros((8, 8, 3), np.uint8), "proprio": self.proprio.copy()}

    def _info(self):
        return {"T_base_cam": self.T_base_cam.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.actions = []
        return self._obs(), self._info()

    def step(self, action):
        self.actions.append(np.array(action, dtype=np.float64))
        return self._obs(), 0.0, False, False, self._info()


def tiny_policy_options(instruction: str = "lift the red cube", image_size: int = 32) -> dict:
    """PolicyConfig overrides for a network that steps a real env in about a millisecond."""
    return {
        "object_dim": 10,  # the auxiliary object head of the default recipe (Lift's object state is 10 wide)
        "language": "learned",
        "instructions": (instruction,),
        "image_size": image_size,
        "encoder_channels": (8, 8),
        "num_keypoints": 4,
        "hidden": (32,),
        "head_hidden": (32,),
        "geo_hidden": 16,
        "chunk": 4,
        "n_action_steps": 2,
    }


def rollouts_with_and_without_skipped_renders(env, policy, cfg, instruction: str, horizon: int, predictor=None):
    """One :func:`evaluation.rollout` that may skip renders, then the same episode with every frame
    rendered (an ``on_step`` probe turns the skipping off). Returns, per rollout, the episode record
    (without its wall time), the actions stepped (N, 7) and the number of frames rendered."""
    from evaluation.harness import rollout

    adapter, step = env.unwrapped, env.step
    render, renders, actions = adapter.render_camera, [], []
    adapter.render_camera = lambda *a, **k: renders.__setitem__(-1, renders[-1] + 1) or render(*a, **k)
    env.step = lambda action: actions[-1].append(np.array(action)) or step(action)
    episodes = []
    try:
        for probe in (None, lambda *args: None):
            renders.append(0)
            actions.append([])
            episode = rollout(env, policy, cfg, 0, 0, instruction, horizon, predictor=predictor, on_step=probe)
            episodes.append({k: v for k, v in episode.items() if k != "seconds"})
    finally:
        adapter.render_camera, env.step = render, step
    return episodes, [np.stack(a) for a in actions], renders
