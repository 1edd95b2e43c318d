"""PPO fine-tuning of a BC CamVLA-lite policy (Stable-Baselines3), evaluated before and after.

Usage:
    # residual PPO on the competent BC policies, camera frame (CamVLA) and base frame (baseline)
    python experiments/ppo_finetune.py env=Lift action_frame=camera seed=0 \\
        init=outputs/competence/Lift_Panda/camvla/seed0/train/policy.pt
    python experiments/ppo_finetune.py env=Lift action_frame=base seed=0 \\
        init=outputs/competence/Lift_Panda/baseline/seed0/train/policy.pt
    python experiments/ppo_finetune.py env=Lift init=none action_frame=base       # from-scratch PPO (actor=full)
    python experiments/ppo_finetune.py ... resume=true                             # continue a killed run
    python experiments/ppo_finetune.py ... resume=true ppo.total_timesteps=200000  # extend a finished run
    python experiments/ppo_finetune.py ... debug=ppo_smoke                         # smoke run

Writes ``<out_root>/<task>_<robot>/<name>/seed<k>/`` (name: ``<frame>_<actor>``, ``<frame>_scratch``,
or ``camera_baseresidual`` for ``ppo.residual_frame=base``): ``ppo.zip`` (SB3 checkpoint),
``train_log.csv``, ``learning_curve.csv``,
``eval_curve.csv`` (deterministic success on training views and on unseen views, placements
disjoint from the test placements, vs env steps), ``tb/``; ``eval_before/`` (the BC policy on the
test grid: copied from the BC run's own evaluation when it used the same test episodes),
``eval_start_check/`` (the BC policy on the step-0 curve episodes: the fine-tuning's starting point
must match it), ``eval_after/`` (the fine-tuned policy on the test grid), ``eval_select/{bc,after}/``
(BC and the fine-tuned policy on the training views only, ``select.episodes`` placements each, disjoint
from every other set: where recipes are compared), ``eval_test_iid/{bc,after}`` (both on the test grid
again, every episode its own placement: the main test shares its ``eval.episodes`` placements across all
views, so its episodes are clustered), ``results.md``, ``run.json``. The BC policy's selection and
independent-placement evaluations are also kept beside it (``<init's folder>/ppo_evals/``): its other PPO
runs on the same episodes (another seed of PPO, another recipe) read them instead of rolling out again.

A finished run re-run with ``resume=true`` and a larger ``ppo.total_timesteps`` continues training
from its checkpoint (constant learning rates: the same run as one started at the larger budget); its
earlier evaluations move to ``eval_after_<env steps>/``, ``eval_select_<env steps>/`` and
``eval_test_iid_<env steps>/`` and stay in the report. Any other change of the PPO recipe on resume is an error.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import hydra  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import defaults  # noqa: E402

defaults.register()

log = logging.getLogger(__name__)

#: PPOConfig fields that may differ when a run is resumed (everything else is its recipe)
RESUMABLE_CHANGES = ("total_timesteps", "resume", "progress_bar", "device", "out_dir")  # out_dir: a moved run


def extend_finished(run_dir: Path, pcfg, tested: bool = True) -> bool:
    """True when ``run_dir`` is a finished run (``run.json``, and ``eval_after/`` when ``tested``) still
    to be trained: one that reached fewer env steps than ``pcfg.total_timesteps`` moves ``eval_after/``
    to ``eval_after_<steps>/`` and continues. Raises ValueError when the recipe differs from the run's."""
    info_path, after = run_dir / "run.json", run_dir / "eval_after"
    if not (info_path.is_file() and (not tested or (after / "results.json").is_file())):
        return True
    info = json.loads(info_path.read_text())
    before = info.get("ppo_config", {})
    changed = sorted(
        k for k, v in pcfg.__dict__.items() if k not in RESUMABLE_CHANGES and k in before and before[k] != v
    )
    if changed:
        diff = ", ".join(f"{k}: {before[k]!r} -> {pcfg.__dict__[k]!r}" for k in changed)
        raise ValueError(f"{run_dir} was trained with another PPO recipe ({diff}); use name=<other> for a new run")
    if info["timesteps"] >= pcfg.total_timesteps:
        return False
    steps = info["timesteps"]
    log.info(
        "%s: extending %d -> %d env steps (eval_*_%d/ keep the earlier ones)",
        run_dir,
        steps,
        pcfg.total_timesteps,
        steps,
    )
    if after.is_dir():
        after.rename(run_dir / f"eval_after_{steps}")
    for kind in ("eval_select", "eval_test_iid"):
        if (run_dir / kind / "after").is_dir():
            (run_dir / f"{kind}_{steps}").mkdir(exist_ok=True)
            (run_dir / kind / "after").rename(run_dir / f"{kind}_{steps}" / "after")
    return True


