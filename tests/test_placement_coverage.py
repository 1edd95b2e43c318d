"""experiments/placement_coverage.py: where the demos and the test episodes put the grasped object,
and the statistics of success against the distance between them."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from camvla_suite.data.demos import EnvSpec, demo_names, open_demos
from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "experiments"))
import placement_coverage as pc  # noqa: E402


def test_nearest_distances_average_the_k_closest_demo_points():
    demos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [10.0, 10.0]])
    tests = np.array([[0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_allclose(pc.nearest_distances(tests, demos, 1), [0.0, 1.0])
    np.testing.assert_allclose(pc.nearest_distances(tests, demos, 2), [0.5, (1.0 + np.sqrt(2.0)) / 2])
    with pytest.raises(ValueError, match="k must be between 1 and the number of demo placements \\(4\\), got 5"):
        pc.nearest_distances(tests, demos, 5)


def test_correlations_of_a_monotone_relation_and_of_no_relation():
    distance = np.arange(12.0)
    falling = pc.correlations(1.0 - distance / 12.0, distance, permutations=2000)
    assert falling["spearman_rho"] == pytest.approx(-1.0) and falling["pearson_r"] == pytest.approx(-1.0)
    assert falling["p_value"] < 0.01
    # ties get their mean rank: a step function is still perfectly rank-correlated
    step = pc.correlations((distance < 6).astype(float), distance, permutations=2000)
    assert step["spearman_rho"] == pytest.approx(-3.0 / np.sqrt(143.0 / 12.0))  # ranks 2.5 / 8.5 against 0..11
    assert pc.correlations(np.ones(12), distance)["spearman_rho"] is None  # every placement succeeded
    shuffled = pc.correlations(np.random.default_rng(1).permutation(distance), distance, permutations=2000)
    assert shuffled["p_value"] > 0.05
    with pytest.raises(ValueError, match="need >= 3 paired values, got 3 and 2"):
        pc.correlations([1, 0, 1], [0.1, 0.2])


@pytest.mark.robosuite
def test_demo_placements_are_the_cube_where_each_demo_starts(debug_lift_data):
    path = debug_lift_data / "lift.hdf5"
    starts = pc.demo_placements(path)
    env = EnvSpec("Lift").make(camera=None, object_obs=True)
    cube = env.unwrapped.object_slices["cube_pos"]
    env.close()
    with open_demos(path) as f:
        names = sorted(demo_names(f), key=lambda n: int(n.split("_")[1]))
        recorded = np.array([f["data"][n]["obs"]["object"][0][cube] for n in names])
    assert starts.shape == (len(names), 3)
    np.testing.assert_allclose(starts, recorded, atol=1e-9)  # metres
    assert np.ptp(starts[:, :2], axis=0).max() > 0.005  # the demos do start from different placements


@pytest.mark.robosuite
def test_an_eval_placement_depends_on_the_seed_only_not_on_the_view_or_camera():
    from evaluation import EvalConfig, make_eval_env

    class Still:  # a base-frame policy object: make_eval_env needs one to build the env
        image_size = 32

        def reset(self, instruction):
            pass

        def select_action(self, obs):
            return np.zeros(7)

    spec = EnvSpec("Lift", horizon=20)
    seeds = [1_000_000, 1_000_001]
    light = pc.eval_placements(spec, seeds)
    env, _ = make_eval_env(spec, Still(), EvalConfig(views=[-60.0, 45.0], episodes=2, workers=1, progress=False))
    body = pc._grasped_body(env)
    for view in (0, 1):
        for seed, expected in zip(seeds, light, strict=True):
            env.reset(seed=seed, options={"view_index": view})
            np.testing.assert_allclose(env.unwrapped.sim.data.body_xpos[body], expected, atol=1e-12)
    env.close()
    assert np.linalg.norm(light[0, :2] - light[1, :2]) > 1e-3  # two seeds, two placements


def test_placements_are_grouped_by_reset_seed_shared_or_distinct(monkeypatch):
    """Shared placements: one seed over several views, one rate; distinct: every episode its own."""
    monkeypatch.setattr(pc, "demo_placements", lambda path: np.array([[0.0, 0.0, 0.8], [0.1, 0.0, 0.8]]))
    where = {5: [0.0, 0.01, 0.8], 6: [0.1, 0.03, 0.8], 7: [0.3, 0.0, 0.8]}
    monkeypatch.setattr(pc, "eval_placements", lambda spec, seeds: np.array([where[s] for s in seeds]))
    results = {
        "env": {"task": "Lift", "robot": "Panda", "seed": 0, "base_yaw_deg": 0.0, "horizon": 20, "control_freq": 20},
        "episodes": [
            {"view_index": 0, "episode": 0, "seed": 5, "success": True},
            {"view_index": 1, "episode": 0, "seed": 5, "success": False},
            {"view_index": 0, "episode": 1, "seed": 6, "success": True},
            {"view_index": 1, "episode": 1, "seed": 7, "success": False},
        ],
    }
    cov = pc.coverage(results, "unused.hdf5", k=1)
    rows = {r["seed"]: r for r in cov["placements"]}
    assert {s: (r["success"], r["views"]) for s, r in rows.items()} == {5: (0.5, 2), 6: (1.0, 1), 7: (0.0, 1)}
    assert [round(rows[s]["nearest_demos_cm"], 6) for s in (5, 6, 7)] == [1.0, 3.0, 20.0]
    assert cov["n"] == 3 and cov["spearman_rho"] == pytest.approx(-0.5)
