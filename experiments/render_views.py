"""Render views of saved demos by replaying their states (no physics re-run).

Usage:
    python experiments/render_views.py dataset=data/Lift_Panda.hdf5 views=train15
    python experiments/render_views.py dataset=data/Lift_Panda.hdf5 views=test image_size=128
    python experiments/render_views.py dataset=data/Lift_Panda.hdf5 views=canonical drift=true
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from camvla_suite.data.render import render_views  # noqa: E402
from camvla_suite.logs import setup_logging  # noqa: E402
from camvla_suite.views import DriftingCamera  # noqa: E402


@hydra.main(config_path="conf", config_name="render_views", version_base="1.3")
def main(cfg: DictConfig) -> None:
    setup_logging()
    files = render_views(
        hydra.utils.to_absolute_path(cfg.dataset),
        cfg.views,
        image_size=cfg.image_size,
        pivot=cfg.pivot,
        drift=DriftingCamera() if cfg.drift else None,
        drift_seed=cfg.drift_seed,
        render_quality=cfg.render_quality,
        overwrite=cfg.overwrite,
        progress=cfg.progress,
        workers=cfg.workers,
    )
    print(f"{len(files)} view files in {files[0].parent}")


if __name__ == "__main__":
    main()
