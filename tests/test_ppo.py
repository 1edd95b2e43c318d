"""SB3 bridge and PPO fine-tuning: the BC-initialised actor equals the BC policy; smoke runs, resume."""

import csv
import shutil

import numpy as np
import pytest
import torch

from policies import CamVLALite, PolicyConfig
from policies.ppo import PPOConfig, finetune, finetuned_policy
from policies.residual import ResidualPolicy
from tests.fakes import tiny_policy_options

INSTRUCTION = "lift the red cube"
TINY = tiny_policy_options()

pytestmark = pytest.mark.robosuite


@pytest.fixture(scope="module")
def bc_policies(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bc")
    rng = np.random.default_rng(0)
    paths = {}
    for name in ("baseline", "camvla"):
        policy = CamVLALite(PolicyConfig.preset(name, **TINY))
        # non-trivial normalisation: the SB3 actor must de-normalise exactly like the BC policy
        policy.set_normalization(
            {
                "action": {"mean": rng.normal(0, 0.1, 7), "std": rng.uniform(0.2, 1.0, 7)},
                "proprio": {"mean": rng.normal(0, 0.1, 8), "std": rng.uniform(0.1, 1.0, 8)},
                # the auxiliary object head of the default recipe (unused by PPO)
                "object": {
                    "mean": rng.normal(0, 0.1, TINY["object_dim"]),
                    "std": rng.uniform(0.1, 1.0, TINY["object_dim"]),
                },
            }
        )
        paths[name] = str(policy.save(folder / f"{name}.pt"))
    return paths


def _config(tmp_path, init, frame, **kw):
    base = dict(
        init=init,
        action_frame=frame,
        image_size=32,
        n_envs=1,
        total_timesteps=32,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        critic_warmup_max_steps=0,
        checkpoint_every=32,
        eval_every=32,
        progress_bar=False,
        out_dir=str(tmp_path / frame),
        device="cpu",
    )
    return PPOConfig(**{**base, **kw})


def test_bc_initialised_actor_mean_is_the_bc_policys_first_action(bc_policies):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecTransposeImage

    from policies.ppo import make_env_fn
    from policies.sb3 import CamVLAActorCritic, policy_kwargs

    cfg = PPOConfig(init=bc_policies["camvla"], actor="full", image_size=32, n_envs=1, device="cpu")
    venv = VecTransposeImage(DummyVecEnv([make_env_fn(cfg, 0, INSTRUCTION)]))
    try:
        model = PPO(
            CamVLAActorCritic,
            venv,
            n_steps=32,
            batch_size=32,
            device="cpu",
            policy_kwargs=policy_kwargs(cfg.init, INSTRUCTION, log_std_init=-2.0),
        )
        obs = venv.reset()
        for _ in range(3):  # a few different observations
            obs_t, _ = model.policy.obs_to_tensor(obs)
            with torch.no_grad():
                dist = model.policy.get_distribution(obs_t)
            sb3_mean = dist.distribution.mean[0].numpy()
            bc = CamVLALite.load(cfg.init)
            bc.reset(INSTRUCTION)
            raw = {"image": obs["image"][0].transpose(1, 2, 0), "proprio": obs["proprio"][0]}
            np.testing.assert_allclose(sb3_mean, bc.select_action(raw), atol=1e-5)
            np.testing.assert_allclose(dist.distribution.stddev[0].numpy(), np.exp(-2.0), rtol=1e-6)
            obs, *_ = venv.step(np.clip(sb3_mean[None], -1, 1))
    finally:
        venv.close()


@pytest.mark.parametrize("frame", ["camera", "base"])
def test_residual_ppo_smoke_run_both_frames_resumes(bc_policies, tmp_path, frame):
    """A residual run per frame; killed (here: stopped) at 32 env steps and resumed to 64, the same
    run goes on: the step counter, the logs and the evaluation curve continue without repeats."""
    init = bc_policies["camvla" if frame == "camera" else "baseline"]
    calls = []

    def evaluate_fn(policy, step):
        calls.append(step)
        assert policy.action_frame == frame
        return [{"split": "train_views", "successes": 0, "episodes": 1, "success": 0.0}]

    out = finetune(_config(tmp_path, init, frame), evaluate_fn)
    assert out["timesteps"] == 32 and calls == [0, 32]
    with pytest.raises(FileExistsError, match="resume=true"):
        finetune(_config(tmp_path, init, frame))
    again = finetune(_config(tmp_path, init, frame, total_timesteps=64, resume=True), evaluate_fn)
    assert again["timesteps"] == 64 and calls == [0, 32, 64]
    run = tmp_path / frame
    assert [int(r["timesteps"]) for r in csv.DictReader(open(run / "train_log.csv"))] == [32, 64]
    assert [int(r["timesteps"]) for r in csv.DictReader(open(run / "eval_curve.csv"))] == [0, 32, 64]
    assert (run / "vecnormalize.pkl").is_file()
    # a kill after the checkpoint at 64 but before the next one leaves rows past 64 behind: the
    # resumed run drops them and logs those steps once
    with open(run / "train_log.csv", "a") as f:
        f.write("96,ppo,0.5,0.5,1,0,0.01,0.1,-3,0.3\n")
    again = finetune(_config(tmp_path, init, frame, total_timesteps=96, resume=True), evaluate_fn)
    assert [int(r["timesteps"]) for r in csv.DictReader(open(run / "train_log.csv"))] == [32, 64, 96]
    policy = finetuned_policy(_config(tmp_path, init, frame))
    assert isinstance(policy, ResidualPolicy) and policy.action_frame == frame


def test_full_actor_smoke_run_exports_a_bc_checkpoint(bc_policies, tmp_path):
    out = finetune(_config(tmp_path, bc_policies["camvla"], "camera", actor="full"))
    exported = CamVLALite.load(out["policy"])
    assert exported.config.n_action_steps == 1 and exported.config.action_frame == "camera"


def test_critic_warmup_of_the_full_actor_leaves_the_shared_encoder_bit_identical(bc_policies, tmp_path):
    from policies.ppo import FineTunePPO

    cfg = _config(
        tmp_path, bc_policies["camvla"], "camera", actor="full", critic_warmup_ev=0.99, critic_warmup_max_steps=10**6
    )
    out = finetune(cfg)
    model = FineTunePPO.load(out["checkpoint"], device="cpu")
    assert not model.warmup_done
    bc = CamVLALite.load(cfg.init)
    fx = model.policy.features_extractor
    for name, p in bc.encoder.state_dict().items():
        torch.testing.assert_close(fx.encoder.state_dict()[name], p, rtol=0, atol=0)
    for name, p in bc.action_head.state_dict().items():
        torch.testing.assert_close(model.policy.action_net.head.state_dict()[name], p, rtol=0, atol=0)
    assert float(model.policy.log_std.detach().mean()) == pytest.approx(cfg.log_std_init)


def test_a_residual_policy_evaluates_the_same_in_worker_processes(bc_policies, tmp_path):
    """Policy objects go to eval workers as plain pickle bytes: tensors sent through the Pool's own
    pickling land in shared memory, which freed the storage under the policy's numpy arrays."""
    from camvla_suite.data.demos import EnvSpec
    from evaluation import EvalConfig, evaluate

    out = finetune(_config(tmp_path, bc_policies["camvla"], "camera"))
    policy = finetuned_policy(_config(tmp_path, bc_policies["camvla"], "camera"))
    rng = np.random.default_rng(0)
    obs = {"image": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8), "proprio": rng.normal(0, 0.1, 8)}

    def first_action():
        policy.reset(INSTRUCTION)
        return policy.select_action(obs)

    before = first_action()
    runs = []
    for workers in (1, 2):
        cfg = EvalConfig(views=[0.0, 20.0], episodes=1, workers=workers, videos=0, progress=False)
        result = evaluate(policy, EnvSpec("Lift", horizon=12), cfg, instruction=INSTRUCTION, train_azimuths=[0.0])
        runs.append(sorted((e["view_index"], e["length"], e["rot_err_deg"]) for e in result["episodes"]))
    assert out["timesteps"] == 32 and runs[0] == runs[1]
    np.testing.assert_array_equal(first_action(), before)  # the caller's copy is intact too


