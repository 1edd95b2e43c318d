"""Run a long compute plan job by job, across sessions that each end before the plan does.

A campaign file (YAML, ``experiments/campaigns/*.yaml``) lists jobs in the order they should run.
Each job is one command of an experiment script that is idempotent by itself: ``bc.py`` keeps a
finished seed and resumes an interrupted one, ``ppo_finetune.py resume=true`` continues a killed
run. So a campaign killed at any point and started again does only what is missing:

    python experiments/campaign.py experiments/campaigns/ppo_lift.yaml            # run what is missing
    python experiments/campaign.py experiments/campaigns/ppo_lift.yaml --status   # what is done, what is left
    nohup nice -n 19 python experiments/campaign.py <file> > /tmp/campaign.out 2>&1 &
    python experiments/campaign.py ppo_lift.yaml tables.yaml   # tables.yaml once ppo_lift.yaml is all done

Two campaigns side by side on 2 cores: give the one that matters a lower nice value (say 0, the
other 19). A 2-thread BC training step takes ~0.46 s alone; beside equal-priority work it took
1.31-1.36 s (another training) and ~2 s (two rendering processes) while OpenMP threads spun in their
waits, ~0.87 s beside the rendering with ``OMP_WAIT_POLICY=PASSIVE`` (camvla_suite's default since
2026-12-18; docs/measurements.md).
The runner's nice reaches its jobs even though each runs in its own session (:func:`carry_niceness`).

What the runner adds to the scripts' own resume:

- **A frozen copy of the code.** The jobs run the scripts of ``git archive <commit>`` (HEAD by
  default) unpacked in ``outputs/campaign/trees/<commit>/``, with the repository root as the working
  directory (so ``data/`` and ``outputs/`` are the repository's). Editing or checking out the working
  tree during a campaign of many hours changes no running job. ``--live`` runs the working tree.
- **Skips** a job whose ``done`` file exists (a file its script writes only when it has finished).
- **Archives** after every job that ran (``experiments/archive.py save`` of the campaign's
  ``archive`` folders that exist by then), so a finished run is in ``reports/runs/`` before the next job starts.
- **Records** one JSON line per job in ``outputs/campaign/<campaign>/jobs.jsonl``: command, commit,
  start, wall seconds, exit code (and ``runner_stopped`` when the runner itself was interrupted or
  terminated mid-job, so that segment's time is kept too); each job's output goes to ``.../logs/<job>.log``.
- **Stops** at the first job that fails, with its exit code.
- **Shares a file between runners.** A runner holds a job while it runs it
  (``outputs/campaign/<campaign>/running/<job>.pid``, created exclusively; a file whose process
  is gone is stale and taken over), and another runner of the same file passes over a held job.
  A job starts only once the jobs it names under ``after`` are done; a runner whose remaining jobs
  are all held, or wait on held ones, waits for them. So two runners of one file use both cores and
  never run a job twice, nor a job before what it needs.
- **Shares the memory.** A job that states ``memory_gb`` (a BC run holds its rendered views in
  memory: PickPlaceCan's 13 views of 100 demos are 3.9 GB at 84 px, 9.2 GB at 128 px) claims it while
  it runs, and starts only while the machine's memory less 3 GB (:data:`RESERVE_GB`) minus what the
  jobs of other runners, of any campaign, claim leaves room; meanwhile the runner takes the next job
  that fits, or waits. Two such jobs side by side would otherwise be killed by the kernel.
- **Fits the session** (``--until HH:MM``): a development machine can be replaced between sessions
  with nothing outside git left but the archive. With ``--until``, a job starts only if its ``minutes``
  (its wall time with the cores to itself, as the file states it) end before the deadline, or if it
  ``carries_over`` (its resumable state is archived: PPO's ``ppo.zip`` every checkpoint interval, a
  BC training's ``checkpoint.pt`` every ``train.checkpoint_every`` steps (``archive.py``), so a kill
  loses at most that interval, on any machine); a job with neither is not started. At the
  deadline the running job is stopped (SIGTERM to its process group, SIGKILL 60 s later), what it
  finished is archived, and the runner exits 0. A BC training answers the SIGTERM with a checkpoint
  at the step it reached (``policies.training``), so a deadline costs it only the step under way
  (or the selection rollouts under way, which its resume redoes).

Campaign file::

    archive: [outputs/competence, outputs/ppo]   # archive.py save after each job (optional)
    env: {OMP_NUM_THREADS: "1"}                  # for every job (optional)
    carries_over: true                           # the jobs' default (optional; false unless given)
    jobs:
      - name: bc_camvla_seed1                     # unique; [A-Za-z0-9_.-]
        run: bc.py env=Lift policy=camvla "seeds=[0,1]" out_root=outputs/competence
        done: outputs/competence/Lift_Panda/camvla/seed1/run.json
        env: {OMP_NUM_THREADS: "1"}               # this job only (optional)
        minutes: 150                              # wall time alone on the machine (optional; --until)
        carries_over: false                       # true: resumable on a new machine (optional; --until)
        after: [bc_camvla_seed0]                  # jobs (earlier in the file) that must be done first (optional)
        memory_gb: 9                              # peak resident memory it claims while it runs (optional)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
STATE = ROOT / "outputs" / "campaign"
JOB_KEYS = {"name", "run", "done", "env", "minutes", "carries_over", "after", "memory_gb"}
FILE_KEYS = {"archive", "env", "jobs", "carries_over"}
NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
#: seconds a job stopped at the deadline gets between SIGTERM and SIGKILL
GRACE_S = 60.0
#: seconds between looks at the jobs another runner holds
WAIT_S = 60.0
#: GB of the machine's memory never claimed by jobs (the OS, the runners, undeclared jobs)
RESERVE_GB = 3.0


@dataclass(frozen=True)
class Job:
    name: str
    script: str  # relative to experiments/
    args: tuple[str, ...]
    done: str | None = None  # relative to the repository root
    env: dict[str, str] = field(default_factory=dict)
    minutes: float | None = None  # expected wall time with the machine to itself
    carries_over: bool = False  # its resumable state is archived: a kill loses little, on any machine
    after: tuple[str, ...] = ()  # jobs that must be done before this one starts
    memory_gb: float | None = None  # peak resident memory it claims while it runs (None: not counted)

    def is_done(self, root: Path) -> bool:
        return self.done is not None and (root / self.done).is_file()

    def fits(self, left_s: float) -> bool:
        """May this job start with ``left_s`` seconds to the deadline?"""
        return self.carries_over or (self.minutes is not None and self.minutes * 60.0 <= left_s)


@dataclass(frozen=True)
class Campaign:
    name: str
    jobs: tuple[Job, ...]
    archive: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)


def _env_map(value: object, where: str) -> dict[str, str]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"{where}: env must be a mapping of variable -> value, got {value!r}")
    return {str(k): str(v) for k, v in value.items()}


def load_campaign(path: Path, scripts: Path = ROOT / "experiments") -> Campaign:
    """Parse and check a campaign file; every error names the file, the job and the bad value."""
    spec = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(spec, dict) or not isinstance(spec.get("jobs"), list) or not spec["jobs"]:
        raise ValueError(f"{path}: needs a non-empty list under 'jobs'")
    unknown = set(spec) - FILE_KEYS
    if unknown:
        raise ValueError(f"{path}: unknown keys {sorted(unknown)} (allowed: {sorted(FILE_KEYS)})")
    default_carry = spec.get("carries_over", False)
    if not isinstance(default_carry, bool):
        raise ValueError(f"{path}: carries_over must be true or false, got {default_carry!r}")
    jobs, seen = [], set()
    for i, entry in enumerate(spec["jobs"]):
        where = f"{path}: job {i}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where}: must be a mapping with 'name' and 'run', got {entry!r}")
        unknown = set(entry) - JOB_KEYS
        if unknown:
            raise ValueError(f"{where}: unknown keys {sorted(unknown)} (allowed: {sorted(JOB_KEYS)})")
        name = str(entry.get("name", ""))
        if not NAME.match(name):
            raise ValueError(f"{where}: name {name!r} must be non-empty and use only [A-Za-z0-9_.-]")
        if name in seen:
            raise ValueError(f"{where}: name {name!r} is used twice")
        seen.add(name)
        words = shlex.split(str(entry.get("run", "")))
        if not words or not words[0].endswith(".py"):
            raise ValueError(
                f"{where} ({name}): run must start with a script of experiments/, got {entry.get('run')!r}"
            )
        if not (scripts / words[0]).is_file():
            raise ValueError(f"{where} ({name}): there is no {scripts / words[0]}")
        done = entry.get("done")
        minutes = entry.get("minutes")
        if minutes is not None and (
            isinstance(minutes, bool) or not isinstance(minutes, (int, float)) or not minutes > 0
        ):
            raise ValueError(f"{where} ({name}): minutes must be a positive number, got {minutes!r}")
        carries_over = entry.get("carries_over", default_carry)
        if not isinstance(carries_over, bool):
            raise ValueError(f"{where} ({name}): carries_over must be true or false, got {carries_over!r}")
        after = entry.get("after") or []
        if not isinstance(after, list) or any(str(a) not in seen - {name} for a in after):
            raise ValueError(
                f"{where} ({name}): after must list jobs named earlier in the file, got {entry.get('after')!r}"
            )
        memory = entry.get("memory_gb")
        if memory is not None and (isinstance(memory, bool) or not isinstance(memory, (int, float)) or not memory > 0):
            raise ValueError(f"{where} ({name}): memory_gb must be a positive number, got {memory!r}")
        jobs.append(
            Job(
                name,
                words[0],
                tuple(words[1:]),
                str(done) if done else None,
                _env_map(entry.get("env"), where),
                float(minutes) if minutes is not None else None,
                carries_over,
                tuple(map(str, after)),
                float(memory) if memory is not None else None,
            )
        )
    archive = spec.get("archive") or []
    if not isinstance(archive, list):
        raise ValueError(f"{path}: archive must be a list of folders under outputs/, got {archive!r}")
    return Campaign(Path(path).stem, tuple(jobs), tuple(map(str, archive)), _env_map(spec.get("env"), str(path)))


def frozen_tree(commit: str, root: Path = ROOT, state: Path = STATE) -> tuple[Path, str]:
    """``git archive`` of ``commit`` unpacked once under ``state/trees/<sha>`` (atomically); returns (tree, sha)."""
    sha = subprocess.run(
        ["git", "rev-parse", "--verify", f"{commit}^{{commit}}"], cwd=root, capture_output=True, text=True
    )
    if sha.returncode != 0:
        raise ValueError(f"--commit {commit!r} is not a commit of {root}: {sha.stderr.strip()}")
    sha = sha.stdout.strip()[:12]
    tree = state / "trees" / sha
    if tree.is_dir():
        return tree, sha
    tree.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{sha}.", dir=tree.parent))
    try:
        with tempfile.TemporaryFile() as tar:
            subprocess.run(["git", "archive", "--format=tar", sha], cwd=root, stdout=tar, check=True)
            tar.seek(0)
            with tarfile.open(fileobj=tar) as tf:
                tf.extractall(tmp, filter="data")
        try:
            tmp.rename(tree)
        except OSError:
            if not tree.is_dir():  # a concurrent campaign unpacking the same commit got there first: use its tree
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return tree, sha


def _history(log_path: Path) -> dict[str, dict]:
    """The last record of every job in ``jobs.jsonl``."""
    last: dict[str, dict] = {}
    if log_path.is_file():
        for line in log_path.read_text().splitlines():
            if line.strip():
                record = json.loads(line)
                last[record["job"]] = record
    return last


def status_lines(campaign: Campaign, root: Path = ROOT, state: Path = STATE) -> list[str]:
    history = _history(state / campaign.name / "jobs.jsonl")
    lines = [f"campaign {campaign.name}: {sum(j.is_done(root) for j in campaign.jobs)}/{len(campaign.jobs)} done"]
    for job in campaign.jobs:
        mark = "done " if job.is_done(root) else "to do"
        record = history.get(job.name)
        last = ""
        if record:
            ended = f"runner stopped ({record['runner_stopped']})" if "runner_stopped" in record else "exit"
            last = f"  (last run {record['start']}, {record['wall_s'] / 60:.1f} min, {ended} {record['returncode']})"
        lines.append(f"  [{mark}] {job.name}{last}")
    return lines


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _holder(folder: Path, job: Job) -> int | None:
    """The pid of the live runner that holds ``job``, else None (a stale hold is removed)."""
    path = folder / "running" / f"{job.name}.pid"
    try:
        pid = int(path.read_text().strip() or 0)
    except (FileNotFoundError, ValueError):
        return None
    if pid and pid != os.getpid() and _alive(pid):
        return pid
    path.unlink(missing_ok=True)
    return None


def _hold(folder: Path, job: Job) -> bool:
    """Take ``job`` for this runner: False if another live runner holds it. A job with ``memory_gb``
    also claims that memory (``running/<job>.memory``) until :func:`_release`."""
    path = folder / "running" / f"{job.name}.pid"
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if _holder(folder, job) is not None:
                return False
            continue  # a stale hold, removed: try again
        if job.memory_gb is not None:
            (folder / "running" / f"{job.name}.memory").write_text(f"{job.memory_gb:g}")
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        return True
    return False


def _release(folder: Path, job: Job) -> None:
    (folder / "running" / f"{job.name}.memory").unlink(missing_ok=True)
    (folder / "running" / f"{job.name}.pid").unlink(missing_ok=True)


def memory_claimed_gb(state: Path = STATE) -> float:
    """The memory (GB) that jobs held by other live runners claim, over every campaign under ``state``."""
    total = 0.0
    for claim in state.glob("*/running/*.memory"):
        try:
            pid = int(claim.with_suffix(".pid").read_text().strip() or 0)
            gb = float(claim.read_text().strip())
        except (FileNotFoundError, ValueError):
            continue
        if pid and pid != os.getpid() and _alive(pid):
            total += gb
    return total


def machine_memory_gb(meminfo: Path = Path("/proc/meminfo")) -> float | None:
    """The machine's total memory in GB (``MemTotal``), None where /proc/meminfo is missing."""
    try:
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 1024**2
    except OSError:
        pass
    return None


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        pass


