import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import archive  # noqa: E402


def _run_folder(outputs: Path) -> Path:
    """A BC run's layout, with files the archive keeps and files it leaves out."""
    run = outputs / "competence" / "Lift_Panda" / "camvla" / "seed0"
    files = {
        "run.json": b'{"config": {}}',
        "results.md": b"| a |",
        "eval/results.json": b'{"episodes": [1, 0, 1]}',
        "eval/per_view.csv": b"az,success\n0,1\n",
        "eval/success_vs_azimuth.png": b"\x89PNG",
        "eval/videos/view0.mp4": b"\x00" * 10,
        "train/policy.pt": b"weights",
        "train/checkpoint.pt": b"optimiser" * 10,
        "train/policy_last.pt": b"last",
        "train/tb/events.out": b"tb",
        ".hydra/config.json": b"{}",
    }
    for rel, data in files.items():
        (run / rel).parent.mkdir(parents=True, exist_ok=True)
        (run / rel).write_bytes(data)
    ppo = outputs / "ppo" / "Lift_Panda" / "camera_residual_hardviews" / "seed0"
    ppo.mkdir(parents=True)
    for name in ("ppo.zip", "vecnormalize.pkl", "view_curriculum.json", "train_log.csv"):
        (ppo / name).write_bytes(name.encode())
    return run


KEPT = {
    "competence/Lift_Panda/camvla/seed0/run.json",
    "competence/Lift_Panda/camvla/seed0/results.md",
    "competence/Lift_Panda/camvla/seed0/eval/results.json",
    "competence/Lift_Panda/camvla/seed0/eval/per_view.csv",
    "competence/Lift_Panda/camvla/seed0/train/policy.pt",
    "ppo/Lift_Panda/camera_residual_hardviews/seed0/ppo.zip",
    "ppo/Lift_Panda/camera_residual_hardviews/seed0/vecnormalize.pkl",
    "ppo/Lift_Panda/camera_residual_hardviews/seed0/view_curriculum.json",
    "ppo/Lift_Panda/camera_residual_hardviews/seed0/train_log.csv",
}


def test_save_keeps_results_and_final_weights_only(tmp_path):
    outputs, store = tmp_path / "outputs", tmp_path / "reports" / "runs"
    _run_folder(outputs)
    summary = archive.save([outputs / "competence", outputs / "ppo"], outputs, store)
    assert set(summary.copied) == KEPT
    assert {str(p) for p in archive.kept_files(store)} == KEPT
    # a second save copies nothing; a changed file is copied again
    assert archive.save([outputs / "competence"], outputs, store).copied == []
    (outputs / "competence/Lift_Panda/camvla/seed0/eval/results.json").write_bytes(b'{"episodes": [1, 1, 1]}')
    again = archive.save([outputs / "competence"], outputs, store)
    assert again.copied == ["competence/Lift_Panda/camvla/seed0/eval/results.json"]
    assert (store / again.copied[0]).read_bytes() == b'{"episodes": [1, 1, 1]}'


def test_restore_fills_a_new_machine_and_never_overwrites_newer_work(tmp_path):
    outputs, store = tmp_path / "outputs", tmp_path / "reports" / "runs"
    _run_folder(outputs)
    archive.save([outputs], outputs, store)

    fresh = tmp_path / "fresh_outputs"
    restored = archive.restore(fresh, store)
    assert set(restored.copied) == KEPT
    for rel in KEPT:
        assert (fresh / rel).read_bytes() == (outputs / rel).read_bytes()

    # a PPO run that went on after the save: restore leaves its checkpoint alone, --force replaces it
    zip_ = fresh / "ppo/Lift_Panda/camera_residual_hardviews/seed0/ppo.zip"
    zip_.write_bytes(b"newer")
    (fresh / "competence/Lift_Panda/camvla/seed0/run.json").unlink()
    second = archive.restore(fresh, store)
    assert second.copied == ["competence/Lift_Panda/camvla/seed0/run.json"]
    assert second.kept == ["ppo/Lift_Panda/camera_residual_hardviews/seed0/ppo.zip"]
    assert zip_.read_bytes() == b"newer"
    assert archive.restore(fresh, store, force=True).copied == [second.kept[0]]
    assert zip_.read_bytes() == b"ppo.zip"


