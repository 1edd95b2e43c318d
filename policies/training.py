"""Behaviour-cloning trainer for :class:`policies.camvla_lite.CamVLALite`.

``train(policy, dataset, TrainConfig(...))`` runs AdamW with a linear warm-up + cosine schedule
(:func:`lr_schedule`), gradient clipping, TensorBoard scalars (``out_dir/tb``), a tqdm bar and
``logging``. Every ``checkpoint_every`` steps and at the end it writes ``out_dir/checkpoint.pt``
atomically (temporary file in the same folder, fsync, ``os.replace``): model, optimizer, scheduler,
step and the torch / numpy / python RNG states; a SIGTERM (a campaign's deadline) writes one at the
step reached before the process stops (:class:`_DeferredSigterm`). ``resume=True`` continues from
that checkpoint; the final policy is also written with :meth:`CamVLALite.save` to ``out_dir/policy.pt``.

Exact resume. The batches come from a seeded batch sampler whose order is a function of the step
alone: epoch ``e`` is the permutation drawn from ``seed + e`` (a reshuffle every epoch), cut into
``len(dataset) // batch_size`` batches (the incomplete last batch is dropped, unless the dataset is
smaller than one batch). A resumed run therefore starts exactly at the batch the interrupted run
would have drawn next, and with the restored RNG states (augmentation and the flow head draw from
torch's global generator) it reproduces the uninterrupted run's parameters on the same device.

Multi-process data parallel (DDP). Launch the same script once per GPU with ``torchrun``::

    torchrun --nproc_per_node=2 experiments/bc.py ...          # one machine, two GPUs (or CPU processes)

When ``WORLD_SIZE > 1`` (torchrun sets ``RANK``, ``LOCAL_RANK``, ``WORLD_SIZE``, ``MASTER_ADDR``,
``MASTER_PORT``), :func:`train` initialises ``torch.distributed`` unless the caller already has
(``nccl`` on CUDA, ``gloo`` on CPU), trains on ``cuda:LOCAL_RANK`` for ``device="auto"`` / ``"cuda"``,
and wraps the policy in ``DistributedDataParallel``, which averages the gradients over the ranks.
``batch_size`` stays the *global* batch: the seeded sampler above draws the same global batch of a
step on every rank and rank ``r`` takes its ``r``-th contiguous ``batch_size // world_size`` share,
so the batch order is still a function of the step. Every rank computes the same normalisation from
the data (and DDP broadcasts rank 0's parameters and buffers at the start); the logged ``train/*``
and ``valid/*`` metrics are means over all ranks. Rank ``r`` seeds its RNG streams with ``seed + r``
(distinct augmentation and flow noise per rank); a checkpoint stores every rank's RNG state, so a
resume with the same world size is exact too. Only rank 0 writes ``checkpoint.pt``, ``policy.pt``,
TensorBoard and the progress bar; the other ranks wait at a barrier until a file is complete, and
every rank restores from it (``out_dir`` must be a folder all ranks see). An explicit device such as
``"cuda:1"`` is used as given on every rank. A process group that :func:`train` created is destroyed
when it returns (left to the process's exit after an exception, when a peer may still be blocked in a
collective); to call :func:`train` more than once in one process, initialise the group yourself:
re-initialising on torchrun's store after a destroy can hang (pytorch/pytorch#55967).

The ranks' averaged gradient equals the single-process gradient of the global batch (up to float
rounding) when each rank's loss is a plain mean over its samples. The masked action MSE divides by
the valid (unpadded) steps *of the rank's share*, so with padded chunks the samples are weighted
slightly differently from one process; without augmentation and padding the runs agree (see
``tests/test_ddp.py``).

Example:
    >>> cfg = TrainConfig(steps=100, warmup_steps=10, lr=1e-3, out_dir="outputs/run")
    >>> round(lr_schedule(9, cfg), 6), lr_schedule(100, cfg)
    (0.001, 0.0)
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import random
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, Sampler, Subset

from camvla_suite.data.dataset import collate
from camvla_suite.logs import progress
from policies.camvla_lite import CamVLALite, atomic_torch_save, compute_normalization
from policies.config import PolicyConfig
from policies.precision import PRECISIONS, autocast, hardware_name, keep_freed_memory, resolve_precision

__all__ = [
    "CHECKPOINT_NAME",
    "POLICY_NAME",
    "SNAPSHOT_DIR",
    "TRAIN_CHECKPOINT_FORMAT",
    "TrainConfig",
    "best_snapshot",
    "finished_training",
    "lr_schedule",
    "make_optimizer",
    "optimization_step",
    "seeded_policy",
    "train",
]

logger = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.pt"
POLICY_NAME = "policy.pt"
#: The folder (inside out_dir) of the snapshots a selector scores.
SNAPSHOT_DIR = "snapshots"
#: The weights at the last step when a selector picked another snapshot as policy.pt.
LAST_POLICY_NAME = "policy_last.pt"
#: Scores of the snapshots a selector rated, and the one chosen.
SELECTION_NAME = "selection.json"
#: Stored in every training checkpoint; resuming refuses other files.
TRAIN_CHECKPOINT_FORMAT = "camvla_lite_train/1"
#: At most this many samples are read to compute the normalisation (all of a smaller dataset).
NORM_MAX_SAMPLES = 2048


@dataclass
class TrainConfig:
    """Options of :func:`train`, validated on construction.

    Raises:
        ValueError: naming the field and the bad value.
    """

    steps: int = 12_000  # optimizer steps in total (a resumed run stops at the same total)
    batch_size: int = 64  # samples per step, over all DDP ranks together (divisible by the world size)
    lr: float = 3e-4  # peak learning rate, reached at the end of the warm-up
    weight_decay: float = 1e-4  # AdamW decoupled weight decay
    warmup_steps: int = 200  # linear warm-up steps (then cosine decay to 0 at `steps`); <= steps
    grad_clip: float = 1.0  # max global gradient norm; 0 = no clipping
    seed: int = 0  # seeds torch, numpy, python and the batch order
    device: str = "auto"  # "auto" (cuda if available, else cpu), "cpu", "cuda", "cuda:1", ...
    checkpoint_every: int = 1000  # steps between checkpoints (one is always written at the end); 0 = end only
    log_every: int = 50  # steps between TensorBoard / log lines (metrics averaged over the interval)
    eval_every: int = 1000  # steps between validation passes over valid_dataset; 0 = never
    num_workers: int = 0  # DataLoader worker processes
    ema: float = 0.0  # decay of an exponential moving average of the weights (0 = off); saved policies are the EMA
    select_every: int = 2000  # steps between snapshots scored by train()'s `selector` (rollouts); 0 = never
    precision: str = "auto"  # "auto" (bf16 autocast where the hardware has bf16 units, else fp32), "fp32", "bf16"
    out_dir: str | os.PathLike = "outputs/train"  # checkpoint.pt, policy.pt and tb/ go here

    def __post_init__(self):
        for name, minimum in (
            ("steps", 1),
            ("batch_size", 1),
            ("warmup_steps", 0),
            ("checkpoint_every", 0),
            ("log_every", 1),
            ("eval_every", 0),
            ("select_every", 0),
            ("num_workers", 0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"TrainConfig.{name} must be an integer >= {minimum}, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"TrainConfig.seed must be an integer, got {self.seed!r}")
        if self.warmup_steps > self.steps:
            raise ValueError(f"TrainConfig.warmup_steps={self.warmup_steps!r} must be <= steps={self.steps!r}")
        for name, positive in (("lr", True), ("weight_decay", False), ("grad_clip", False)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"TrainConfig.{name} must be a finite number, got {value!r}")
            if value < 0 or (positive and value == 0):
                raise ValueError(f"TrainConfig.{name} must be {'> 0' if positive else '>= 0'}, got {value!r}")
        if isinstance(self.ema, bool) or not isinstance(self.ema, (int, float)) or not 0.0 <= self.ema < 1.0:
            raise ValueError(f"TrainConfig.ema must be a decay in [0, 1), got {self.ema!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"TrainConfig.precision must be one of {PRECISIONS}, got {self.precision!r}")
        if not isinstance(self.device, str):
            raise ValueError(f"TrainConfig.device must be a string, got {self.device!r}")
        if self.device != "auto":
            try:
                torch.device(self.device)
            except (RuntimeError, ValueError) as e:
                raise ValueError(f"TrainConfig.device must be 'auto' or a torch device, got {self.device!r}") from e
        if not isinstance(self.out_dir, (str, os.PathLike)) or not str(self.out_dir):
            raise ValueError(f"TrainConfig.out_dir must be a non-empty path, got {self.out_dir!r}")

    def resolved_device(self) -> torch.device:
        """The device to train on (``"auto"`` resolved)."""
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return torch.device(self.device)


def lr_schedule(step: int, cfg: TrainConfig) -> float:
    """Learning rate of optimizer step ``step`` (0-based): linear warm-up, then cosine decay to 0.

    Warm-up: ``lr * (step + 1) / warmup_steps`` for ``step < warmup_steps`` (the peak ``lr`` at the
    last warm-up step). Then ``lr * (1 + cos(pi * p)) / 2`` with ``p = (step - warmup) / (steps -
    warmup)``: ``lr`` at the first decay step, 0 at ``steps`` (and after).
    """
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    decay = cfg.steps - cfg.warmup_steps
    if decay <= 0:
        return cfg.lr
    progress = min(1.0, (step - cfg.warmup_steps) / decay)
    return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * progress))


# --------------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------------


class _StepBatchSampler(Sampler[list[int]]):
    """Endless batches of indices whose order depends only on (seed, step): see the module docstring.

    With ``world_size > 1`` it yields rank ``rank``'s contiguous share of each global batch.
    """

    def __init__(self, n: int, batch_size: int, seed: int, start_step: int = 0, rank: int = 0, world_size: int = 1):
        if n < 1:
            raise ValueError("the training dataset is empty")
        self.n, self.seed, self.start_step = n, seed, start_step
        self.batch_size = min(batch_size, n)
        self.batches_per_epoch = n // self.batch_size
        if self.batch_size % world_size:
            raise ValueError(f"global batch size {self.batch_size} is not divisible by the world size {world_size}")
        self.rank, self.world_size = rank, world_size
        self.share = self.batch_size // world_size

    def __iter__(self) -> Iterator[list[int]]:
        epoch, offset = divmod(self.start_step, self.batches_per_epoch)
        while True:
            perm = torch.randperm(self.n, generator=torch.Generator().manual_seed(self.seed + epoch)).tolist()
            for b in range(offset, self.batches_per_epoch):
                start = b * self.batch_size + self.rank * self.share
                yield perm[start : start + self.share]
            epoch, offset = epoch + 1, 0


def _normalization_from(dataset: Dataset, seed: int) -> dict[str, dict[str, np.ndarray]]:
    """:func:`compute_normalization` over all of ``dataset``, or a seeded sample of NORM_MAX_SAMPLES."""
    n = len(dataset)
    indices = np.arange(n)
    if n > NORM_MAX_SAMPLES:
        indices = np.sort(np.random.default_rng(seed).choice(n, NORM_MAX_SAMPLES, replace=False))
    actions, proprio, pads, hand_eye, objects = [], [], [], [], []
    for i in indices:
        sample = dataset[int(i)]
        if "object" in sample:
            objects.append(np.asarray(sample["object"], dtype=np.float64))
        if "T_base_cam" in sample:
            hand_eye.append(np.asarray(sample["T_base_cam"], dtype=np.float64))
        actions.append(np.asarray(sample["action"], dtype=np.float64))
        proprio.append(np.asarray(sample["proprio"], dtype=np.float64))
        pad = sample.get("action_is_pad")
        pads.append(np.zeros(actions[-1].shape[:-1], bool) if pad is None else np.asarray(pad, dtype=bool))
    action = np.stack(actions)
    return compute_normalization(
        action,
        np.stack(proprio),
        np.stack(pads) if action.ndim == 3 else None,
        np.stack(hand_eye) if len(hand_eye) == len(indices) else None,
        np.stack(objects) if len(objects) == len(indices) else None,
    )


def _has_default_normalization(policy: CamVLALite) -> bool:
    stats = policy.normalization()
    return all(np.all(stats[key]["mean"] == 0) and np.all(stats[key]["std"] == 1) for key in ("action", "proprio"))


# --------------------------------------------------------------------------------------------------
# Distributed data parallel
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Ranks:
    """Where this process stands in the process group (one process: rank 0 of 1)."""

    rank: int = 0
    world_size: int = 1
    created: bool = False  # train() initialised the process group, so it destroys it at the end

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def _distributed_setup(cfg: TrainConfig, n_data: int) -> tuple[_Ranks, torch.device]:
    """Join (or initialise from torchrun's environment) the process group; pick this rank's device.

    Raises:
        ValueError: the global batch does not split evenly over the ranks, or the dataset is smaller
            than one global batch.
    """
    initialised = dist.is_available() and dist.is_initialized()
    if initialised:
        rank, world_size = dist.get_rank(), dist.get_world_size()
    else:
        rank, world_size = int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return _Ranks(), cfg.resolved_device()
    if not dist.is_available():
        raise RuntimeError(f"WORLD_SIZE={world_size} but this PyTorch build has no torch.distributed")
    if cfg.batch_size % world_size:
        raise ValueError(
            f"TrainConfig.batch_size={cfg.batch_size} is the global batch and must be divisible by the "
            f"world size {world_size}"
        )
    if n_data < cfg.batch_size:
        raise ValueError(f"the training dataset ({n_data} samples) is smaller than one global batch ({cfg.batch_size})")
    device = cfg.resolved_device()
    if cfg.device in ("auto", "cuda") and torch.cuda.is_available():
        local_rank = int(os.environ.get("LOCAL_RANK", rank % torch.cuda.device_count()))
        device = torch.device("cuda", local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)  # NCCL and the object collectives use the current device
    if not initialised:
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return _Ranks(rank, world_size, created=not initialised), device


def _barrier(device: torch.device) -> None:
    dist.barrier(device_ids=[device.index]) if device.type == "cuda" else dist.barrier()


def _mean_over_ranks(metrics: dict[str, float], device: torch.device, world_size: int) -> dict[str, float]:
    """Every rank's float metrics averaged over the ranks (the same keys on every rank)."""
    values = torch.tensor([metrics[k] for k in metrics], dtype=torch.float64, device=device)
    dist.all_reduce(values)
    return dict(zip(metrics, (values / world_size).tolist(), strict=True))


# --------------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------------


def _rng_state() -> dict[str, Any]:
    np_state = np.random.get_state(legacy=False)
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "bit_generator": np_state["bit_generator"],
            "key": torch.from_numpy(np.asarray(np_state["state"]["key"], dtype=np.int64)),
            "pos": int(np_state["state"]["pos"]),
            "has_gauss": int(np_state["has_gauss"]),
            "gauss": float(np_state["gauss"]),
        },
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    s = state["numpy"]
    np.random.set_state(
        {
            "bit_generator": s["bit_generator"],
            "state": {"key": s["key"].numpy().astype(np.uint32), "pos": s["pos"]},
            "has_gauss": s["has_gauss"],
            "gauss": s["gauss"],
        }
    )
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _checkpoint(
    policy,
    optimizer,
    scheduler,
    step: int,
    cfg: TrainConfig,
    n_data: int,
    rng_per_rank: list | None = None,
    ema: _EMA | None = None,
    elapsed_s: float | None = 0.0,
    segments: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The training state; ``rng_per_rank``: every rank's RNG state under DDP (``rng`` is rank 0's);
    ``elapsed_s``: the wall seconds the run has trained for up to here, over all its resumed calls
    (None once a call resumed from a checkpoint that did not record them: unknown from then on);
    ``segments``: the steps each call trained up to here, on what and in which precision
    (:func:`_segment`)."""
    extra = {} if rng_per_rank is None else {"rng_per_rank": rng_per_rank}
    if ema is not None:
        extra["ema"] = ema.state_dict()
    return {
        "format": TRAIN_CHECKPOINT_FORMAT,
        "step": step,
        "policy_config": policy.config.to_dict(),
        "model": {k: v.detach().cpu() for k, v in policy.state_dict().items()},
        "instruction_cache": policy.language.cache_state(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "rng": _rng_state(),
        "seed": cfg.seed,
        "batch_size": cfg.batch_size,
        "dataset_len": n_data,
        "world_size": 1 if rng_per_rank is None else len(rng_per_rank),
        "elapsed_s": elapsed_s,
        "segments": segments or [],
        **extra,
    }


def _restore(
    path: Path, policy, optimizer, scheduler, cfg: TrainConfig, n_data: int, ranks: _Ranks, ema: _EMA | None = None
) -> tuple[int, float | None, list[dict[str, Any]]]:
    """Load ``path`` into the objects; returns the step it was written at, the wall seconds trained
    up to it (None when unknown: a checkpoint that predates that field, or one of its resumes) and the
    segments trained up to it (:func:`_segment`; steps a checkpoint of an earlier version does not
    account for are one segment whose hardware and precision are None: unknown).

    Each rank restores its own RNG state when the world size is the one the checkpoint was written
    with; otherwise rank 0 restores rank 0's and the other ranks keep their fresh ``seed + rank`` streams.
    """
    ckpt = _load_checkpoint(path)
    # a checkpoint that predates a field was trained as PolicyConfig.from_saved reads it
    saved, now = PolicyConfig.from_saved(ckpt["policy_config"]).to_dict(), policy.config.to_dict()
    if saved != now:
        differ = {k: (saved.get(k), now.get(k)) for k in sorted(set(saved) | set(now)) if saved.get(k) != now.get(k)}
        raise ValueError(
            f"{path} was written for another policy config (field: (checkpoint, now) {differ}); "
            "resume with the same PolicyConfig"
        )
    saved_world = ckpt.get("world_size", 1)  # absent from single-process checkpoints of earlier versions
    for key, then, now in (
        ("seed", ckpt["seed"], cfg.seed),
        ("batch_size", ckpt["batch_size"], cfg.batch_size),
        ("dataset_len", ckpt["dataset_len"], n_data),
        ("world_size", saved_world, ranks.world_size),
    ):
        if then != now and ranks.main:
            logger.warning("resuming %s with %s=%r (checkpoint: %r): not an exact continuation", path, key, now, then)
    policy.load_state_dict(ckpt["model"])
    if policy.language.kind == "minilm":
        policy.language.cache.update(type(policy.language).cache_from_state(ckpt["instruction_cache"]))
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    if ema is not None:
        if "ema" not in ckpt:
            raise ValueError(f"{path} was written without an EMA of the weights; resume with ema=0 (as it was trained)")
        ema.load_state_dict(ckpt["ema"])
    if saved_world == ranks.world_size and ranks.distributed:
        _set_rng_state(ckpt["rng_per_rank"][ranks.rank])
    elif ranks.main:
        _set_rng_state(ckpt["rng"])
    return _progress(ckpt)


def _load_checkpoint(path: Path) -> dict:
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != TRAIN_CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a training checkpoint (format {TRAIN_CHECKPOINT_FORMAT!r})")
    return ckpt


def _progress(ckpt: dict) -> tuple[int, float | None, list[dict[str, Any]]]:
    """A checkpoint's step, the wall seconds trained up to it and its segments (see :func:`_restore`)."""
    elapsed, step = ckpt.get("elapsed_s"), int(ckpt["step"])
    segments = [dict(seg) for seg in ckpt.get("segments", [])]
    accounted = segments[-1]["steps"][1] if segments else 0
    if accounted < step:
        segments.append(_segment(accounted, step, None, None, None))
    return step, None if elapsed is None else float(elapsed), segments


