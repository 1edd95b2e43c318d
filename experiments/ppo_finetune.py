"""PPO fine-tuning of a BC CamVLA-lite policy (Stable-Baselines3), evaluated before and after.

Usage:
    python experiments/ppo_finetune.py env=Lift init=outputs/bc/Lift_Panda/camvla/train/policy.pt action_frame=camera
    python experiments/ppo_finetune.py env=Lift init=outputs/bc/Lift_Panda/baseline/train/policy.pt action_frame=base
    python experiments/ppo_finetune.py env=Lift init=none action_frame=base       # from-scratch PPO
    python experiments/ppo_finetune.py ... resume=true                             # continue a killed run
    python experiments/ppo_finetune.py ... debug=ppo_smoke                              # smoke run

Writes ``<out_root>/<task>_<robot>/<name>/``: ``ppo.zip`` (SB3 checkpoint), ``policy.pt`` (the
fine-tuned weights as a CamVLA-lite checkpoint), ``learning_curve.csv``, ``tb/``,
``eval_before/`` (the BC policy as trained), ``eval_start/`` (the same weights re-planning every
step, as PPO's actor acts: its starting point) and ``eval_after/`` (the BC harness on the test
grid), ``results.md``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
import logging  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import hydra  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import defaults  # noqa: E402

defaults.register()

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="ppo_finetune", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from camvla_suite.data.demos import EnvSpec
    from camvla_suite.logs import setup_logging, write_json
    from camvla_suite.tasks import get_task
    from camvla_suite.views import ViewGrid
    from evaluation import EvalConfig, evaluate, format_table
    from policies import CamVLALite, PolicyConfig
    from policies.ppo import PPOConfig, finetune

    setup_logging()
    init = None if str(cfg.init).lower() in ("none", "null", "") else hydra.utils.to_absolute_path(str(cfg.init))
    name = cfg.name or f"{cfg.action_frame}_{'bc' if init else 'scratch'}"
    run_dir = Path(hydra.utils.to_absolute_path(cfg.out_root)) / f"{cfg.env.task}_{cfg.env.robot}" / name
    if run_dir.exists() and not cfg.resume:
        if not cfg.overwrite:
            raise FileExistsError(
                f"{run_dir} exists: pass resume=true to continue it, overwrite=true to start again, or name=<other>"
            )
        shutil.rmtree(run_dir)
    scratch_policy = None
    if init is None:
        preset = "baseline" if cfg.action_frame == "base" else "camvla_dagger"
        # no auxiliary object loss: PPO has no object-state labels
        scratch_policy = PolicyConfig.preset(
            preset, aux_object=0.0, instructions=(get_task(cfg.env.task).instruction,)
        ).to_dict()
    hand_eye = cfg.hand_eye if cfg.action_frame == "camera" else "ground_truth"
    if init is None and hand_eye == "predicted":  # no trained head to predict with: the one sensible choice
        log.info("init=none has no trained geometric head: camera-frame actions are composed with the ground truth")
        hand_eye = "ground_truth"
    ppo = OmegaConf.to_container(cfg.ppo, resolve=True)
    pcfg = PPOConfig(
        task=cfg.env.task,
        robot=cfg.env.robot,
        horizon=cfg.env.horizon,
        base_yaw_deg=cfg.env.base_yaw_deg,
        init=init,
        policy=scratch_policy,
        action_frame=cfg.action_frame,
        hand_eye=hand_eye,
        seed=cfg.seed,
        device=cfg.device,
        resume=cfg.resume,
        out_dir=str(run_dir),
        **ppo,
    )
    spec = EnvSpec(cfg.env.task, robot=cfg.env.robot, horizon=cfg.env.horizon, base_yaw_deg=cfg.env.base_yaw_deg)
    train_azimuths = [v.azimuth_deg for v in ViewGrid.named(pcfg.views)]
    interval = int(round(train_azimuths[1] - train_azimuths[0])) if len(train_azimuths) > 1 else 15

    def eval_cfg(out: Path, **extra) -> EvalConfig:
        options = OmegaConf.to_container(cfg.eval, resolve=True)
        if options["views"] is None:
            options["views"] = f"test_vs_train{interval}"
        return EvalConfig(**options, train_interval_deg=interval, out_dir=out, **extra)

    camera_predicted = cfg.action_frame == "camera" and pcfg.hand_eye == "predicted"
    hand_eye = {} if cfg.action_frame == "base" else {"hand_eye": "predicted" if camera_predicted else "ground_truth"}
    frozen_head = {"hand_eye_policy": init} if camera_predicted else {}  # the head the envs use in fine-tuning

    def evaluated(policy_path, folder: str, label: str, **extra) -> dict:
        """The BC harness on ``policy_path`` (read back from ``folder`` when a resumed run has it)."""
        if (run_dir / folder / "results.json").is_file():
            return json.loads((run_dir / folder / "results.json").read_text())
        cfg_eval = eval_cfg(run_dir / folder, **hand_eye, **extra)
        return evaluate(policy_path, spec, cfg_eval, label=f"{name} {label}", train_azimuths=train_azimuths)

    results = []
    if init is not None:
        results.append(evaluated(init, "eval_before", "before (BC, chunks of k)"))
        # PPO's actor re-plans every step: the same BC weights executed that way are its starting point
        start = CamVLALite.load(init)
        start.config = start.config.replace(n_action_steps=1)
        start_path = start.save(run_dir / "start_policy.pt")
        results.append(evaluated(start_path, "eval_start", "start (BC, k=1)", **frozen_head))
    out = finetune(pcfg)
    results.append(evaluated(out["policy"], "eval_after", "after PPO", **frozen_head))
    table = format_table(results)
    (run_dir / "results.md").write_text(table + "\n")
    write_json(
        run_dir / "run.json",
        {
            "config": OmegaConf.to_container(cfg, resolve=True),
            **out,
            "summary": {r["policy"]["label"]: r["summary"] for r in results},
        },
    )
    print(f"\n{table}\n\nrun folder: {run_dir}")
    return out


if __name__ == "__main__":
    main()
