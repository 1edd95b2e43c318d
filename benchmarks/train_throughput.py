"""Training and evaluation throughput: fp32 vs the precision training chooses, in the same run.

1. Training samples/s of CamVLA-lite (the default run's network, 84 px, batch 64) through the
   trainer's own step (:func:`policies.training.optimization_step`: forward, backward, clipping,
   fused AdamW) with batches from a ``DataLoader`` over an in-memory dataset in DemoDataset's
   format, as in training. Three paths, each round in a fresh process (the allocator setting is
   process-wide) and alternating over ``--rounds`` rounds; medians and ratios to plain fp32:
   ``fp32`` (stock allocator: the old training path), ``fp32+keep`` (fp32 with
   :func:`policies.precision.keep_freed_memory`) and the path training takes on this machine
   (``precision="auto"`` plus the allocator setting on a CPU). A bf16 step's loss is checked
   against fp32's on the same batch and weights.
2. Evaluation rollouts: closed-loop env steps/s (Lift, the env stack of the evaluation harness,
   the policy acting, chunks of 5) with the policy in fp32 and under the chosen precision. The
   harness acts in fp32: one observation at a time, bf16's casts cost more than they save (measured
   0.71x here), and physics dominates a step anyway.

Usage:
    python benchmarks/train_throughput.py                    # about 3 minutes on 2 cores
    python benchmarks/train_throughput.py --json outputs/train_throughput.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from camvla_suite.logs import setup_logging, write_json  # noqa: E402

OBJECT_DIM = 10  # Lift's object state: what the default recipe's auxiliary object head regresses


class _Synthetic:
    """Samples in DemoDataset's format (random images and labels): the step's cost, not learning."""

    def __init__(self, n: int, size: int, chunk: int, seed: int = 0):
        import numpy as np

        rng = np.random.default_rng(seed)
        self.images = rng.integers(0, 256, (n, 3, size, size), dtype=np.uint8)
        self.proprio = rng.normal(size=(n, 8)).astype(np.float32)
        self.action = rng.normal(size=(n, chunk, 7)).astype(np.float32)
        self.hand_eye = rng.normal(size=(n, 6)).astype(np.float32)
        self.object = rng.normal(size=(n, OBJECT_DIM)).astype(np.float32)  # the auxiliary loss's target

    def __len__(self):
        return len(self.images)

    def __getitem__(self, i):
        import torch

        return {
            "image": torch.from_numpy(self.images[i]),
            "proprio": torch.from_numpy(self.proprio[i]),
            "action": torch.from_numpy(self.action[i]),
            "action_is_pad": torch.zeros(len(self.action[i]), dtype=torch.bool),
            "tau": torch.from_numpy(self.hand_eye[i, :3]),
            "omega": torch.from_numpy(self.hand_eye[i, 3:]),
            "object": torch.from_numpy(self.object[i]),
            "instruction": "lift the cube",
        }


def _policy(variant: str, size: int):
    from policies import CamVLALite, PolicyConfig

    return CamVLALite(
        PolicyConfig.preset(
            variant, language="learned", instructions=("lift the cube",), image_size=size, object_dim=OBJECT_DIM
        )
    )


def time_training(precision: str, args, state_dict=None) -> float:
    """Samples/s of ``args.steps`` timed steps (after 3 warm-up steps) in ``precision``."""
    import torch
    from torch.utils.data import DataLoader

    from policies.training import TrainConfig, make_optimizer, optimization_step

    torch.manual_seed(0)
    policy = _policy(args.variant, args.size)
    if state_dict is not None:
        policy.load_state_dict(state_dict)
    policy.train()
    device = torch.device("cpu")
    optimizer = make_optimizer(policy, TrainConfig(lr=1e-4, warmup_steps=0), device)
    loader = DataLoader(_Synthetic(args.batch_size * 8, args.size, 10), batch_size=args.batch_size, shuffle=True)
    batches = iter(loader)

    def step():
        nonlocal batches
        try:
            batch = next(batches)
        except StopIteration:
            batches = iter(loader)
            batch = next(batches)
        optimization_step(policy, optimizer, batch, precision, device)

    for _ in range(3):
        step()
    start = time.perf_counter()
    for _ in range(args.steps):
        step()
    return args.steps * args.batch_size / (time.perf_counter() - start)


def loss_agreement(precision: str, args) -> dict:
    """fp32 and ``precision`` losses of the same weights on the same batch (no augmentation)."""
    import torch

    from policies.precision import autocast

    torch.manual_seed(0)
    policy = _policy(args.variant, args.size).eval()
    batch = next(iter(torch.utils.data.DataLoader(_Synthetic(args.batch_size, args.size, 10, seed=1), args.batch_size)))
    with torch.no_grad():
        fp32 = float(policy(batch)[0])
        with autocast(precision, torch.device("cpu")):
            other = float(policy(batch)[0])
    return {"loss_fp32": fp32, f"loss_{precision}": other, "relative_difference": abs(other - fp32) / abs(fp32)}


def time_rollouts(precision: str, args) -> float:
    """Closed-loop env steps/s: the evaluation harness's env stack with a (random-init) policy acting."""
    import torch

    from camvla_suite.data.demos import EnvSpec
    from evaluation.harness import EvalConfig, _make_eval_env
    from policies.precision import autocast

    torch.manual_seed(0)
    policy = _policy("camvla", args.size).eval()
    env, _ = _make_eval_env(EnvSpec("Lift", horizon=10_000), policy, EvalConfig(views=[0.0, 45.0], workers=1))
    obs, _ = env.reset(seed=0)
    policy.reset("lift the cube")
    with autocast(precision, torch.device("cpu")):
        for _ in range(5):
            obs, *_ = env.step(policy.select_action(obs))
        start = time.perf_counter()
        for _ in range(args.rollout_steps):
            obs, *_ = env.step(policy.select_action(obs))
        rate = args.rollout_steps / (time.perf_counter() - start)
    env.close()
    return rate


