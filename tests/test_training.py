"""Behaviour-cloning trainer: schedule, learning, exact resume after a kill, atomic checkpoints, config.

Tiny networks on a synthetic in-memory dataset in DemoDataset's format; about 10 s on one CPU thread.
"""

from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest
import torch
from torch.utils.data import Dataset

from camvla_suite import geometry
from policies import CamVLALite, PolicyConfig
from policies.precision import cpu_has_bf16_units, hardware_name
from policies.training import (
    CHECKPOINT_NAME,
    POLICY_NAME,
    TrainConfig,
    finished_training,
    lr_schedule,
    seeded_policy,
    train,
)
from tests.fakes import tiny_policy_options

INSTRUCTIONS = ("lift the cube", "open the door")
TINY = {
    **tiny_policy_options(image_size=16),
    "aux_object": 0.0,  # the synthetic batches carry no object state (the auxiliary loss has its own tests)
    "object_dim": 0,
    "instructions": INSTRUCTIONS,
    "crop": 1,  # augmentation on: the resume test must restore torch's RNG to be exact
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class SyntheticDemos(Dataset):
    """In-memory samples in DemoDataset's format; actions are a fixed linear map of proprio (learnable).

    Args:
        n: number of samples.
        fail_on_call: ``__getitem__`` raises RuntimeError on this call (1-based), simulating a kill.
        sigterm_on_call: ``__getitem__`` sends this process SIGTERM on this call (a campaign's stop).
    """

    def __init__(
        self,
        n: int = 32,
        chunk: int = 4,
        seed: int = 0,
        fail_on_call: int | None = None,
        sigterm_on_call: int | None = None,
    ):
        g = torch.Generator().manual_seed(seed)
        rng = np.random.default_rng(seed)
        self.images = torch.randint(0, 256, (n, 3, 32, 32), dtype=torch.uint8, generator=g)
        self.proprio = torch.randn(n, 8, generator=g) * 0.5 + 1.0
        W = torch.randn(8, chunk * 7, generator=torch.Generator().manual_seed(123)) * 0.3
        self.action = (self.proprio @ W).view(n, chunk, 7)
        self.pad = torch.zeros(n, chunk, dtype=torch.bool)
        self.pad[::5, -1] = True
        R = geometry.random_rotation(rng, 1)[0]
        self.T = torch.eye(4)
        self.T[:3, :3] = torch.from_numpy(R).float()
        self.T[:3, 3] = torch.tensor([0.5, 0.0, 0.8])
        self.omega = torch.from_numpy(geometry.matrix_to_axis_angle(R)).float()
        self.fail_on_call = fail_on_call
        self.sigterm_on_call = sigterm_on_call
        self.calls = 0

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> dict:
        self.calls += 1
        if self.fail_on_call is not None and self.calls == self.fail_on_call:
            raise RuntimeError("simulated kill")
        if self.calls == self.sigterm_on_call:
            os.kill(os.getpid(), signal.SIGTERM)
        return {
            "image": self.images[i],
            "proprio": self.proprio[i],
            "action": self.action[i],
            "action_is_pad": self.pad[i],
            "tau": self.T[:3, 3].clone(),
            "omega": self.omega.clone(),
            "T_base_cam": self.T.clone(),
            "instruction": INSTRUCTIONS[i % 2],
            "view_id": 0,
            "azimuth_deg": 0.0,
        }


def make_policy(seed: int = 0, **overrides) -> CamVLALite:
    return seeded_policy(PolicyConfig.camvla(**{**TINY, **overrides}), seed)


def config(tmp_path, **overrides) -> TrainConfig:
    base = {
        "steps": 20,
        "batch_size": 8,
        "lr": 3e-3,
        "weight_decay": 0.0,
        "warmup_steps": 3,
        "grad_clip": 1.0,
        "seed": 7,
        "device": "cpu",
        "precision": "fp32",  # exactness tests (resume, DDP) compare to float rounding
        "checkpoint_every": 10,
        "log_every": 5,
        "out_dir": str(tmp_path / "run"),
    }
    return TrainConfig(**{**base, **overrides})


def dataset_loss(policy: CamVLALite, ds: Dataset) -> float:
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    policy.eval()
    with torch.no_grad():
        loss, _ = policy(batch)
    policy.train()
    return float(loss)


# --------------------------------------------------------------------------------------------------
# Schedule and config
# --------------------------------------------------------------------------------------------------


def test_lr_schedule_warmup_peak_and_cosine_decay():
    cfg = TrainConfig(steps=100, warmup_steps=10, lr=2e-3, out_dir="unused")
    lrs = np.array([lr_schedule(s, cfg) for s in range(cfg.steps + 1)])
    warm = lrs[:10]
    np.testing.assert_allclose(warm, 2e-3 * np.arange(1, 11) / 10)  # linear rise
    np.testing.assert_allclose(np.diff(warm), 2e-4)
    assert lrs.max() == pytest.approx(2e-3) and lrs[9] == pytest.approx(2e-3) and lrs[10] == pytest.approx(2e-3)
    assert np.all(np.diff(lrs[10:]) <= 0)  # monotone decay
    assert lrs[99] < 1e-6 and lrs[100] == 0.0
    mid = 10 + 45  # half-way through the decay: half the peak
    assert lrs[mid] == pytest.approx(1e-3)
    no_warm = TrainConfig(steps=5, warmup_steps=0, lr=1.0, out_dir="unused")
    assert lr_schedule(0, no_warm) == 1.0
    assert lr_schedule(5, TrainConfig(steps=5, warmup_steps=5, lr=1.0, out_dir="unused")) == 1.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("steps", 0),
        ("batch_size", -3),
        ("batch_size", True),
        ("lr", 0.0),
        ("lr", float("nan")),
        ("weight_decay", -0.1),
        ("warmup_steps", 1001),
        ("grad_clip", -1.0),
        ("seed", 1.5),
        ("device", "toaster"),
        ("checkpoint_every", -1),
        ("log_every", 0),
        ("eval_every", -2),
        ("num_workers", -1),
        ("out_dir", ""),
    ],
)
def test_config_validation_names_field_and_value(field, value):
    with pytest.raises(ValueError) as info:
        TrainConfig(**{"steps": 1000, field: value})
    message = str(info.value)
    assert f"TrainConfig.{field}" in message and repr(value) in message, message