def test_save_refuses_a_large_file_by_name_and_copies_nothing(tmp_path):
    outputs, store = tmp_path / "outputs", tmp_path / "runs"
    run = _run_folder(outputs)
    (run / "train" / "policy.pt").write_bytes(b"\x00" * (2 * 2**20))
    with pytest.raises(ValueError, match=r"policy\.pt is 2\.0 MB, over --max-mb 1"):
        archive.save([outputs / "competence"], outputs, store, max_mb=1.0)
    assert not store.exists()


def test_save_refuses_folders_outside_outputs_or_missing(tmp_path):
    outputs = tmp_path / "outputs"
    _run_folder(outputs)
    with pytest.raises(ValueError, match="folders inside"):
        archive.save([tmp_path], outputs, tmp_path / "runs")
    with pytest.raises(FileNotFoundError, match="no run folder"):
        archive.save([outputs / "nope"], outputs, tmp_path / "runs")
    with pytest.raises(ValueError, match="max_mb must be > 0, got 0"):
        archive.save([outputs], outputs, tmp_path / "runs", max_mb=0)


def test_command_line_round_trip(tmp_path):
    outputs, store = tmp_path / "outputs", tmp_path / "runs"
    _run_folder(outputs)
    common = ["--outputs", str(outputs), "--archive", str(store)]
    assert len(archive.main(["save", str(outputs / "ppo"), *common]).copied) == 4
    fresh = ["--outputs", str(tmp_path / "fresh"), "--archive", str(store)]
    assert len(archive.main(["restore", *fresh]).copied) == 4


def _unfinished_training(outputs: Path) -> Path:
    """A seed whose training was interrupted after two scored snapshots (the first one the better)."""
    seed = outputs / "competence" / "Stack_Panda" / "camvla" / "seed0"
    train = seed / "train"
    (train / "snapshots").mkdir(parents=True)
    (train / "checkpoint.pt").write_bytes(b"step 4000")
    for step in (2000, 4000):
        (train / "snapshots" / f"step_{step:06d}.pt").write_bytes(f"weights {step}".encode())
    history = [
        {"step": 2000, "path": "/elsewhere/snapshots/step_002000.pt", "score": 0.5},
        {"step": 4000, "path": "/elsewhere/snapshots/step_004000.pt", "score": 0.25},
    ]
    (train / "selection.json").write_text(json.dumps({"snapshots": history, "chosen": None}))
    return seed


def test_an_unfinished_training_carries_its_checkpoint_and_best_snapshot_until_it_finishes(tmp_path):
    outputs, store = tmp_path / "outputs", tmp_path / "runs"
    seed = _unfinished_training(outputs)
    resume = {
        "competence/Stack_Panda/camvla/seed0/train/checkpoint.pt",
        "competence/Stack_Panda/camvla/seed0/train/snapshots/step_002000.pt",  # the best so far, not the last
    }
    summary = archive.save([outputs / "competence"], outputs, store)
    assert set(summary.copied) == resume | {"competence/Stack_Panda/camvla/seed0/train/selection.json"}
    fresh = tmp_path / "fresh"
    assert set(archive.restore(fresh, store).copied) == set(summary.copied)
    assert (fresh / "competence/Stack_Panda/camvla/seed0/train/checkpoint.pt").read_bytes() == b"step 4000"

    # a later snapshot becomes the best: the archive swaps them
    (seed / "train" / "snapshots" / "step_006000.pt").write_bytes(b"weights 6000")
    selection = json.loads((seed / "train" / "selection.json").read_text())
    selection["snapshots"].append({"step": 6000, "path": "/x/step_006000.pt", "score": 0.75})
    (seed / "train" / "selection.json").write_text(json.dumps(selection))
    again = archive.save([outputs / "competence"], outputs, store)
    assert "competence/Stack_Panda/camvla/seed0/train/snapshots/step_006000.pt" in again.copied
    assert again.removed == ["competence/Stack_Panda/camvla/seed0/train/snapshots/step_002000.pt"]

    # once the run has its run.json, its resume state leaves the archive; its results stay
    (seed / "run.json").write_text("{}")
    (seed / "train" / "policy.pt").write_bytes(b"weights 6000")
    done = archive.save([outputs / "competence"], outputs, store)
    assert sorted(done.removed) == [
        "competence/Stack_Panda/camvla/seed0/train/checkpoint.pt",
        "competence/Stack_Panda/camvla/seed0/train/snapshots/step_006000.pt",
    ]
    assert {str(p) for p in archive.kept_files(store)} == {
        "competence/Stack_Panda/camvla/seed0/run.json",
        "competence/Stack_Panda/camvla/seed0/train/policy.pt",
        "competence/Stack_Panda/camvla/seed0/train/selection.json",
    }


