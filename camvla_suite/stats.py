"""Uncertainty of success rates: Wilson intervals, seed aggregates, paired tests on matched episodes.

- :func:`wilson_interval`: the 95% score interval of a binomial rate (one policy's episodes);
  well behaved at 0% and 100%, unlike the normal approximation.
- :func:`seed_summary`: several training seeds of one configuration: mean, sample std and the
  95% t-interval of the mean over seeds (the spread between trainings, which the per-episode
  interval of a single run does not show).
- :func:`mcnemar`: exact McNemar test of two policies on the *same* episodes (same view, same
  initial placement): only the discordant pairs carry information, and under the null hypothesis
  each is equally likely to favour either policy, so the two-sided p-value is a binomial tail.
- :func:`paired_comparison`: matches two evaluations' episodes by (azimuth, seed) and runs it, and
  the clustered test below.
- :func:`clustered_interval`: the Wilson interval of episodes that come in clusters (an evaluation's
  episode ``j`` of every view starts from the same placement, so its episodes are not independent
  draws): the same score interval at the effective sample size ``n / design effect``.
- :func:`sign_flip_test`: the paired test that respects those clusters: per-cluster differences,
  their signs flipped at random under the null hypothesis (with clusters of one pair it is McNemar).

A plain Wilson interval over all episodes of a shared-placement evaluation is optimistic whenever
success depends on the placement more than on the view: on the Lift PPO test grids (37 views x 20
placements) the seen or unseen episodes had design effects of 1.0-3.4, so the 260 seen episodes of
one BC policy carried the information of 76 independent ones.

Example:
    >>> lo, hi = wilson_interval(27, 30)
    >>> round(lo, 3), round(hi, 3)
    (0.744, 0.965)
    >>> round(mcnemar([1, 1, 1, 1, 1, 0], [0, 0, 0, 0, 0, 0])["p_value"], 4)
    0.0625
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "Z95",
    "clustered_interval",
    "format_rate",
    "format_seeds",
    "matched_episodes",
    "mcnemar",
    "mean_difference",
    "paired_comparison",
    "paired_seeds",
    "seed_summary",
    "sign_flip_test",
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
    return _wilson(successes / n, n, z)


def _wilson(p: float, n: float, z: float) -> tuple[float, float]:
    """The Wilson interval of rate ``p`` at a (possibly fractional, effective) sample size ``n``."""
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _cluster_index(clusters: Sequence[Hashable]) -> tuple[np.ndarray, int]:
    """Each element's cluster number (0, 1, ... in order of first appearance) and the number of clusters."""
    keys: dict[Hashable, int] = {}
    return np.array([keys.setdefault(c, len(keys)) for c in clusters]), len(keys)


def clustered_interval(successes: Sequence[bool], clusters: Sequence[Hashable], z: float = Z95) -> dict[str, Any]:
    """Wilson interval of episodes grouped in clusters (e.g. by initial placement), at the effective
    sample size ``n_eff = n / deff``.

    The design effect ``deff`` is the ratio of the cluster-robust variance of the pooled rate (the
    ratio estimator's, from the spread of the per-cluster success counts) to the binomial one, floored
    at 1: clustering never makes the interval narrower than Wilson's. Clusters of one episode each, or
    a rate of 0 or 1 (no spread to measure), give Wilson's interval.

    Returns:
        ``ci95``, ``deff``, ``n_eff``, ``clusters`` (their number).

    >>> r = clustered_interval([1, 1, 1, 1, 0, 0, 1, 1], ["a", "a", "b", "b", "c", "c", "d", "d"])
    >>> round(r["deff"], 2), [round(x, 3) for x in r["ci95"]]
    (2.67, [0.256, 0.963])

    Raises:
        ValueError: empty, or ``successes`` and ``clusters`` of different lengths.
    """
    y = np.asarray(successes, dtype=np.float64)
    if y.ndim != 1 or y.size == 0 or len(clusters) != y.size:
        raise ValueError(
            f"clustered_interval needs equally many outcomes and cluster keys, got {y.size} and {len(clusters)}"
        )
    index, k = _cluster_index(clusters)
    n = float(y.size)
    p = float(y.mean())
    deff = 1.0
    if 1 < k < y.size and 0.0 < p < 1.0:
        wins, sizes = np.bincount(index, weights=y, minlength=k), np.bincount(index, minlength=k)
        robust = k / (k - 1) * float(np.sum((wins - p * sizes) ** 2)) / n**2
        deff = max(1.0, robust / (p * (1 - p) / n))
    lo, hi = _wilson(p, n / deff, z)
    return {"ci95": [lo, hi], "deff": deff, "n_eff": n / deff, "clusters": k}


