"""Evaluate saved CamVLA-lite policies over a view grid (evaluation.harness).

Usage:
    python experiments/evaluate.py checkpoint=outputs/bc/Lift_Panda/camvla/train/policy.pt
    python experiments/evaluate.py checkpoint=[<baseline>/policy.pt,<camvla>/policy.pt]   # one plot
    python experiments/evaluate.py checkpoint=... eval.hand_eye=noisy eval.noise_deg=10
    python experiments/evaluate.py checkpoint=... eval.drift=true eval.episodes=20

The env (task, robot, horizon, base yaw, the demos' model seed), the instruction and the training
views come from the ``run.json`` that ``bc.py`` writes beside the run; without one, from ``env``.
Writes, per policy, ``<out_dir>/<label>/`` (results.json, per_view.csv, success_vs_azimuth.png,
videos/) and, for several, ``<out_dir>/success_vs_azimuth.png`` and ``<out_dir>/results.md``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import hydra  # noqa: E402
from omegaconf import DictConfig, ListConfig, OmegaConf  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import defaults  # noqa: E402

defaults.register()


def run_info(checkpoint: Path) -> dict | None:
    """``run.json`` of the bc.py run a checkpoint belongs to (``<run>/train/policy.pt``), if any."""
    for folder in (checkpoint.parent, checkpoint.parent.parent):
        path = folder / "run.json"
        if path.is_file():
            info = json.loads(path.read_text())
            if "demos" in info:  # not a PPO run's run.json
                return info
    return None


def env_of(checkpoint: Path, cfg: DictConfig):
    """``(spec, instruction, train_azimuths, label)`` for one checkpoint."""
    from camvla_suite.data.demos import EnvSpec, open_demos, read_spec
    from camvla_suite.tasks import get_task
    from camvla_suite.views import ViewGrid

    info = run_info(checkpoint)
    if info is not None:
        with open_demos(info["demos"][0]) as f:
            spec = read_spec(f)
            instruction = str(f["data"].attrs["instruction"])
        azimuths = info["train_azimuths"]
        if cfg.train_interval_deg is not None:
            azimuths = [v.azimuth_deg for v in ViewGrid.train(int(cfg.train_interval_deg))]
        return spec, instruction, azimuths, info["name"]
    env = cfg.env
    spec = EnvSpec(env.task, robot=env.robot, horizon=env.horizon, base_yaw_deg=env.base_yaw_deg)
    interval = int(cfg.train_interval_deg or 15)
    return spec, get_task(env.task).instruction, [v.azimuth_deg for v in ViewGrid.train(interval)], None


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> list[dict]:
    from camvla_suite.logs import setup_logging
    from evaluation.harness import EvalConfig, evaluate, format_table, plot_success_vs_azimuth
    from policies import CamVLALite

    setup_logging()
    paths = cfg.checkpoint if isinstance(cfg.checkpoint, ListConfig) else [cfg.checkpoint]
    paths = [Path(hydra.utils.to_absolute_path(str(p))) for p in paths]
    for path in paths:
        if not path.is_file():
            raise FileNotFoundError(f"checkpoint={path}: no such file")
    jobs, labels = [], []
    for path in paths:
        spec, instruction, azimuths, label = env_of(path, cfg)
        label = label or CamVLALite.load(path).config.variant
        while label in labels:
            label += "'"
        labels.append(label)
        jobs.append((path, spec, instruction, azimuths, label))
    out_root = cfg.out_dir or f"outputs/evaluate/{labels[0]}_{time.strftime('%Y-%m-%d_%H-%M-%S')}"
    out_root = Path(hydra.utils.to_absolute_path(out_root))
    results = []
    for path, spec, instruction, azimuths, label in jobs:
        options = OmegaConf.to_container(cfg.eval, resolve=True)
        interval = int(round(azimuths[1] - azimuths[0])) if len(azimuths) > 1 else 15
        options["train_interval_deg"] = interval  # marks a list of azimuths seen / unseen
        if options["views"] is None:
            options["views"] = f"test_vs_train{interval}"
        out_dir = out_root / label if len(jobs) > 1 else out_root
        eval_cfg = EvalConfig(**options, out_dir=out_dir)
        results.append(evaluate(path, spec, eval_cfg, instruction, train_azimuths=azimuths, label=label))
    table = format_table(results)
    if len(results) > 1:
        plot_success_vs_azimuth(results, out_root / "success_vs_azimuth.png")
    (out_root / "results.md").write_text(table + "\n")
    print(f"\n{table}\n\nwritten to {out_root}")
    return results


if __name__ == "__main__":
    main()