def test_action_frame_must_match_the_bc_policy(bc_policies, tmp_path):
    with pytest.raises(ValueError, match="predicts 'camera'-frame actions"):
        finetune(_config(tmp_path, bc_policies["camvla"], "base"))
    with pytest.raises(ValueError, match="hand_eye=ground_truth"):
        PPOConfig(init=None, policy=PolicyConfig.camvla(**TINY).to_dict(), action_frame="camera", actor="full")
    with pytest.raises(ValueError, match="residual_scale must be > 0"):
        _config(tmp_path, bc_policies["camvla"], "camera", residual_scale=0.0)
    with pytest.raises(ValueError, match="give init, or use actor='full'"):
        PPOConfig(init=None, policy=PolicyConfig.camvla(**TINY).to_dict(), action_frame="base")
    with pytest.raises(ValueError, match="view_sampling must be one of"):
        _config(tmp_path, bc_policies["camvla"], "camera", view_sampling="hard")
    with pytest.raises(ValueError, match="view_uniform_mix must be in"):
        _config(tmp_path, bc_policies["camvla"], "camera", view_uniform_mix=-0.1)


def test_view_curriculum_counts_travel_with_the_checkpoint(bc_policies, tmp_path):
    """view_sampling="failures": the workers' counts are saved with ppo.zip and a resumed run
    continues them (16-step episodes: two per 32 env steps, all failures for an untrained policy)."""
    import json

    kw = dict(view_sampling="failures", horizon=16)
    finetune(_config(tmp_path, bc_policies["baseline"], "base", **kw))
    state = json.loads((tmp_path / "base" / "view_curriculum.json").read_text())["workers"]
    assert len(state) == 1 and sum(state[0]["episodes"]) == 2 and state[0]["failures"] == state[0]["episodes"]
    finetune(_config(tmp_path, bc_policies["baseline"], "base", total_timesteps=64, resume=True, **kw))
    state = json.loads((tmp_path / "base" / "view_curriculum.json").read_text())["workers"]
    assert sum(state[0]["episodes"]) == 4