def finished_training(out_dir: str | os.PathLike, steps: int) -> dict[str, Any] | None:
    """What :func:`train` returns on resuming the finished training in ``out_dir`` (it trains no
    further), read from its checkpoint and selection record alone; None if the training there has not
    reached ``steps`` and saved its policy.

    No dataset is needed, so ``bc.py`` resumes a run whose evaluation was interrupted without
    rendering its training views again (~50 min per task on a fresh machine).
    """
    out_dir = Path(out_dir)
    ckpt_path = out_dir / CHECKPOINT_NAME
    if not ((out_dir / POLICY_NAME).is_file() and ckpt_path.is_file()):
        return None
    ckpt = _load_checkpoint(ckpt_path)
    step, elapsed, segments = _progress(ckpt)
    if step < steps:
        return None
    chosen = best_snapshot(_read_selection(out_dir / SELECTION_NAME, step))
    return {
        "steps": step,
        "seconds": 0.0,
        "seconds_total": elapsed,
        "precision": segments[-1]["precision"] if segments else None,
        "segments": segments,
        **({"selected_step": chosen["step"]} if chosen else {}),
    }


def _segment(first: int, last: int, hardware: str | None, precision: str | None, seconds: float | None) -> dict:
    """One call's share of a training: steps ``first`` to ``last``, trained on ``hardware``
    (:func:`policies.precision.hardware_name`) in ``precision`` for ``seconds`` of wall time."""
    return {
        "steps": [int(first), int(last)],
        "hardware": hardware,
        "precision": precision,
        "seconds": None if seconds is None else round(float(seconds), 1),
    }


