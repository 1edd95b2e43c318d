"""Cost of CamVLA's geometric head: parameters, FLOPs and CPU latency, baseline vs camvla (paper Table 3).

The paper reports that the geometric head adds 0.19% of the parameters and about 1 ms per inference
to a 3B-parameter VLA. This measures the same quantities for CamVLA-lite, ``PolicyConfig.baseline()``
against ``PolicyConfig.camvla()`` (random init, or trained checkpoints via ``--checkpoint-*``):

1. Parameters per component and in total, and the geometric head's share. On a 1.5M-parameter
   policy the paper's 1024-wide head is most of the network, so expect a large share here.
2. FLOPs of one inference pass (``torch.utils.flop_counter.FlopCounterMode``, batch 1): matmuls and
   convolutions only, 2 FLOPs per multiply-add; norms, activations and resizing are not counted.
3. CPU latency, ``torch.set_num_threads(--threads)`` (1, like an env worker):

   * *inference*: ``reset()`` then ``select_action(obs)``, so every call runs the network and
     queues a new chunk (the step that pays for the pass);
   * *env step*: ``select_action`` on consecutive observations, amortised over the chunk (the
     network runs every ``n_action_steps`` calls); for camvla also ``predict_hand_eye(obs)``, which
     ``PredictedHandEye`` calls on every step and which reuses the chunk's pass (~0);
   * the head's own cost, two ways: the head alone (pool + MLP on its input features, then the
     float64 conversion of omega to ``R_base_cam`` that ``predict`` does), and camvla minus an
     *ablated twin* (a copy of the camvla policy with the head removed, same weights elsewhere).
     A config cannot express the twin: ``geometric_head=False`` forces ``hand_eye="none"`` and
     hence ``action_frame="base"``, which is exactly the baseline preset (the action frame does
     not change the network), so camvla minus baseline is reported too.

   Medians and p90s over ``--rounds x --steps`` calls after ``--warmup`` calls; the policies are
   timed in rounds whose order alternates, and ratios are medians of per-round ratios.

Language: with the default ``language="minilm"`` the frozen sentence encoder embeds the instruction
once before timing (model load + encode, reported); the embedding is cached, so no timed call runs
the sentence encoder.

Usage:
    python benchmarks/policy_latency.py                       # 84 px, 1 thread, random init
    python benchmarks/policy_latency.py --threads 2 --json outputs/policy_latency_2t.json
    python benchmarks/policy_latency.py --checkpoint-baseline runs/base/policy.pt \\
        --checkpoint-camvla runs/camvla/policy.pt
"""

from __future__ import annotations

import argparse
import copy
import logging
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import camvla_suite  # noqa: F401  (first: its process-wide settings must precede torch's import)

# isort: split
import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode
from tqdm import tqdm

from camvla_suite.geometry import axis_angle_to_matrix_torch
from camvla_suite.logs import setup_logging, write_json
from camvla_suite.tasks import get_task
from policies import CamVLALite, PolicyConfig

log = logging.getLogger("policy_latency")

COMPONENTS = ("encoder", "pool", "language", "trunk", "action_head", "geometric_head", "object_head")
#: Distinct observations cycled through by the timing loops (an env returns a new one each step).
OBS_POOL = 16


# --------------------------------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------------------------------


def build_policy(preset: str, checkpoint: Path | None, args: argparse.Namespace) -> CamVLALite:
    """A random-init preset policy, or the checkpoint's (its own config wins over the flags)."""
    if checkpoint is not None:
        policy = CamVLALite.load(checkpoint)
        if policy.config.image_size != args.image_size:
            log.warning(
                "%s: checkpoint image_size=%d, observations are %d px (the policy resizes them)",
                checkpoint,
                policy.config.image_size,
                args.image_size,
            )
    else:
        # the auxiliary object head (training only) needs the data's object-state width; Lift's is 10
        overrides: dict[str, Any] = {"image_size": args.image_size, "language": args.language, "object_dim": 10}
        if args.language == "learned":
            overrides["instructions"] = (args.instruction,)
        policy = CamVLALite(PolicyConfig.preset(preset, **overrides))
    if preset == "camvla" and policy.geometric_head is None:
        raise ValueError(f"--checkpoint-camvla {checkpoint}: variant {policy.config.variant!r} has no geometric head")
    return policy.eval()


