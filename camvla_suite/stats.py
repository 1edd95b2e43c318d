"""Uncertainty of success rates: Wilson intervals, seed aggregates, paired tests on matched episodes.

- :func:`wilson_interval`: the 95% score interval of a binomial rate (one policy's episodes);
  well behaved at 0% and 100%, unlike the normal approximation.
- :func:`seed_summary`: several training seeds of one configuration: mean, sample std and the
  95% t-interval of the mean over seeds (the spread between trainings, which the per-episode
  interval of a single run does not show).
- :func:`mcnemar`: exact McNemar test of two policies on the *same* episodes (same view, same
  initial placement): only the discordant pairs carry information, and under the null hypothesis
  each is equally likely to favour either policy, so the two-sided p-value is a binomial tail.
- :func:`paired_comparison`: matches two evaluations' episodes by (azimuth, seed) and runs it.

Caveat: the episodes of an evaluation share placements across views (episode ``j`` of every view
starts from the same placement), so they are not independent draws; an interval over all episodes
of a run treats them as if they were and is optimistic when success depends on the placement more
than on the view. The seed aggregate and the paired test do not have this problem.

Example:
    >>> lo, hi = wilson_interval(27, 30)
    >>> round(lo, 3), round(hi, 3)
    (0.744, 0.965)
    >>> round(mcnemar([1, 1, 1, 1, 1, 0], [0, 0, 0, 0, 0, 0])["p_value"], 4)
    0.0625
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "Z95",
    "format_rate",
    "format_seeds",
    "mcnemar",
    "mean_difference",
    "paired_comparison",
    "paired_seeds",
    "seed_summary",
    "wilson_interval",
]

#: Two-sided 95% normal quantile.
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate ``successes / n``.

    Raises:
        ValueError: ``n < 1`` or ``successes`` outside ``[0, n]``.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if int(successes) != successes or not 0 <= successes <= n:
        raise ValueError(f"successes must be an integer in [0, n={n}], got {successes!r}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _t95(dof: int) -> float:
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def seed_summary(rates: Sequence[float]) -> dict[str, Any]:
    """Mean, sample std (ddof 1) and the 95% t-interval of the mean of per-seed rates, clipped to [0, 1].

    With one seed the std and the interval are None (a single training says nothing about the
    spread between trainings).

    >>> s = seed_summary([0.8, 0.9, 1.0])
    >>> round(s["mean"], 3), round(s["std"], 3), [round(x, 3) for x in s["ci95"]]
    (0.9, 0.1, [0.652, 1.0])

    Raises:
        ValueError: no rates, or a rate outside [0, 1].
    """
    values = np.asarray([float(r) for r in rates], dtype=np.float64)
    if values.size == 0:
        raise ValueError("seed_summary needs at least one rate, got none")
    if np.any(~np.isfinite(values)) or np.any((values < 0) | (values > 1)):
        raise ValueError(f"rates must be in [0, 1], got {values.tolist()}")
    mean = float(values.mean())
    if values.size == 1:
        return {"n_seeds": 1, "mean": mean, "std": None, "ci95": None, "values": values.tolist()}
    std = float(values.std(ddof=1))
    half = _t95(values.size - 1) * std / math.sqrt(values.size)
    return {
        "n_seeds": int(values.size),
        "mean": mean,
        "std": std,
        "ci95": [max(0.0, mean - half), min(1.0, mean + half)],
        "values": values.tolist(),
    }


def paired_seeds(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Paired t-test over training seeds: seed k of A against seed k of B.

    The McNemar test on pooled episodes treats every episode as independent and so ignores how much
    a result moves from one training to the next; this one asks whether the per-seed differences
    ``a_k - b_k`` are centred away from 0 given their spread (it needs >= 2 seeds).

    >>> r = paired_seeds([0.9, 0.8, 0.7], [0.8, 0.7, 0.7])
    >>> round(r["mean"], 4), [round(x, 3) for x in r["ci95"]], round(r["p_value"], 3)
    (0.0667, [-0.077, 0.21], 0.184)

    Raises:
        ValueError: different numbers of seeds, fewer than 2, or a rate outside [0, 1].
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise ValueError(f"paired_seeds needs the same >= 2 seeds on both sides, got {a.size} and {b.size}")
    for v in (a, b):
        if np.any(~np.isfinite(v)) or np.any((v < 0) | (v > 1)):
            raise ValueError(f"rates must be in [0, 1], got {v.tolist()}")
    return mean_difference(a - b)


def mean_difference(differences: Sequence[float]) -> dict[str, Any]:
    """One-sample t-test of per-seed differences against 0 (any sign and size: e.g. the gain of one
    fine-tuning minus another's, seed k against seed k): mean, std, 95% t-interval, two-sided p.

    >>> r = mean_difference([0.1, 0.1, 0.0])
    >>> round(r["mean"], 4), round(r["p_value"], 3)
    (0.0667, 0.184)

    Raises:
        ValueError: fewer than 2 differences, or a non-finite one.
    """
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 1 or d.size < 2 or np.any(~np.isfinite(d)):
        raise ValueError(f"mean_difference needs >= 2 finite differences, got {d.tolist()}")
    from scipy import stats

    mean, std = float(d.mean()), float(d.std(ddof=1))
    half = _t95(d.size - 1) * std / math.sqrt(d.size)
    p = 1.0 if std == 0 else float(2 * stats.t.sf(abs(mean) / (std / math.sqrt(d.size)), d.size - 1))
    return {"n_seeds": int(d.size), "mean": mean, "std": std, "ci95": [mean - half, mean + half], "p_value": p}


def mcnemar(a: Sequence[bool], b: Sequence[bool]) -> dict[str, Any]:
    """Exact two-sided McNemar test of paired binary outcomes (episode ``i`` of ``a`` and of ``b``
    started from the same state).

    Returns:
        ``n`` pairs, ``a_only`` (a succeeded, b failed), ``b_only``, ``both``, ``neither``,
        ``rate_a``, ``rate_b``, ``p_value`` (1.0 without discordant pairs).

    Raises:
        ValueError: sequences of different lengths, or empty.
    """
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"mcnemar needs two equally long, non-empty outcome lists, got {a.shape} and {b.shape}")
    a_only, b_only = int(np.sum(a & ~b)), int(np.sum(~a & b))
    discordant = a_only + b_only
    if discordant == 0:
        p = 1.0
    else:
        from scipy import stats

        p = float(min(1.0, 2.0 * stats.binom.cdf(min(a_only, b_only), discordant, 0.5)))
    return {
        "n": int(a.size),
        "a_only": a_only,
        "b_only": b_only,
        "both": int(np.sum(a & b)),
        "neither": int(np.sum(~a & ~b)),
        "rate_a": float(a.mean()),
        "rate_b": float(b.mean()),
        "p_value": p,
    }


def paired_comparison(
    episodes_a: Sequence[Mapping[str, Any]],
    episodes_b: Sequence[Mapping[str, Any]],
    azimuths: Sequence[float] | None = None,
) -> dict[str, Any]:
    """McNemar on the episodes two evaluations share: matched by (azimuth, seed).

    Args:
        episodes_a, episodes_b: per-episode records (``results["episodes"]`` of
            :func:`evaluation.harness.evaluate`: ``azimuth_deg``, ``seed``, ``success``).
        azimuths: only these views (e.g. the unseen ones); None: every shared view.

    Raises:
        ValueError: the evaluations share no episode.
    """
    keep = None if azimuths is None else {round(float(x), 6) for x in azimuths}

    def index(episodes):
        out = {}
        for e in episodes:
            key = (round(float(e["azimuth_deg"]), 6), int(e["seed"]))
            if keep is None or key[0] in keep:
                out[key] = bool(e["success"])
        return out

    ia, ib = index(episodes_a), index(episodes_b)
    shared = sorted(set(ia) & set(ib))
    if not shared:
        raise ValueError("the two evaluations share no (azimuth, seed) episode: nothing to pair")
    return mcnemar([ia[k] for k in shared], [ib[k] for k in shared])


def format_rate(rate: float | None, n: int | None = None, ci: Sequence[float] | None = None) -> str:
    """``"85.0% [77.1, 90.6]"``: a rate with its 95% interval (Wilson from ``n`` episodes, or ``ci``
    as given); ``"n/a"`` for None.

    >>> format_rate(0.85, 100)
    '85.0% [76.7, 90.7]'
    """
    if rate is None:
        return "n/a"
    if ci is None and n:
        ci = wilson_interval(int(round(rate * n)), int(n))
    if ci is None:
        return f"{100 * rate:.1f}%"
    return f"{100 * rate:.1f}% [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def format_seeds(summary: Mapping[str, Any]) -> str:
    """``"82.3% +- 4.1 [72.1, 92.5]"``: a :func:`seed_summary` as mean +- std over seeds [95% t-interval]
    (just the mean for one seed).

    >>> format_seeds(seed_summary([0.8, 0.9, 1.0]))
    '90.0% +- 10.0 [65.2, 100.0]'
    """
    if summary["std"] is None:
        return f"{100 * summary['mean']:.1f}% (1 seed)"
    lo, hi = summary["ci95"]
    return f"{100 * summary['mean']:.1f}% +- {100 * summary['std']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"
