"""Quick-start demo: Lift seen from several views, driven by random camera-frame actions.

Wraps Lift/Panda with :class:`wrappers.RandomizeCameraExtrinsics` and
:class:`wrappers.CameraCentricAction` (ground-truth hand-eye), rolls out smooth random
camera-frame actions for one episode per view, and writes an mp4 plus a PNG contact sheet
(first frame of every view, with its azimuth and hand-eye rotation).

Usage:
    python experiments/demo.py                        # 5 views x 40 steps -> outputs/demo/
    python experiments/demo.py --views -90 -45 0 45 90 --steps 60 --out outputs/demo
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v2 as imageio  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import camvla_suite  # noqa: E402
from camvla_suite import geometry  # noqa: E402
from camvla_suite.logs import setup_logging  # noqa: E402
from wrappers.stack import camera_stack  # noqa: E402

log = logging.getLogger("demo")


def smooth_random_actions(rng: np.random.Generator, steps: int, every: int = 8) -> np.ndarray:
    """Piecewise-linear random camera-frame actions (steps, 7), gentle enough to watch."""
    knots = rng.uniform(-1, 1, size=(steps // every + 2, 7)) * np.array([0.8, 0.8, 0.8, 0.2, 0.2, 0.2, 1.0])
    t = np.arange(steps) / every
    actions = np.stack([np.interp(t, np.arange(len(knots)), knots[:, i]) for i in range(7)], axis=1)
    actions[:, 6] = np.sign(actions[:, 6])
    return actions


def main(argv=None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="Lift")
    parser.add_argument("--robot", default="Panda")
    parser.add_argument(
        "--views", type=float, nargs="+", default=[-90.0, -45.0, 0.0, 45.0, 90.0], help="azimuths (deg)"
    )
    parser.add_argument("--steps", type=int, default=40, help="control steps per view")
    parser.add_argument("--size", type=int, default=84, help="observation image size")
    parser.add_argument("--video-size", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    args = parser.parse_args(argv)
    setup_logging()

    env = camvla_suite.make_env(args.task, robot=args.robot, image_size=args.size, render_size=args.video_size)
    views = camvla_suite.ViewGrid([camvla_suite.View(azimuth_deg=a) for a in args.views])
    env = camera_stack(env, views, action_frame="camera", hand_eye="ground_truth")
    rng = np.random.default_rng(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    frames, sheet = [], []
    for i, azimuth in enumerate(tqdm(args.views, desc="views")):
        obs, info = env.reset(seed=args.seed + i, options={"view_index": i})
        R = info["T_base_cam"][:3, :3]
        sheet.append(env.render())
        log.info(
            "azimuth %+6.1f deg: hand-eye rotation %.1f deg from the base axes",
            azimuth,
            np.degrees(geometry.rotation_angle(R)),
        )
        for a_cam in smooth_random_actions(rng, args.steps):
            obs, reward, terminated, truncated, info = env.step(a_cam)
            frames.append(env.render())
            if terminated or truncated:
                break
    env.close()
    video = args.out / "demo.mp4"
    imageio.mimsave(video, frames, fps=20, macro_block_size=1)
    contact = args.out / "views.png"
    imageio.imwrite(contact, np.concatenate(sheet, axis=1))
    log.info("wrote %s (%d frames) and %s", video, len(frames), contact)
    return video


if __name__ == "__main__":
    main()
