"""Keep finished runs in git: copy their results and final weights between ``outputs/`` and ``reports/runs/``.

``outputs/`` is not tracked (checkpoints, videos, TensorBoard logs), and a development machine can
be replaced between sessions with nothing of it left. The report pages, the paired tests and the
PPO fine-tuning all read the runs' own files (``results.json`` per episode, ``run.json``, the PPO
logs, the BC ``policy.pt`` a PPO run starts from), so those are mirrored into the tracked folder
``reports/runs/`` under the same relative paths:

    outputs/competence/Lift_Panda/camvla/seed0/eval/results.json
    -> reports/runs/competence/Lift_Panda/camvla/seed0/eval/results.json

What is kept: text results (``*.json``, ``*.csv``, ``*.md``), final weights (``policy.pt``), a
PPO run's resumable state (``ppo.zip``, ``vecnormalize.pkl``; ``view_curriculum.json`` is JSON), and
an unfinished BC training's resumable state: a ``train/`` folder with a ``checkpoint.pt`` and no
``run.json`` beside it yet keeps that checkpoint (weights, optimiser, RNG states: the resume is
exact) and the best-scoring selection snapshot its ``selection.json`` names (the one the training
would pick so far), so that ``bc.py`` continues it on a new machine instead of starting at step 0. Likewise an
evaluation under way keeps its journal of finished episodes (``episodes.partial.jsonl``), and the
resumed evaluation runs only the episodes it lacks.
Once the run has its ``run.json``, ``save`` deletes that resume state from the archive again (git's
history keeps each saved version: ~19 MB for a CamVLA-lite checkpoint).
What is not: finished trainings' checkpoints, the other snapshots, ``policy_last.pt``, TensorBoard
logs, videos, plots (the report command redraws them) and Hydra's config copies.

Usage:
    python experiments/archive.py save outputs/competence outputs/ppo   # then git add reports/runs
    python experiments/archive.py restore                                # on a new machine
    python experiments/archive.py size <commit>                          # what commit..HEAD would submit

A submission is refused whole when the diffs of its commits add up to more than 256 MiB
(:data:`SUBMIT_MAX_MB`; a file added in one commit and removed in a later one counts twice). Each
commit of a changed resume checkpoint adds ~19-25 MB, so commit resume state once, at the session's
end, and check ``size`` against the commit the session started from before stopping (a session
that committed checkpoints every half hour lost all its work this way on 2026-12-23).

``save`` copies what is new or changed and refuses a kept file over ``--max-mb`` (naming it; a
resume file over ``RESUME_MAX_MB``);
``restore`` copies back what ``outputs/`` lacks and never overwrites a file that is there (a run
that went on after it was archived is newer), unless ``--force``. Both write atomically, so a
killed copy leaves no half-written file behind, and ``save`` holds an exclusive lock
(``outputs/.archive.lock``): two campaign runners stopping at one deadline archive one after the
other rather than one pruning a snapshot that the other is comparing.
"""

from __future__ import annotations

import argparse
import filecmp
import fnmatch
import json
import logging
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from camvla_suite.data.demos import file_lock
from evaluation.harness import EPISODE_JOURNAL
from policies.training import CHECKPOINT_NAME as CHECKPOINT
from policies.training import SNAPSHOT_DIR as SNAPSHOTS
from policies.training import best_snapshot

log = logging.getLogger("archive")

ROOT = Path(__file__).resolve().parent.parent
OUTPUTS = ROOT / "outputs"
ARCHIVE = ROOT / "reports" / "runs"

#: file names a run keeps in git (fnmatch patterns on the name alone)
KEPT = ("*.json", "*.csv", "*.md", "policy.pt", "ppo.zip", "vecnormalize.pkl", EPISODE_JOURNAL)
#: folders never kept, wherever they are: TensorBoard logs, videos, Hydra's config copies
SKIPPED_DIRS = ("tb", "videos", ".hydra")
#: the largest file ``save`` keeps by default (a CamVLA-lite policy.pt is about 6 MB)
MAX_MB = 16.0
#: the largest resume file (checkpoint.pt, a snapshot) of an unfinished BC training (CamVLA-lite: ~19 MB)
RESUME_MAX_MB = 32.0
#: the most a submission's diffs may add up to (MiB), and the share of it ``size`` warns at
SUBMIT_MAX_MB = 256.0
SUBMIT_WARN_SHARE = 0.6


