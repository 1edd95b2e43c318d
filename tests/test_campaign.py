"""experiments/campaign.py: jobs run in order from a frozen tree, done jobs are skipped, a failure stops the queue."""

import json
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
    ],
)
def test_a_bad_campaign_file_names_the_bad_value(root: Path, jobs, extra, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        campaign.load_campaign(_file(root, jobs, **extra), scripts=root / "experiments")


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