def instruction_for(policy: CamVLALite, wanted: str) -> str:
    """``wanted``, unless a learned vocabulary lacks it: then its first instruction (logged)."""
    language = policy.language
    if language.kind == "learned" and wanted not in language.vocabulary:
        chosen = next(iter(language.vocabulary))
        log.warning(
            "instruction %r not in the learned vocabulary of %s; using %r", wanted, policy.config.variant, chosen
        )
        return chosen
    return wanted


def embed_instruction(policy: CamVLALite, instruction: str) -> float:
    """Put ``instruction`` into the minilm cache now, outside the timing; returns the seconds it took
    (first policy: sentence-encoder load + encode; 0 when already cached or ``"learned"``)."""
    if policy.language.kind != "minilm":
        return 0.0
    start = time.perf_counter()
    policy.language.embed_missing([instruction])
    return time.perf_counter() - start


def ablated_twin(policy: CamVLALite) -> CamVLALite:
    """A copy of ``policy`` without its geometric head: the forward pass skips it, nothing else changes."""
    twin = copy.deepcopy(policy)
    twin.geometric_head = None
    return twin


def make_observations(image_size: int, proprio_dim: int, n: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
    """``n`` random env observations: ``image`` (S, S, 3) uint8, ``proprio`` (P,) float32."""
    rng = np.random.default_rng(seed)
    return [
        {
            "image": rng.integers(0, 256, (image_size, image_size, 3), dtype=np.uint8),
            "proprio": rng.normal(0.0, 0.1, proprio_dim).astype(np.float32),
        }
        for _ in range(n)
    ]


def as_batch(obs: Mapping[str, np.ndarray], instruction: str) -> dict[str, Any]:
    """One observation as the batch ``predict`` takes: image (1, 3, S, S) uint8, proprio (1, P)."""
    return {
        "image": torch.from_numpy(np.ascontiguousarray(obs["image"].transpose(2, 0, 1)))[None],
        "proprio": torch.from_numpy(obs["proprio"])[None],
        "instruction": [instruction],
    }


# --------------------------------------------------------------------------------------------------
# FLOPs
# --------------------------------------------------------------------------------------------------


class _Inference(nn.Module):
    """Calls ``policy.predict``; being the root module the counter sees, it makes the counter name
    the policy's components by attribute (``_Inference.policy.trunk``) rather than by class."""

    def __init__(self, policy: CamVLALite):
        super().__init__()
        self.policy = policy

    def forward(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        return self.policy.predict(batch)


def inference_flops(policy: CamVLALite, batch: Mapping[str, Any]) -> dict[str, int]:
    """FLOPs of one ``predict`` pass, in total and per component (see the module docstring)."""
    root = _Inference(policy)
    with FlopCounterMode(display=False) as counter:
        root(batch)
    per_module = {name: sum(ops.values()) for name, ops in counter.get_flop_counts().items()}
    flops = {"total": int(counter.get_total_flops())}
    for component in COMPONENTS:
        prefix = f"_Inference.policy.{component}"
        names = [n for n in per_module if n == prefix or n.startswith(prefix + ".")]
        # A component whose own forward is not called (action_head.sample) is counted in its
        # children: sum the outermost tracked modules under it, whose counts include their children.
        outermost = [n for n in names if not any(n.startswith(m + ".") for m in names)]
        flops[component] = int(sum(per_module[n] for n in outermost))
    return flops


# --------------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------------


def time_inference(policy: CamVLALite, observations: list[dict], n: int) -> list[float]:
    """ms of ``select_action`` with an empty queue (``reset()`` untimed before each call)."""
    times = []
    for i in range(n):
        policy.reset()
        obs = observations[i % len(observations)]
        start = time.perf_counter_ns()
        policy.select_action(obs)
        times.append((time.perf_counter_ns() - start) / 1e6)
    return times


def time_env_steps(policy: CamVLALite, observations: list[dict], n: int, hand_eye: bool) -> tuple[list, list]:
    """ms of ``select_action`` (and ``predict_hand_eye`` when ``hand_eye``) per step of one episode."""
    policy.reset()
    select, predict = [], []
    for i in range(n):
        obs = observations[i % len(observations)]
        start = time.perf_counter_ns()
        policy.select_action(obs)
        mid = time.perf_counter_ns()
        if hand_eye:
            policy.predict_hand_eye(obs)
            predict.append((time.perf_counter_ns() - mid) / 1e6)
        select.append((mid - start) / 1e6)
    return select, predict


def head_calls(policy: CamVLALite, batch: Mapping[str, Any]) -> dict[str, Callable[[], Any]]:
    """What the geometric head adds to a pass, as callables on inputs captured from one real pass.

    Returns:
        ``"mlp"``: mean-pool the feature map (for ``geo_features="encoder"``) and run the head;
        ``"rotation"``: what ``predict`` and ``select_action`` then do with its omega (float64
        Rodrigues to ``R_base_cam``, to NumPy), also skipped by a policy without a head.
    """
    captured: dict[str, Any] = {}
    hooks = [
        policy.encoder.register_forward_hook(lambda m, i, out: captured.__setitem__("fmap", out)),
        policy.geometric_head.register_forward_pre_hook(lambda m, i: captured.__setitem__("geo_in", i[0])),
    ]
    try:
        omega = policy.predict(batch)["omega"]
    finally:
        for hook in hooks:
            hook.remove()
    head = policy.geometric_head
    by_encoder = policy.config.geo_features == "encoder"
    fmap, geo_in = captured["fmap"], captured["geo_in"]

    @torch.no_grad()
    def mlp():
        return head(fmap.mean(dim=(2, 3)) if by_encoder else geo_in)

    @torch.no_grad()
    def rotation():
        return axis_angle_to_matrix_torch(omega.double())[0].cpu().numpy()

    return {"mlp": mlp, "rotation": rotation}


def time_calls(fn: Callable[[], Any], n: int) -> list[float]:
    times = []
    for _ in range(n):
        start = time.perf_counter_ns()
        fn()
        times.append((time.perf_counter_ns() - start) / 1e6)
    return times


def stats(times: list[float]) -> dict[str, float]:
    """median, p90 and mean of ms timings."""
    x = np.asarray(times, dtype=np.float64)
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "mean": float(x.mean()), "n": len(x)}


# --------------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------------


def print_report(result: dict) -> None:
    pol = result["policies"]
    names = list(pol)
    cfg = result["config"]
    print(
        f"\nCamVLA-lite policy cost, {cfg['image_size']} px, batch 1, CPU, {cfg['threads']} thread(s), "
        f"{cfg['rounds']} rounds x {cfg['steps']} calls (torch {cfg['torch']})"
    )
    print(f"\n{'parameters':<16}" + "".join(f"{n:>14}" for n in names))
    for component in (*COMPONENTS, "total"):
        print(f"{component:<16}" + "".join(f"{pol[n]['params'][component]:>14,}" for n in names))
    print(f"{'geo head share':<16}" + "".join(f"{pol[n]['params_geometric_head_fraction']:>14.2%}" for n in names))

    print(f"\n{'MFLOPs / pass':<16}" + "".join(f"{n:>14}" for n in names))
    for component in (*COMPONENTS, "total"):
        print(f"{component:<16}" + "".join(f"{pol[n]['flops'][component] / 1e6:>14.2f}" for n in names))
    print(f"{'geo head share':<16}" + "".join(f"{pol[n]['flops_geometric_head_fraction']:>14.2%}" for n in names))

    print(f"\n{'latency (ms)':<40}" + "".join(f"{n:>18}" for n in names))
    print(f"{'':<40}" + "".join(f"{'median / p90':>18}" for _ in names))

    def row(label: str, key: str) -> None:
        cells = []
        for n in names:
            s = pol[n].get(key)
            cells.append(f"{s['median']:>8.3f} / {s['p90']:<7.3f}" if s else f"{'-':>18}")
        print(f"{label:<40}" + "".join(cells))

    row("inference (select_action, new chunk)", "inference_ms")
    row("select_action, queued action", "queued_step_ms")
    row("predict_hand_eye (reuses the pass)", "hand_eye_ms")
    k = cfg["n_action_steps"]
    print(
        f"{f'env step, amortised over k={k} (mean)':<40}"
        + "".join(f"{pol[n]['env_step_ms_amortised']:>18.3f}" for n in names)
    )

    g = result["geometric_head"]
    print("\ngeometric head (camvla)")
    print(f"  parameters          {g['params']:>12,}  ({g['params_fraction']:.2%} of camvla; paper: 0.19%)")
    print(f"  FLOPs / pass        {g['flops'] / 1e6:>12.2f}M ({g['flops_fraction']:.2%} of camvla's pass)")
    a, m, r = g["alone_ms"], g["alone_mlp_ms"], g["alone_rotation_ms"]
    print(
        f"  head alone          {a['median']:>9.3f} ms  median (p90 {a['p90']:.3f}), "
        f"{g['alone_fraction_of_inference']:.1%} of camvla inference"
    )
    print(f"    = pool + MLP {m['median']:.3f} ms + omega -> R_base_cam (float64, to NumPy) {r['median']:.3f} ms")
    print(
        f"  camvla - twin       {g['ablation_ms']:>+9.3f} ms  ({g['ablation_fraction']:+.1%}; twin: same policy, "
        "head removed; median of per-round differences)"
    )
    print(
        f"  camvla - baseline   {g['vs_baseline_ms']:>+9.3f} ms  ({g['vs_baseline_fraction']:+.1%}; "
        f"inference ratio camvla/baseline {result['inference_ratio_camvla_over_baseline']:.3f})"
    )
    print("  paper (3B VLA): ~1 ms")
    lang = result["language"]
    print(
        f"\nlanguage: {lang['kind']}; instruction embedded once before timing "
        f"({lang['first_embedding_s']:.2f} s incl. model load), cached: no timed call runs the sentence encoder"
    )


# --------------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--image-size", type=int, default=84, help="observation (and, random init, policy) size")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (1: like one env worker)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=200, help="timed calls per round and policy, for each measure")
    parser.add_argument("--warmup", type=int, default=20, help="untimed calls per policy first")
    parser.add_argument("--language", choices=("minilm", "learned"), default="minilm", help="random-init policies")
    parser.add_argument("--instruction", default=get_task("Lift").instruction)
    parser.add_argument("--checkpoint-baseline", type=Path, default=None, help="CamVLALite.save file")
    parser.add_argument("--checkpoint-camvla", type=Path, default=None, help="CamVLALite.save file")
    parser.add_argument("--seed", type=int, default=0, help="torch seed of the random init")
    parser.add_argument("--json", type=Path, default=Path("outputs/policy_latency.json"))
    args = parser.parse_args(argv)
    for name in ("threads", "rounds", "steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    setup_logging()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    started = time.perf_counter()

    policies = {
        "baseline": build_policy("baseline", args.checkpoint_baseline, args),
        "camvla": build_policy("camvla", args.checkpoint_camvla, args),
    }
    instructions, embed_s = {}, {}
    for name, policy in policies.items():
        instructions[name] = instruction_for(policy, args.instruction)
        embed_s[name] = embed_instruction(policy, instructions[name])
        policy.reset(instruction=instructions[name])
    twin = ablated_twin(policies["camvla"])  # after embedding: it shares the cache, needs no encoder call
    twin.reset(instruction=instructions["camvla"])
    timed = {**policies, "twin": twin}

    observations = {
        name: make_observations(args.image_size, p.config.proprio_dim, OBS_POOL, seed=i)
        for i, (name, p) in enumerate(timed.items())
    }
    k = policies["camvla"].config.n_action_steps
    env_steps = -(-args.steps // k) * k  # whole chunks: every round runs the same number of passes
    head = head_calls(policies["camvla"], as_batch(observations["camvla"][0], instructions["camvla"]))

    for name, policy in timed.items():  # warm-up: allocator, oneDNN kernels, first-call paths
        time_inference(policy, observations[name], args.warmup)
        time_env_steps(policy, observations[name], args.warmup, hand_eye=name == "camvla")
    for fn in head.values():
        time_calls(fn, args.warmup)

    inference = {name: [] for name in timed}
    rounds: dict[str, list[float]] = {name: [] for name in timed}
    select = {name: [] for name in policies}
    hand_eye: list[float] = []
    head_alone: dict[str, list[float]] = {part: [] for part in head}
    order = list(timed)
    for r in tqdm(range(args.rounds), desc="rounds"):
        for name in order if r % 2 == 0 else order[::-1]:
            policy = timed[name]
            times = time_inference(policy, observations[name], args.steps)
            inference[name] += times
            rounds[name].append(float(np.median(times)))
            if name in policies:
                s, h = time_env_steps(policy, observations[name], env_steps, hand_eye=name == "camvla")
                select[name].append(s)
                hand_eye += h
        for part, fn in head.items():
            head_alone[part] += time_calls(fn, args.steps)

    result: dict[str, Any] = {"policies": {}}
    for name, policy in policies.items():
        counts = policy.parameter_counts()
        flops = inference_flops(policy, as_batch(observations[name][0], instructions[name]))
        per_step = [t for episode in select[name] for t in episode]
        # The first call of each chunk runs the network; the other k - 1 pop the queue.
        queued = [t for episode in select[name] for i, t in enumerate(episode) if i % k]
        amortised = [float(np.mean(e)) for e in select[name]]
        entry = {
            "variant": policy.config.variant,
            "checkpoint": str(getattr(args, f"checkpoint_{name}")) if getattr(args, f"checkpoint_{name}") else None,
            "instruction": instructions[name],
            "params": counts,
            "params_geometric_head_fraction": policy.geometric_head_fraction(),
            "flops": flops,
            "flops_geometric_head_fraction": flops["geometric_head"] / flops["total"],
            "inference_ms": stats(inference[name]),
            "queued_step_ms": stats(queued),
            "select_action_step_ms": stats(per_step),
            "hand_eye_ms": stats(hand_eye) if name == "camvla" else None,
            "env_step_ms_amortised": float(np.median(amortised)),
        }
        if name == "camvla":
            # PredictedHandEye asks for the rotation on every step.
            per_episode = np.asarray(hand_eye).reshape(args.rounds, env_steps).mean(axis=1)
            entry["env_step_ms_amortised"] = float(np.median(np.asarray(amortised) + per_episode))
        result["policies"][name] = entry

    cam = result["policies"]["camvla"]
    camvla_ms = cam["inference_ms"]["median"]
    ablation = float(np.median(np.subtract(rounds["camvla"], rounds["twin"])))
    vs_baseline = float(np.median(np.subtract(rounds["camvla"], rounds["baseline"])))
    # One pass runs both: add the i-th MLP and the i-th rotation timing.
    alone = stats(list(np.add(head_alone["mlp"], head_alone["rotation"])))
    result["geometric_head"] = {
        "params": cam["params"]["geometric_head"],
        "params_fraction": cam["params_geometric_head_fraction"],
        "flops": cam["flops"]["geometric_head"],
        "flops_fraction": cam["flops_geometric_head_fraction"],
        "alone_ms": alone,
        "alone_mlp_ms": stats(head_alone["mlp"]),
        "alone_rotation_ms": stats(head_alone["rotation"]),
        "alone_fraction_of_inference": alone["median"] / camvla_ms,
        "ablation_ms": ablation,
        "ablation_fraction": ablation / camvla_ms,
        "twin_inference_ms": stats(inference["twin"]),
        "vs_baseline_ms": vs_baseline,
        "vs_baseline_fraction": vs_baseline / camvla_ms,
    }
    result["inference_ratio_camvla_over_baseline"] = float(np.median(np.divide(rounds["camvla"], rounds["baseline"])))
    result["per_round_inference_median_ms"] = rounds
    result["language"] = {
        "kind": policies["camvla"].language.kind,
        "first_embedding_s": max(embed_s.values()),
        "embedding_s": embed_s,
        "cached": True,
    }
    result["config"] = {
        "image_size": args.image_size,
        "threads": args.threads,
        "rounds": args.rounds,
        "steps": args.steps,
        "env_steps": env_steps,
        "warmup": args.warmup,
        "n_action_steps": k,
        "seed": args.seed,
        "torch": torch.__version__,
        "flop_counter": "torch.utils.flop_counter.FlopCounterMode: matmul/conv only, 2 FLOPs per MAC",
    }
    result["wall_s"] = time.perf_counter() - started
    print_report(result)
    print(f"\ntook {result['wall_s']:.1f} s")
    write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
