"""Env throughput of camvla_suite vs stock robosuite, measured in the same run.

Ours: ``make_env`` (fast rendering, soft reset, :class:`camvla_suite.control.ControlLoop`) +
``RandomizeCameraExtrinsics`` (a random training view per episode), one camera; "ours with
robosuite's step" is the same env stepping through ``rs_env.step`` (the control loop's own share).
Stock: ``robosuite.make`` with the same task, robot, camera and image size, camera observations
on, its default hard reset. All take uniform random actions. They are measured in alternating
rounds (so machine noise hits them alike) and the medians are compared. Printed as ratios;
``--json PATH`` writes them.

Also runs ``--mem-resets`` resets with camera moves and reports the growth of resident memory
after a warm-up (a GL context or texture leak would show here).

Usage:
    python benchmarks/env_throughput.py                    # Lift / Panda / agentview / 84 px
    python benchmarks/env_throughput.py --json outputs/env_throughput.json
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from camvla_suite.logs import setup_logging, write_json  # noqa: E402

log = logging.getLogger("env_throughput")


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


def make_ours(args, control_loop: bool = True):
    import camvla_suite
    from wrappers import RandomizeCameraExtrinsics

    env = camvla_suite.make_env(args.task, robot=args.robot, camera=args.camera, image_size=args.size)
    if not control_loop:
        env._control = None  # robosuite's own env.step
    env = RandomizeCameraExtrinsics(env, views=camvla_suite.ViewGrid.train(15))
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step():
        env.step(rng.uniform(-1, 1, 7))

    def reset():
        env.reset()

    return env, step, reset


def make_stock(args):
    import robosuite

    env = robosuite.make(
        args.task,
        robots=args.robot,
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=True,
        camera_names=args.camera,
        camera_heights=args.size,
        camera_widths=args.size,
        ignore_done=True,
    )
    env.reset()
    rng = np.random.default_rng(0)

    # robosuite renders into whichever GL context is current; with two envs in one process
    # the stock env must claim its own, or it would draw with ours (decimated meshes).
    def current():
        env.sim._render_context_offscreen.gl_ctx.make_current()

    def step():
        current()
        env.step(rng.uniform(-1, 1, 7))

    def reset():
        current()
        env.reset()

    return env, step, reset


def rate(fn, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - start)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="Lift")
    parser.add_argument("--robot", default="Panda")
    parser.add_argument("--camera", default="agentview")
    parser.add_argument("--size", type=int, default=84)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=60, help="steps per round and env")
    parser.add_argument("--resets", type=int, default=4, help="resets per round and env (stock hard resets are slow)")
    parser.add_argument("--mem-resets", type=int, default=1000)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    setup_logging()

    ours_env, ours_step, ours_reset = make_ours(args)
    rsloop_env, rsloop_step, _ = make_ours(args, control_loop=False)
    stock_env, stock_step, stock_reset = make_stock(args)
    for fn in (ours_step, rsloop_step, stock_step):  # warm-up: JIT, caches, first-frame allocations
        rate(fn, 10)
    rates = {k: [] for k in ("ours_step", "rsloop_step", "stock_step", "ours_reset", "stock_reset")}
    for _ in tqdm(range(args.rounds), desc="rounds"):
        rates["ours_step"].append(rate(ours_step, args.steps))
        rates["rsloop_step"].append(rate(rsloop_step, args.steps))
        rates["stock_step"].append(rate(stock_step, args.steps))
        rates["ours_reset"].append(rate(ours_reset, args.resets * 5))
        rates["stock_reset"].append(rate(stock_reset, args.resets))
    stock_env.close()
    rsloop_env.close()
    med = {k: float(np.median(v)) for k, v in rates.items()}

    warmup = 50
    for _ in range(warmup):
        ours_reset()
    rss_start = rss_mb()
    for _ in tqdm(range(args.mem_resets), desc="resets with camera moves"):
        ours_reset()
    rss_growth = rss_mb() - rss_start
    ours_env.close()

    result = {
        "step_speedup": med["ours_step"] / med["stock_step"],
        "control_loop_speedup": float(np.median(np.divide(rates["ours_step"], rates["rsloop_step"]))),
        "reset_speedup": med["ours_reset"] / med["stock_reset"],
        "ours_steps_per_s": med["ours_step"],
        "stock_steps_per_s": med["stock_step"],
        "ours_with_robosuite_step_steps_per_s": med["rsloop_step"],
        "ours_resets_per_s": med["ours_reset"],
        "stock_resets_per_s": med["stock_reset"],
        "rss_growth_mb_over_resets": rss_growth,
        "mem_resets": args.mem_resets,
        "config": {
            "task": args.task,
            "robot": args.robot,
            "camera": args.camera,
            "size": args.size,
            "rounds": args.rounds,
        },
    }
    ours, stock = med["ours_step"], med["stock_step"]
    print(f"step speedup  {result['step_speedup']:6.2f}x  (ours {ours:.1f} vs stock {stock:.1f} steps/s)")
    print(
        f"control loop  {result['control_loop_speedup']:6.2f}x  (ours {ours:.1f} vs ours with robosuite's step "
        f"{med['rsloop_step']:.1f} steps/s; median of per-round ratios)"
    )
    ours, stock = med["ours_reset"], med["stock_reset"]
    print(f"reset speedup {result['reset_speedup']:6.2f}x  (ours {ours:.2f} vs stock {stock:.2f} resets/s)")
    print(f"RSS growth over {args.mem_resets} resets with camera moves: {rss_growth:+.1f} MB")
    write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