def test_an_evaluation_under_way_carries_its_episode_journal_until_its_results_are_written(tmp_path):
    outputs, store = tmp_path / "outputs", tmp_path / "runs"
    evaluation = outputs / "competence" / "Door_Panda" / "camvla" / "seed0" / "eval"
    evaluation.mkdir(parents=True)
    (evaluation / archive.EPISODE_JOURNAL).write_text('{"key": {}}\n{"episode": {}, "elapsed_s": 3.0}\n')
    name = f"competence/Door_Panda/camvla/seed0/eval/{archive.EPISODE_JOURNAL}"
    assert archive.save([outputs / "competence"], outputs, store).copied == [name]
    assert archive.restore(tmp_path / "fresh", store).copied == [name]

    (evaluation / archive.EPISODE_JOURNAL).unlink()  # what evaluate() does once results.json is written
    (evaluation / "results.json").write_text("{}")
    done = archive.save([outputs / "competence"], outputs, store)
    assert done.removed == [name] and done.copied == ["competence/Door_Panda/camvla/seed0/eval/results.json"]
    assert not (store / name).exists()


def test_a_resume_file_over_its_limit_is_refused_by_name(tmp_path, monkeypatch):
    outputs, store = tmp_path / "outputs", tmp_path / "runs"
    _unfinished_training(outputs)
    monkeypatch.setattr(archive, "RESUME_MAX_MB", 1e-6)
    with pytest.raises(ValueError, match=r"checkpoint\.pt is 0\.0 MB, over RESUME_MAX_MB 1e-06"):
        archive.save([outputs / "competence"], outputs, store)
    assert not store.exists()


def test_two_saves_at_one_deadline_take_turns(tmp_path):
    """Two campaign runners stopping together once raced: one pruned a stale snapshot while the
    other compared it (FileNotFoundError). A save waits while another holds the archive's lock."""
    import threading

    from camvla_suite.data.demos import file_lock

    outputs, store = tmp_path / "outputs", tmp_path / "runs"
    _run_folder(outputs)
    done = threading.Event()
    with file_lock(outputs / "archive") as held:  # what a running save holds
        assert held
        saver = threading.Thread(target=lambda: (archive.save([outputs], outputs, store), done.set()))
        saver.start()
        assert not done.wait(0.5), "save ran while another save held the archive"
        assert not store.exists()
    saver.join(10)
    assert done.is_set() and {str(p) for p in archive.kept_files(store)} == KEPT
    assert not (outputs / ".archive.lock").exists()


def test_size_counts_a_submission_as_the_limit_does(tmp_path):
    """Added and removed files count their size, a changed file old plus new (so a resume
    checkpoint committed, changed and removed again counts three times)."""
    import subprocess

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@t")
    git("config", "user.name", "t")
    (tmp_path / "a.txt").write_text("x")
    git("add", ".")
    git("commit", "-qm", "base")
    head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True)
    base = head.stdout.strip()
    mib = 2**20
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(b"\x01" * mib)
    git("add", ".")
    git("commit", "-qm", "add 1 MiB")
    ckpt.write_bytes(b"\x02" * (2 * mib))
    git("add", ".")
    git("commit", "-qm", "change to 2 MiB")
    git("rm", "-q", "checkpoint.pt")
    git("commit", "-qm", "remove")
    sizes = archive.diff_mb(base, tmp_path)
    assert [round(mb, 6) for _, mb in sizes] == [1.0, 3.0, 2.0]
    with pytest.raises(ValueError, match="nope"):
        archive.diff_mb("nope", tmp_path)
