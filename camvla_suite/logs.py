"""Logging set-up shared by the entry points."""

from __future__ import annotations

import logging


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