def test_residual_env_renders_once_per_chunk_and_acts_the_same(bc_policies):
    """Frames BC does not read (inside a chunk) are not drawn; the trajectory is unchanged."""
    from camvla_suite.envs import make_env
    from camvla_suite.views import ViewGrid
    from policies.residual import ResidualEnv
    from wrappers.stack import camera_stack

    bc = CamVLALite.load(bc_policies["camvla"])
    bc.reset(INSTRUCTION)
    env = make_env("Lift", image_size=32, object_obs=True)
    env = camera_stack(env, ViewGrid.named("train15"), action_frame="camera", hand_eye=bc.predict_hand_eye)
    env = ResidualEnv(env, bc, INSTRUCTION, scale=0.1, horizon=150)
    adapter, count = env.unwrapped, [0]
    render = adapter.render_camera

    def counting(*args, **kwargs):
        count[0] += 1
        return render(*args, **kwargs)

    adapter.render_camera = counting
    trajectories, renders = [], []
    try:
        for skip in (True, False):
            env._skip_render, count[0] = skip, 0
            obs, _ = env.reset(seed=5)
            rows = [obs["policy"].copy()]
            for _ in range(12):
                obs, *_ = env.step(np.full(7, 0.3, np.float32))
                rows.append(obs["policy"].copy())
            trajectories.append(np.array(rows))
            renders.append(count[0])
    finally:
        env.close()
    np.testing.assert_array_equal(trajectories[0], trajectories[1])
    k = TINY["n_action_steps"]
    assert renders[1] == 13 and renders[0] == 1 + 12 // k  # reset + one frame per chunk


def _smoke_command(init, out_root, *options) -> list[str]:
    """``experiments/ppo_finetune.py debug=ppo_smoke`` from ``init`` into ``out_root``, one worker each."""
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "experiments" / "ppo_finetune.py"
    return [
        sys.executable,
        str(script),
        f"init={init}",
        "debug=ppo_smoke",
        f"out_root={out_root}",
        "ppo.n_envs=1",
        "ppo.progress_bar=false",
        "eval.workers=1",
        "eval.progress=false",
        *options,
    ]


TEXT = {"capture_output": True, "text": True}


def _run_smoke_twice(command: list[str]):
    """Runs ``command``, then again with resume=true (which only re-reports); returns the second run."""
    import subprocess

    for attempt in range(2):
        done = subprocess.run([*command, *(["resume=true"] if attempt else [])], **TEXT)
        assert done.returncode == 0, done.stderr[-3000:]
    return done


