"""One source of defaults: the command line's policy / train / eval / ppo options are the dataclasses'
defaults (experiments/defaults.py), and no YAML file restates one."""

import dataclasses
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from evaluation import EvalConfig
from policies import PolicyConfig, TrainConfig
from policies.config import PRESETS, SAVED_BEFORE_FIELD
from policies.ppo import PPOConfig

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "experiments" / "conf"
sys.path.insert(0, str(ROOT / "experiments"))

import bc  # noqa: E402  (registers the nodes)
import defaults  # noqa: E402


def composed(config: str, *overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return OmegaConf.to_container(compose(config, overrides=list(overrides)), resolve=False)


def dataclass_defaults(cls, leave_out=()) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in leave_out:
            value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_policy_presets_on_the_command_line_are_the_python_presets(preset):
    cli = composed("bc", f"policy={preset}")["policy"]
    python = PolicyConfig.preset(preset, **({"object_dim": 3} if preset == "state" else {})).to_dict()
    python.pop("instructions")
    if preset == "state":
        python["object_dim"] = 0  # set from the data by bc.py
    assert cli == python


def test_train_and_eval_defaults_are_the_dataclasses():
    cfg = composed("bc")
    assert cfg["train"] == dataclass_defaults(TrainConfig, defaults.SCRIPT_SET["train"])
    expected = dataclass_defaults(EvalConfig, defaults.SCRIPT_SET["eval"])
    assert cfg["eval"] == {**expected, "views": None}  # null: the test grid against the run's own interval


def test_ppo_defaults_are_the_dataclass():
    cfg = composed("ppo_finetune", "init=none")
    assert cfg["ppo"] == dataclass_defaults(PPOConfig, defaults.SCRIPT_SET["ppo"])


@pytest.mark.parametrize(
    "path,block,cls", [("bc.yaml", "eval", EvalConfig), ("evaluate.yaml", "eval", EvalConfig),
                       ("ppo_finetune.yaml", "eval", EvalConfig), ("bc.yaml", "train", TrainConfig),
                       ("ppo_finetune.yaml", "ppo", PPOConfig)],
)  # fmt: skip
def test_no_yaml_restates_a_default(path, block, cls):
    """A value in a script's YAML that equals the dataclass default is a second source waiting to drift."""
    values = OmegaConf.to_container(OmegaConf.load(CONF / path)).get(block, {})
    python = dataclass_defaults(cls)
    restated = {k: v for k, v in values.items() if k in python and python[k] == v}
    assert not restated, f"{path} restates {block} defaults {restated}: delete them (the dataclass has them)"


def test_there_are_no_policy_yaml_files_beside_the_presets():
    assert not list((CONF / "policy").glob("*.yaml")), "policy presets live in policies.config.PRESETS"


def test_saved_configs_keep_what_they_were_trained_with():
    data = PolicyConfig.camvla().to_dict()
    for key in SAVED_BEFORE_FIELD:
        data.pop(key)
    old = PolicyConfig.from_saved(data)
    assert (old.aux_object, old.geo_rot_loss) == (0.0, "axis_angle")
    assert PolicyConfig.from_dict(data).aux_object == 1.0  # a new config takes today's default


def test_debug_smoke_applies_after_an_ablation_and_before_the_command_line():
    cfg = composed("bc", "ablation=noise", "debug=smoke", "train.steps=50")
    assert cfg["eval"]["views"] == [0.0, 10.0, 45.0] and cfg["out_root"] == "outputs/bc_debug"
    assert cfg["train"]["steps"] == 50 and cfg["eval"]["hand_eye"] == "noisy"


def test_env_configs_are_the_task_registry():
    from camvla_suite.tasks import TASKS

    assert not list((CONF / "env").glob("*.yaml")), "tasks live in camvla_suite.tasks"
    for name, task in TASKS.items():
        env = composed("bc", f"env={name}")["env"]
        expected = {"task": name, "robot": "Panda", "horizon": task.horizon, "base_yaw_deg": 0.0}
        assert env == {**expected, "demo_noise": task.demo_noise}
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("bc", overrides=["tasks=[Lift,Door]", "env.robot=Sawyer"])
    assert [(e.task, e.robot, e.horizon) for e in bc.task_envs(cfg)] == [
        ("Lift", "Sawyer", 150),
        ("Door", "Sawyer", 200),
    ]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("bc", overrides=["tasks=[Lift,Reach]"])
    with pytest.raises(ValueError, match=r"unknown task\(s\) \['Reach'\]; registered tasks"):
        bc.task_envs(cfg)


def _demo_files(*overrides: str) -> list[tuple[str, str, float]]:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("bc", overrides=list(overrides))
    envs = bc.task_envs(cfg)
    return [(e.task, bc.demo_path(cfg, e).name, float(bc.task_data(cfg, e).noise)) for e in envs]


def test_each_task_collects_its_demos_with_its_own_noise_into_its_own_file():
    from camvla_suite.tasks import get_task

    noisy = get_task("PickPlaceCan").demo_noise
    assert noisy > 0 and get_task("Lift").demo_noise == 0
    assert _demo_files("env=Lift") == [("Lift", "Lift_Panda_n100.hdf5", 0.0)]
    assert _demo_files("env=PickPlaceCan") == [("PickPlaceCan", f"PickPlaceCan_Panda_n100_noise{noisy:g}.hdf5", noisy)]
    # multi-task: every task its own default; a value on the command line applies to all of them
    assert _demo_files("tasks=[Lift,PickPlaceCan]") == [
        ("Lift", "Lift_Panda_n100.hdf5", 0.0),
        ("PickPlaceCan", f"PickPlaceCan_Panda_n100_noise{noisy:g}.hdf5", noisy),
    ]
    assert _demo_files("tasks=[Lift,PickPlaceCan]", "data.noise=0.05") == [
        ("Lift", "Lift_Panda_n100_noise0.05.hdf5", 0.05),
        ("PickPlaceCan", "PickPlaceCan_Panda_n100_noise0.05.hdf5", 0.05),
    ]
    assert _demo_files("tasks=[Lift,PickPlaceCan]", "data.path=/tmp/Lift_Panda.hdf5") == [
        ("Lift", "Lift_Panda.hdf5", 0.0),
        ("PickPlaceCan", "PickPlaceCan_Panda.hdf5", noisy),
    ]
    # collect.py writes the file bc.py reads
    collect = composed("collect", "env=PickPlaceCan")
    assert OmegaConf.create(collect).path.endswith(f"PickPlaceCan_Panda_n100_noise{noisy:g}.hdf5")


def test_hand_eye_sources_have_one_vocabulary():
    from evaluation.harness import HAND_EYE_CHOICES
    from policies.config import HAND_EYE_SOURCES as POLICY_SOURCES
    from policies.ppo import HAND_EYE as PPO_SOURCES
    from wrappers.hand_eye import HAND_EYE_SOURCES

    assert set(POLICY_SOURCES) <= set(HAND_EYE_SOURCES) and set(PPO_SOURCES) <= set(HAND_EYE_SOURCES)
    assert set(HAND_EYE_CHOICES) - {"policy"} <= set(HAND_EYE_SOURCES)  # "policy": the policy's own