def test_device_auto_resolves():
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert TrainConfig(device="auto").resolved_device().type == expected


# --------------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------------


def test_loss_decreases_and_outputs_are_written(tmp_path):
    ds = SyntheticDemos(32)
    policy = make_policy()
    assert np.all(policy.normalization()["action"]["mean"] == 0)
    cfg = config(tmp_path, steps=60, warmup_steps=5, log_every=10, checkpoint_every=30, eval_every=30)
    result = train(policy, ds, cfg, valid_dataset=SyntheticDemos(8, seed=1))
    # Normalisation was set from the data before training, so compare losses under it.
    fresh = make_policy()
    fresh.set_normalization(policy.normalization())
    before = dataset_loss(fresh, ds)
    after = dataset_loss(policy, ds)
    assert after < 0.5 * before, (before, after)
    assert result["steps"] == 60 and result["seconds"] > 0
    assert math.isfinite(result["train/loss"]) and "valid/loss" in result and "train/lr" in result
    np.testing.assert_allclose(policy.normalization()["proprio"]["mean"], ds.proprio.mean(0).numpy(), atol=1e-5)
    out = tmp_path / "run"
    assert (out / CHECKPOINT_NAME).is_file() and (out / POLICY_NAME).is_file()
    assert list((out / "tb").glob("events.out.tfevents.*"))
    loaded = CamVLALite.load(out / POLICY_NAME)
    for k, v in policy.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    assert torch.load(out / CHECKPOINT_NAME, weights_only=True)["step"] == 60


def test_existing_checkpoint_without_resume_raises(tmp_path):
    ds = SyntheticDemos(16)
    train(make_policy(), ds, config(tmp_path, steps=2, warmup_steps=0, checkpoint_every=0))
    with pytest.raises(FileExistsError, match=CHECKPOINT_NAME):
        train(make_policy(), ds, config(tmp_path, steps=2, warmup_steps=0))
    with pytest.raises(FileNotFoundError, match=CHECKPOINT_NAME):
        train(
            make_policy(), ds, config(tmp_path, steps=2, warmup_steps=0, out_dir=str(tmp_path / "empty")), resume=True
        )


