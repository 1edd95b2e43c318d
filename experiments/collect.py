"""Collect scripted-expert demonstrations into a robomimic-style HDF5 file.

Usage:
    python experiments/collect.py env=Lift n_demos=100          (the file bc.py env=Lift reads)
    python experiments/collect.py env=Stack n_demos=100 resume=true
    python experiments/collect.py env=Lift env.robot=Sawyer path=data/lift_sawyer.hdf5
"""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from camvla_suite.data.demos import collect_demos  # noqa: E402
from camvla_suite.logs import setup_logging  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import defaults  # noqa: E402

defaults.register()  # the env=<task> configs and the noise_tag resolver


@hydra.main(config_path="conf", config_name="collect", version_base="1.3")
def main(cfg: DictConfig) -> None:
    setup_logging()
    report = collect_demos(
        cfg.env.task,
        cfg.n_demos,
        hydra.utils.to_absolute_path(cfg.path),
        robot=cfg.env.robot,
        seed=cfg.seed,
        base_yaw_deg=cfg.env.base_yaw_deg,
        horizon=cfg.env.horizon,
        noise=cfg.noise,
        keep_failed=cfg.keep_failed,
        resume=cfg.resume,
        commit_every=cfg.commit_every,
        progress=cfg.progress,
    )
    print(
        f"{report.path}: {report.demos_in_file} demos (+{report.demos_added}); expert success "
        f"{100 * report.success_rate:.1f}% of {report.episodes_tried} episodes; mean length {report.mean_length:.0f}"
    )


if __name__ == "__main__":
    main()