def _stop(proc: subprocess.Popen) -> int:
    """SIGTERM the job's process group (its eval and SubprocVecEnv workers too), SIGKILL what is left
    after :data:`GRACE_S`; the job's exit code."""
    _signal_group(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=GRACE_S)
    except subprocess.TimeoutExpired:
        pass
    _signal_group(proc.pid, signal.SIGKILL)
    return proc.wait()


def _run(cmd: list[str], cwd: Path, env: dict[str, str], out, timeout_s: float | None) -> tuple[int, bool]:
    """Run ``cmd`` in its own process group, stopped past ``timeout_s`` or when the runner itself is
    interrupted or terminated. Returns (exit code, whether the deadline stopped it)."""
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    carry_niceness(proc.pid)
    try:
        return proc.wait(timeout=None if timeout_s is None else max(timeout_s, 0.0)), False
    except subprocess.TimeoutExpired:
        return _stop(proc), True
    except BaseException:  # Ctrl-C or SIGTERM of the runner: its own process group no longer reaches the job
        _stop(proc)
        raise


def carry_niceness(pid: int) -> None:
    """Give the job's session the runner's niceness (``nice -n 19 campaign.py ...``).

    Linux's autogroup scheduling (on by default) shares the CPU between sessions first, and a
    process's nice counts only inside its own session's group: a job in its own session would get an
    equal share beside a nice-0 job whatever the runner's nice (measured: 1 core each of 2). The
    group's own nice, ``/proc/<pid>/autogroup``, is what ranks it. No-op without autogroup.
    """
    niceness = os.nice(0)
    path = Path(f"/proc/{pid}/autogroup")
    if niceness > 0 and path.exists():
        try:
            path.write_text(str(niceness))
        except OSError as err:  # the job still runs, at the group's default share
            print(f"[campaign] could not set {path} to nice {niceness}: {err}", flush=True)