#: EvalConfig fields that must agree for the BC run's own test evaluation to stand in for eval_before
SAME_TEST_EPISODES = ("views", "episodes", "seed", "placements", "hand_eye", "hand_eye_refresh", "horizon", "drift")


def reusable_before(init: Path, wanted: dict, train_interval: int) -> dict | None:
    """The BC run's test results (``<run>/eval/results.json`` beside ``<run>/train/policy.pt``) when
    they were measured on the same test episodes, else None."""
    from evaluation import load_results

    path = init.parent.parent / "eval" / "results.json"
    if init.parent.name != "train" or not path.is_file():
        return None
    results = load_results(path)
    have = results.get("config", {})
    if have.get("train_interval_deg") != train_interval:
        return None
    return results if all(have.get(k) == wanted.get(k) for k in SAME_TEST_EPISODES) else None


#: EvalConfig fields that do not change an episode's outcome (only where it is written or how it is labelled)
NOT_OUTCOME = ("seen_azimuths", "train_interval_deg", "workers", "progress", "videos", "video_scale", "out_dir")


def bc_eval_cache(init: Path, config, spec, instruction: str) -> Path:
    """Where the frozen BC policy ``init``'s evaluation under ``config`` is kept for all its PPO runs:
    ``<init's folder>/ppo_evals/<digest>/results.json``, the digest of the policy file's bytes (a
    retrained policy misses), the env and every ``config`` field that decides the episodes (not the
    seen/unseen labels, which each run sets anew: :func:`relabel`)."""
    import hashlib

    key = {k: v for k, v in config.to_dict().items() if k not in NOT_OUTCOME}
    key.update(
        policy_sha256=hashlib.sha256(Path(init).read_bytes()).hexdigest(),
        env=dataclasses.asdict(spec),
        instruction=instruction,
    )
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return Path(init).parent / "ppo_evals" / digest / "results.json"


def relabel(results: dict, config, train_azimuths) -> dict:
    """``results`` (episodes measured under another run's seen/unseen labels) summarised under ``config``'s."""
    from evaluation import summarize

    grid = config.grid()
    return {
        **results,
        "config": config.to_dict(),
        "train_azimuths": [float(a) for a in train_azimuths],
        "grid": grid.name,
        **summarize(results["episodes"], grid, train_azimuths),
    }


