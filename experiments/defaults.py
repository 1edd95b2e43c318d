"""The command line's defaults are the dataclasses' defaults: one source, registered in Hydra's ConfigStore.

``policy/<preset>`` (one per :data:`policies.config.PRESETS`: ``policy=baseline``, ...) is
``PolicyConfig.preset(name)`` as a mapping, ``env/<task>`` a registered task of
:mod:`camvla_suite.tasks` (``env=Stack env.robot=Sawyer env.base_yaw_deg=30``), ``train`` is
:class:`policies.TrainConfig`'s defaults, ``eval`` is :class:`evaluation.EvalConfig`'s and ``ppo`` is
:class:`policies.ppo.PPOConfig`'s. The YAML files under ``conf/`` only change what a script needs
changed (``eval.views: null``: the test grid against the run's own training interval) and never restate
a default, so Python and the CLI cannot disagree (``tests/test_config_defaults.py``). ``python
experiments/bc.py --cfg job`` prints the whole resolved config; the dataclasses document every field.

Fields a script sets itself are left out: the training ``seed``, ``device`` and ``out_dir`` (top-level
options of bc.py), the evaluation's ``out_dir`` and seen views, PPO's env and init fields."""

from __future__ import annotations

import dataclasses
from typing import Any

#: Fields each script fills in itself, per config node.
SCRIPT_SET = {
    "policy": ("instructions",),
    "train": ("seed", "device", "out_dir"),
    "eval": ("out_dir", "seen_azimuths", "train_interval_deg"),
    "ppo": (
        *("task", "robot", "horizon", "base_yaw_deg", "env_seed", "init", "policy", "action_frame", "hand_eye"),
        *("instruction", "image_size", "seed", "device", "resume", "out_dir", "extra"),
    ),
}


def _plain(value: Any) -> Any:
    """Tuples as lists (OmegaConf has no tuples), recursively."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def node(name: str) -> dict[str, Any]:
    """The defaults of one config node (``train``, ``eval``, ``ppo``) as a plain mapping."""
    from evaluation import EvalConfig
    from policies import TrainConfig
    from policies.ppo import PPOConfig

    cls = {"train": TrainConfig, "eval": EvalConfig, "ppo": PPOConfig}[name]
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in SCRIPT_SET[name]:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        values[f.name] = _plain(default)
    return values


def env_node(task: str) -> dict[str, Any]:
    """``env=<task>``: a registered task (:mod:`camvla_suite.tasks`) on the Panda, base unrotated."""
    from camvla_suite.tasks import get_task

    spec = get_task(task)
    return {"task": task, "robot": "Panda", "horizon": spec.horizon, "base_yaw_deg": 0.0, "demo_noise": spec.demo_noise}


def policy_node(preset: str) -> dict[str, Any]:
    """``PolicyConfig.preset(preset)`` as a mapping (the state bound's ``object_dim`` comes from the data)."""
    from policies.config import PolicyConfig

    config = PolicyConfig.preset(preset, **({"object_dim": 1} if preset == "state" else {})).to_dict()
    if preset == "state":
        config["object_dim"] = 0
    return {k: v for k, v in config.items() if k not in SCRIPT_SET["policy"]}


def trained_run(variant: str, folder: str, suffix: str = "") -> str | None:
    """``${trained_run:<variant>,<folder>[,<suffix>]}`` in a config: the run whose weights ``variant``
    evaluates (``<folder>/<trained-as variant><suffix>``, :data:`policies.config.TRAINED_AS`), or
    None for a variant that trains its own."""
    from policies.config import TRAINED_AS

    return f"{folder}/{TRAINED_AS[variant]}{suffix}" if variant in TRAINED_AS else None


def noise_tag(noise: float) -> str:
    """``${noise_tag:<std>}`` in a demo file name: nothing for noiseless demos, else ``_noise<std>``."""
    return f"_noise{float(noise):g}" if float(noise) > 0 else ""


def register() -> None:
    """Store the nodes: ``policy/<preset>`` for each preset, and ``_defaults/{train,eval,ppo}`` that
    bc.yaml, evaluate.yaml and ppo_finetune.yaml list in their ``defaults``; and the ``trained_run``
    resolver the ablations name their weights with."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from camvla_suite.tasks import TASKS
    from policies.config import PRESETS

    OmegaConf.register_new_resolver("trained_run", trained_run, replace=True)
    OmegaConf.register_new_resolver("noise_tag", noise_tag, replace=True)

    store = ConfigStore.instance()
    for preset in PRESETS:
        store.store(group="policy", name=preset, node=policy_node(preset))
    for task in TASKS:
        store.store(group="env", name=task, node=env_node(task))
    for name in ("train", "eval", "ppo"):
        store.store(group="_defaults", name=name, node=node(name), package=name)