def parse_until(text: str, now: dt.datetime | None = None) -> dt.datetime:
    """``HH:MM`` (the next such time: today, or tomorrow if it has passed) or an ISO date-time."""
    now = now or dt.datetime.now()
    try:
        if re.fullmatch(r"\d{1,2}:\d{2}", text):
            t = dt.time.fromisoformat(text.zfill(5))
            when = dt.datetime.combine(now.date(), t)
            return when if when > now else when + dt.timedelta(days=1)
        return dt.datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"--until {text!r}: give HH:MM or an ISO date-time like 2026-12-18T07:15") from None


def run_campaign(
    campaign: Campaign,
    tree: Path,
    commit: str,
    root: Path = ROOT,
    state: Path = STATE,
    only: set[str] | None = None,
    until: dt.datetime | None = None,
    memory_gb: float | None = None,
) -> int:
    """Run the jobs that are not done, in order; 0 when all ran or were done, else the failing exit code.

    With ``until``, a job starts only if it fits before then (:meth:`Job.fits`); the running job is
    stopped at ``until``; both end the run with 0 (see the module docstring). A job with
    ``memory_gb`` starts only while that much of ``memory_gb`` (default: the machine's, less
    :data:`RESERVE_GB`) is not claimed by jobs other runners hold; until then the runner takes the
    next job that fits, or waits.
    """
    if only:
        missing = only - {j.name for j in campaign.jobs}
        if missing:
            raise ValueError(f"--only: no job named {sorted(missing)} in campaign {campaign.name}")
    folder = state / campaign.name
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    jobs = [job for job in campaign.jobs if not only or job.name in only]
    by_name = {job.name: job for job in campaign.jobs}
    for job in jobs:
        if job.is_done(root):
            print(f"[campaign] {job.name}: done ({job.done}), skipped", flush=True)
    finished: set[str] = set()  # run by this runner now (a job without a done file counts as done after it)
    if memory_gb is None:
        total = machine_memory_gb()
        memory_gb = None if total is None else total - RESERVE_GB
    while True:
        free = None if memory_gb is None else memory_gb - memory_claimed_gb(state)
        job, waiting, blocked = _next_job(jobs, by_name, folder, root, finished, free, memory_gb)
        left_s = (until - dt.datetime.now()).total_seconds() if until else None
        if job is None:
            if not waiting:
                if blocked:
                    print(f"[campaign] not run: {blocked}", flush=True)
                return 0
            if left_s is not None and left_s <= WAIT_S:
                print(f"[campaign] stopped at --until {until:%H:%M}; another runner holds {waiting}", flush=True)
                return 0
            print(f"[campaign] waiting for another runner: {waiting}", flush=True)
            time.sleep(WAIT_S)
            continue
        if left_s is not None and not job.fits(left_s):
            need = f"needs ~{job.minutes:g} min" if job.minutes is not None else "states no minutes"
            print(
                f"[campaign] stopped before {job.name}: it {need} and does not carry over; "
                f"{max(left_s, 0) / 60:.0f} min left before --until {until:%Y-%m-%d %H:%M}",
                flush=True,
            )
            return 0
        if not _hold(folder, job):
            continue  # another runner took it since _next_job looked
        try:
            code, stopped = _run_job(campaign, job, tree, commit, root, folder, left_s)
        finally:
            _release(folder, job)
        if stopped:
            print(f"[campaign] stopped {job.name} at --until {until:%Y-%m-%d %H:%M} (exit {code})", flush=True)
            return 0
        if code != 0:
            print(f"[campaign] stopped: {job.name} failed (log: {folder / 'logs' / (job.name + '.log')})", flush=True)
            return code
        if job.done and not job.is_done(root):
            print(f"[campaign] stopped: {job.name} exited 0 but did not write {job.done}", flush=True)
            return 1
        finished.add(job.name)


