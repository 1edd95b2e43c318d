"""experiments/campaign.py: jobs run in order from a frozen tree, done jobs are skipped, a failure stops the queue."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import campaign  # noqa: E402

# A job script: writes its argv, cwd and PYTHONPATH to the file named by its first argument, then exits
# with the code given as the second argument (0 when absent).
JOB = """import json, os, sys
out = sys.argv[1]
os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
if len(sys.argv) > 2 and sys.argv[2] != "0":
    sys.exit(int(sys.argv[2]))
json.dump({"argv": sys.argv[1:], "cwd": os.getcwd(), "pythonpath": os.environ["PYTHONPATH"],
           "x": os.environ.get("X")}, open(out, "w"))
"""
ARCHIVE = """import sys
open("archived.txt", "a").write(" ".join(sys.argv[1:]) + "\\n")
"""


@pytest.fixture
def root(tmp_path: Path) -> Path:
    (tmp_path / "experiments").mkdir()
    (tmp_path / "experiments" / "job.py").write_text(JOB)
    (tmp_path / "experiments" / "archive.py").write_text(ARCHIVE)
    return tmp_path


def _file(root: Path, jobs: list[dict], **extra) -> Path:
    path = root / "plan.yaml"
    path.write_text(json.dumps({"jobs": jobs, **extra}))  # JSON is YAML
    return path


def test_runs_what_is_missing_in_order_and_stops_at_a_failure(root: Path):
    path = _file(
        root,
        [
            {"name": "a", "run": "job.py out/a.json", "done": "out/a.json", "env": {"X": "1"}},
            {"name": "b", "run": "job.py out/b.json 3", "done": "out/b.json"},
            {"name": "c", "run": "job.py out/c.json", "done": "out/c.json"},
        ],
        archive=["outputs/g", "outputs/made_later"],
    )
    (root / "outputs" / "g").mkdir(parents=True)
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    state = root / "state"
    code = campaign.run_campaign(plan, tree=root, commit="abc", root=root, state=state)
    assert code == 3  # b failed: c never ran
    a = json.loads((root / "out" / "a.json").read_text())
    assert a["argv"] == ["out/a.json"] and Path(a["cwd"]) == root and a["x"] == "1"
    assert a["pythonpath"].split(":")[0] == str(root)
    assert not (root / "out" / "c.json").exists()
    records = [json.loads(line) for line in (state / "plan" / "jobs.jsonl").read_text().splitlines()]
    assert [(r["job"], r["returncode"], r["commit"]) for r in records] == [("a", 0, "abc"), ("b", 3, "abc")]
    # after every job that ran, the archive folders that exist (outputs/made_later does not yet)
    assert (root / "archived.txt").read_text() == "save outputs/g\n" * 2

    # fixed and started again: a is done and skipped, b and c run
    path.write_text(path.read_text().replace("out/b.json 3", "out/b.json"))
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    assert campaign.run_campaign(plan, tree=root, commit="abd", root=root, state=state) == 0
    records = [json.loads(line) for line in (state / "plan" / "jobs.jsonl").read_text().splitlines()]
    assert [r["job"] for r in records] == ["a", "b", "b", "c"]
    lines = campaign.status_lines(plan, root=root, state=state)
    assert lines[0] == "campaign plan: 3/3 done" and all("[done ]" in line for line in lines[1:])


def test_a_job_that_exits_0_without_its_done_file_stops_the_queue(root: Path):
    path = _file(root, [{"name": "a", "run": "job.py out/a.json", "done": "out/elsewhere.json"}])
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=root / "state") == 1


@pytest.mark.parametrize(
    ("jobs", "extra", "message"),
    [
        ([{"name": "a", "run": "job.py x", "retries": 2}], {}, "unknown keys ['retries']"),
        ([{"name": "a", "run": "job.py x"}, {"name": "a", "run": "job.py y"}], {}, "'a' is used twice"),
        ([{"name": "a b", "run": "job.py x"}], {}, "name 'a b'"),
        ([{"name": "a", "run": "nope.py x"}], {}, "nope.py"),
        ([{"name": "a", "run": "echo hi"}], {}, "must start with a script"),
        ([{"name": "a", "run": "job.py", "env": ["X"]}], {}, "env must be a mapping"),
        ([], {}, "non-empty list under 'jobs'"),
        ([{"name": "a", "run": "job.py"}], {"archiv": []}, "unknown keys ['archiv']"),
        ([{"name": "a", "run": "job.py", "minutes": 0}], {}, "minutes must be a positive number, got 0"),
        ([{"name": "a", "run": "job.py", "minutes": "2h"}], {}, "minutes must be a positive number, got '2h'"),
        ([{"name": "a", "run": "job.py", "carries_over": "yes"}], {}, "carries_over must be true or false"),
        ([{"name": "a", "run": "job.py"}], {"carries_over": 1}, "carries_over must be true or false, got 1"),
        (
            [{"name": "a", "run": "job.py", "after": ["b"]}, {"name": "b", "run": "job.py"}],
            {},
            "after must list jobs named earlier in the file, got ['b']",
        ),
        ([{"name": "a", "run": "job.py", "after": "a"}], {}, "after must list jobs named earlier in the file, got 'a'"),
        ([{"name": "a", "run": "job.py", "memory_gb": -1}], {}, "memory_gb must be a positive number, got -1"),
    ],
)
def test_a_bad_campaign_file_names_the_bad_value(root: Path, jobs, extra, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        campaign.load_campaign(_file(root, jobs, **extra), scripts=root / "experiments")


# A job that sleeps until it is stopped; on SIGTERM it writes what a resumable job saves, and exits 143.
SLEEPER = """import os, signal, sys, time
def stop(*_):
    open(sys.argv[1], "w").write("saved")
    sys.exit(143)
