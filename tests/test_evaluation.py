"""View-grid evaluation: the metrics on hand-made numbers, and real rollouts of tiny saved policies."""

import json
import math

import numpy as np
import pytest

from camvla_suite import geometry
from camvla_suite.data.demos import EnvSpec
from camvla_suite.stats import wilson_interval
from camvla_suite.views import ViewGrid
from evaluation.harness import (
    EvalConfig,
    _init_worker,
    evaluate,
    format_table,
    make_eval_env,
    relative_drops,
    summarize,
)
from policies import CamVLALite, PolicyConfig
from tests.fakes import rollouts_with_and_without_skipped_renders, tiny_policy_options

TINY = tiny_policy_options()


# ----------------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------------
def test_relative_drop_matches_the_papers_definition():
    rows = [
        {"azimuth_deg": a, "success": s}
        for a, s in [(-15, 0.4), (-10, 0.2), (-5, 0.4), (0, 0.8), (5, 0.8), (10, 1.0), (15, 0.6)]
    ]
    drops = relative_drops(rows, [-15, 0, 15])
    assert [d["interval"] for d in drops] == [[-15.0, 0.0], [0.0, 15.0]]
    left, right = drops
    assert left["seen"] == 0.8 and math.isclose(left["unseen"], 0.3)
    assert math.isclose(left["drop"], (0.8 - 0.3) / 0.8)
    assert math.isclose(right["unseen"], 0.9) and math.isclose(right["drop"], (0.8 - 0.9) / 0.8)  # negative: better


def test_relative_drop_is_undefined_when_both_neighbours_fail_and_skips_unevaluated_intervals():
    rows = [{"azimuth_deg": a, "success": s} for a, s in [(0, 0.0), (5, 0.0), (15, 0.0)]]
    assert relative_drops(rows, [0, 15])[0]["drop"] is None
    assert relative_drops(rows, [0, 15, 30]) == relative_drops(rows, [0, 15])  # [15, 30] has no views


def test_summary_averages_views_not_episodes():
    grid = ViewGrid.test(train_interval_deg=45, step_deg=15)  # -90..90: seen at 0, +-45, +-90
    episodes = []
    for vi, view in enumerate(grid):
        n = 4 if view.azimuth_deg == 0 else 2  # unequal episode counts must not weight the means
        for ep in range(n):
            ok = view.seen and ep == 0
            episodes.append({"view_index": vi, "success": ok, "length": 10, "rot_err_deg": 2.0, "trans_err_cm": None})
    out = summarize(episodes, grid, [v.azimuth_deg for v in grid.seen])
    s = out["summary"]
    # seen views: 0 deg succeeds 1/4, the other four seen views 1/2
    assert math.isclose(s["success_seen"], (0.25 + 4 * 0.5) / 5)
    assert s["success_unseen"] == 0.0 and s["views_unseen"] == 8
    assert s["rot_err_deg"] == 2.0 and s["trans_err_cm"] is None
    assert len(out["relative_drops"]) == 4 and all(d["drop"] == 1.0 for d in out["relative_drops"])


