"""Data throughput: replay rendering vs live stepping, and DataLoader samples/s, in one run.

1. Images/s of live stepping with camera observations (our env, one 84x84 camera, the scripted
   expert acting) vs images/s of rendering the same number of frames from saved states (what
   ``render_views`` does: no physics). Reported as a ratio.
2. Samples/s of a torch DataLoader over the rendered dataset, lazy (images read per sample) with
   ``--workers`` worker processes, and in memory.

Usage:
    python benchmarks/data_throughput.py                 # Lift, 4 demos, 2 views, 2 workers
    python benchmarks/data_throughput.py --json outputs/data_throughput.json
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


from camvla_suite.logs import setup_logging, write_json  # noqa: E402


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="Lift")
    parser.add_argument("--demos", type=int, default=4)
    parser.add_argument("--size", type=int, default=84)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    setup_logging()

    import torch

    from camvla_suite.data.dataset import DemoDataset, collate
    from camvla_suite.data.demos import collect_demos, open_demos, read_spec
    from camvla_suite.data.render import render_demo, render_views
    from camvla_suite.envs import make_orbit
    from camvla_suite.experts import make_expert
    from camvla_suite.views import View
    from wrappers import RandomizeCameraExtrinsics

    workdir = Path(tempfile.mkdtemp(prefix="camvla_data_bench_"))
    path = workdir / f"{args.task}.hdf5"
    collect_demos(args.task, args.demos, path, progress=False)
    with open_demos(path) as f:
        spec = read_spec(f)
        seeds = [int(f["data"][n].attrs["seed"]) for n in sorted(f["data"].keys())]
        frames = int(f["data"].attrs["total"])

    # live: step the expert with a camera rendering every observation
    env = RandomizeCameraExtrinsics(spec.make(camera="agentview", image_size=args.size), views=View(azimuth_deg=30))
    expert = make_expert(args.task, env)
    start, live_images = time.perf_counter(), 0
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        expert.reset()
        for _ in range(spec.horizon):
            obs, _, _, _, info = env.step(expert.act(obs))
            live_images += 1
            if info["success"]:
                break
    live_rate = live_images / (time.perf_counter() - start)
    env.close()

    # replay: render the saved states from the same camera (the env is built once, outside the clock)
    env = spec.make(camera="agentview", image_size=args.size)
    env.reset(seed=0)
    pose = make_orbit(env).camera_pose(View(azimuth_deg=30))
    with open_demos(path) as f:
        start = time.perf_counter()
        for name in f["data"]:
            render_demo(env.unwrapped, f["data"][name], [pose])
        replay_rate = frames / (time.perf_counter() - start)
    env.close()
    render_views(path, [View(azimuth_deg=0), View(azimuth_deg=30)], image_size=args.size, progress=False)

    rates = {}
    for name, in_memory, workers in (("lazy", False, args.workers), ("in_memory", True, 0)):
        ds = DemoDataset(path, split="all", in_memory=in_memory, chunk=10, action_frame="camera")
        loader = torch.utils.data.DataLoader(
            ds, batch_size=args.batch_size, shuffle=True, num_workers=workers, collate_fn=collate
        )
        for _ in loader:  # warm-up epoch (worker start-up, file opening)
            pass
        start, n = time.perf_counter(), 0
        for _ in range(3):
            for batch in loader:
                n += len(batch["image"])
        rates[name] = n / (time.perf_counter() - start)

    result = {
        "replay_vs_live_images_ratio": replay_rate / live_rate,
        "live_images_per_s": live_rate,
        "replay_images_per_s": replay_rate,
        "loader_samples_per_s_lazy": rates["lazy"],
        "loader_samples_per_s_in_memory": rates["in_memory"],
        "config": {
            "task": args.task,
            "demos": args.demos,
            "frames": frames,
            "size": args.size,
            "workers": args.workers,
        },
    }
    ratio = result["replay_vs_live_images_ratio"]
    print(f"replay rendering {replay_rate:.0f} img/s vs live stepping {live_rate:.0f} img/s: {ratio:.2f}x")
    lazy, eager = rates["lazy"], rates["in_memory"]
    print(f"DataLoader: {lazy:.0f} samples/s lazy ({args.workers} workers), {eager:.0f} in memory")
    write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
