"""Success rate of the scripted experts on seeded episodes.

Rolls out each task's expert (:mod:`camvla_suite.experts`) on seeds 0..N-1 with robosuite's default
placement randomisation and no rendering, stopping an episode a few steps after its first success
(an episode counts as a success if the task still holds then), and prints a table: task, robot,
success rate, mean steps to the first success and mean episode length.

Usage:
    python experiments/expert_success.py                                  # all tasks, Panda, 50 seeds
    python experiments/expert_success.py --tasks Lift --robot Sawyer --episodes 20
    python experiments/expert_success.py --tasks Lift --base-yaw-deg 30 --noise 0.1 --json out.json
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import camvla_suite  # noqa: E402
from camvla_suite.experts import make_expert  # noqa: E402
from camvla_suite.logs import setup_logging, write_json  # noqa: E402
from camvla_suite.tasks import TASKS, get_task  # noqa: E402

log = logging.getLogger("expert_success")


def rollout(env, expert, seed: int, horizon: int, extra_steps: int) -> dict[str, Any]:
    """One episode; stops ``extra_steps`` after the first success.

    Returns:
        ``{"seed", "success", "first_success" (step index + 1, or None), "length", "phase"}``.
    """
    obs, info = env.reset(seed=seed)
    expert.reset()
    first, success, length = None, False, 0
    for t in range(horizon):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        length = t + 1
        success = bool(info["success"])
        if success and first is None:
            first = length
        if (first is not None and length >= first + extra_steps) or terminated or truncated:
            break
    return {"seed": seed, "success": success, "first_success": first, "length": length, "phase": expert.phase}


def evaluate(
    task: str,
    robot: str,
    episodes: int,
    noise: float,
    base_yaw_deg: float = 0.0,
    horizon: int | None = None,
    extra_steps: int = 5,
) -> dict[str, Any]:
    """Success statistics of one task's expert over seeds ``0..episodes-1``."""
    horizon = horizon or get_task(task).horizon
    env = camvla_suite.make_env(
        task, robot=robot, camera=None, render_quality="full", horizon=horizon + extra_steps, base_yaw_deg=base_yaw_deg
    )
    expert = make_expert(task, env, noise=noise, rng=np.random.default_rng(12345))
    results = []
    for seed in tqdm(range(episodes), desc=f"{task}/{robot}", leave=False):
        results.append(rollout(env, expert, seed, horizon, extra_steps))
        if not results[-1]["success"]:
            log.info("%s/%s seed %d failed in phase %r", task, robot, seed, results[-1]["phase"])
    env.close()
    firsts = [r["first_success"] for r in results if r["success"]]
    return {
        "task": task,
        "robot": robot,
        "base_yaw_deg": base_yaw_deg,
        "noise": noise,
        "episodes": episodes,
        "horizon": horizon,
        "success_rate": float(np.mean([r["success"] for r in results])),
        "mean_steps_to_success": float(np.mean(firsts)) if firsts else float("nan"),
        "mean_length": float(np.mean([r["length"] for r in results])),
        "failed_seeds": [r["seed"] for r in results if not r["success"]],
        "episodes_detail": results,
    }


def format_table(rows: list[dict[str, Any]]) -> str:
    header = f"{'task':<18} {'robot':<8} {'yaw':>5} {'noise':>5} {'success':>8} {'steps_to_succ':>13} {'mean_len':>8}"
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r['task']:<18} {r['robot']:<8} {r['base_yaw_deg']:>5.0f} {r['noise']:>5.2f} "
            f"{100 * r['success_rate']:>7.0f}% {r['mean_steps_to_success']:>13.1f} {r['mean_length']:>8.1f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=sorted(TASKS))
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--robot", default="Panda")
    parser.add_argument("--noise", type=float, default=0.0, help="std of the experts' action noise")
    parser.add_argument("--base-yaw-deg", type=float, default=0.0, help="rotate the robot base about the vertical")
    parser.add_argument("--horizon", type=int, default=None, help="control steps (default: the task's horizon)")
    parser.add_argument("--extra-steps", type=int, default=5, help="steps run after the first success")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    setup_logging()
    for name in ("robosuite", "robosuite_logs"):
        logging.getLogger(name).setLevel(logging.WARNING)
    if args.verbose:
        logging.getLogger("camvla_suite.experts").setLevel(logging.DEBUG)

    rows = []
    for task in args.tasks:
        row = evaluate(task, args.robot, args.episodes, args.noise, args.base_yaw_deg, args.horizon, args.extra_steps)
        log.info("%s/%s: %.0f%% success", task, args.robot, 100 * row["success_rate"])
        rows.append(row)
    print(format_table(rows))
    write_json(args.json, rows)
    return rows


if __name__ == "__main__":
    main()