signal.signal(signal.SIGTERM, stop)
open(sys.argv[1] + ".started", "w").write(str(os.getpid()))
time.sleep(float(sys.argv[2]))
"""


def test_until_starts_only_jobs_that_fit_and_stops_the_running_one_at_the_deadline(root: Path):
    (root / "experiments" / "sleeper.py").write_text(SLEEPER)
    path = _file(
        root,
        [
            {"name": "short", "run": "job.py out/short.json", "done": "out/short.json", "minutes": 0.05},
            {"name": "ppo", "run": "sleeper.py out/ppo.txt 300", "done": "out/ppo.done", "carries_over": True},
            {"name": "long", "run": "job.py out/long.json", "done": "out/long.json", "minutes": 120},
        ],
        archive=["outputs/g"],
    )
    (root / "outputs" / "g").mkdir(parents=True)
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    state = root / "state"
    t0 = campaign.time.monotonic()
    until = campaign.dt.datetime.now() + campaign.dt.timedelta(seconds=8)
    assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state, until=until) == 0
    # short fitted (3 of the 8 s left) and ran; ppo carries over, started, and was stopped at the
    # deadline with SIGTERM (it saved); long was never started
    assert (root / "out" / "short.json").is_file() and (root / "out" / "ppo.txt").read_text() == "saved"
    assert not (root / "out" / "long.json").exists()
    assert 6 < campaign.time.monotonic() - t0 < 30
    records = [json.loads(line) for line in (state / "plan" / "jobs.jsonl").read_text().splitlines()]
    assert [(r["job"], r["returncode"], r.get("stopped_at_deadline")) for r in records] == [
        ("short", 0, None),
        ("ppo", 143, True),
    ]
    assert (root / "archived.txt").read_text() == "save outputs/g\n" * 2  # the stopped job's work is archived

    # a job that states no minutes does not start under --until; without --until everything runs
    path = _file(root, [{"name": "unknown", "run": "job.py out/u.json", "done": "out/u.json"}])
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    far = campaign.dt.datetime.now() + campaign.dt.timedelta(days=1)
    assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state, until=far) == 0
    assert not (root / "out" / "u.json").exists()
    assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state) == 0
    assert (root / "out" / "u.json").is_file()


def test_a_runner_stopped_mid_job_records_that_segment_before_it_stops(root: Path, monkeypatch):
    # SIGTERM of the runner is SystemExit (main's handler) raised while it waits on its job
    def terminated(cmd, cwd, env, out, timeout_s):
        campaign.time.sleep(0.2)
        raise SystemExit(143)

    monkeypatch.setattr(campaign, "_run", terminated)
    plan = campaign.load_campaign(
        _file(root, [{"name": "t", "run": "job.py out/t.json", "done": "out/t.json"}]), scripts=root / "experiments"
    )
    state = root / "state"
    with pytest.raises(SystemExit):
        campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state)
    (record,) = [json.loads(line) for line in (state / "plan" / "jobs.jsonl").read_text().splitlines()]
    assert record["job"] == "t" and record["runner_stopped"] == "SystemExit" and record["returncode"] is None
    assert record["wall_s"] >= 0.2
    assert "runner stopped (SystemExit)" in campaign.status_lines(plan, root=root, state=state)[1]


def test_the_job_stopped_at_the_deadline_takes_its_workers_with_it(root: Path):
    # the job forks a worker into its process group, as eval workers and SubprocVecEnv do; SIGTERM
    # is ignored by both, so only the SIGKILL of the whole group after the grace period ends them
    (root / "experiments" / "forker.py").write_text(
        "import os, signal, sys, time\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "if os.fork() == 0:\n"
        "    open(sys.argv[1], 'w').write(str(os.getpid())); time.sleep(60); os._exit(0)\n"
        "time.sleep(60)\n"
    )
    plan = campaign.load_campaign(
        _file(root, [{"name": "f", "run": "forker.py worker.pid", "carries_over": True}]), scripts=root / "experiments"
    )
    campaign.GRACE_S, grace = 1.0, campaign.GRACE_S
    try:
        until = campaign.dt.datetime.now() + campaign.dt.timedelta(seconds=3)
        assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=root / "state", until=until) == 0
    finally:
        campaign.GRACE_S = grace
    pid = int((root / "worker.pid").read_text())
    for _ in range(50):  # reaped by init shortly after the kill
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        campaign.time.sleep(0.1)
    else:
        pytest.fail(f"the job's worker {pid} outlived the deadline")


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="no autogroup scheduling here")
def test_a_niced_runner_gives_its_niceness_to_the_jobs_session(tmp_path: Path, monkeypatch):
    # a job runs in its own session, whose autogroup starts at nice 0 whatever the runner's nice
    monkeypatch.setattr(campaign.os, "nice", lambda increment: 7)  # the runner as if under `nice -n 7`
    seen = tmp_path / "autogroup"
    read = f"import time; time.sleep(0.5); open({str(seen)!r}, 'w').write(open('/proc/self/autogroup').read())"
    with open(tmp_path / "log", "w") as log:
        assert campaign._run([sys.executable, "-c", read], tmp_path, dict(os.environ), log, None) == (0, False)
    assert seen.read_text().split()[-1] == "7", seen.read_text()


def test_parse_until_takes_the_next_such_time_or_an_iso_date():
    now = campaign.dt.datetime(2026, 12, 18, 6, 0)
    assert campaign.parse_until("07:15", now) == campaign.dt.datetime(2026, 12, 18, 7, 15)
    assert campaign.parse_until("5:30", now) == campaign.dt.datetime(2026, 12, 19, 5, 30)  # passed: tomorrow
    assert campaign.parse_until("2026-12-20T01:00", now) == campaign.dt.datetime(2026, 12, 20, 1, 0)
    with pytest.raises(ValueError, match="--until '7pm'"):
        campaign.parse_until("7pm", now)


def test_only_names_unknown_jobs(root: Path):
    plan = campaign.load_campaign(
        _file(root, [{"name": "a", "run": "job.py out/a.json"}]), scripts=root / "experiments"
    )
    with pytest.raises(ValueError, match=r"no job named \['z'\]"):
        campaign.run_campaign(plan, tree=root, commit="x", root=root, state=root / "state", only={"z"})


def _one_commit_repo(tmp_path: Path) -> Path:
    """A git repository whose one commit holds ``f.txt`` = "committed"."""
    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(repo)]
    subprocess.run([*git, "init", "-q"], check=True)
    (repo / "f.txt").write_text("committed")
    subprocess.run([*git, "add", "f.txt"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "c"], check=True)
    return repo


def test_frozen_tree_is_the_commit_not_the_working_tree(tmp_path: Path):
    repo = _one_commit_repo(tmp_path)
    (repo / "f.txt").write_text("edited after")
    tree, sha = campaign.frozen_tree("HEAD", root=repo, state=tmp_path / "state")
    assert (tree / "f.txt").read_text() == "committed" and len(sha) == 12
    assert campaign.frozen_tree("HEAD", root=repo, state=tmp_path / "state") == (tree, sha)  # unpacked once
    with pytest.raises(ValueError, match="'nosuch' is not a commit"):
        campaign.frozen_tree("nosuch", root=repo, state=tmp_path / "state")


def test_frozen_tree_tolerates_a_concurrent_unpack(tmp_path: Path, monkeypatch):
    repo = _one_commit_repo(tmp_path)
    real_mkdtemp = campaign.tempfile.mkdtemp

    def other_campaign_wins(prefix, dir):  # the other campaign finishes its unpack while this one extracts
        winner = Path(dir) / prefix.strip(".")
        winner.mkdir()
        (winner / "f.txt").write_text("committed")
        return real_mkdtemp(prefix=prefix, dir=dir)

    monkeypatch.setattr(campaign.tempfile, "mkdtemp", other_campaign_wins)
    tree, _ = campaign.frozen_tree("HEAD", root=repo, state=tmp_path / "state")
    assert (tree / "f.txt").read_text() == "committed"
    assert [p.name for p in tree.parent.iterdir()] == [tree.name]  # its own copy was cleaned up


def test_the_shipped_campaigns_parse():
    files = sorted((campaign.ROOT / "experiments" / "campaigns").glob("*.yaml"))
    assert files
    for path in files:
        plan = campaign.load_campaign(path)
        assert plan.jobs and all(job.done for job in plan.jobs), path


def test_the_file_sets_the_jobs_carries_over_default_and_a_job_overrides_it(root: Path):
    jobs = [{"name": "a", "run": "job.py"}, {"name": "b", "run": "job.py", "carries_over": False}]
    plan = campaign.load_campaign(_file(root, jobs, carries_over=True), scripts=root / "experiments")
    assert [job.carries_over for job in plan.jobs] == [True, False]
    assert plan.jobs[0].fits(0.0) and not plan.jobs[1].fits(0.0)
    plain = campaign.load_campaign(_file(root, jobs[:1]), scripts=root / "experiments")
    assert plain.jobs[0].carries_over is False


@pytest.mark.parametrize("path", sorted((Path(campaign.ROOT) / "experiments" / "campaigns").glob("*.yaml")), ids=str)
def test_every_campaign_file_of_the_repository_loads(path: Path):
    """A typo in a plan of many hours would otherwise surface only when a session starts it."""
    plan = campaign.load_campaign(path)
    assert plan.jobs and all(job.done for job in plan.jobs)


def _other_runner() -> subprocess.Popen:
    """A live process standing for a second runner of the same file."""
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])


def test_two_runners_share_a_file_without_running_a_job_twice_or_before_what_it_needs(root: Path, monkeypatch):
    import threading

    monkeypatch.setattr(campaign, "WAIT_S", 0.2)
    path = _file(
        root,
        [
            {"name": "a", "run": "job.py out/a.json", "done": "out/a.json"},
            {"name": "b", "run": "job.py out/b.json", "done": "out/b.json", "after": ["a"]},
            {"name": "c", "run": "job.py out/c.json", "done": "out/c.json"},
        ],
    )
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    state = root / "state"
    held = state / "plan" / "running" / "a.pid"
    held.parent.mkdir(parents=True)
    other = _other_runner()
    held.write_text(str(other.pid))  # the other runner is running a

    def other_finishes():
        campaign.time.sleep(1.5)
        (root / "out").mkdir(exist_ok=True)
        (root / "out" / "a.json").write_text("{}")
        held.unlink()
        other.kill()

    thread = threading.Thread(target=other_finishes)
    thread.start()
    try:
        assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state) == 0
    finally:
        thread.join()
        other.kill()
    records = [json.loads(line)["job"] for line in (state / "plan" / "jobs.jsonl").read_text().splitlines()]
    # a was the other runner's; c went first, then b waited for a
    assert records == ["c", "b"]
    assert not list((state / "plan" / "running").iterdir())  # this runner's holds are released


def test_a_stale_hold_is_taken_over_and_a_job_waiting_on_a_left_out_one_is_named(root: Path, capsys):
    path = _file(
        root,
        [
            {"name": "a", "run": "job.py out/a.json", "done": "out/a.json"},
            {"name": "b", "run": "job.py out/b.json", "done": "out/b.json", "after": ["a"]},
        ],
    )
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    state = root / "state"
    assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state, only={"b"}) == 0
    assert "not run: b (after a, not done)" in capsys.readouterr().out
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (state / "plan" / "running").mkdir(parents=True, exist_ok=True)
    (state / "plan" / "running" / "a.pid").write_text(str(dead.pid))  # a runner that was killed
    assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state) == 0
    assert (root / "out" / "a.json").is_file() and (root / "out" / "b.json").is_file()


def test_several_files_run_in_order_and_the_next_waits_until_the_first_is_all_done(root: Path):
    def plan(name: str, jobs: list[dict]) -> campaign.Campaign:
        path = root / f"{name}.yaml"
        path.write_text(json.dumps({"jobs": jobs}))
        return campaign.load_campaign(path, scripts=root / "experiments")

    state = root / "state"
    first = plan("first", [{"name": "a", "run": "job.py out/a.json", "done": "out/a.json", "minutes": 0.05}])
    second = plan("second", [{"name": "b", "run": "job.py out/b.json", "done": "out/b.json", "minutes": 0.05}])
    assert campaign.run_campaigns([first, second], tree=root, commit="x", root=root, state=state) == 0
    assert (root / "out" / "a.json").is_file() and (root / "out" / "b.json").is_file()

    # the first file's next job does not fit before the deadline: the second file's job is not started
    first = plan(
        "first",
        [
            {"name": "a", "run": "job.py out/a.json", "done": "out/a.json"},
            {"name": "c", "run": "job.py out/c.json", "done": "out/c.json", "minutes": 600},
        ],
    )
    second = plan("second", [{"name": "d", "run": "job.py out/d.json", "done": "out/d.json", "minutes": 0.05}])
    soon = campaign.dt.datetime.now() + campaign.dt.timedelta(minutes=30)
    assert campaign.run_campaigns([first, second], tree=root, commit="x", root=root, state=state, until=soon) == 0
    assert not (root / "out" / "c.json").exists() and not (root / "out" / "d.json").exists()

    # a failure in the first file is the exit code, and the second does not run
    first = plan("first", [{"name": "e", "run": "job.py out/e.json 4", "done": "out/e.json"}])
    assert campaign.run_campaigns([first, second], tree=root, commit="x", root=root, state=state) == 4
    assert not (root / "out" / "d.json").exists()


def test_only_takes_one_file(root: Path, capsys):
    a, b = root / "a.yaml", root / "b.yaml"
    for path in (a, b):
        path.write_text(json.dumps({"jobs": [{"name": "x", "run": "bc.py debug=smoke", "done": "out/x.json"}]}))
    with pytest.raises(SystemExit):
        campaign.main([str(a), str(b), "--only", "x"])
    assert "--only takes one campaign file, got 2" in capsys.readouterr().err


def test_a_job_starts_only_while_the_memory_it_claims_is_free_of_other_runners_claims(root: Path, monkeypatch):
    import threading

    monkeypatch.setattr(campaign, "WAIT_S", 0.2)
    path = _file(
        root,
        [
            {"name": "big", "run": "job.py out/big.json", "done": "out/big.json", "memory_gb": 9},
            {"name": "small", "run": "job.py out/small.json", "done": "out/small.json", "memory_gb": 2},
            {"name": "huge", "run": "job.py out/huge.json", "done": "out/huge.json", "memory_gb": 40},
        ],
    )
    plan = campaign.load_campaign(path, scripts=root / "experiments")
    state = root / "state"
    other = _other_runner()  # another campaign's runner holds a 9 GB job
    running = state / "other_plan" / "running"
    running.mkdir(parents=True)
    (running / "render.pid").write_text(str(other.pid))
    (running / "render.memory").write_text("9")
    assert campaign.memory_claimed_gb(state) == 9.0

    def other_finishes():
        campaign.time.sleep(1.5)
        (running / "render.memory").unlink()
        (running / "render.pid").unlink()
        other.kill()

    thread = threading.Thread(target=other_finishes)
    thread.start()
    try:  # 16 GB for jobs: big (9) waits for the other's 9 to be released, small (2) goes first
        assert campaign.run_campaign(plan, tree=root, commit="x", root=root, state=state, memory_gb=16.0) == 0
    finally:
        thread.join()
        other.kill()
    records = [json.loads(line)["job"] for line in (state / "plan" / "jobs.jsonl").read_text().splitlines()]
    assert records == ["small", "big"]  # huge never fits this machine: not run
    assert not (root / "out" / "huge.json").exists()
    assert not list((state / "plan" / "running").iterdir())  # claims are released with the holds
    # a claim whose runner is gone counts for nothing
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (running / "x.pid").write_text(str(dead.pid))
    (running / "x.memory").write_text("9")
    assert campaign.memory_claimed_gb(state) == 0.0


def test_machine_memory_is_read_from_meminfo(tmp_path: Path):
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24683520 kB\nMemFree:         1000 kB\n")
    assert campaign.machine_memory_gb(meminfo) == pytest.approx(23.54, abs=0.01)
    assert campaign.machine_memory_gb(tmp_path / "missing") is None