@dataclass
class Summary:
    """What a ``save`` or ``restore`` did, file by file (paths relative to the source folder)."""

    copied: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)  # restore: present and different, left as it was
    removed: list[str] = field(default_factory=list)  # save: resume files of runs that have finished

    def line(self) -> str:
        line = f"{len(self.copied)} copied, {len(self.unchanged)} unchanged, {len(self.kept)} kept as they were"
        return line + (f", {len(self.removed)} resume files of finished runs removed" if self.removed else "")


def resume_files(train_dir: Path) -> list[Path]:
    """The resume state of an unfinished BC training in ``train_dir`` (relative to it): its
    ``checkpoint.pt`` and the best-scoring snapshot so far; none once ``run.json`` is beside it."""
    if train_dir.name != "train" or not (train_dir / CHECKPOINT).is_file() or (train_dir.parent / "run.json").is_file():
        return []
    files = [Path(CHECKPOINT)]
    selection = train_dir / "selection.json"
    if selection.is_file():
        best = best_snapshot(json.loads(selection.read_text())["snapshots"])
        if best is not None and (train_dir / SNAPSHOTS / Path(best["path"]).name).is_file():
            files.append(Path(SNAPSHOTS) / Path(best["path"]).name)
    return files


def kept_files(root: Path) -> list[Path]:
    """The files under ``root`` that the archive keeps (sorted, relative to ``root``), the resume
    files of unfinished trainings included (:func:`resume_files`)."""
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIPPED_DIRS)
        for name in sorted(filenames):
            if any(fnmatch.fnmatch(name, pattern) for pattern in KEPT) and not name.startswith("."):
                found.append((Path(dirpath) / name).relative_to(root))
        found += [(Path(dirpath) / rel).relative_to(root) for rel in resume_files(Path(dirpath))]
    return sorted(found)


def _archived_resume_files(folder: Path) -> list[Path]:
    """Every checkpoint and snapshot of a ``train/`` folder, and every evaluation's episode journal,
    in the archive under ``folder``."""
    if not folder.is_dir():
        return []
    journals = folder.rglob(EPISODE_JOURNAL)
    return sorted([*folder.rglob(f"train/{CHECKPOINT}"), *folder.rglob(f"train/{SNAPSHOTS}/*.pt"), *journals])


def _copy_atomic(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp{os.getpid()}")
    try:
        shutil.copy2(src, tmp)
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)


def _relative_to_outputs(folder: Path, outputs: Path) -> Path:
    try:
        return folder.resolve().relative_to(outputs.resolve())
    except ValueError:
        raise ValueError(f"archive.py save takes folders inside {outputs}, got {folder}") from None


def save(folders: list[Path], outputs: Path = OUTPUTS, archive: Path = ARCHIVE, max_mb: float = MAX_MB) -> Summary:
    """Copy the kept files of ``folders`` (inside ``outputs``) to the same paths under ``archive``.

    Raises:
        FileNotFoundError: a folder does not exist.
        ValueError: a folder is outside ``outputs``, or a kept file is larger than ``max_mb``
            (nothing is copied then).
    """
    if max_mb <= 0:
        raise ValueError(f"max_mb must be > 0, got {max_mb}")
    with file_lock(outputs / "archive"):  # outputs/.archive.lock: one save at a time
        return _save_locked(folders, outputs, archive, max_mb)


def _save_locked(folders: list[Path], outputs: Path, archive: Path, max_mb: float) -> Summary:
    plan: list[tuple[Path, Path, str]] = []
    for folder in folders:
        if not folder.is_dir():
            raise FileNotFoundError(f"no run folder {folder}")
        prefix = _relative_to_outputs(folder, outputs)
        for rel in kept_files(folder):
            src = folder / rel
            size_mb = src.stat().st_size / 2**20
            resume = rel.name == CHECKPOINT or rel.parent.name == SNAPSHOTS
            limit, option = (RESUME_MAX_MB, "RESUME_MAX_MB") if resume else (max_mb, "--max-mb")
            if size_mb > limit:
                raise ValueError(f"{src} is {size_mb:.1f} MB, over {option} {limit:g}: not archived (nothing was)")
            plan.append((src, archive / prefix / rel, str(prefix / rel)))
    summary = Summary()
    for src, dst, name in plan:
        if dst.exists() and filecmp.cmp(src, dst, shallow=False):
            summary.unchanged.append(name)
            continue
        _copy_atomic(src, dst)
        summary.copied.append(name)
    # resume state the plan no longer holds: a training that has finished, a snapshot no longer the
    # best, the journal of an evaluation that has written its results
    planned = {dst for _, dst, _ in plan}
    for folder in folders:
        prefix = _relative_to_outputs(folder, outputs)
        for stale in _archived_resume_files(archive / prefix):
            if stale not in planned:
                stale.unlink()
                summary.removed.append(str(stale.relative_to(archive)))
    return summary