def test_ppo_finetune_recipe_experiment_on_held_out_training_views(bc_policies, tmp_path):
    """test=false skips the test grid; PPO on train90's 3 views is checked on train45's 5 (BC's
    training views), the 2 it skipped marked unseen; the residual without image features is its own run."""
    import json
    import subprocess

    options = ["test=false", "ppo.views=train90", "select.views=train45", "ppo.residual_image_features=false"]
    done = _run_smoke_twice(_smoke_command(bc_policies["camvla"], tmp_path, *options))
    run = tmp_path / "Lift_Panda" / "camera_residual_noimage" / "seed0"
    assert "is finished" in done.stdout + done.stderr
    assert not {"eval_before", "eval_after", "eval_test_iid"} & {p.name for p in run.iterdir()}
    for who in ("bc", "after"):
        select = json.loads((run / "eval_select" / who / "results.json").read_text())
        seen = {v["azimuth_deg"]: v["seen"] for v in select["per_view"]}
        assert seen == {-90.0: True, -45.0: False, 0.0: True, 45.0: False, 90.0: True}
    assert "selection set: after PPO" in (run / "results.md").read_text()
    info = json.loads((run / "run.json").read_text())
    assert info["ppo_config"]["residual_image_features"] is False
    # BC's selection episodes are kept beside the policy for its other PPO runs: re-measured from there
    first = json.loads((run / "eval_select" / "bc" / "results.json").read_text())
    shutil.rmtree(run / "eval_select" / "bc")
    done = subprocess.run([*_smoke_command(bc_policies["camvla"], tmp_path, *options), "resume=true"], **TEXT)
    assert done.returncode == 0 and "BC's episodes from" in done.stdout + done.stderr, done.stderr[-3000:]
    again = json.loads((run / "eval_select" / "bc" / "results.json").read_text())
    assert again["episodes"] == first["episodes"] and again["per_view"] == first["per_view"]


def test_bc_evaluation_cache_key_is_the_episodes_and_the_policy_bytes(bc_policies, tmp_path):
    """Two runs share BC's evaluation exactly when their episodes are the same (views, placements,
    hand-eye, rendering, env, instruction) and the policy file is; seen labels and workers do not count,
    and the shared episodes are summarised under the reading run's seen views."""
    import dataclasses
    import sys
    from pathlib import Path

    from camvla_suite.data.demos import EnvSpec
    from evaluation import EvalConfig, summarize

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    import ppo_finetune

    init = tmp_path / "train" / "policy.pt"
    init.parent.mkdir()
    shutil.copy(bc_policies["camvla"], init)
    spec = EnvSpec("Lift", horizon=150)
    views = [-90.0, -45.0, 0.0, 45.0, 90.0]
    config = EvalConfig(views=views, seen_azimuths=[-90.0, 0.0, 90.0], episodes=2, seed=7, placements="distinct")

    def key(c, instruction=INSTRUCTION, env=spec):
        return ppo_finetune.bc_eval_cache(init, c, env, instruction)

    path = key(config)
    assert path.parent.parent == init.parent / "ppo_evals"
    relabelled = dataclasses.replace(config, seen_azimuths=views, workers=1, progress=False, out_dir=tmp_path)
    assert key(relabelled) == path
    for change in ({"episodes": 3}, {"seed": 8}, {"hand_eye": "ground_truth"}, {"render_quality": "full"}):
        assert key(dataclasses.replace(config, **change)) != path, change
    assert key(config, instruction="stack the cubes") != path
    assert key(config, env=dataclasses.replace(spec, base_yaw_deg=90.0)) != path
    init.write_bytes(init.read_bytes() + b"retrained")
    assert key(config) != path

    episodes = [
        {
            "view_index": i,
            "azimuth_deg": a,
            "episode": 0,
            "seed": 7 + 2 * i,
            "success": i % 2 == 0,
            "length": 50,
            "rot_err_deg": 1.0,
            "trans_err_cm": 0.5,
        }
        for i, a in enumerate(views)
    ]
    measured = {"config": config.to_dict(), "episodes": episodes, **summarize(episodes, config.grid(), [-90, 0, 90])}
    assert measured["summary"]["views_unseen"] == 2
    out = ppo_finetune.relabel(measured, relabelled, views)
    assert out["summary"]["views_unseen"] == 0 and out["summary"]["success_seen"] == 0.6
    assert out["config"]["seen_azimuths"] == views and out["episodes"] == episodes