def sign_flip_test(
    a: Sequence[bool], b: Sequence[bool], clusters: Sequence[Hashable], draws: int = 200_000
) -> dict[str, Any]:
    """Two-sided paired test of outcomes ``a[i]``, ``b[i]`` (the same episode under two policies) whose
    pairs come in clusters: the statistic is the summed difference, and under the null hypothesis the
    sign of each cluster's difference is a fair coin. Exact (all sign patterns) for up to 20 clusters
    whose difference is not 0, else ``draws`` random patterns (seeded: the same answer every time).

    With one pair per cluster it is the exact McNemar test of :func:`mcnemar`.

    >>> r = sign_flip_test([1, 1, 1, 1, 1, 0], [0, 0, 0, 0, 0, 0], range(6))
    >>> round(r["p_value"], 4), r["clusters"]
    (0.0625, 6)

    Raises:
        ValueError: sequences of different lengths, or empty.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0 or len(clusters) != a.size:
        sizes = f"{a.size}, {b.size}, {len(clusters)}"
        raise ValueError(f"sign_flip_test needs equally long, non-empty a, b and clusters, got {sizes}")
    index, k = _cluster_index(clusters)
    d = np.bincount(index, weights=a - b, minlength=k)
    d = d[d != 0]
    observed = abs(float(d.sum()))
    if d.size == 0:
        p = 1.0
    elif d.size <= 20:
        signs = 1 - 2 * ((np.arange(2**d.size)[:, None] >> np.arange(d.size)) & 1)
        p = float(np.mean(np.abs(signs @ d) >= observed - 1e-9))
    else:
        signs = np.random.default_rng(0).choice([-1.0, 1.0], size=(int(draws), d.size))
        p = float((np.sum(np.abs(signs @ d) >= observed - 1e-9) + 1) / (int(draws) + 1))
    return {"n": int(a.size), "clusters": k, "difference": float((a - b).mean()), "p_value": p}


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
    # Rates that are means of per-view rates carry float noise (~1e-16): identical per-seed differences
    # then have a spread of ~1e-16 and a t statistic of ~1e14, a p of ~1e-15 that no experiment showed.
    # A spread at rounding level is no spread: the test cannot tell, p = 1.
    if std <= 1e-9 * max(1.0, float(np.abs(d).max())):
        std = 0.0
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


def matched_episodes(
    episodes_a: Sequence[Mapping[str, Any]],
    episodes_b: Sequence[Mapping[str, Any]],
    azimuths: Sequence[float] | None = None,
) -> tuple[list[tuple[float, int]], list[bool], list[bool]]:
    """The episodes two evaluations share, matched by (azimuth, reset seed): ``(keys, a, b)``.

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
    return shared, [ia[k] for k in shared], [ib[k] for k in shared]


def paired_comparison(
    episodes_a: Sequence[Mapping[str, Any]],
    episodes_b: Sequence[Mapping[str, Any]],
    azimuths: Sequence[float] | None = None,
) -> dict[str, Any]:
    """McNemar on the episodes two evaluations share (:func:`matched_episodes`), and the same
    comparison clustered by placement (``p_value_placements``: :func:`sign_flip_test` with one
    cluster per reset seed; the one to trust when placements are shared across views), with each
    side's rate interval clustered the same way (``ci95_a``, ``ci95_b``: :func:`clustered_interval`).
    """
    keys, a, b = matched_episodes(episodes_a, episodes_b, azimuths)
    placements = [k[1] for k in keys]
    clustered = sign_flip_test(a, b, placements)
    return {
        **mcnemar(a, b),
        "placements": clustered["clusters"],
        "p_value_placements": clustered["p_value"],
        "ci95_a": clustered_interval(a, placements)["ci95"],
        "ci95_b": clustered_interval(b, placements)["ci95"],
    }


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