def test_summary_interval_counts_shared_placements_once():
    """Success set by the placement alone (the same 2 of 10 fail on every view): 370 episodes hold the
    information of 10, so the interval is as wide as 10 independent episodes' and much wider than 370's;
    with every episode its own placement it is the plain Wilson interval."""
    grid = ViewGrid.test(train_interval_deg=15)
    shared = [
        {"view_index": vi, "seed": 100 + ep, "success": ep >= 2, "length": 1, "rot_err_deg": None, "trans_err_cm": None}
        for vi in range(len(grid))
        for ep in range(10)
    ]
    s = summarize(shared, grid, [v.azimuth_deg for v in grid.seen])["summary"]
    assert math.isclose(s["success_all"], 0.8)
    assert s["success_all_deff"] > 30
    lo, hi = s["success_all_ci95"]
    assert lo < 0.55 and hi > 0.93  # Wilson at n=10: [0.49, 0.94]; at n=370: [0.76, 0.84]
    distinct = [{**e, "seed": 1000 + i} for i, e in enumerate(shared)]
    s = summarize(distinct, grid, [v.azimuth_deg for v in grid.seen])["summary"]
    assert s["success_all_deff"] == 1.0
    assert np.allclose(s["success_all_ci95"], wilson_interval(296, 370))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"episodes": 0}, "episodes"),
        ({"hand_eye": "oracle"}, "hand_eye"),
        ({"noise_deg": 5.0}, "noise_deg=5.0 needs hand_eye='noisy'"),
        ({"hand_eye": "noisy", "noise_deg": -1.0}, "noise_deg"),
        ({"views": "test17"}, "unknown view grid 'test17'"),
        ({"views": []}, "empty"),
        ({"horizon": 0}, "horizon"),
    ],
)
def test_eval_config_names_the_bad_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EvalConfig(**kwargs)


def test_azimuth_list_is_marked_against_the_training_interval():
    grid = EvalConfig(views=[0, 10, 30, 45], train_interval_deg=15).grid()
    assert [v.seen for v in grid] == [True, False, True, True]


# ----------------------------------------------------------------------------------------------
# Rollouts (robosuite)
# ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("policies")
    paths = {}
    for name in ("baseline", "camvla", "camvla_star"):
        paths[name] = CamVLALite(PolicyConfig.preset(name, **TINY)).save(folder / f"{name}.pt")
    return paths


@pytest.mark.robosuite
def test_evaluate_in_two_workers_writes_every_artifact(saved, tmp_path):
    cfg = EvalConfig(views=[0, 5, 15], episodes=2, horizon=6, workers=2, videos=1, out_dir=tmp_path, progress=False)
    res = evaluate(saved["camvla"], EnvSpec("Lift", horizon=150), cfg)
    assert res["workers"] == 2
    assert [(e["view_index"], e["episode"]) for e in res["episodes"]] == [(v, e) for v in range(3) for e in range(2)]
    # the same seed for episode j of every view: views are compared on the same placements
    assert {e["seed"] for e in res["episodes"] if e["episode"] == 1} == {cfg.seed + 1}
    assert all(e["length"] == 6 for e in res["episodes"])
    assert res["policy"]["hand_eye_at_execution"] == "predicted"
    # an untrained head: errors are large but finite, in degrees and centimetres
    assert all(0 <= r["rot_err_deg"] <= 180 and r["trans_err_cm"] > 0 for r in res["per_view"])
    assert [r["seen"] for r in res["per_view"]] == [True, False, True]
    saved_json = json.loads((tmp_path / "results.json").read_text())
    assert saved_json["summary"] == res["summary"]
    assert (tmp_path / "per_view.csv").read_text().count("\n") == 4
    assert (tmp_path / "success_vs_azimuth.png").stat().st_size > 10_000
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    assert "| camvla | predicted |" in format_table([res])


@pytest.mark.robosuite
def test_distinct_placements_give_every_rollout_its_own_seed(saved):
    """placements="distinct" (checkpoint selection): view i's episode j resets with seed + i * episodes + j."""
    cfg = EvalConfig(views=[0, 15], episodes=2, horizon=2, workers=1, progress=False, placements="distinct")
    res = evaluate(saved["baseline"], EnvSpec("Lift", horizon=150), cfg)
    assert [e["seed"] for e in res["episodes"]] == [cfg.seed + k for k in range(4)]
    with pytest.raises(ValueError, match="placements must be"):
        EvalConfig(placements="random")