@pytest.mark.parametrize("frame", ["camera", "base"])
def test_ppo_finetune_script_smoke_per_frame(bc_policies, tmp_path, frame):
    """``experiments/ppo_finetune.py debug=ppo_smoke``: before, the start check, PPO, after, the table;
    run again with resume=true it only re-reports."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    command = _smoke_command(
        bc_policies["camvla" if frame == "camera" else "baseline"], tmp_path, f"action_frame={frame}"
    )
    done = _run_smoke_twice(command)
    run = tmp_path / "Lift_Panda" / f"{frame}_residual" / "seed0"
    info = json.loads((run / "run.json").read_text())
    assert info["timesteps"] == 128 and "is finished" in done.stdout + done.stderr
    assert {"eval_before", "eval_after", "eval_start_check", "eval_select"} <= {p.name for p in run.iterdir()}
    for who in ("bc", "after"):  # the training views only (views 0 and 45 of train45), 1 placement each
        select = json.loads((run / "eval_select" / who / "results.json").read_text())
        assert sorted({e["azimuth_deg"] for e in select["episodes"]}) == [-90.0, -45.0, 0.0, 45.0, 90.0]
    for who in ("bc", "after"):  # the test views (0 and 10) again, every episode its own placement
        iid = json.loads((run / "eval_test_iid" / who / "results.json").read_text())
        assert iid["config"]["placements"] == "distinct" and iid["config"]["seed"] == 4_000_000
        assert sorted((e["azimuth_deg"], e["seed"]) for e in iid["episodes"]) == [(0.0, 4_000_000), (10.0, 4_000_001)]
    assert "after PPO" in (run / "results.md").read_text()
    if frame != "camera":
        return
    # a larger budget continues the finished run and keeps its 128-step test evaluation
    done = subprocess.run([*command, "resume=true", "ppo.total_timesteps=192"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((run / "run.json").read_text())["timesteps"] == 192
    assert (run / "eval_after_128" / "results.json").is_file() and (run / "eval_after" / "results.json").is_file()
    assert (run / "eval_select_128" / "after" / "results.json").is_file()
    assert (run / "eval_select" / "after" / "results.json").is_file()
    assert (run / "eval_test_iid_128" / "after" / "results.json").is_file()
    assert "after 128 env steps" in (run / "results.md").read_text()
    # another recipe on resume is an error naming what changed
    done = subprocess.run([*command, "resume=true", "ppo.learning_rate=0.0003"], capture_output=True, text=True)
    assert done.returncode != 0 and "learning_rate: 0.0001 -> 0.0003" in done.stderr
    # the failure-mode diagnostic replays the fine-tuned policy's test episodes exactly
    sys.path.insert(0, str(root / "experiments"))
    import failure_modes

    rows = failure_modes.main(
        ["--results", str(run / "eval_after" / "results.json"), "--ppo-run", str(run), "--episodes", "all"]
    )
    after = json.loads((run / "eval_after" / "results.json").read_text())
    assert len(rows) == len(after["episodes"]) and all(r["success"] == r["recorded_success"] for r in rows)
    assert all(r["class"] in failure_modes.CLASSES for r in rows)
    assert "0 ended differently" in (run / "eval_after" / "failure_modes.md").read_text()


def test_from_scratch_ppo_has_no_critic_warm_up(tmp_path):
    """``init=none``: no BC start to keep, so the actor learns from the first update (a warm-up
    would wait for a critic that a success-only reward without successes never gives)."""
    import csv
    import json
    import subprocess

    command = _smoke_command("none", tmp_path, "action_frame=base", "test=false", "ppo.critic_warmup_max_steps=96")
    done = subprocess.run(command, **TEXT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "init=none: no critic warm-up" in done.stdout + done.stderr
    run = tmp_path / "Lift_Panda" / "base_scratch" / "seed0"
    assert json.loads((run / "run.json").read_text())["ppo_config"]["critic_warmup_max_steps"] == 0
    with open(run / "train_log.csv") as f:
        phases = [row["phase"] for row in csv.DictReader(f)]
    assert phases and "warmup" not in phases