# --------------------------------------------------------------------------------------------------
# Weight averaging and snapshot selection
# --------------------------------------------------------------------------------------------------


class _EMA:
    """Exponential moving average of a policy's parameters (buffers, e.g. the normalisation, copied).

    The decay ramps up as ``min(decay, (1 + n) / (10 + n))`` after ``n`` updates, so early weights
    do not linger (the usual warm-up of Diffusion Policy's and timm's EMA).
    """

    def __init__(self, policy: CamVLALite, decay: float):
        self.decay, self.updates = float(decay), 0
        self.policy = copy.deepcopy(policy).eval()
        for p in self.policy.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, policy: CamVLALite) -> None:
        self.updates += 1
        decay = min(self.decay, (1 + self.updates) / (10 + self.updates))
        mine = list(self.policy.parameters())
        torch._foreach_lerp_(mine, [p.detach() for p in policy.parameters()], 1.0 - decay)
        for b_mine, b in zip(self.policy.buffers(), policy.buffers(), strict=True):
            b_mine.copy_(b)

    def state_dict(self) -> dict[str, Any]:
        return {"updates": self.updates, "model": {k: v.detach().cpu() for k, v in self.policy.state_dict().items()}}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.updates = int(state["updates"])
        self.policy.load_state_dict(state["model"])


