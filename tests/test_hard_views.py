"""The hard-view curriculum: uniform at the start, failing views drawn more, state round trip."""

import gymnasium as gym
import numpy as np
import pytest

from wrappers.hard_views import HardViewCurriculum


class ViewEnv(gym.Env):
    """One-step episodes on ``n`` views; success on the views in ``succeeds``."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def __init__(self, succeeds=()):
        self.succeeds, self.view, self.resets = set(succeeds), None, []

    def reset(self, *, seed=None, options=None):
        self.view = (options or {})["view_index"]
        self.resets.append(self.view)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, True, {"success": self.view in self.succeeds}


def run(env, episodes):
    for _ in range(episodes):
        env.reset()
        env.step(np.zeros(1))


def test_starts_uniform_and_favours_the_failing_views():
    env = HardViewCurriculum(ViewEnv(succeeds={0, 1, 2}), uniform_mix=0.5, n_views=4)
    env.reset(seed=0)
    assert np.allclose(env.probabilities(), 0.25)
    run(env, 400)
    p = env.probabilities()
    assert p.sum() == pytest.approx(1.0)
    # view 3 always fails: its rate -> 1, the others' -> 0; p_3 -> 0.5 / 4 + 0.5
    assert p[3] > 0.55 and all(p[:3] < 0.16)
    assert p[:3].min() >= 0.5 / 4  # the uniform share keeps every view in the draw
    drawn = np.bincount(env.env.resets[200:], minlength=4) / len(env.env.resets[200:])
    assert drawn[3] > 0.45
    assert env.episodes.sum() == 400 and env.failures.tolist() == [0, 0, 0, env.episodes[3]]


def test_uniform_mix_one_is_uniform_and_counts_each_episode_once():
    env = HardViewCurriculum(ViewEnv(), uniform_mix=1.0, n_views=3)
    env.reset(seed=1)
    env.step(np.zeros(1))
    env.step(np.zeros(1))  # past the end: not counted again
    assert env.episodes.sum() == 1
    run(env, 50)
    assert np.allclose(env.probabilities(), 1 / 3)


def test_an_explicit_view_wins_and_is_counted():
    env = HardViewCurriculum(ViewEnv(), n_views=3)
    env.reset(options={"view_index": 2})
    env.step(np.zeros(1))
    assert env.env.resets == [2] and env.episodes.tolist() == [0, 0, 1]


def test_state_round_trip_and_bad_state():
    env = HardViewCurriculum(ViewEnv(succeeds={1}), n_views=2)
    env.reset(seed=3)
    run(env, 20)
    other = HardViewCurriculum(ViewEnv(), n_views=2)
    other.load_curriculum_state(env.curriculum_state())
    assert np.array_equal(other.probabilities(), env.probabilities())
    with pytest.raises(ValueError, match="views"):
        HardViewCurriculum(ViewEnv(), n_views=3).load_curriculum_state(env.curriculum_state())
    with pytest.raises(ValueError, match="failures outside"):
        other.load_curriculum_state({"episodes": [1, 1], "failures": [2, 0]})


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="uniform_mix"):
        HardViewCurriculum(ViewEnv(), uniform_mix=1.5, n_views=2)
    with pytest.raises(ValueError, match="n_views"):
        HardViewCurriculum(ViewEnv(), n_views=0)
    with pytest.raises(TypeError, match="RandomizeCameraExtrinsics"):
        HardViewCurriculum(ViewEnv())
