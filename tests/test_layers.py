"""Imports flow one way: camvla_suite <- wrappers <- policies <- evaluation (<- experiments, benchmarks).

Two checks: every import statement in a package's files (function-local ones included, where a
cycle likes to hide) names only its own layer or a lower one; and importing every module of a
layer in a fresh interpreter loads no higher layer.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["camvla_suite", "wrappers", "policies", "evaluation"]


def _modules(layer: str) -> list[str]:
    names = []
    for path in sorted((ROOT / layer).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def _imported_layers(path: Path) -> set[tuple[str, int]]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found.update((name.split(".")[0], node.lineno) for name in names if name.split(".")[0] in LAYERS)
    return found


@pytest.mark.parametrize("layer", LAYERS)
def test_no_import_statement_reaches_a_higher_layer(layer):
    rank = LAYERS.index(layer)
    bad = [
        f"{path.relative_to(ROOT)}:{line} imports {top}"
        for path in sorted((ROOT / layer).rglob("*.py"))
        for top, line in sorted(_imported_layers(path))
        if LAYERS.index(top) > rank
    ]
    assert not bad, f"{layer} must not import a higher layer ({' > '.join(LAYERS[::-1])}):\n" + "\n".join(bad)


@pytest.mark.parametrize("layer", LAYERS[:-1])
def test_importing_a_layer_loads_no_higher_layer(layer):
    higher = LAYERS[LAYERS.index(layer) + 1 :]
    code = (
        "import importlib, sys\n"
        f"for name in {_modules(layer)!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(higher)!r}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


#: Where a process can first import torch: the layers, the entry points and the benchmarks that do.
TORCH_ENTRIES = ["policies", "evaluation.harness", "bc", "ppo_finetune", "evaluate", "ppo_throughput", "policy_latency"]


@pytest.mark.parametrize("module", TORCH_ENTRIES)
def test_torch_loads_after_the_process_wide_settings(module):
    # libgomp reads OMP_WAIT_POLICY once, when torch loads it: camvla_suite's default must be set by then
    code = (
        "import importlib, os, sys\n"
        "class Watch:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' and 'torch' not in sys.modules:\n"
        "            print('torch:', os.environ.get('OMP_WAIT_POLICY'))\n"
        "sys.meta_path.insert(0, Watch())\n"
        "sys.path[:0] = ['experiments', 'benchmarks']\n"
        f"importlib.import_module({module!r})\n"
        "import torch\n"  # a module that defers torch: the check then only says the setting is in place
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, check=True)
    assert out.stdout.strip().splitlines()[0] == "torch: PASSIVE", out.stdout