@pytest.mark.robosuite
def test_a_killed_evaluation_resumes_from_its_journal_and_matches_an_uninterrupted_one(saved, tmp_path, monkeypatch):
    from evaluation import harness

    spec = EnvSpec("Lift", horizon=150)
    cfg = dict(views=[0, 15], episodes=2, horizon=3, workers=1, progress=False)
    whole = evaluate(saved["camvla"], spec, EvalConfig(**cfg, out_dir=tmp_path / "whole"))
    assert not (tmp_path / "whole" / harness.EPISODE_JOURNAL).exists()  # removed once results.json is written

    real, ran = harness._run_episode, []

    def killed_after_three(job):
        if len(ran) == 3:
            raise KeyboardInterrupt  # the deadline's kill, after three finished episodes
        ran.append(job)
        return real(job)

    out = tmp_path / "resumed"
    monkeypatch.setattr(harness, "_run_episode", killed_after_three)
    with pytest.raises(KeyboardInterrupt):
        evaluate(saved["camvla"], spec, EvalConfig(**cfg, out_dir=out))
    journal = out / harness.EPISODE_JOURNAL
    assert len(journal.read_text().splitlines()) == 1 + 3 and not (out / "results.json").exists()
    with open(journal, "a") as f:
        f.write('{"episode": {"view_ind')  # a line cut short by the kill: that episode runs again

    ran.clear()
    monkeypatch.setattr(harness, "_run_episode", lambda job: ran.append(job) or real(job))
    resumed = evaluate(saved["camvla"], spec, EvalConfig(**{**cfg, "progress": True}, out_dir=out))  # not in the key
    assert [(vi, ep) for vi, ep, _ in ran] == [(1, 1)]  # only the missing episode ran
    assert not journal.exists()

    def outcome(res):
        return [{k: v for k, v in e.items() if k not in ("seconds", "video")} for e in res["episodes"]]

    assert outcome(resumed) == outcome(whole)
    assert resumed["summary"] == whole["summary"]
    assert resumed["seconds"] >= sum(e["seconds"] for e in resumed["episodes"][:3])

    # a journal of other options (or another policy file) is not reused
    monkeypatch.setattr(harness, "_run_episode", killed_after_three)
    ran.clear()
    with pytest.raises(KeyboardInterrupt):
        evaluate(saved["camvla"], spec, EvalConfig(**cfg, out_dir=out))
    ran.clear()
    monkeypatch.setattr(harness, "_run_episode", lambda job: ran.append(job) or real(job))
    evaluate(saved["baseline"], spec, EvalConfig(**cfg, out_dir=out))
    assert len(ran) == 4


@pytest.mark.robosuite
def test_worker_that_cannot_start_fails_the_evaluation(saved, tmp_path):
    cfg = EvalConfig(views=[0], episodes=2, horizon=2, workers=2, hand_eye="noisy", noise_deg=5.0, progress=False)
    with pytest.raises(RuntimeError, match="needs a camera-frame policy"):
        evaluate(saved["baseline"], EnvSpec("Lift"), cfg)


def _episode_env(policy_path, **cfg_kwargs):
    from evaluation import harness as evaluation

    cfg = EvalConfig(views=[30], episodes=1, horizon=4, workers=1, progress=False, **cfg_kwargs)
    _init_worker(str(policy_path), EnvSpec("Lift").__dict__, cfg.to_dict(), "lift the red cube", 1)
    assert "error" not in evaluation._WORKER
    return evaluation._WORKER


@pytest.mark.robosuite
def test_executed_rotation_is_the_heads_prediction_from_the_same_pass(saved):
    w = _episode_env(saved["camvla"])
    env, policy = w["env"], w["policy"]
    try:
        obs, info = env.reset(seed=3, options={"view_index": 0})
        policy.reset("lift the red cube")
        for _ in range(3):
            action = policy.select_action(obs)
            R_pred = policy.predict_hand_eye(obs)
            obs, _, _, _, info = env.step(action)
            np.testing.assert_allclose(info["R_base_cam_used"], R_pred)
            np.testing.assert_allclose(info["action_base"], geometry.camera_to_base_action(R_pred, action, bound=True))
    finally:
        env.close()


