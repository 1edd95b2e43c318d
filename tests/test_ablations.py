"""The paper's ablations (experiments/conf/ablation/*.yaml): every job of every sweep resolves to a
valid, uniquely named run; each ablation runs in debug=smoke; a real multirun reuses weights."""

import importlib.util
import itertools
import json
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from policies import PolicyConfig

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "experiments" / "conf"
sys.path.insert(0, str(ROOT / "experiments"))

import bc  # noqa: E402
import report_ablations  # noqa: E402

from tests.test_bc import run_bc  # noqa: E402

ABLATIONS = sorted(p.stem for p in (CONF / "ablation").glob("*.yaml"))


def sweep(ablation: str) -> list[list[str]]:
    """Every job's overrides: the cartesian product of the config's ``hydra.sweeper.params``."""
    params = OmegaConf.load(CONF / "ablation" / f"{ablation}.yaml").hydra.sweeper.params
    axes = [[f"{key}={value}" for value in str(values).split(",")] for key, values in params.items()]
    return [list(job) for job in itertools.product(*axes)]


def compose_job(ablation: str, job: list[str], *extra: str, hydra_config: bool = False):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("bc", overrides=[f"ablation={ablation}", *job, *extra], return_hydra_config=hydra_config)


def run_folder(cfg, debug: str | None = None) -> tuple[str, str]:
    policy = OmegaConf.to_container(cfg.policy, resolve=True)
    policy["variant"] = bc.variant_name(policy)
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        reference = bc.reference_config(debug)
    return str(cfg.out_root), bc.run_name(cfg, policy, reference)


def test_there_are_the_paper_ablations():
    assert set(ABLATIONS) == {"variants", "density", "noise", "pose", "features", "multitask", "drift", "off_orbit"}


@pytest.mark.parametrize("ablation", ABLATIONS)
def test_every_job_resolves_to_a_valid_uniquely_named_run(ablation, tmp_path):
    jobs = sweep(ablation)
    folders = []
    for job in jobs:
        cfg = compose_job(ablation, job)
        assert cfg.skip_done, f"{ablation}: a re-run of the sweep must skip finished jobs"
        PolicyConfig(**OmegaConf.to_container(cfg.policy, resolve=True))  # raises on a bad value
        bc.eval_config(cfg, tmp_path)  # raises on a bad view grid, hand-eye source or noise
        env = cfg.env.task
        folders.append((env, *run_folder(cfg)))
    assert len(set(folders)) == len(jobs), f"{ablation}: two jobs write one run folder: {folders}"


@pytest.mark.slow  # composes every sweep's jobs
def test_run_names_are_the_ones_the_report_reads():
    names = {ab: [run_folder(compose_job(ab, job))[1] for job in sweep(ab)] for ab in ABLATIONS}
    assert set(names["variants"]) == set(report_ablations.VARIANTS)
    density = {report_ablations._density_name(v, i) for v in report_ablations.DENSITY_VARIANTS for i in (30, 45)}
    assert set(names["density"]) == density
    assert set(names["pose"]) | set(names["features"]) == set(report_ablations.HEAD_VARIANTS)
    assert set(names["drift"]) == {"baseline-drift", "camvla-drift"}
    assert set(names["off_orbit"]) == {f"{p}-{g}" for p in ("baseline", "camvla") for g in report_ablations.OFF_ORBIT}
    assert len(names["noise"]) == 26 and all(n.startswith("camvla_dagger-noise") for n in names["noise"])
    noise = [compose_job("noise", job).eval.noise_deg for job in sweep("noise")]
    assert noise == [*range(21), 25, 30, 35, 40, 45]  # the supplement's levels
    assert [c.env.task for c in map(lambda j: compose_job("multitask", j), sweep("multitask"))][::2] == list(
        report_ablations.TASKS
    )


def test_the_noise_sweep_perturbs_the_ground_truth_rotation(tmp_path):
    cfg = compose_job("noise", ["eval.noise_deg=7"])
    assert bc.variant_name(OmegaConf.to_container(cfg.policy)) == "camvla_dagger"
    ev = bc.eval_config(cfg, tmp_path)
    assert (ev.hand_eye, ev.noise_deg, ev.views, ev.episodes) == ("noisy", 7.0, "train30", 15)


@pytest.mark.skipif(importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None, reason="no submitit")
def test_a_cluster_launcher_is_a_config_change():
    overrides = ["hydra/launcher=submitit_slurm", "hydra.launcher.gpus_per_node=1"]
    cfg = compose_job("density", sweep("density")[0], *overrides, hydra_config=True)
    assert "submitit" in cfg.hydra.launcher._target_ and cfg.hydra.launcher.gpus_per_node == 1