def test_resume_after_kill_matches_uninterrupted_run(tmp_path):
    """Kill at step 15 (the dataset raises while the 15th batch is collated), resume from the
    step-10 checkpoint: the final parameters equal those of an uninterrupted run of the same seed."""
    cfg_ref = config(tmp_path, out_dir=str(tmp_path / "reference"))
    reference = make_policy()
    train(reference, SyntheticDemos(32), cfg_ref)

    cfg = config(tmp_path, out_dir=str(tmp_path / "killed"))
    batch = cfg.batch_size
    killed = make_policy()
    # Normalisation reads 32 samples first; then step s reads calls 32 + (s-1)*8 + 1 .. 32 + s*8.
    crashing = SyntheticDemos(32, fail_on_call=32 + 14 * batch + 1)
    with pytest.raises(RuntimeError, match="simulated kill"):
        train(killed, crashing, cfg)
    ckpt = torch.load(tmp_path / "killed" / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["step"] == 10  # the last interval (steps 11..14) is lost, nothing more
    assert not (tmp_path / "killed" / POLICY_NAME).exists()

    resumed = make_policy(seed=99)  # a different init: everything must come from the checkpoint
    result = train(resumed, SyntheticDemos(32), cfg, resume=True)
    assert result["steps"] == cfg.steps
    assert torch.load(tmp_path / "killed" / CHECKPOINT_NAME, weights_only=True)["step"] == cfg.steps
    for (k, a), b in zip(reference.state_dict().items(), resumed.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6, msg=k)


class _Terminated(Exception):
    pass


def test_sigterm_checkpoints_the_step_reached_and_the_resumed_run_matches_an_uninterrupted_one(tmp_path):
    """A SIGTERM while step 15's batch is collated (checkpoints every 10): the step finishes, a
    checkpoint at step 15 is written, the signal then reaches the handler installed before training
    (here one that raises), and no policy.pt exists; resuming from step 15 ends where an uninterrupted
    run of the same seed ends. A run that is not signalled leaves that handler in place."""

    def terminated(signum, frame):
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        cfg_ref = config(tmp_path, out_dir=str(tmp_path / "reference"))
        reference = make_policy()
        train(reference, SyntheticDemos(32), cfg_ref)
        assert signal.getsignal(signal.SIGTERM) is terminated

        cfg = config(tmp_path, out_dir=str(tmp_path / "stopped"))
        stopped = SyntheticDemos(32, sigterm_on_call=32 + 14 * cfg.batch_size + 1)  # as in the kill test
        with pytest.raises(_Terminated):
            train(make_policy(), stopped, cfg)
        assert signal.getsignal(signal.SIGTERM) is terminated
    finally:
        signal.signal(signal.SIGTERM, previous)
    ckpt = torch.load(tmp_path / "stopped" / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["step"] == 15  # not the step-10 checkpoint: nothing is lost
    assert [s["steps"] for s in ckpt["segments"]] == [[0, 15]]
    assert not (tmp_path / "stopped" / POLICY_NAME).exists()

    resumed = make_policy(seed=99)
    assert train(resumed, SyntheticDemos(32), cfg, resume=True)["steps"] == cfg.steps
    for (k, a), b in zip(reference.state_dict().items(), resumed.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6, msg=k)


def test_a_resumed_run_counts_the_wall_time_of_the_calls_before_it(tmp_path):
    """A run that spans sessions reports its whole training time: each checkpoint carries the wall
    seconds trained up to it, and the resumed call adds its own."""
    ds = SyntheticDemos(16)
    cfg = config(tmp_path, steps=4, warmup_steps=0, checkpoint_every=2)
    first = train(make_policy(), ds, cfg)
    path = tmp_path / "run" / CHECKPOINT_NAME
    ckpt = torch.load(path, weights_only=True)
    assert 0 < ckpt["elapsed_s"] <= first["seconds"] == first["seconds_total"]
    ckpt["step"], ckpt["elapsed_s"] = 2, 3600.0  # as if the first call had trained for an hour
    torch.save(ckpt, path)
    resumed = train(make_policy(), ds, cfg, resume=True)
    assert resumed["seconds_total"] == pytest.approx(3600.0 + resumed["seconds"])
    assert 3600.0 < torch.load(path, weights_only=True)["elapsed_s"] <= resumed["seconds_total"]


def test_a_resumed_run_records_what_each_call_trained_on(tmp_path):
    """Each call's steps are a segment with its hardware and precision, carried through resumes; steps
    a checkpoint of an earlier version trained are one segment whose hardware is unknown (None)."""
    ds = SyntheticDemos(16)
    cfg = config(tmp_path, steps=6, warmup_steps=0, checkpoint_every=2)
    first = train(make_policy(), ds, cfg)
    here = hardware_name(torch.device("cpu"))
    assert here.startswith("cpu: ") and here.endswith(f"{torch.get_num_threads()} threads")
    assert ("(bf16 units)" in here) == cpu_has_bf16_units()
    assert [(s["steps"], s["hardware"], s["precision"]) for s in first["segments"]] == [([0, 6], here, "fp32")]
    path = tmp_path / "run" / CHECKPOINT_NAME
    ckpt = torch.load(path, weights_only=True)
    ckpt["step"], ckpt["segments"] = 4, [dict(first["segments"][0], steps=[0, 4], hardware="cuda: an older GPU")]
    torch.save(ckpt, path)
    resumed = train(make_policy(), ds, cfg, resume=True)
    assert [(s["steps"], s["hardware"]) for s in resumed["segments"]] == [
        ([0, 4], "cuda: an older GPU"),
        ([4, 6], here),
    ]
    ckpt = torch.load(path, weights_only=True)
    ckpt["step"] = 2
    del ckpt["segments"]  # a checkpoint from before segments were recorded
    torch.save(ckpt, path)
    resumed = train(make_policy(), ds, cfg, resume=True)
    assert [(s["steps"], s["hardware"], s["precision"]) for s in resumed["segments"]] == [
        ([0, 2], None, None),
        ([2, 6], here, "fp32"),
    ]


def test_seeded_policy_draws_its_initial_weights_from_the_seed_alone():
    """torch seeds its global generator differently in every process: the initial weights must come
    from the training seed, not from whatever state the generator is in."""
    cfg = PolicyConfig.camvla(**TINY)
    torch.manual_seed(1)
    a = seeded_policy(cfg, 0)
    after_a = torch.rand(3)
    torch.manual_seed(2)
    b = seeded_policy(cfg, 0)
    c = seeded_policy(cfg, 1)
    for (k, x), y in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(x, y), k
    assert any(not torch.equal(x, y) for x, y in zip(a.parameters(), c.parameters(), strict=True))
    torch.manual_seed(1)
    assert torch.equal(torch.rand(3), after_a)  # the caller's generator is left as it was
    with pytest.raises(ValueError, match="seed must be an integer, got '0'"):
        seeded_policy(cfg, "0")


def test_resume_reads_a_checkpoint_that_predates_a_field_and_names_a_changed_one(tmp_path):
    """A run interrupted before a field was added (its default = what the run trained with) resumes
    under the new code; a field that really changed is refused, by name."""
    ds = SyntheticDemos(16)
    cfg = config(tmp_path, steps=4, warmup_steps=0, checkpoint_every=2)
    train(make_policy(), ds, cfg)
    path = tmp_path / "run" / CHECKPOINT_NAME
    ckpt = torch.load(path, weights_only=True)
    del ckpt["policy_config"]["object_rotation"], ckpt["policy_config"]["object_quat_slots"], ckpt["elapsed_s"]
    ckpt["step"] = 2
    torch.save(ckpt, path)
    resumed = train(make_policy(), ds, cfg, resume=True)
    assert resumed["steps"] == 4
    assert resumed["seconds_total"] is None  # no earlier time recorded: unknown, none is made up
    assert torch.load(path, weights_only=True)["elapsed_s"] is None  # and it stays unknown on later resumes
    with pytest.raises(ValueError, match=r"'chunk': \(4, 5\)"):
        train(make_policy(chunk=5), ds, cfg, resume=True)


def test_checkpoint_write_failure_keeps_previous_checkpoint(tmp_path, monkeypatch):
    ds = SyntheticDemos(16)
    real_save = torch.save
    calls = []

    def failing_save(obj, f, *args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            return real_save(obj, f, *args, **kwargs)
        f.write(b"half a checkpoint")  # a partial write, then the "crash"
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", failing_save)
    cfg = config(tmp_path, steps=10, checkpoint_every=5)
    with pytest.raises(OSError, match="disk full"):
        train(make_policy(), ds, cfg)
    monkeypatch.undo()
    out = tmp_path / "run"
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == [CHECKPOINT_NAME]  # no temp file left
    ckpt = torch.load(out / CHECKPOINT_NAME, weights_only=True)
    assert ckpt["step"] == 5
    # ... and it is usable: resuming finishes the run.
    assert train(make_policy(), ds, cfg, resume=True)["steps"] == 10


# --------------------------------------------------------------------------------------------------
# Precision, EMA, snapshot selection
# --------------------------------------------------------------------------------------------------


def test_precision_auto_follows_the_hardware(monkeypatch):
    from policies import precision

    monkeypatch.setattr(precision, "cpu_has_bf16_units", lambda: False)
    assert precision.resolve_precision("auto", torch.device("cpu")) == "fp32"  # emulated bf16 is slower
    monkeypatch.setattr(precision, "cpu_has_bf16_units", lambda: True)
    assert precision.resolve_precision("auto", torch.device("cpu")) == "bf16"
    assert precision.resolve_precision("fp32", torch.device("cpu")) == "fp32"
    with pytest.raises(ValueError, match="precision must be one of"):
        TrainConfig(precision="fp16")


def test_bf16_step_loss_is_close_to_fp32_on_the_same_batch():
    """The same weights and batch under bf16 autocast give the fp32 loss to within bf16's precision,
    and the gradients point the same way."""
    from policies.precision import autocast

    torch.manual_seed(0)
    policy = CamVLALite(PolicyConfig.camvla(**{**TINY, "crop": 0}))
    batch = next(iter(torch.utils.data.DataLoader(SyntheticDemos(16), batch_size=16)))
    losses, grads = {}, {}
    for precision in ("fp32", "bf16"):
        policy.zero_grad()
        with autocast(precision, torch.device("cpu")):
            loss, _ = policy(batch)
        loss.backward()
        losses[precision] = float(loss.detach())
        grads[precision] = torch.cat([p.grad.flatten() for p in policy.parameters() if p.grad is not None])
    assert losses["bf16"] == pytest.approx(losses["fp32"], rel=2e-2)
    cosine = torch.nn.functional.cosine_similarity(grads["bf16"], grads["fp32"], dim=0)
    assert cosine > 0.99


def test_ema_and_rollout_selection_pick_the_best_snapshot(tmp_path):
    """select_every: snapshots are scored (here by a fake selector preferring step 4), the best one
    becomes policy.pt, the last weights policy_last.pt; with ema the snapshots hold the average."""
    import json

    torch.manual_seed(0)
    policy = CamVLALite(PolicyConfig.camvla(**TINY))
    cfg = TrainConfig(
        steps=8, batch_size=8, warmup_steps=1, lr=1e-3, select_every=4, ema=0.9, log_every=4, out_dir=tmp_path
    )
    scored = []

    def selector(step, path):
        scored.append((step, CamVLALite.load(path)))
        return {"score": 1.0 if step == 4 else 0.5}

    metrics = train(policy, SyntheticDemos(32), cfg, selector=selector)
    assert [s for s, _ in scored] == [4, 8] and metrics["selected_step"] == 4
    chosen = CamVLALite.load(tmp_path / POLICY_NAME)
    for a, b in zip(chosen.state_dict().values(), scored[0][1].state_dict().values(), strict=True):
        assert torch.equal(a, b)
    last = CamVLALite.load(tmp_path / "policy_last.pt")
    # the EMA lags the raw weights: the saved last policy is not the trained module itself
    assert not torch.equal(last.trunk[0].weight, policy.trunk[0].weight)
    selection = json.loads((tmp_path / "selection.json").read_text())
    assert selection["chosen"]["step"] == 4 and len(selection["snapshots"]) == 2


def test_a_finished_training_is_read_from_its_folder_as_resuming_it_would_return(tmp_path):
    """finished_training: the metrics train(resume=True) returns for a finished run (chosen snapshot,
    wall time, segments), without a dataset; None for a folder that has not reached ``steps``."""
    cfg = TrainConfig(steps=8, batch_size=8, warmup_steps=1, lr=1e-3, select_every=4, log_every=4, out_dir=tmp_path)

    def selector(step, path):
        return {"score": 1.0 if step == 4 else 0.5}

    assert finished_training(tmp_path, 8) is None  # nothing trained yet
    first = train(CamVLALite(PolicyConfig.camvla(**TINY)), SyntheticDemos(32), cfg, selector=selector)
    read = finished_training(tmp_path, 8)
    resumed = train(CamVLALite(PolicyConfig.camvla(**TINY)), SyntheticDemos(32), cfg, resume=True, selector=selector)
    assert read["selected_step"] == resumed["selected_step"] == first["selected_step"] == 4
    assert read["steps"] == resumed["steps"] == 8 and read["segments"] == resumed["segments"]
    assert [seg["steps"] for seg in read["segments"]] == [seg["steps"] for seg in first["segments"]] == [[0, 8]]
    assert read["seconds_total"] == pytest.approx(first["seconds_total"], abs=0.5)
    assert read["precision"] == first["precision"]
    assert finished_training(tmp_path, 12) is None  # a longer schedule trains on
    (tmp_path / POLICY_NAME).unlink()
    assert finished_training(tmp_path, 8) is None  # stopped between its last checkpoint and its policy


def test_a_run_stopped_between_checkpoint_and_selection_scores_that_step_on_resume(tmp_path):
    """The step-4 checkpoint is written, then the run is killed while step 4 is scored: the resumed
    run scores step 4 from the restored weights before training on, so its best snapshot is not lost."""
    import json

    torch.manual_seed(0)
    cfg = TrainConfig(
        steps=8,
        batch_size=8,
        warmup_steps=1,
        lr=1e-3,
        select_every=4,
        checkpoint_every=4,
        log_every=4,
        out_dir=tmp_path,
    )

    def killed(step, path):
        raise RuntimeError("simulated kill during the selection")

    with pytest.raises(RuntimeError, match="simulated kill"):
        train(CamVLALite(PolicyConfig.camvla(**TINY)), SyntheticDemos(32), cfg, selector=killed)
    checkpoint = torch.load(tmp_path / CHECKPOINT_NAME, weights_only=True)
    assert checkpoint["step"] == 4
    assert not (tmp_path / "selection.json").exists()
    checkpointed = checkpoint["model"]

    scored = []

    def selector(step, path):
        scored.append((step, CamVLALite.load(path)))
        return {"score": 1.0 if step == 4 else 0.5}

    metrics = train(CamVLALite(PolicyConfig.camvla(**TINY)), SyntheticDemos(32), cfg, resume=True, selector=selector)
    assert [s for s, _ in scored] == [4, 8] and metrics["selected_step"] == 4
    for k, v in scored[0][1].state_dict().items():  # step 4's snapshot holds the checkpoint's weights
        assert torch.equal(v, checkpointed[k]), k
    assert [h["step"] for h in json.loads((tmp_path / "selection.json").read_text())["snapshots"]] == [4, 8]


def test_a_run_resumed_in_another_folder_picks_its_snapshot_by_name(tmp_path):
    """The archive carries an unfinished training to a new machine: selection.json's snapshot paths
    name the old folder, and the final choice reads the snapshot of that name in the new one."""
    import shutil

    torch.manual_seed(0)
    cfg = dict(steps=4, batch_size=8, warmup_steps=1, lr=1e-3, select_every=4, checkpoint_every=4, log_every=4)
    first, moved = tmp_path / "first", tmp_path / "moved"

    def selector(step, path):
        return {"score": 1.0 if step == 4 else 0.5}

    train(
        CamVLALite(PolicyConfig.camvla(**TINY)),
        SyntheticDemos(32),
        TrainConfig(**cfg, out_dir=first),
        selector=selector,
    )
    shutil.copytree(first, moved)
    shutil.rmtree(first)
    (moved / POLICY_NAME).unlink()
    resumed = TrainConfig(**{**cfg, "steps": 8}, out_dir=moved)
    metrics = train(
        CamVLALite(PolicyConfig.camvla(**TINY)), SyntheticDemos(32), resumed, resume=True, selector=selector
    )
    assert metrics["selected_step"] == 4
    assert (moved / POLICY_NAME).read_bytes() == (moved / "snapshots" / "step_000004.pt").read_bytes()
