"""Training precision: bf16 autocast and channels-last where the hardware has bf16 matrix units.

``precision="auto"`` (the default of :class:`policies.training.TrainConfig`) resolves to

- ``"bf16"`` on a CPU with bf16 matrix instructions -- AMX tiles (Intel Sapphire Rapids and later) or
  AVX512-BF16 (Intel Cooper Lake, AMD Zen 4 and later) -- or on a CUDA device that supports bf16: the
  forward pass runs under
  ``torch.autocast(device, dtype=torch.bfloat16)``; parameters, optimizer state, gradients and the
  losses stay float32 (the policy casts its head outputs to float32 before any loss);
- ``"fp32"`` everywhere else: on a CPU without either, oneDNN emulates bf16 and it is slower than fp32.

Measured with ``benchmarks/train_throughput.py``'s training step (CamVLA-lite, 84 px, batch 64):
on 2 Xeon cores with AMX, fp32 175 ms -> bf16 95 ms per step; on 2 AMD EPYC cores with AVX512-BF16
and no AMX (the Lift runs' config, other jobs paused), fp32 158 -> bf16 381 samples/s, with the same
loss to 2e-5 relative (docs/competence.md, "Speed").

Measured and not used (``benchmarks/train_throughput.py``, CamVLA-lite at 84 px, batch 64, 2 cores
with AMX): channels-last convolutions (fp32 175 -> 171-186 ms per step, bf16 95 -> 110 ms; on one
thread of the AVX2-only AMD EPYC beside two trainings, fp32 2.41 -> 3.53 s per step, medians of 3
alternating rounds, 2026-12-25) and
``torch.compile`` of the encoder (slower than eager here, after a 17-34 s compile).

Example:
    >>> resolve_precision("fp32", torch.device("cpu"))
    'fp32'
    >>> resolve_precision("fp16", torch.device("cpu"))
    Traceback (most recent call last):
    ...
    ValueError: precision must be one of ('auto', 'fp32', 'bf16'), got 'fp16'
"""

from __future__ import annotations

import contextlib
import functools

import torch

PRECISIONS = ("auto", "fp32", "bf16")


@functools.lru_cache(maxsize=1)
def cpu_has_bf16_units() -> bool:
    """Whether this CPU has bf16 matrix instructions (AMX tiles or AVX512-BF16), as PyTorch sees them."""
    for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        probe = getattr(torch.cpu, name, None)
        try:
            if probe is not None and probe():
                return True
        except RuntimeError:  # pragma: no cover - a build without the probe's backend
            continue
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """``"auto"`` -> ``"bf16"`` where bf16 has hardware support on ``device`` (see the module
    docstring), else ``"fp32"``; ``"fp32"`` / ``"bf16"`` are returned as asked.

    Raises:
        ValueError: an unknown precision, or ``"bf16"`` on a CUDA device without bf16.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    device = torch.device(device)
    cuda_bf16 = device.type == "cuda" and torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if precision == "auto":
        return "bf16" if (device.type == "cpu" and cpu_has_bf16_units()) or cuda_bf16 else "fp32"
    if precision == "bf16" and device.type == "cuda" and not cuda_bf16:
        raise ValueError(f"precision='bf16' but {device} does not support bf16; use 'fp32' or 'auto'")
    return precision


#: glibc ``mallopt`` parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def is_glibc() -> bool:
    """Linux with glibc: where :func:`keep_freed_memory` takes effect."""
    import platform

    return platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"


@functools.lru_cache(maxsize=1)
def keep_freed_memory() -> bool:
    """Let glibc's allocator keep and reuse freed blocks instead of returning them to the kernel.

    A CPU training step allocates and frees the same large activation buffers every step; above
    glibc's mmap threshold (at most 32 MB) each one is a fresh ``mmap`` whose pages the kernel must
    fault in and zero again (1.5 M minor page faults per 40 steps here, ~12% of the step in system
    time). Raising the mmap and trim thresholds to 1 GB keeps those buffers in the heap: 6-12x fewer
    faults and ~15-20% faster steps in fp32 and bf16 alike (``benchmarks/train_throughput.py``).
    Numerics are untouched. Process-wide and idempotent; a no-op (returns False) off glibc.
    """
    import ctypes
    import ctypes.util

    if not is_glibc():
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, 1 << 30)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30))
    except (OSError, AttributeError):  # pragma: no cover - an unusual libc
        return False


def hardware_name(device: torch.device) -> str:
    """What a training ran on, for its record: a CUDA device's name, or the CPU's model name (Linux's
    ``/proc/cpuinfo``, else ``platform.processor()``), whether it has bf16 units and torch's thread
    count, e.g. ``"cpu: AMD EPYC (bf16 units), 2 threads"``. The same config trains at different
    speeds, and in another precision (``resolve_precision``), on different machines, so a run resumed
    across machines says so; one model name can cover both kinds (an AVX2-only EPYC and a Zen 4 one
    with AVX512-BF16 both read "AMD EPYC"; their speeds: docs/competence.md, "Speed").
    """
    device = torch.device(device)
    if device.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(device)}"
    import platform

    name = ""
    try:
        with open("/proc/cpuinfo") as f:
            name = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    units = " (bf16 units)" if cpu_has_bf16_units() else ""
    return f"{device.type}: {name or platform.processor() or 'unknown'}{units}, {torch.get_num_threads()} threads"


def autocast(precision: str, device: torch.device):
    """The autocast context of a resolved precision (a no-op context for ``"fp32"``)."""
    if precision == "bf16":
        return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