@pytest.mark.robosuite
@pytest.mark.parametrize("ablation", ABLATIONS)
def test_every_ablation_runs_in_debug(ablation, tmp_path, debug_lift_data):
    """The ablation's config with its first job's overrides, in debug sizes, end to end."""
    job = sweep(ablation)[0]
    if ablation == "multitask":  # the Lift job is every other test's; this one collects Door's demos
        job = ["env=Door", "policy=camvla"]
    # weights=null: the eval-only ablations' runs to evaluate (outputs/bc/...) do not exist here
    overrides = [f"ablation={ablation}", *job, "eval.workers=1", "train.steps=2", "weights=null"]
    proc = run_bc(tmp_path, *overrides, data=None if ablation == "multitask" else debug_lift_data)
    overrides += ["debug=smoke", f"out_root={tmp_path / 'runs'}", f"data.path={tmp_path / 'data' / 'lift.hdf5'}"]
    cfg = compose_job(ablation, overrides[1:])
    name = run_folder(cfg, "smoke")[1]  # debug sizes do not rename the run
    out_root = str(cfg.out_root)
    info = json.loads((Path(out_root) / f"{cfg.env.task}_Panda" / name / "run.json").read_text())
    assert info["name"] == name and set(info["summary"]) == {name}, proc.stdout[-2000:]


@pytest.mark.robosuite
def test_variants_multirun_trains_once_per_recipe_and_skips_finished_runs(tmp_path, debug_lift_data):
    """``-m ablation=variants`` in debug: CamVLA-dagger and -ddagger take CamVLA's and CamVLA-star's
    weights (bit-identical, execution options changed); a second sweep does nothing."""
    import torch

    args = ["-m", "ablation=variants", "eval.workers=1", "train.steps=2", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    run_bc(tmp_path, *args, data=debug_lift_data)
    runs = tmp_path / "runs" / "Lift_Panda"
    for reused, source in (("camvla_dagger", "camvla"), ("camvla_ddagger", "camvla_star")):
        info = json.loads((runs / reused / "run.json").read_text())
        assert info["train_reused_from"] == str(runs / source)
        a = torch.load(runs / reused / "train" / "policy.pt", weights_only=True)
        b = torch.load(runs / source / "train" / "policy.pt", weights_only=True)
        assert a["config"]["hand_eye"] == "ground_truth" and b["config"]["hand_eye"] == "predicted"
        for key, value in b["state_dict"].items():
            assert torch.equal(a["state_dict"][key], value), key
        assert not (runs / reused / "train" / "checkpoint.pt").exists()  # never trained
    assert json.loads((runs / "camvla" / "run.json").read_text())["train_reused_from"] is None
    stamps = {p: p.stat().st_mtime_ns for p in runs.rglob("run.json")}
    again = run_bc(tmp_path, *args)
    assert again.stdout.count("nothing to do") + again.stderr.count("nothing to do") == 5
    assert {p: p.stat().st_mtime_ns for p in runs.rglob("run.json")} == stamps


def test_training_recipe_ignores_execution_options_only():
    config = OmegaConf.to_container(compose_job("variants", ["policy=camvla"]), resolve=True)
    same = json.loads(json.dumps(config))
    same["policy"].update(hand_eye="ground_truth", variant="camvla_dagger", n_action_steps=1)
    same["train"]["log_every"] = 7
    same["eval"]["episodes"] = 1
    same["data"]["path"] = "/somewhere/else/" + Path(config["data"]["path"]).name  # the same file, absolute
    assert bc.training_recipe(same) == bc.training_recipe(config)
    for section, key, value in (("policy", "geo_detach", True), ("train", "steps", 10), ("data", "train_views", "x")):
        other = json.loads(json.dumps(config))
        other[section][key] = value
        assert bc.recipe_differences(bc.training_recipe(other), bc.training_recipe(config)) == [
            f"{section}.{key}: {value!r} vs {config[section][key]!r}"
        ]
    del same["policy"]["geo_reference"]  # a run saved before the option existed: the default
    assert bc.training_recipe(same) == bc.training_recipe(config)


def test_the_state_bounds_recipe_reads_although_its_object_dim_comes_from_the_data():
    config = OmegaConf.to_container(compose_job("variants", ["policy=state"]), resolve=True)
    assert config["policy"]["object_dim"] == 0  # bc.py sets it from the demos
    executed = json.loads(json.dumps(config))
    executed["policy"]["n_action_steps"] = 1
    assert bc.training_recipe(executed) == bc.training_recipe(config)
    matrix = json.loads(json.dumps(config))
    matrix["policy"]["object_rotation"] = "matrix"
    assert bc.recipe_differences(bc.training_recipe(matrix), bc.training_recipe(config)) == [
        "policy.object_rotation: 'matrix' vs 'quat'"
    ]


@pytest.mark.robosuite
def test_weights_of_another_recipe_are_refused_naming_the_difference(tmp_path, debug_lift_data):
    """weights=<run> evaluates a finished run's weights only if it was trained with this recipe."""
    run_bc(tmp_path, "policy=baseline", "train.steps=2", "eval.workers=1", data=debug_lift_data)
    runs = tmp_path / "runs" / "Lift_Panda"
    proc = run_bc(tmp_path, "policy=camvla", f"weights={runs / 'baseline'}", "train.steps=2", check=False)
    assert proc.returncode != 0
    assert "policy.action_frame: 'base' vs 'camera'" in proc.stderr, proc.stderr[-3000:]
    missing = run_bc(tmp_path, "policy=camvla_dagger", f"weights={runs / 'camvla'}", check=False)
    assert "is not a finished bc.py run" in missing.stderr, missing.stderr[-3000:]