@hydra.main(config_path="conf", config_name="ppo_finetune", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from camvla_suite.data.demos import EnvSpec
    from camvla_suite.logs import setup_logging, write_json
    from camvla_suite.stats import format_rate
    from camvla_suite.tasks import get_task
    from camvla_suite.views import ViewGrid
    from evaluation import EvalConfig, evaluate, format_table, load_results, write_results
    from policies import CamVLALite, PolicyConfig
    from policies.ppo import CHECKPOINT, PPOConfig, finetune, finetuned_policy

    setup_logging()
    started = time.time()
    init = None if str(cfg.init).lower() in ("none", "null", "") else hydra.utils.to_absolute_path(str(cfg.init))
    ppo = OmegaConf.to_container(cfg.ppo, resolve=True)
    if init is None and ppo["actor"] == "residual":
        log.info("init=none: no BC policy to add a residual to; the whole network is the actor (actor=full)")
        ppo["actor"] = "full"
    if init is None and ppo["critic_warmup_max_steps"]:
        # the warm-up keeps the actor at BC until the critic is ready; from scratch there is nothing to keep,
        # and with a success-only reward and no successes the critic cannot explain the returns at all
        log.info("init=none: no critic warm-up (critic_warmup_max_steps=0): actor and critic learn from the start")
        ppo["critic_warmup_max_steps"] = 0
    actor = ppo["actor"] if init else "scratch"
    if actor == "residual" and cfg.action_frame == "camera" and ppo["residual_frame"] == "base":
        actor = "baseresidual"  # the diagnostic (policies.residual): its own run
    if init and not ppo["residual_image_features"]:
        actor += "_noimage"  # the residual without the BC pass's image features: its own run
    if ppo["view_sampling"] == "failures":
        actor += "_hardviews"  # the view curriculum (wrappers.hard_views): its own run
    name = cfg.name or f"{cfg.action_frame}_{actor}"
    run_dir = Path(hydra.utils.to_absolute_path(cfg.out_root)) / f"{cfg.env.task}_{cfg.env.robot}" / name
    run_dir = run_dir / f"seed{cfg.seed}"
    if run_dir.exists() and not cfg.resume:
        if not cfg.overwrite:
            raise FileExistsError(
                f"{run_dir} exists: pass resume=true to continue it, overwrite=true to start again, or name=<other>"
            )
        shutil.rmtree(run_dir)
    scratch_policy = None
    instruction = get_task(cfg.env.task).instruction
    if init is None:
        preset = "baseline" if cfg.action_frame == "base" else "camvla_dagger"
        # no auxiliary object loss: PPO has no object-state labels
        scratch_policy = PolicyConfig.preset(preset, aux_object=0.0, instructions=(instruction,)).to_dict()
    hand_eye = cfg.hand_eye if cfg.action_frame == "camera" else "ground_truth"
    if init is None and hand_eye == "predicted":  # no trained head to predict with: the one sensible choice
        log.info("init=none has no trained geometric head: camera-frame actions are composed with the ground truth")
        hand_eye = "ground_truth"
    pcfg = PPOConfig(
        task=cfg.env.task,
        robot=cfg.env.robot,
        horizon=cfg.env.horizon,
        base_yaw_deg=cfg.env.base_yaw_deg,
        init=init,
        image_size=CamVLALite.load(init).config.image_size if init else PPOConfig.image_size,
        policy=scratch_policy,
        action_frame=cfg.action_frame,
        hand_eye=hand_eye,
        seed=cfg.seed,
        device=cfg.device,
        resume=bool(cfg.resume) and (run_dir / CHECKPOINT).is_file(),  # nothing to continue: start
        out_dir=str(run_dir),
        **ppo,
    )
    spec = EnvSpec(cfg.env.task, robot=cfg.env.robot, horizon=cfg.env.horizon, base_yaw_deg=cfg.env.base_yaw_deg)
    train_azimuths = [v.azimuth_deg for v in ViewGrid.named(pcfg.views)]
    interval = int(round(train_azimuths[1] - train_azimuths[0])) if len(train_azimuths) > 1 else 15
    # the policy's own hand-eye (its head) unless fine-tuning composed with the ground truth
    ground_truth = cfg.action_frame == "camera" and pcfg.hand_eye == "ground_truth"
    hand_eye_eval = {"hand_eye": "ground_truth" if ground_truth else "policy"}

    def test_cfg(out: Path | None) -> EvalConfig:
        options = OmegaConf.to_container(cfg.eval, resolve=True)
        if options["views"] is None:
            options["views"] = f"test_vs_train{interval}"
        options.update(hand_eye_eval)
        return EvalConfig(**options, train_interval_deg=interval, out_dir=out)

    # learning-curve episodes: training views and unseen views, on placements disjoint from the test's
    unseen = [
        a for a in [v.azimuth_deg for v in ViewGrid.named("test")] if min(abs(a - t) for t in train_azimuths) > 1e-6
    ]
    stride = max(1, len(unseen) // int(cfg.curve.unseen_views))
    curve_views = {"train_views": train_azimuths, "unseen_views": unseen[::stride][: int(cfg.curve.unseen_views)]}

    def distinct_eval(policy, out: Path, block: DictConfig, views: EvalConfig) -> dict:
        """``policy`` on the views of ``views``, ``block.episodes`` per view, every episode its own placement
        (kept in ``out``). The frozen BC policy (``init``) is measured once per set of episodes for all its
        PPO runs (:func:`bc_eval_cache`)."""
        if (out / "results.json").is_file():
            return load_results(out / "results.json")
        options = {"episodes": int(block.episodes), "seed": int(block.seed), "placements": "distinct"}
        config = dataclasses.replace(views, **options, videos=0, progress=False, out_dir=out)
        if policy != init:
            return evaluate(policy, spec, config, instruction=instruction, train_azimuths=train_azimuths)
        # the frozen BC policy: another PPO run of it may have measured these very episodes already
        cache = bc_eval_cache(Path(init), config, spec, instruction)
        if cache.is_file():
            log.info("%s: BC's episodes from %s", out, cache.parent)
            result = relabel(load_results(cache), config, train_azimuths)
            write_results(result, out)
            return result
        result = evaluate(policy, spec, config, instruction=instruction, train_azimuths=train_azimuths)
        write_json(cache, result)
        return result

    def curve_eval(policy, out: Path | None) -> list[dict]:
        rows = []
        for split, views in curve_views.items():
            result = evaluate(
                policy,
                spec,
                EvalConfig(
                    views=views,
                    seen_azimuths=train_azimuths,
                    episodes=int(cfg.curve.episodes),
                    seed=int(cfg.curve.seed),
                    placements="distinct",
                    workers=int(cfg.curve.workers),
                    videos=0,
                    progress=False,
                    out_dir=None if out is None else out / split,
                    **hand_eye_eval,
                ),
                instruction=instruction,
                train_azimuths=train_azimuths,
            )
            n = result["summary"]["episodes"]
            k = sum(bool(e["success"]) for e in result["episodes"])
            rows.append({"split": split, "successes": k, "episodes": n, "success": k / n})
            log.info("curve %s: %s", split, format_rate(k / n, n))
        return rows

    results = []
    if init is not None and cfg.test:
        before_dir = run_dir / "eval_before"
        reused = reusable_before(Path(init), test_cfg(None).__dict__, interval)
        if (before_dir / "results.json").is_file():
            results.append(load_results(before_dir / "results.json"))
        elif reused is not None:
            log.info("eval_before: the BC run's own test evaluation (same episodes)")
            before_dir.mkdir(parents=True, exist_ok=True)
            write_json(before_dir / "results.json", reused)
            results.append(reused)
        else:
            results.append(
                evaluate(
                    init,
                    spec,
                    test_cfg(before_dir),
                    label=f"{name} before (BC)",
                    instruction=instruction,
                    train_azimuths=train_azimuths,
                )
            )
    if init is not None:
        check = run_dir / "eval_start_check" / "rows.json"
        if not check.is_file() and pcfg.actor == "residual":
            check.parent.mkdir(parents=True, exist_ok=True)
            write_json(check, curve_eval(CamVLALite.load(init), None))  # BC itself on the step-0 curve episodes
    if cfg.resume and not extend_finished(run_dir, pcfg, tested=bool(cfg.test)):
        out = json.loads((run_dir / "run.json").read_text())
        log.info("%s is finished (%d env steps): re-reporting it", run_dir, out["timesteps"])
        out = {k: out[k] for k in ("checkpoint", "timesteps", "warmup_done", "train_seconds") if k in out}
    else:
        out = finetune(pcfg, evaluate_fn=lambda policy, step: curve_eval(policy, None))
    after_dir = run_dir / "eval_after"
    finetuned = finetuned_policy(pcfg, f"{name} after PPO")  # for the test grid and the selection set
    if cfg.test:
        earlier = {int(p.parent.name.removeprefix("eval_after_")): p for p in run_dir.glob("eval_after_*/results.json")}
        for steps, path in sorted(earlier.items()):
            res = load_results(path)
            res["policy"] = {**res["policy"], "label": f"{name} after {steps:,} env steps"}
            results.append(res)
        if (after_dir / "results.json").is_file():
            results.append(load_results(after_dir / "results.json"))
        else:
            results.append(
                evaluate(finetuned, spec, test_cfg(after_dir), instruction=instruction, train_azimuths=train_azimuths)
            )
    if init is not None:
        # recipes are compared on the selection set: BC and the fine-tuned policy on training views only
        # (select.views: BC's training views when PPO trains on fewer; those it skipped are marked unseen)
        select_views = train_azimuths
        if cfg.select.views is not None:
            select_views = [v.azimuth_deg for v in ViewGrid.named(cfg.select.views)]
        train_views = EvalConfig(
            views=select_views, seen_azimuths=train_azimuths, workers=int(cfg.eval.workers), **hand_eye_eval
        )
        selected = [
            distinct_eval(init, run_dir / "eval_select" / "bc", cfg.select, train_views),
            distinct_eval(finetuned, run_dir / "eval_select" / "after", cfg.select, train_views),
        ]
        if not cfg.test:
            selected[0]["policy"] = {**selected[0]["policy"], "label": f"{name} selection set: BC"}
            selected[1]["policy"] = {**selected[1]["policy"], "label": f"{name} selection set: after PPO"}
            results += selected
        if cfg.test and int(cfg.test_iid.episodes) > 0:  # the test grid again, on independent placements
            distinct_eval(init, run_dir / "eval_test_iid" / "bc", cfg.test_iid, test_cfg(None))
            distinct_eval(finetuned, run_dir / "eval_test_iid" / "after", cfg.test_iid, test_cfg(None))
    table = format_table(results)
    (run_dir / "results.md").write_text(table + "\n")
    write_json(
        run_dir / "run.json",
        {
            "config": OmegaConf.to_container(cfg, resolve=True),
            "ppo_config": pcfg.__dict__,
            **out,
            "summary": {r["policy"]["label"]: r["summary"] for r in results},
            "seconds": time.time() - started,
        },
    )
    print(f"\n{table}\n\nrun folder: {run_dir}")
    return out


if __name__ == "__main__":
    main()
