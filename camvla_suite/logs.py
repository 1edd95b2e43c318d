"""Logging set-up shared by the entry points."""

from __future__ import annotations

import logging
import sys

#: Seconds between progress lines when stderr is not a terminal (a log file, CI).
LOG_PROGRESS_EVERY_S = 30.0


def setup_logging(level: int = logging.INFO) -> None:
    """Log ``name: message`` to stderr; keep robosuite's own (already printed) records out of it.

    robosuite's logger has a console handler of its own, so propagating its records to the root
    logger would print each one twice; its INFO chatter (controller config paths) is dropped.
    """
    logging.basicConfig(level=level, format="%(name)s: %(message)s")
    robosuite_logger = logging.getLogger("robosuite_logs")
    robosuite_logger.propagate = False
    robosuite_logger.setLevel(logging.WARNING)


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON, creating parent folders; logged. A None path does nothing.

    Atomic: a temporary sibling is written and renamed over ``path``, so readers never see half a file.
    """
    import json
    import os
    from pathlib import Path

    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)
    logging.getLogger(__name__).info("wrote %s", path)


class _Lines:
    """A file for tqdm that turns its carriage-return redraws into whole lines (for log files)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> None:
        text = text.replace("\r", "").strip()
        if text:
            self.stream.write(text + "\n")

    def flush(self) -> None:
        self.stream.flush()


def progress(total: int, desc: str, *, unit: str = "it", initial: int = 0, enabled: bool = True):
    """A tqdm progress bar on a terminal; in a non-interactive log one plain line every
    :data:`LOG_PROGRESS_EVERY_S` seconds (no carriage returns flooding the file); nothing when
    ``enabled`` is false."""
    from tqdm import tqdm

    if not enabled:
        return tqdm(total=total, initial=initial, disable=True)
    if sys.stderr.isatty():
        return tqdm(total=total, initial=initial, desc=desc, unit=unit, dynamic_ncols=True)
    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit=unit,
        file=_Lines(sys.stderr),
        mininterval=LOG_PROGRESS_EVERY_S,
        maxinterval=LOG_PROGRESS_EVERY_S,
        ncols=100,
    )


_WATCHING = False  # this process runs exit_with_parent's watch


def exit_with_parent(poll_s: float = 2.0) -> bool:
    """In a ``multiprocessing`` worker: exit when the process that started it dies.

    A killed evaluation or PPO run otherwise leaves its env workers running (reparented), holding
    cores until someone finds them. A daemon thread polls the parent's pid every ``poll_s`` seconds.
    Does nothing in a process that multiprocessing did not start (an entry point: its own parent, a
    shell, may well exit first). Returns whether the watch was started.
    """
    import multiprocessing
    import os
    import threading
    import time

    global _WATCHING
    starter = multiprocessing.parent_process()
    if starter is None:
        return False
    if _WATCHING:
        return True
    # the starter's pid as multiprocessing passed it: a parent that died before this call counts too
    _WATCHING, parent = True, starter.pid

    def watch():
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()
    return True