def _train_in_child(precision: str, keep: bool, args) -> float:
    """:func:`time_training` in a fresh interpreter (with or without the allocator setting)."""
    import json
    import subprocess
    import sys

    cmd = [sys.executable, __file__, "--child", precision, "--child-keep", str(int(keep))]
    cmd += ["--variant", args.variant, "--size", str(args.size), "--batch-size", str(args.batch_size)]
    cmd += ["--steps", str(args.steps)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return float(json.loads(out.strip().splitlines()[-1])["samples_per_s"])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", default="camvla")
    parser.add_argument("--size", type=int, default=84)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--steps", type=int, default=15, help="timed training steps per round")
    parser.add_argument("--rollout-steps", type=int, default=150, help="timed env steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)  # one timing, in a fresh process
    parser.add_argument("--child-keep", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        import json

        from policies.precision import keep_freed_memory

        if args.child_keep:
            keep_freed_memory()
        print(json.dumps({"samples_per_s": time_training(args.child, args)}))
        return {}
    setup_logging()

    import torch

    from policies.precision import cpu_has_bf16_units, is_glibc, resolve_precision

    chosen = resolve_precision("auto", torch.device("cpu"))
    keeps = is_glibc()  # training calls keep_freed_memory() on a CPU; it takes effect on glibc only
    path = f"{chosen}+keep" if keeps else chosen  # what training does on this machine
    paths = {"fp32": ("fp32", False), "fp32+keep": ("fp32", True), path: (chosen, keeps)}
    if not keeps:
        paths.pop("fp32+keep")
    train = {name: [] for name in paths}
    rollout = {"fp32": [], chosen: []}
    for _ in range(args.rounds):  # alternate, so that a noisy neighbour hits every path alike
        for name, (precision, keep) in paths.items():
            train[name].append(_train_in_child(precision, keep, args))
        for p in rollout:
            rollout[p].append(time_rollouts(p, args))
    med = {k: statistics.median(v) for k, v in train.items()}
    med_roll = {k: statistics.median(v) for k, v in rollout.items()}
    result = {
        "cpu_has_bf16_units": cpu_has_bf16_units(),
        "torch_threads": torch.get_num_threads(),
        "chosen_precision": chosen,
        "variant": args.variant,
        "image_size": args.size,
        "batch_size": args.batch_size,
        "training_path": path,
        "train_samples_per_s": med,
        "train_ratio": med[path] / med["fp32"],
        "train_ratio_precision_only": (med[path] / med["fp32+keep"] if "fp32+keep" in med else med[path] / med["fp32"]),
        "train_rounds": train,
        "rollout_env_steps_per_s": med_roll,
        "rollout_ratio": med_roll[chosen] / med_roll["fp32"],
        "loss_agreement": loss_agreement(chosen, args) if chosen != "fp32" else None,
    }
    units, threads = result["cpu_has_bf16_units"], result["torch_threads"]
    print(f"CPU bf16 units (AMX or AVX512-BF16): {units}, {threads} torch threads; chosen precision: {chosen}")
    print(
        f"training ({args.variant}, {args.size} px, batch {args.batch_size}): "
        + ", ".join(f"{k} {v:.0f} samples/s" for k, v in med.items())
        + f"; {path} / fp32: {result['train_ratio']:.2f}x ({result['train_ratio_precision_only']:.2f}x from the "
        "precision alone)"
    )
    print(
        f"evaluation rollouts (Lift, env + policy): fp32 {med_roll['fp32']:.1f} env steps/s, {chosen} "
        f"{med_roll[chosen]:.1f}: {result['rollout_ratio']:.2f}x (evaluation acts in fp32)"
    )
    if result["loss_agreement"]:
        print(f"loss on one batch: {result['loss_agreement']}")
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
