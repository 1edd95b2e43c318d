"""experiments/bc.py end to end in debug mode: demos -> views -> training -> evaluation -> table."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import bc  # noqa: E402


def run_bc(
    tmp_path: Path, *overrides: str, check: bool = True, data: Path | None = None
) -> subprocess.CompletedProcess:
    """``bc.py debug=smoke`` in ``tmp_path`` (runs in ``runs/``, demos ``data/lift.hdf5``); ``data``: a
    folder of ready demos and views (the ``debug_lift_data`` fixture) copied to ``data/`` first."""
    if data is not None:
        shutil.copytree(data, tmp_path / "data", dirs_exist_ok=True)
    cmd = [
        sys.executable,
        str(ROOT / "experiments" / "bc.py"),
        *(o for o in overrides if o.startswith("-")),  # Hydra's flags (-m) before the overrides
        "debug=smoke",
        f"out_root={tmp_path / 'runs'}",
        f"data.path={tmp_path / 'data' / 'lift.hdf5'}",
        f"hydra.run.dir={tmp_path / 'hydra'}",
        "eval.progress=false",
        *(o for o in overrides if not o.startswith("-")),
    ]
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"bc.py failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


@pytest.mark.robosuite
def test_bc_debug_runs_end_to_end_and_resumes(tmp_path):
    proc = run_bc(tmp_path, "train.steps=4")
    run = tmp_path / "runs" / "Lift_Panda" / "camvla"
    assert "| camvla | predicted |" in proc.stdout
    assert (tmp_path / "data" / "lift.hdf5").is_file()  # the command line's data.path beats debug=smoke's
    for name in (
        "train/policy.pt",
        "train/checkpoint.pt",
        "eval/results.json",
        "eval/per_view.csv",
        "eval/success_vs_azimuth.png",
        "results.md",
        "run.json",
    ):
        assert (run / name).is_file(), name
    info = json.loads((run / "run.json").read_text())
    assert info["train"]["steps"] == 4  # train.steps on the command line beats debug=smoke's' 6
    assert info["train_azimuths"] == [-90.0, -45.0, 0.0, 45.0, 90.0]
    assert set(info["stages_s"]) == {"data_s", "train_s", "eval_s"} and all(t >= 0 for t in info["stages_s"].values())
    assert "stages: data " in proc.stdout
    results = json.loads((run / "eval" / "results.json").read_text())
    assert [r["azimuth_deg"] for r in results["per_view"]] == [0.0, 10.0, 45.0]
    assert [r["seen"] for r in results["per_view"]] == [True, False, True]

    again = run_bc(tmp_path, "train.steps=4", check=False)
    assert again.returncode != 0 and "resume=true" in again.stdout + again.stderr

    # a longer run resumes from step 4 and reuses the cached demos and views
    cached = sorted((tmp_path / "data").rglob("*.hdf5"))
    stamps = [p.stat().st_mtime_ns for p in cached]
    trained_s = torch.load(run / "train" / "checkpoint.pt", weights_only=True)["elapsed_s"]
    resumed = run_bc(tmp_path, "train.steps=6", "resume=true")
    log = resumed.stdout + resumed.stderr
    assert "resumed" in log and "at step 4" in log
    assert [p.stat().st_mtime_ns for p in cached] == stamps and len(cached) == 1 + 5  # demos + train45 views
    info = json.loads((run / "run.json").read_text())
    assert info["train"]["steps"] == 6
    assert info["stages_s"]["train_s"] >= round(trained_s, 1) > 0  # the first call's training counts too

    # evaluate.py on the saved policy: env and training views come from run.json
    cmd = [
        sys.executable,
        str(ROOT / "experiments" / "evaluate.py"),
        f"checkpoint={run / 'train' / 'policy.pt'}",
        "eval.views=[0,30]",
        "eval.episodes=1",
        "eval.horizon=3",
        "eval.workers=1",
        "eval.progress=false",
        f"out_dir={tmp_path / 'ev'}",
        f"hydra.run.dir={tmp_path / 'hydra_ev'}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert [r["seen"] for r in res["per_view"]] == [True, False]  # 30 deg is unseen for the train45 run
    assert res["env"]["task"] == "Lift" and res["instruction"] == "lift the red cube"

    # hand_eye_error.py on the run: offline error per training view (held-out frames) next to closed loop
    cmd = [sys.executable, str(ROOT / "experiments" / "hand_eye_error.py"), str(run)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = (run / "eval" / "hand_eye_error.csv").read_text().splitlines()
    assert len(rows) == 1 + 5 and (run / "eval" / "hand_eye_error.png").stat().st_size > 5000  # header + train45

    # a finished training whose evaluation is resumed on a fresh machine renders no training views
    views = [path for path in cached if path.parent.name.endswith(".views")]
    for path in views:
        path.unlink()
    (run / "run.json").unlink()
    again = run_bc(tmp_path, "train.steps=6", "resume=true")
    assert "trained to step 6 already" in again.stdout + again.stderr
    assert not any(path.exists() for path in views)
    again_info = json.loads((run / "run.json").read_text())
    assert again_info["views"] == info["views"]
    segments = [
        [(s["steps"], s["hardware"], s["precision"]) for s in i["train"]["segments"]] for i in (info, again_info)
    ]
    assert segments[0] == segments[1]  # the seconds: the checkpoint's, before the last selection
    assert again_info["stages_s"]["train_s"] >= round(trained_s, 1) > 0
    assert again_info["summary"] == info["summary"]  # the same policy on the same episodes


@pytest.mark.robosuite
def test_bc_debug_baseline(tmp_path, debug_lift_data):
    proc = run_bc(tmp_path, "policy=baseline", "train.steps=2", data=debug_lift_data)
    assert "| baseline | none |" in proc.stdout


@pytest.mark.robosuite
def test_two_trainings_of_one_seed_end_with_the_same_weights(tmp_path, debug_lift_data):
    """From scratch, in two processes: the initial weights come from the training seed, not from the
    generator torch seeds afresh in every process (a seed-1 run once measured 77% and then 97%)."""
    import torch

    weights = []
    for name in ("first", "second"):
        run_bc(tmp_path / name, "policy=baseline", "train.steps=2", data=debug_lift_data)
        (path,) = (tmp_path / name / "runs" / "Lift_Panda").glob("*/train/policy.pt")
        weights.append(torch.load(path, map_location="cpu", weights_only=False)["state_dict"])
    assert weights[0].keys() == weights[1].keys()
    for k in weights[0]:
        assert torch.equal(weights[0][k], weights[1][k]), k


@pytest.mark.robosuite
def test_bc_debug_state_bound_reads_the_cube_quaternion_as_a_matrix(tmp_path, debug_lift_data):
    import torch

    run_bc(tmp_path, "policy=state", "policy.object_rotation=matrix", "train.steps=2", data=debug_lift_data)
    (path,) = (tmp_path / "runs" / "Lift_Panda").glob("*/train/policy.pt")
    config = torch.load(path, map_location="cpu", weights_only=False)["config"]
    # Lift's object state: cube_pos (0:3), cube_quat (3:7), gripper_to_cube_pos (7:10)
    assert config["object_rotation"] == "matrix" and list(config["object_quat_slots"]) == [3]


@pytest.mark.robosuite
def test_a_demo_file_holding_more_demos_than_asked_is_refused(tmp_path, debug_lift_data):
    """The dataset reads every demo in its file: one with more than data.n_demos (two runners once
    collected an n100 file to 200) must stop the run, naming both counts."""
    from hydra import compose, initialize_config_dir

    from camvla_suite.data.demos import demo_names, open_demos

    shutil.copytree(debug_lift_data, tmp_path / "data")
    path = tmp_path / "data" / "lift.hdf5"
    with open_demos(path) as f:
        n = len(demo_names(f))
    with initialize_config_dir(config_dir=str(ROOT / "experiments" / "conf"), version_base="1.3"):
        cfg = compose("bc", overrides=["debug=smoke", f"data.path={path}", f"data.n_demos={n - 1}"])
    with pytest.raises(ValueError, match=f"holds {n} demos, not data.n_demos={n - 1}"):
        bc.prepare_data(cfg, cfg.env)


def test_command_line_variants_map_to_the_papers_names():
    from policies.config import PRESETS

    for name, preset in PRESETS.items():
        assert bc.variant_name({**preset, "variant": "camvla"}) == name
    custom = {"action_frame": "camera", "state_frame": "base", "hand_eye": "weird", "variant": "mine"}
    assert bc.variant_name(custom) == "mine"
