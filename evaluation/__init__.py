"""Closed-loop evaluation over a view grid: the layer above ``policies`` (see :mod:`evaluation.harness`).

Layers import only downward: ``camvla_suite`` (geometry, views, the robosuite adapter and env
factory, rendering, experts, data) <- ``wrappers`` <- ``policies`` <- ``evaluation`` and
``experiments/`` (``tests/test_layers.py`` checks it).
"""

from evaluation import harness
from evaluation.harness import (  # noqa: F401 - the public API, listed once in harness.__all__
    EVAL_SEED,
    EvalConfig,
    add_intervals,
    episode_seed,
    evaluate,
    format_table,
    load_results,
    make_eval_env,
    plot_success_vs_azimuth,
    relative_drops,
    rollout,
    summarize,
    write_results,
)

__all__ = harness.__all__