@pytest.mark.robosuite
def test_rotation_from_another_checkpoints_head(saved, tmp_path):
    other = CamVLALite(PolicyConfig.camvla(**{**TINY, "geo_hidden": 8}))
    other_path = other.save(tmp_path / "other.pt")
    w = _episode_env(saved["camvla"], hand_eye="predicted", hand_eye_policy=str(other_path))
    env, policy = w["env"], w["policy"]
    try:
        obs, info = env.reset(seed=0, options={"view_index": 0})
        policy.reset("lift the red cube")
        other.reset("lift the red cube")
        action = policy.select_action(obs)
        obs2, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["R_base_cam_used"], other.predict_hand_eye(obs), atol=1e-6)
        assert not np.allclose(info["R_base_cam_used"], policy.predict_hand_eye(obs), atol=1e-3)
    finally:
        env.close()


@pytest.mark.robosuite
def test_noisy_ground_truth_turns_by_the_injected_angle_every_step(saved):
    w = _episode_env(saved["camvla"], hand_eye="noisy", noise_deg=7.0)
    env, policy = w["env"], w["policy"]
    try:
        obs, info = env.reset(seed=0, options={"view_index": 0})
        policy.reset("lift the red cube")
        used = []
        for _ in range(3):
            obs, _, _, _, new_info = env.step(policy.select_action(obs))
            R_gt = np.asarray(info["T_base_cam"])[:3, :3]
            angle = math.degrees(geometry.rotation_angle(new_info["R_base_cam_used"].T @ R_gt))
            assert angle == pytest.approx(7.0, abs=1e-6)
            used.append(new_info["R_base_cam_used"])
            info = new_info
        assert not np.allclose(used[0], used[1])  # re-sampled per step
    finally:
        env.close()


@pytest.mark.robosuite
def test_star_variant_sees_camera_frame_proprio_and_drift_moves_the_camera(saved):
    w = _episode_env(saved["camvla_star"], drift=True, drift_amplitude_deg=20.0)
    env, policy = w["env"], w["policy"]
    try:
        obs, info = env.reset(seed=0, options={"view_index": 0})
        T_cam0 = np.asarray(info["T_base_cam"])
        p_base = env.unwrapped.T_base_eef()[:3, 3]
        p_cam = obs["proprio"][:3]
        assert p_cam[2] > 0.3  # the gripper is in front of the camera (z forward), tens of cm away
        np.testing.assert_allclose(T_cam0[:3, :3] @ p_cam + T_cam0[:3, 3], p_base, atol=1e-5)
        policy.reset("lift the red cube")
        for _ in range(3):
            obs, _, _, _, info = env.step(policy.select_action(obs))
        moved = math.degrees(geometry.rotation_angle(np.asarray(info["T_base_cam"])[:3, :3].T @ T_cam0[:3, :3]))
        assert moved > 0.01
    finally:
        env.close()


@pytest.mark.robosuite
def testmake_eval_env_refuses_predicted_hand_eye_without_a_head(saved):
    policy = CamVLALite.load(saved["baseline"])
    with pytest.raises(ValueError, match="acts in the base frame"):
        make_eval_env(EnvSpec("Lift"), policy, EvalConfig(views=[0], hand_eye="ground_truth"))


# ----------------------------------------------------------------------------------------------
# Any policy object (evaluation.EvalPolicy), not only CamVLA-lite checkpoints
# ----------------------------------------------------------------------------------------------
class _Scripted:
    """A camera-frame policy that moves along the optical axis and predicts a fixed hand-eye."""

    action_frame = "camera"
    hand_eye = "predicted"
    image_size = 32
    label = "scripted"

    def __init__(self, T_base_cam):
        self.T_base_cam = np.asarray(T_base_cam, dtype=np.float64)
        self.resets, self.calls = [], 0

    def reset(self, instruction):
        self.resets.append(instruction)

    def select_action(self, obs):
        assert obs["image"].shape == (32, 32, 3)
        self.calls += 1
        return np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, -1.0])

    def predict_T_base_cam(self, obs):
        return self.T_base_cam