def restore(outputs: Path = OUTPUTS, archive: Path = ARCHIVE, force: bool = False) -> Summary:
    """Copy every archived file that ``outputs`` lacks back to its place; with ``force``, also
    overwrite files that differ (otherwise they are kept and listed)."""
    summary = Summary()
    if not archive.is_dir():
        return summary
    for rel in kept_files(archive):
        src, dst = archive / rel, outputs / rel
        if dst.exists():
            if filecmp.cmp(src, dst, shallow=False):
                summary.unchanged.append(str(rel))
                continue
            if not force:
                summary.kept.append(str(rel))
                continue
        _copy_atomic(src, dst)
        summary.copied.append(str(rel))
    return summary


def diff_mb(since: str, repo: Path = ROOT) -> list[tuple[str, float]]:
    """Per commit of ``since..HEAD`` (oldest first): its short hash and the MiB of its diff, counted
    as a submission counts it: a file added or removed is its size, a changed file its old plus new
    size (an upper bound for text, what a binary file costs)."""

    def git(*args: str, stdin: str | None = None) -> str:
        done = subprocess.run(["git", "-C", str(repo), *args], input=stdin, capture_output=True, text=True)
        if done.returncode:
            raise ValueError(f"git {' '.join(args)}: {done.stderr.strip()}")
        return done.stdout

    commits = git("rev-list", "--reverse", f"{since}..HEAD").split()
    sizes = []
    for commit in commits:
        blobs = []
        for line in git("diff-tree", "-r", "--no-commit-id", "--root", commit).splitlines():
            old, new = line.split()[2:4]
            blobs += [sha for sha in (old, new) if set(sha) != {"0"}]
        total = 0
        if blobs:
            for line in git("cat-file", "--batch-check=%(objectsize)", stdin="\n".join(blobs) + "\n").splitlines():
                total += int(line)
        sizes.append((commit[:10], total / 2**20))
    return sizes


def main(argv: list[str] | None = None) -> Summary | float:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_save = sub.add_parser("save", help="copy runs' results and weights from outputs/ to reports/runs/")
    p_save.add_argument("folders", nargs="+", type=Path, help="run folders or groups inside outputs/")
    p_save.add_argument("--max-mb", type=float, default=MAX_MB)
    p_restore = sub.add_parser("restore", help="copy archived runs back into outputs/")
    p_restore.add_argument("--force", action="store_true", help="overwrite files in outputs/ that differ")
    for p in (p_save, p_restore):
        p.add_argument("--outputs", type=Path, default=OUTPUTS)
        p.add_argument("--archive", type=Path, default=ARCHIVE)
    p_size = sub.add_parser("size", help="the diffs a submission of since..HEAD adds up to (MiB)")
    p_size.add_argument("since", help="the commit the session started from (the last one that landed)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.command == "size":
        sizes = diff_mb(args.since)
        for commit, mb in sizes:
            if mb >= 1:
                log.info("%s %7.1f MiB", commit, mb)
        total = sum(mb for _, mb in sizes)
        if total > SUBMIT_MAX_MB:
            verdict = "OVER the limit: squash or drop resume commits"
        elif total > SUBMIT_WARN_SHARE * SUBMIT_MAX_MB:
            verdict = "within the limit, but close: commit no more resume state"
        else:
            verdict = "within the limit"
        log.info("%d commits, %.1f of %g MiB of diffs: %s", len(sizes), total, SUBMIT_MAX_MB, verdict)
        return total
    if args.command == "save":
        summary = save(args.folders, args.outputs, args.archive, args.max_mb)
    else:
        summary = restore(args.outputs, args.archive, args.force)
        for name in summary.kept:
            log.info("kept (differs from the archive): %s", name)
    log.info("%s: %s", args.command, summary.line())
    return summary


if __name__ == "__main__":
    try:
        main()
    except (FileNotFoundError, ValueError) as err:
        sys.exit(f"archive.py: {err}")
