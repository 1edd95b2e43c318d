"""Data-parallel training: ``policies.training.train`` under torchrun with 2 gloo CPU processes.

One launch of ``tests/ddp_worker.py`` (see its docstring for the four runs) is shared by the tests
of this module; with tiny networks it takes about 10 s on two cores.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
from torch.utils.data import default_collate

from policies.training import CHECKPOINT_NAME, POLICY_NAME, _StepBatchSampler, train
from tests.ddp_worker import BATCH, CHECKPOINT_EVERY, STEPS, exact_setup, run_config
from tests.test_training import SyntheticDemos, config, make_policy

pytestmark = [
    pytest.mark.skipif(
        not (dist.is_available() and dist.is_gloo_available()), reason="needs torch.distributed with gloo"
    ),
    pytest.mark.usefixtures("one_torch_thread"),
    pytest.mark.slow,  # two processes, each training
]

WORKER = Path(__file__).with_name("ddp_worker.py")
WORLD_SIZE = 2
RUNS = ("exact", "reference", "killed", "resumed")


@pytest.fixture(scope="module")
def ddp_root(tmp_path_factory) -> Path:
    """The folder the torchrun launch wrote its runs and per-rank dumps to."""
    root = tmp_path_factory.mktemp("ddp")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for key in ("RANK", "LOCAL_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={WORLD_SIZE}"]
    done = subprocess.run(
        [*command, str(WORKER), str(root)],
        cwd=WORKER.parents[1],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, f"torchrun failed ({done.returncode}):\n{(done.stdout + done.stderr)[-6000:]}"
    return root


def state(root: Path, run: str, rank: int) -> dict[str, torch.Tensor]:
    return torch.load(root / f"{run}_rank{rank}.pt", weights_only=True)


def info(root: Path, run: str, rank: int) -> dict:
    return json.loads((root / f"{run}_rank{rank}.json").read_text())


def test_ranks_end_with_bit_identical_parameters_and_metrics(ddp_root):
    for run in ("exact", "reference", "resumed"):
        rank0, rank1 = state(ddp_root, run, 0), state(ddp_root, run, 1)
        for k, v in rank0.items():
            assert torch.equal(v, rank1[k]), (run, k)
        timing = ("seconds", "seconds_total")  # each rank's own wall clock
        result0, result1 = (
            {k: v for k, v in info(ddp_root, run, r)["result"].items() if k not in timing} for r in (0, 1)
        )
        for result in (result0, result1):  # and each rank's segment times
            result["segments"] = [{k: v for k, v in seg.items() if k != "seconds"} for seg in result["segments"]]
        assert result0 == result1, run  # all-reduced: the same on every rank


def test_only_rank_0_writes(ddp_root):
    writes = [CHECKPOINT_NAME] * (STEPS // CHECKPOINT_EVERY)
    assert info(ddp_root, "exact", 0)["checkpoint_writes"] == writes
    assert info(ddp_root, "exact", 1)["checkpoint_writes"] == []
    out = ddp_root / "exact"
    assert sorted(p.name for p in out.iterdir()) == sorted([CHECKPOINT_NAME, POLICY_NAME, "tb"])  # no temp file
    assert len(list((out / "tb").glob("events.out.tfevents.*"))) == 1
    ckpt = torch.load(out / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["step"] == STEPS and ckpt["world_size"] == WORLD_SIZE and ckpt["batch_size"] == BATCH
    rng0, rng1 = (r["torch"] for r in ckpt["rng_per_rank"])
    assert torch.equal(ckpt["rng"]["torch"], rng0) and not torch.equal(rng0, rng1)  # seed + rank streams


def test_group_created_by_train_is_destroyed_and_a_callers_group_is_left(ddp_root):
    assert not info(ddp_root, "exact", 0)["group_up"] and not info(ddp_root, "exact", 1)["group_up"]
    assert all(info(ddp_root, run, r)["group_up"] for run in RUNS[1:] for r in range(WORLD_SIZE))


def _parameters_with_gradient(policy, dataset) -> set[str]:
    """Names of the parameters whose loss gradient is not zero up to rounding.

    A conv bias under a GroupNorm with one channel per group, or the keypoint bias under the spatial
    softmax, cancels out of the output: its gradient is rounding noise, which Adam scales up to
    ``lr``-sized steps, so its value depends on summation order and means nothing.
    """
    policy.zero_grad()
    loss, _ = policy(default_collate([dataset[i] for i in range(len(dataset))]))
    loss.backward()
    norms = {n: float(p.grad.abs().max()) for n, p in policy.named_parameters()}
    policy.zero_grad()
    return {n for n, g in norms.items() if g > 1e-6 * max(norms.values())}


def test_ddp_matches_one_process_with_the_same_global_batch(ddp_root, tmp_path):
    """Mean loss per sample, no padded steps, no augmentation: the ranks' averaged gradient is the
    full-batch gradient up to float rounding, so both runs reach the same function."""
    single, train_ds, valid_ds = exact_setup()
    result = train(single, train_ds, run_config(tmp_path, "single", eval_every=3), valid_dataset=valid_ds)
    ddp_result = info(ddp_root, "exact", 0)["result"]
    for key in ("train/loss", "train/loss_act", "train/loss_ext", "valid/loss", "valid/rot_err_deg"):
        assert ddp_result[key] == pytest.approx(result[key], rel=1e-5, abs=1e-6), key

    ddp, _, _ = exact_setup()
    ddp.load_state_dict(state(ddp_root, "exact", 0))
    torch.testing.assert_close(ddp.action_mean, single.action_mean, rtol=0, atol=0)  # normalisation
    probe = exact_setup()[0]
    probe.set_normalization(single.normalization())
    meaningful = _parameters_with_gradient(probe, train_ds)
    assert len(meaningful) > 0.8 * len(list(probe.parameters()))
    initial = probe.state_dict()
    for name, value in single.named_parameters():
        if name in meaningful:
            assert not torch.equal(value.detach(), initial[name]), name  # training moved it ...
            torch.testing.assert_close(ddp.state_dict()[name], value.detach(), rtol=0, atol=1e-6, msg=name)  # alike
    batch = default_collate([train_ds[i] for i in range(len(train_ds))])
    single.eval(), ddp.eval()
    with torch.no_grad():
        want, got = single.predict(batch), ddp.predict(batch)
    for key in ("action", "omega", "tau"):
        torch.testing.assert_close(got[key], want[key], rtol=0, atol=1e-5, msg=key)


def test_resume_under_ddp_matches_uninterrupted_run(ddp_root):
    """Augmentation on, so every rank must get its own RNG state back, not rank 0's."""
    assert info(ddp_root, "killed", 0)["checkpoint_writes"] == [CHECKPOINT_NAME]  # step 3, then the kill
    assert info(ddp_root, "resumed", 0)["checkpoint_writes"] == [CHECKPOINT_NAME]  # the end (step 6)
    assert info(ddp_root, "resumed", 0)["result"]["steps"] == STEPS
    assert torch.load(ddp_root / "killed" / CHECKPOINT_NAME, weights_only=True)["step"] == STEPS
    reference = state(ddp_root, "reference", 0)
    for k, v in state(ddp_root, "resumed", 0).items():
        torch.testing.assert_close(v, reference[k], rtol=0, atol=1e-6, msg=k)