@pytest.mark.robosuite
def test_any_policy_object_is_evaluated_and_its_hand_eye_error_measured():
    """A predictor off by exactly 7 deg about one axis (and 2 cm) is measured at 7 deg and 2 cm."""
    spec = EnvSpec("Lift", horizon=150)
    cfg = EvalConfig(views=[30.0], episodes=2, horizon=5, workers=1, progress=False, videos=0)
    env, _ = make_eval_env(spec, _Scripted(np.eye(4)), cfg)
    _, info = env.reset(seed=cfg.seed, options={"view_index": 0})
    T_gt = info["T_base_cam"]
    env.close()
    T = T_gt.copy()
    T[:3, :3] = T_gt[:3, :3] @ geometry.axis_angle_to_matrix(np.deg2rad(7.0) * np.array([0.0, 1.0, 0.0]))
    T[:3, 3] += [0.02, 0.0, 0.0]
    policy = _Scripted(T)
    res = evaluate(policy, spec, cfg, instruction="lift the red cube")
    assert res["policy"]["label"] == "scripted" and res["policy"]["path"] is None
    assert res["policy"]["hand_eye_at_execution"] == "predicted"
    (row,) = res["per_view"]
    assert row["rot_err_deg"] == pytest.approx(7.0, abs=1e-6)  # a static camera: the same every step
    assert row["trans_err_cm"] == pytest.approx(2.0, abs=1e-6)
    assert policy.resets == ["lift the red cube"] * 2 and policy.calls == sum(e["length"] for e in res["episodes"])


def test_a_policy_object_gets_clear_errors():
    spec = EnvSpec("Lift", horizon=150)

    class NoAction:
        def reset(self, instruction): ...

    with pytest.raises(TypeError, match="NoAction has no select_action"):
        evaluate(NoAction(), spec, EvalConfig(views=[0.0], workers=1))
    with pytest.raises(ValueError, match="hand_eye_refresh='chunk' re-configures a CamVLA-lite policy"):
        evaluate(_Scripted(np.eye(4)), spec, EvalConfig(views=[0.0], workers=1, hand_eye_refresh="chunk"))
    unpicklable = _Scripted(np.eye(4))
    unpicklable.select_action = lambda obs: np.zeros(7)
    with pytest.raises(ValueError, match="cannot be .*pass EvalConfig\\(workers=1\\)"):
        evaluate(unpicklable, spec, EvalConfig(views=[0.0, 5.0], workers=2))
    wrong = _Scripted(np.eye(4))
    wrong.action_frame = "tool"
    with pytest.raises(ValueError, match="_Scripted.action_frame must be 'base' or 'camera', got 'tool'"):
        evaluate(wrong, spec, EvalConfig(views=[0.0], workers=1))


@pytest.mark.robosuite
@pytest.mark.parametrize("refresh", ["chunk", "step"])
def test_skipped_renders_leave_the_rollout_unchanged(saved, refresh):
    """A chunked policy reads one frame per chunk: the frames in between are not rendered, and the
    episode (every action, the hand-eye errors, the return) is the same as with every frame rendered."""
    w = _episode_env(saved["camvla"])
    env, policy = w["env"], w["policy"]
    policy.config = policy.config.replace(hand_eye_refresh=refresh)
    try:
        episodes, actions, renders = rollouts_with_and_without_skipped_renders(
            env, policy, w["cfg"], "lift the red cube", 12, predictor=policy
        )
    finally:
        env.close()
    assert episodes[0] == episodes[1]
    np.testing.assert_array_equal(actions[0], actions[1])
    n_steps = episodes[0]["length"]
    assert renders[1] == 1 + n_steps  # the reset's frame and every step's
    # n_action_steps = 2: one frame in two is read, unless the hand-eye is refreshed every step
    assert renders[0] == (1 + n_steps if refresh == "step" else 1 + n_steps // 2)
