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
