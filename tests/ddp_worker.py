"""``torchrun`` worker of ``tests/test_ddp.py``: tiny CamVLALite runs under DDP, results dumped to a folder.

Every rank runs, in one launch:

1. ``exact``: a deterministic policy (no augmentation, MSE head) on data without padded steps;
   :func:`policies.training.train` initialises the gloo process group from torchrun's environment
   and destroys it at the end. A validation set of odd size gives the ranks unequal shares.
2. ``reference``: augmentation on (so each rank's RNG stream matters), in a process group this
   script creates on a fresh ``FileStore`` (re-initialising on torchrun's store after a destroy can
   hang: pytorch/pytorch#55967), which ``train`` must use and leave up.
3. ``killed``: the same run, whose dataset raises while step 5 is collated (on every rank, so no
   rank is left in a collective).
4. ``resumed``: a differently initialised policy resumed from ``killed``'s step-3 checkpoint.

Each rank writes ``<root>/<run>_rank<r>.pt`` (state dict), ``<root>/<run>_rank<r>.json`` (result and
checkpoint writes) for the test to compare.

Usage::

    python -m torch.distributed.run --standalone --nproc_per_node=2 tests/ddp_worker.py ROOT
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

STEPS, BATCH, CHECKPOINT_EVERY = 6, 8, 3


def exact_setup():
    """(policy, dataset, valid dataset, policy overrides) of the ``exact`` run; shared with the test."""
    from tests.test_training import SyntheticDemos, make_policy

    train_ds, valid_ds = SyntheticDemos(32), SyntheticDemos(7, seed=1)
    for ds in (train_ds, valid_ds):
        ds.pad[:] = False  # a per-sample mean loss: DDP's averaged gradient is the full-batch one
    return make_policy(crop=0), train_ds, valid_ds


def run_config(root: Path, name: str, **overrides):
    from tests.test_training import config

    base = {"steps": STEPS, "batch_size": BATCH, "checkpoint_every": CHECKPOINT_EVERY, "log_every": 2}
    return config(root, **{**base, **overrides, "out_dir": str(root / name)})


def main(root: Path) -> None:
    import torch
    import torch.distributed as dist

    import policies.training as training
    from tests.test_training import SyntheticDemos, make_policy

    torch.set_num_threads(1)
    writes = []
    real_save = training.atomic_torch_save

    def counting_save(obj, path):
        writes.append(Path(path).name)
        return real_save(obj, path)

    training.atomic_torch_save = counting_save  # counts checkpoint writes on this rank

    def dump(name: str, policy, result: dict | None) -> None:
        rank = int(os.environ["RANK"])
        if policy is not None:
            torch.save(policy.state_dict(), root / f"{name}_rank{rank}.pt")
        info = {"result": result, "checkpoint_writes": list(writes), "group_up": dist.is_initialized()}
        (root / f"{name}_rank{rank}.json").write_text(json.dumps(info))
        writes.clear()

    policy, train_ds, valid_ds = exact_setup()
    result = training.train(policy, train_ds, run_config(root, "exact", eval_every=3), valid_dataset=valid_ds)
    dump("exact", policy, result)

    store = dist.FileStore(str(root / "filestore"), int(os.environ["WORLD_SIZE"]))
    dist.init_process_group("gloo", store=store, rank=int(os.environ["RANK"]), world_size=int(os.environ["WORLD_SIZE"]))
    policy = make_policy()
    dump("reference", policy, training.train(policy, SyntheticDemos(32), run_config(root, "reference")))

    share = BATCH // 2
    # Normalisation reads 32 samples; then step s reads calls 32 + (s-1)*share + 1 .. 32 + s*share.
    crashing = SyntheticDemos(32, fail_on_call=32 + 4 * share + 1)
    cfg = run_config(root, "killed")
    try:
        training.train(make_policy(), crashing, cfg)
    except RuntimeError as e:
        assert "simulated kill" in str(e), e
    else:
        raise AssertionError("the killed run did not fail")
    dump("killed", None, None)

    resumed = make_policy(seed=99)
    dump("resumed", resumed, training.train(resumed, SyntheticDemos(32), cfg, resume=True))
    dist.destroy_process_group()


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: `tests` is a package
    main(Path(sys.argv[1]))