def run_campaigns(campaigns: list[Campaign], tree: Path, commit: str, root: Path = ROOT, **kwargs) -> int:
    """Run several campaigns in priority order with one runner: the next starts only when every job
    of the one before is done (a runner whose first file ends mid-session takes up the second
    without anyone restarting it). Returns the first non-zero exit code, else 0; a campaign left
    unfinished (its deadline, a job that does not fit, another runner's hold) ends the run there."""
    for plan in campaigns:
        code = run_campaign(plan, tree, commit, root=root, **kwargs)
        if code != 0:
            return code
        left = [job.name for job in plan.jobs if not job.is_done(root)]
        if left:
            if plan is not campaigns[-1]:
                print(f"[campaign] {plan.name} is not done ({len(left)} jobs left): the next file waits", flush=True)
            return 0
    return 0


def _next_job(
    jobs: list[Job],
    by_name: dict[str, Job],
    folder: Path,
    root: Path,
    finished: set[str],
    free_gb: float | None = None,
    budget_gb: float | None = None,
) -> tuple[Job | None, str, str]:
    """The first of ``jobs`` that is not done, not held by another runner, whose ``after`` jobs are
    done and whose ``memory_gb`` fits in ``free_gb`` (None: memory not counted). Else ``(None,
    waiting, blocked)``: what the rest waits on (jobs other runners hold, memory they claim), and the
    jobs that cannot run here (after a job this runner does not run, ``--only``; more memory than
    ``budget_gb``); both empty when all are done."""

    def done(job: Job) -> bool:
        return job.name in finished or job.is_done(root)

    waiting, blocked = [], []
    for job in jobs:
        if done(job):
            continue
        holder = _holder(folder, job)
        if holder is not None:
            waiting.append(f"{job.name} (pid {holder})")
            continue
        needs = [by_name[name] for name in job.after if not done(by_name[name])]
        if not needs:
            gb = job.memory_gb
            if gb is not None and budget_gb is not None and gb > budget_gb:
                blocked.append(f"{job.name} (needs {gb:g} GB of memory; jobs get {budget_gb:.1f} here)")
            elif gb is not None and free_gb is not None and gb > free_gb:
                waiting.append(f"{job.name} (needs {gb:g} GB; {max(free_gb, 0.0):.1f} not claimed by other runners)")
            else:
                return job, "", ""
            continue
        for need in needs:
            holder = _holder(folder, need)
            if holder is not None:
                waiting.append(f"{need.name} (pid {holder})")
            elif need not in jobs:
                blocked.append(f"{job.name} (after {need.name}, not done)")
        # else: what it needs is still to do and comes earlier in the list: this runner has failed it or
        # will take it first
    return None, ", ".join(dict.fromkeys(waiting)), ", ".join(blocked)