# --------------------------------------------------------------------------------------------------
# In-process: sharding and validation
# --------------------------------------------------------------------------------------------------


def test_rank_shares_partition_each_global_batch():
    n, batch, seed = 20, 8, 3
    everyone = iter(_StepBatchSampler(n, batch, seed))
    ranks = [iter(_StepBatchSampler(n, batch, seed, rank=r, world_size=4)) for r in range(4)]
    resumed = iter(_StepBatchSampler(n, batch, seed, start_step=5, rank=1, world_size=4))
    for step in range(9):  # several epochs (2 batches each)
        shares = [next(r) for r in ranks]
        assert [len(s) for s in shares] == [2] * 4
        assert sum(shares, []) == next(everyone), step
        if step >= 5:
            assert next(resumed) == shares[1], step
    with pytest.raises(ValueError, match="divisible"):
        _StepBatchSampler(n, 6, seed, world_size=4)


def test_global_batch_not_divisible_by_world_size_raises_before_joining(tmp_path, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    with pytest.raises(ValueError, match=r"batch_size=7 is the global batch and must be divisible by the world size 2"):
        train(make_policy(), SyntheticDemos(16), config(tmp_path, batch_size=7))
    with pytest.raises(ValueError, match="smaller than one global batch"):
        train(make_policy(), SyntheticDemos(6), config(tmp_path, batch_size=8))
    assert not dist.is_initialized()