def _write_selection(path: Path, history: list[dict[str, Any]], chosen: dict[str, Any] | None) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"snapshots": history, "chosen": chosen}, indent=2))
    os.replace(tmp, path)


def best_snapshot(history: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The snapshot a selection picks: the best score, the later step on a tie (None: no snapshots)."""
    return max(history, key=lambda h: (float(h["score"]), h["step"])) if history else None


def _read_selection(path: Path, up_to_step: int) -> list[dict[str, Any]]:
    """The scored snapshots of an interrupted run, up to the step it resumes from."""
    if not path.is_file():
        return []
    return [h for h in json.loads(path.read_text())["snapshots"] if h["step"] <= up_to_step]


# --------------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------------


def seeded_policy(config: PolicyConfig, seed: int) -> CamVLALite:
    """A new :class:`CamVLALite` whose initial weights are drawn from ``seed``.

    torch seeds its global generator afresh in every process (``torch.initial_seed()`` differs run to
    run), so a policy constructed before :func:`train` seeds would start from weights no run could
    reproduce: two trainings of one seed then differ by far more than float noise. The global
    generator is left as it was.
    """
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return CamVLALite(config)


def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


@torch.no_grad()
def _evaluate(policy: CamVLALite, loader: DataLoader, seed: int, ranks: _Ranks, precision: str) -> dict[str, float]:
    """Mean validation metrics (sample-weighted, over all ranks' shares); the training RNG streams are
    left untouched."""
    was_training = policy.training
    policy.eval()
    sums: dict[str, float] = {}
    count = 0
    devices = [policy.device] if policy.device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        for batch in loader:
            b = len(batch["action"])
            with autocast(precision, policy.device):
                _, metrics = policy(batch, prefix="valid")
            for k, v in metrics.items():
                sums[k] = sums.get(k, 0.0) + v * b
            count += b
    policy.train(was_training)
    if ranks.distributed:  # a rank's share may be empty, so gather (sums, count) rather than reduce tensors
        shares: list[Any] = [None] * ranks.world_size
        dist.all_gather_object(shares, (sums, count))
        sums, count = {}, 0
        for rank_sums, rank_count in shares:
            for k, v in rank_sums.items():
                sums[k] = sums.get(k, 0.0) + v
            count += rank_count
    return {k: v / max(count, 1) for k, v in sums.items()}


def _format_metrics(metrics: Mapping[str, float]) -> str:
    """``loss 0.123 rot_err_deg 4.5 ...`` for a log line (prefixes dropped, lr in e-notation)."""
    parts = []
    for k, v in metrics.items():
        name = k.split("/", 1)[-1]
        parts.append(f"{name} {v:.3e}" if name == "lr" else f"{name} {v:.4g}")
    return " ".join(parts)


def optimization_step(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: Mapping[str, Any],
    precision: str,
    device: torch.device,
    grad_clip: float = 1.0,
    world_size: int = 1,
    step: int = 0,
) -> dict[str, float]:
    """One gradient step on ``batch``: forward under the precision's autocast, backward, clipping,
    optimizer step. Returns the batch's ``train/*`` metrics (means over the ranks under DDP) with
    ``train/grad_norm`` and ``train/lr``. The trainer and ``benchmarks/train_throughput.py`` both
    use it, so the benchmark times exactly what training runs.

    Raises:
        FloatingPointError: a non-finite loss (on every rank together).
    """
    with autocast(precision, device):
        loss, metrics = model(batch, prefix="train")
    if world_size > 1:  # before the check, so that every rank raises together
        metrics = _mean_over_ranks(metrics, device, world_size)
    if not math.isfinite(metrics["train/loss"]):
        raise FloatingPointError(f"non-finite training loss {metrics['train/loss']} at step {step}")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()  # under DDP the gradients arrive averaged over the ranks
    params = [p for group in optimizer.param_groups for p in group["params"]]
    if grad_clip > 0:
        grad_norm = float(torch.nn.utils.clip_grad_norm_(params, grad_clip))
    else:
        grad_norm = float(torch.norm(torch.stack([p.grad.norm() for p in params if p.grad is not None])))
    metrics["train/grad_norm"] = grad_norm
    metrics["train/lr"] = optimizer.param_groups[0]["lr"]
    optimizer.step()
    return metrics


def make_optimizer(policy: CamVLALite, cfg: TrainConfig, device: torch.device) -> torch.optim.Optimizer:
    """AdamW over the trainable parameters; the fused kernel (one pass over all of them) on CPU and CUDA."""
    return torch.optim.AdamW(
        [p for p in policy.parameters() if p.requires_grad],
        lr=cfg.lr,
        weight_decay=cfg.weight_decay,
        fused=device.type in ("cpu", "cuda"),
    )


class _DeferredSigterm:
    """SIGTERM as a request the training loop answers at the end of its current step.

    A campaign's ``--until`` (and ``kill``) stops a job with SIGTERM; unhandled, the run lost the
    steps since its last periodic checkpoint (up to ``checkpoint_every``: ~15 min of a CPU run). While
    installed, the signal only sets :attr:`requested`; the loop then writes a checkpoint at the step it
    reached, and :meth:`resend` delivers the signal to the handler that was there before (the default
    one ends the process as the signal would have). Only in the main thread of a single-process run:
    under DDP the ranks would first have to agree on a step, so there the periodic checkpoints stay
    the resume points.
    """

    def __init__(self, enabled: bool):
        self.requested = False
        self._enabled = enabled and threading.current_thread() is threading.main_thread()
        self._previous = None

    def install(self) -> None:
        if self._enabled and signal.getsignal(signal.SIGTERM) not in (signal.SIG_IGN, None):  # ignored stays ignored
            self._previous = signal.signal(signal.SIGTERM, self._request)
        else:
            self._enabled = False

    def _request(self, signum, frame) -> None:
        self.requested = True

    def restore(self) -> None:
        if self._enabled:
            signal.signal(signal.SIGTERM, self._previous)

    def resend(self, step: int, steps: int) -> None:
        """After :meth:`restore`: the deferred signal, to the handler that was there before; if that
        handler lets the process go on, the run still ends here (its checkpoint is written)."""
        signal.raise_signal(signal.SIGTERM)
        raise InterruptedError(f"SIGTERM at step {step}/{steps}: checkpointed; resume=True continues the run")


def train(
    policy: CamVLALite,
    train_dataset: Dataset,
    cfg: TrainConfig,
    valid_dataset: Dataset | None = None,
    resume: bool = False,
    selector: Callable[[int, Path], Mapping[str, Any]] | None = None,
) -> dict[str, float]:
    """Behaviour-cloning training of ``policy`` on ``train_dataset`` (see the module docstring).

    Under ``torchrun`` (``WORLD_SIZE > 1``) or inside an initialised process group every rank calls
    this with the same arguments; ``cfg.batch_size`` is the global batch, split evenly over the ranks.

    Args:
        policy: the policy, trained in place; its normalisation is computed from ``train_dataset``
            first when it still has the defaults (zero mean, unit std).
        train_dataset: samples in :class:`camvla_suite.data.dataset.DemoDataset`'s format.
        cfg: the options.
        valid_dataset: evaluated every ``cfg.eval_every`` steps (``valid/*`` scalars).
        resume: continue from ``out_dir/checkpoint.pt``.
        selector: scores a saved snapshot: ``selector(step, policy_path) -> {"score": float, ...}``
            (e.g. rollout success on training views with placements disjoint from the test
            placements). Called on rank 0 every ``cfg.select_every`` steps and at the last step; the
            scores go to ``out_dir/selection.json`` and the best-scoring snapshot (the later one on a
            tie) becomes ``policy.pt``, the last step's weights ``policy_last.pt``.

    Returns:
        ``train/loss`` (mean over the last log interval), the other ``train/*`` metrics of that
        interval, ``valid/*`` of the last evaluation (all means over the ranks, the same on every
        rank), ``steps`` (total reached), ``seconds`` (this call's wall time) and ``seconds_total``
        (the run's: this call's plus the earlier calls' up to the checkpoint it resumed from; the
        work an interrupted call did after its last checkpoint is redone, so it is not counted; None
        when a checkpoint in the chain did not record its time) and ``segments``, each call's steps with
        the hardware and precision it trained them on (a run resumed on another machine may have
        trained in bf16 on one and fp32 on the other).

    Raises:
        FileExistsError: ``resume=False`` and ``out_dir/checkpoint.pt`` exists.
        FileNotFoundError: ``resume=True`` and there is no checkpoint.
        ValueError: under DDP, ``cfg.batch_size`` is not divisible by the world size or larger than
            the dataset.
    """
    from torch.utils.tensorboard import SummaryWriter  # slow import: only when training

    if not isinstance(cfg, TrainConfig):
        raise TypeError(f"cfg must be a TrainConfig, got {type(cfg).__name__}")
    start_time = time.perf_counter()
    out_dir = Path(cfg.out_dir)
    ckpt_path = out_dir / CHECKPOINT_NAME
    # Every rank checks before the first collective, so none can see a checkpoint written by this run.
    if resume and not ckpt_path.is_file():
        raise FileNotFoundError(f"resume=True but there is no checkpoint at {ckpt_path}")
    if not resume and ckpt_path.exists():
        raise FileExistsError(f"{ckpt_path} exists: pass resume=True to continue that run, or use another out_dir")
    n_data = len(train_dataset)
    ranks, device = _distributed_setup(cfg, n_data)
    main = ranks.main
    if main:
        out_dir.mkdir(parents=True, exist_ok=True)

    _seed_everything(cfg.seed + ranks.rank)  # distinct augmentation / flow-noise streams per rank
    if not resume and _has_default_normalization(policy):
        if main:
            logger.info("computing normalisation from %d training samples", min(n_data, NORM_MAX_SAMPLES))
        policy.set_normalization(_normalization_from(train_dataset, cfg.seed))  # a function of the data
    precision = resolve_precision(cfg.precision, device)
    allocator = device.type == "cpu" and keep_freed_memory()  # ~15-20% faster CPU steps (see precision.py)
    policy.to(device)
    if main:
        logger.info("training on %s in %s%s", device, precision, " (freed memory kept for reuse)" if allocator else "")
    policy.train()
    optimizer = make_optimizer(policy, cfg, device)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_schedule(s, cfg) / cfg.lr)
    ema = _EMA(policy, cfg.ema) if cfg.ema > 0 else None
    step, earlier_s = 0, 0.0  # earlier_s: the wall seconds of the calls this one resumes (None: unknown)
    earlier_segments: list[dict[str, Any]] = []
    if resume:
        step, earlier_s, earlier_segments = _restore(ckpt_path, policy, optimizer, scheduler, cfg, n_data, ranks, ema)
        if main:
            logger.info("resumed %s at step %d", ckpt_path, step)
    first_step, hardware = step, hardware_name(device)

    def segments_to(last: int, seconds: float) -> list[dict[str, Any]]:
        return [*earlier_segments, _segment(first_step, last, hardware, precision, seconds)]

    model: torch.nn.Module = policy
    if ranks.distributed:
        # Broadcasts rank 0's parameters and buffers (the normalisation included) to every rank.
        model = DistributedDataParallel(policy, device_ids=[device.index] if device.type == "cuda" else None)
        logger.debug("rank %d/%d training on %s", ranks.rank, ranks.world_size, device)

    pin = device.type == "cuda"
    loader = DataLoader(
        train_dataset,
        batch_sampler=_StepBatchSampler(
            n_data, cfg.batch_size, cfg.seed, start_step=step, rank=ranks.rank, world_size=ranks.world_size
        ),
        num_workers=cfg.num_workers,
        pin_memory=pin,
        collate_fn=collate,  # DemoDataset gathers whole batches at once (__getitems__)
        generator=torch.Generator().manual_seed(cfg.seed + ranks.rank),  # worker seeds
        persistent_workers=False,
    )
    valid_loader = None
    if valid_dataset is not None and cfg.eval_every > 0:
        if ranks.distributed:  # each rank evaluates every world_size-th sample
            valid_dataset = Subset(valid_dataset, range(ranks.rank, len(valid_dataset), ranks.world_size))
        valid_loader = DataLoader(
            valid_dataset,
            batch_size=cfg.batch_size // ranks.world_size,
            shuffle=False,
            collate_fn=collate,
            num_workers=cfg.num_workers,
            pin_memory=pin,
        )

    writer = SummaryWriter(log_dir=str(out_dir / "tb"), purge_step=step if resume else None) if main else None
    sums: dict[str, float] = {}
    n_sum = 0
    last_train: dict[str, float] = {}
    last_valid: dict[str, float] = {}
    selection_path = out_dir / SELECTION_NAME
    history = _read_selection(selection_path, step) if (resume and selector is not None and main) else []

    def is_select_step(step: int) -> bool:
        return bool(cfg.select_every and step % cfg.select_every == 0) or step == cfg.steps

    def select(step: int) -> None:
        """Snapshot the policy at ``step``, score it with ``selector`` and record the score."""
        if main:
            snapshot = (ema.policy if ema else policy).save(out_dir / SNAPSHOT_DIR / f"step_{step:06d}.pt")
            with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
                result = dict(selector(step, snapshot))
            history.append({"step": step, "path": str(snapshot), **result})
            _write_selection(selection_path, history, None)
            writer.add_scalar("select/score", float(result["score"]), step)
            logger.info("step %d: selection score %.4g", step, float(result["score"]))
        if ranks.distributed:
            _barrier(device)

    # The checkpoint of a selection step is written before its selection runs: a run stopped in between
    # resumes with that step unscored, so it is scored now (the restored weights are the snapshot's).
    if resume and selector is not None and step > 0 and is_select_step(step):
        missing = [main and not any(h["step"] == step for h in history)]  # history is rank 0's
        if ranks.distributed:
            dist.broadcast_object_list(missing, src=0)
        if missing[0]:
            if main:
                logger.info("step %d was checkpointed but not scored: scoring it before training on", step)
            select(step)
    checkpointed = step  # the step of the checkpoint on disk (a resumed run's is the one it read)

    def save_checkpoint(step: int) -> None:
        nonlocal checkpointed
        rng_per_rank = None
        if ranks.distributed:
            rng_per_rank = [None] * ranks.world_size
            dist.all_gather_object(rng_per_rank, _rng_state())
        if main:
            atomic_torch_save(
                _checkpoint(
                    policy,
                    optimizer,
                    scheduler,
                    step,
                    cfg,
                    n_data,
                    rng_per_rank,
                    ema,
                    elapsed_s=None if earlier_s is None else earlier_s + time.perf_counter() - start_time,
                    segments=segments_to(step, time.perf_counter() - start_time),
                ),
                ckpt_path,
            )
            logger.info("checkpoint at step %d: %s", step, ckpt_path)
        if ranks.distributed:
            _barrier(device)  # nobody goes on (and may read it) before the file is complete
        checkpointed = step

    batches = iter(loader)
    bar = progress(cfg.steps, "train", unit="step", initial=step, enabled=main)
    stop = _DeferredSigterm(enabled=not ranks.distributed)
    stop.install()
    try:
        while step < cfg.steps:
            batch = next(batches)
            metrics = optimization_step(
                model, optimizer, batch, precision, device, cfg.grad_clip, ranks.world_size, step=step
            )
            scheduler.step()
            if ema is not None:
                ema.update(policy)
            step += 1
            bar.update(1)
            for k, v in metrics.items():
                sums[k] = sums.get(k, 0.0) + v
            n_sum += 1

            if step % cfg.log_every == 0 or step == cfg.steps:
                last_train = {k: v / n_sum for k, v in sums.items()}
                if main:
                    for k, v in last_train.items():
                        writer.add_scalar(k, v, step)
                    loss, lr = last_train["train/loss"], last_train["train/lr"]
                    bar.set_postfix(loss=f"{loss:.4f}", lr=f"{lr:.2e}", refresh=False)  # drawn with the bar
                    logger.info("step %d/%d %s", step, cfg.steps, _format_metrics(last_train))
                sums, n_sum = {}, 0
            if valid_loader is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
                last_valid = _evaluate(ema.policy if ema else policy, valid_loader, cfg.seed, ranks, precision)
                if main:
                    for k, v in last_valid.items():
                        writer.add_scalar(k, v, step)
                    logger.info("step %d %s", step, _format_metrics(last_valid))
            if (cfg.checkpoint_every > 0 and step % cfg.checkpoint_every == 0) or step == cfg.steps:
                save_checkpoint(step)
            if selector is not None and is_select_step(step):
                select(step)
            if stop.requested:
                if checkpointed != step:
                    save_checkpoint(step)
                logger.info("SIGTERM at step %d/%d: stopping; resume=True continues from here", step, cfg.steps)
                break
    finally:
        stop.restore()
        bar.close()
        if writer is not None:
            writer.close()
        del batches  # shuts worker processes down
    if stop.requested and step < cfg.steps:
        stop.resend(step, cfg.steps)  # ends the process as the signal would have, before any policy.pt

    if main:
        final = ema.policy if ema else policy
        if history:  # the best snapshot by its score (the later on a tie) is the policy
            chosen = best_snapshot(history)
            final.save(out_dir / LAST_POLICY_NAME)
            tmp = out_dir / f".{POLICY_NAME}.tmp"
            # by name in this out_dir: a run resumed from the archive may live under another root
            shutil.copyfile(out_dir / SNAPSHOT_DIR / Path(chosen["path"]).name, tmp)
            os.replace(tmp, out_dir / POLICY_NAME)
            _write_selection(selection_path, history, chosen)
            logger.info("selected the snapshot of step %d (score %.4g)", chosen["step"], float(chosen["score"]))
        else:
            final.save(out_dir / POLICY_NAME)
    if ranks.distributed:
        _barrier(device)
        if ranks.created:
            dist.destroy_process_group()
    seconds = time.perf_counter() - start_time
    if main:
        logger.info("trained to step %d in %.1f s; policy saved to %s", step, seconds, out_dir / POLICY_NAME)
    if stop.requested:  # at the last step: the run is complete, the process still stops
        stop.resend(step, cfg.steps)
    selected = {"selected_step": chosen["step"]} if main and history else {}
    return {
        **last_train,
        **last_valid,
        **selected,
        "steps": step,
        "seconds": seconds,
        "seconds_total": None if earlier_s is None else earlier_s + seconds,
        "precision": precision,
        "segments": segments_to(step, seconds) if step > first_step else earlier_segments,
    }
