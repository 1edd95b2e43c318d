"""The progress bars: a terminal gets tqdm's redraws, a log file gets whole lines."""

from __future__ import annotations

import io
import json

from camvla_suite import logs


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_progress_in_a_log_file_writes_lines_without_carriage_returns(monkeypatch):
    stream = _Stream(tty=False)
    monkeypatch.setattr(logs.sys, "stderr", stream)
    monkeypatch.setattr(logs, "LOG_PROGRESS_EVERY_S", 0.0)  # a line per update
    bar = logs.progress(3, "eval", unit="ep")
    for _ in range(3):
        bar.update(1)
    bar.close()
    text = stream.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) >= 2 and lines[-1].startswith("eval: 100%") and "3/3" in lines[-1]


def test_progress_on_a_terminal_redraws(monkeypatch):
    stream = _Stream(tty=True)
    monkeypatch.setattr(logs.sys, "stderr", stream)
    bar = logs.progress(2, "train", unit="step")
    bar.update(2)
    bar.close()
    assert "\r" in stream.getvalue()


def test_disabled_progress_writes_nothing(monkeypatch):
    stream = _Stream(tty=False)
    monkeypatch.setattr(logs.sys, "stderr", stream)
    bar = logs.progress(2, "x", enabled=False)
    bar.update(2)
    bar.close()
    assert stream.getvalue() == ""


def test_write_json_is_atomic_and_readable(tmp_path):
    path = tmp_path / "a" / "b.json"
    logs.write_json(path, {"x": 1})
    assert json.loads(path.read_text()) == {"x": 1}
    assert not list(path.parent.glob(".*.tmp"))


PARENT_SCRIPT = """
import multiprocessing as mp, sys, time
sys.path.insert(0, {root!r})
from camvla_suite import logs

def worker(watch):
    logs.exit_with_parent(poll_s=0.05) if watch else None
    time.sleep(60)

if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    children = [ctx.Process(target=worker, args=(watch,)) for watch in (True, False)]
    for c in children:
        c.start()
    print(" ".join(str(c.pid) for c in children), flush=True)
    time.sleep(60)
"""


def _alive(pid: int) -> bool:
    import os

    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False
    finally:
        os.sched_yield()


def test_a_worker_exits_with_its_killed_parent(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.conftest import ROOT

    script = tmp_path / "parent.py"
    script.write_text(PARENT_SCRIPT.format(root=str(ROOT)))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    watched, unwatched = (int(pid) for pid in parent.stdout.readline().split())
    time.sleep(0.5)  # the kill may come before the watch starts: it must exit all the same
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 20.0
    while _alive(watched) and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        assert not _alive(watched), "the watched worker outlived its parent"
        assert _alive(unwatched)  # without the watch a worker is orphaned, not killed: the test can fail
    finally:
        for pid in (watched, unwatched):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_exit_with_parent_is_a_no_op_outside_multiprocessing_workers():
    assert logs.exit_with_parent() is False