def _run_job(
    campaign: Campaign, job: Job, tree: Path, commit: str, root: Path, folder: Path, left_s: float | None
) -> tuple[int, bool]:
    """Run one job, record it in ``jobs.jsonl`` and archive; (exit code, whether the deadline stopped it)."""
    env = {**os.environ, **campaign.env, **job.env}  # the scripts default MUJOCO_GL=egl themselves
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])
    cmd = [sys.executable, str(tree / "experiments" / job.script), *job.args]
    start = dt.datetime.now().isoformat(timespec="seconds")
    print(f"[campaign] {start} {job.name}: {shlex.join(cmd)}", flush=True)
    t0 = time.monotonic()
    code, stopped, interrupted = None, False, None
    with open(folder / "logs" / f"{job.name}.log", "a") as out:
        out.write(f"\n===== {start} commit {commit}: {shlex.join(cmd)}\n")
        out.flush()
        try:
            code, stopped = _run(cmd, root, env, out, left_s)
        except BaseException as err:  # the runner is stopped (Ctrl-C, SIGTERM): its job's time still counts
            interrupted = err
    wall = time.monotonic() - t0
    record = {"job": job.name, "commit": commit, "start": start, "wall_s": round(wall, 1), "returncode": code}
    if stopped:
        record["stopped_at_deadline"] = True
    if interrupted is not None:
        record["runner_stopped"] = type(interrupted).__name__
    record["command"] = shlex.join([job.script, *job.args])
    with open(folder / "jobs.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")
    if interrupted is not None:
        raise interrupted
    print(f"[campaign] {job.name}: exit {code} after {wall / 60:.1f} min", flush=True)
    # what finished is kept in git (reports/runs/) even when the job failed later on; a folder that a
    # later job creates is not there yet
    present = [folder for folder in campaign.archive if (root / folder).is_dir()]
    if present:
        archive = [sys.executable, str(root / "experiments" / "archive.py"), "save", *present]
        saved = subprocess.run(archive, cwd=root)
        if saved.returncode != 0:
            print(f"[campaign] warning: archive.py save exited {saved.returncode}; the run is not archived", flush=True)
    return code, stopped


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "file", type=Path, nargs="+", help="campaign YAML (experiments/campaigns/); several: run in this order"
    )
    parser.add_argument("--status", action="store_true", help="list the jobs, done or to do, and exit")
    parser.add_argument("--only", nargs="+", metavar="JOB", help="run only these jobs (in the file's order)")
    parser.add_argument("--commit", default="HEAD", help="the commit whose code the jobs run (default HEAD)")
    parser.add_argument("--live", action="store_true", help="run the working tree instead of a frozen commit")
    parser.add_argument(
        "--until",
        metavar="HH:MM",
        help="start only jobs that fit before then (their minutes) or carry over; stop the running job then",
    )
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))  # so the running job is stopped too
    until = parse_until(args.until) if args.until else None
    campaigns = [load_campaign(path) for path in args.file]
    if args.status:
        print("\n".join(line for plan in campaigns for line in status_lines(plan)))
        return 0
    if args.only and len(campaigns) > 1:
        parser.error(f"--only takes one campaign file, got {len(campaigns)}: {' '.join(map(str, args.file))}")
    if args.live:
        tree, commit = ROOT, "live"
    else:
        tree, commit = frozen_tree(args.commit)
    return run_campaigns(campaigns, tree, commit, only=set(args.only) if args.only else None, until=until)


if __name__ == "__main__":
    sys.exit(main())
