"""How well do a policy's image features locate the objects? The auxiliary object head's error per
position of the object state, on training demos' frames and on held-out demos' (a diagnostic).

CamVLA-lite's recipe regresses the task's object state from the pooled image features
(``policy.aux_object``). This script runs that head on frames drawn from the run's own demos and
views, split by demo as in training, and reports per position slice of the object state (robosuite's
``*_pos`` and ``*_to_*`` observables, e.g. PickPlaceCan's ``Can_pos`` and ``Can_to_robot0_eef_pos``)
the median and 90th-percentile distance (cm) between the head's estimate and the truth. Equal errors
on both splits: the features generalise across the demos' placements; a policy that still misses its
object in closed loop errs elsewhere (compounding, the action head).

Writes ``<out>/object_probe.json`` and prints one line per split.

Usage:
    python experiments/object_probe.py <run>            # a bc.py run folder (run.json, train/policy.pt)
    # options: --frames 2048 --seed 0 --out DIR (default: the run folder)
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

log = logging.getLogger("object_probe")


def position_slices(task: str, robot: str = "Panda") -> dict[str, slice]:
    """The position slices of a task's object state (names as robosuite's observables)."""
    from camvla_suite.data.demos import EnvSpec

    env = EnvSpec(task, robot=robot).make(camera=None, object_obs=True)
    slices = env.unwrapped.object_slices
    env.close()
    return {name: s for name, s in slices.items() if name.endswith("_pos") or ("_to_" in name and "quat" not in name)}


def slice_errors(predicted: np.ndarray, truth: np.ndarray, slices: dict[str, slice]) -> dict[str, dict[str, float]]:
    """Median and 90th percentile of the distance (cm) between predicted and true positions, per slice."""
    out = {}
    for name, s in slices.items():
        d = 100.0 * np.linalg.norm(np.asarray(predicted)[:, s] - np.asarray(truth)[:, s], axis=-1)
        out[name] = {"median_cm": float(np.median(d)), "p90_cm": float(np.percentile(d, 90)), "frames": int(len(d))}
    return out


def probe(run: str | os.PathLike, frames: int = 2048, seed: int = 0) -> dict:
    """The head's errors on ``frames`` frames of each split (fewer if a split has fewer)."""
    import torch

    from camvla_suite.data.dataset import DemoDataset, collate
    from policies.camvla_lite import CamVLALite

    run = Path(run)
    info = json.loads((run / "run.json").read_text())
    if len(info["demos"]) != 1:
        raise ValueError(f"{run}: object_probe reads a single-task run, this one trained on {len(info['demos'])} tasks")
    policy = CamVLALite.load(run / "train" / "policy.pt").eval()
    c = policy.config
    if policy.object_head is None:
        raise ValueError(f"{run}: the policy has no auxiliary object head (policy.aux_object={c.aux_object})")
    env = info["config"]["env"]
    slices = position_slices(env["task"], env["robot"])
    views = info["views"][0]
    out = {"run": str(run), "task": env["task"], "splits": {}}
    for split in ("train", "valid"):
        ds = DemoDataset(
            info["demos"][0],
            views,
            chunk=c.chunk,
            action_frame=c.action_frame,
            state_frame=c.state_frame,
            split=split,
            in_memory=False,
            images=True,
            object_state=True,
        )
        idx = np.random.default_rng([seed, len(split)]).choice(len(ds), min(int(frames), len(ds)), replace=False)
        predicted, truth = [], []
        with torch.no_grad():
            for i in range(0, len(idx), 128):
                batch = collate([ds[int(j)] for j in idx[i : i + 128]])
                predicted.append(policy.predict_object(batch).numpy())
                truth.append(np.asarray(batch["object"], dtype=np.float64))
        errors = slice_errors(np.concatenate(predicted), np.concatenate(truth), slices)
        out["splits"][split] = {"demos": len(ds.demos), "samples": len(ds), "errors": errors}
        shown = ", ".join(f"{k} {v['median_cm']:.2f} cm (p90 {v['p90_cm']:.2f})" for k, v in errors.items())
        log.info("%s (%d demos, %d frames): %s", split, len(ds.demos), len(idx), shown)
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="a bc.py run folder (with run.json and train/policy.pt)")
    p.add_argument("--frames", type=int, default=2048, help="frames per split (default 2048)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="output folder (default: the run folder)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    import torch

    torch.set_num_threads(1)
    result = probe(args.run, args.frames, args.seed)
    from camvla_suite.logs import write_json

    out = Path(args.out or args.run)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "object_probe.json", result)
    log.info("wrote %s", out / "object_probe.json")
    return result


if __name__ == "__main__":
    main()
