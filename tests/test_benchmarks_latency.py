"""Smoke test of benchmarks/policy_latency.py at minimal sizes (learned language: no sentence encoder)."""

import importlib.util
import json
from pathlib import Path

from policies import CamVLALite, PolicyConfig

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "policy_latency.py"
INSTRUCTION = "lift the red cube"


def load_benchmark():
    spec = importlib.util.spec_from_file_location("policy_latency", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_policy_latency_smoke(tmp_path):
    checkpoint = CamVLALite(PolicyConfig.camvla(language="learned", instructions=(INSTRUCTION,), object_dim=10)).save(
        tmp_path / "camvla.pt"
    )
    out = tmp_path / "latency.json"
    argv = ["--rounds", "1", "--steps", "5", "--warmup", "1", "--language", "learned"]
    benchmark = load_benchmark()
    result = benchmark.main([*argv, "--checkpoint-camvla", str(checkpoint), "--json", str(out)])

    assert json.loads(out.read_text())["geometric_head"]["params"] == result["geometric_head"]["params"]
    base, cam = result["policies"]["baseline"], result["policies"]["camvla"]
    assert cam["checkpoint"] == str(checkpoint) and base["checkpoint"] is None
    assert base["params"]["geometric_head"] == 0 and base["flops"]["geometric_head"] == 0
    assert base["hand_eye_ms"] is None
    # Same network but the head: the head accounts for exactly the difference.
    assert cam["params"]["total"] - base["params"]["total"] == cam["params"]["geometric_head"] > 0
    assert cam["flops"]["total"] - base["flops"]["total"] == cam["flops"]["geometric_head"] > 0
    for entry in (base, cam):
        assert sum(entry["flops"][c] for c in benchmark.COMPONENTS) == entry["flops"]["total"]
        assert entry["inference_ms"]["n"] == 5 and entry["inference_ms"]["median"] > 0
    assert 0 < result["geometric_head"]["flops_fraction"] < 1
    assert result["config"]["env_steps"] == 5  # whole chunks of n_action_steps = 5
