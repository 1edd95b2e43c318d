"""Interval maths and the paired test against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camvla_suite.stats import (
    clustered_interval,
    format_rate,
    mcnemar,
    paired_comparison,
    paired_seeds,
    seed_summary,
    sign_flip_test,
    wilson_interval,
)


def test_wilson_matches_hand_computation():
    # 27/30 by hand: p = 0.9, z^2/n = 0.128049, centre = (0.9 + 0.064025) / 1.128049 = 0.854595,
    # half = 1.959964 * sqrt(0.003 + 0.0010671) / 1.128049 = 0.110809
    lo, hi = wilson_interval(27, 30)
    assert lo == pytest.approx(0.854595 - 0.110809, abs=1e-5)
    assert hi == pytest.approx(0.854595 + 0.110809, abs=1e-5)
    # 0/10: lower bound 0, upper z^2 / (n + z^2) = 3.841459 / 13.841459
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(3.841459 / 13.841459, abs=1e-6)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(10 / 13.841459, abs=1e-6)


@pytest.mark.parametrize("successes, n", [(-1, 10), (11, 10), (1, 0), (0.5, 10)])
def test_wilson_rejects_bad_counts(successes, n):
    with pytest.raises(ValueError, match="must be"):
        wilson_interval(successes, n)


def test_seed_summary_matches_t_interval():
    s = seed_summary([0.6, 0.7, 0.8])
    assert s["mean"] == pytest.approx(0.7) and s["std"] == pytest.approx(0.1)
    half = 4.302653 * 0.1 / math.sqrt(3)  # t_{0.975, 2} = 4.302653
    assert s["ci95"] == pytest.approx([0.7 - half, 0.7 + half], abs=1e-5)
    one = seed_summary([0.5])
    assert one["std"] is None and one["ci95"] is None
    assert seed_summary([0.95, 1.0, 1.0])["ci95"][1] == 1.0  # clipped to a rate


def test_paired_seeds_matches_t_test_and_ignores_rounding_level_spread():
    r = paired_seeds([0.9, 0.8, 0.7], [0.8, 0.7, 0.7])  # differences 0.1, 0.1, 0: t = 2, 2 df
    assert r["mean"] == pytest.approx(1 / 15) and r["p_value"] == pytest.approx(0.1835, abs=1e-4)
    # Two seeds whose unseen rates (means over 24 views) differ by the same 10/480: float noise gives
    # the differences a spread of ~1e-16, which must not read as p ~ 1e-15 (a 2026-12-22 density row).
    a, b = [0.9291666666666666, 0.9333333333333332], [0.9083333333333335, 0.9125]
    assert np.std(np.subtract(a, b)) > 0
    r = paired_seeds(a, b)
    assert r["std"] == 0 and r["p_value"] == 1.0 and r["ci95"][0] == r["ci95"][1] == pytest.approx(10 / 480)
    # a real, small spread still gives a real test
    assert paired_seeds([0.93, 0.935], [0.91, 0.912])["p_value"] < 1


@pytest.mark.parametrize("rates", [[], [1.2], [float("nan")]])
def test_seed_summary_rejects_bad_input(rates):
    with pytest.raises(ValueError):
        seed_summary(rates)


def test_mcnemar_exact_binomial():
    # 6 discordant pairs, 5 favour a: p = 2 * P(X <= 1 | n=6, 1/2) = 2 * 7 / 64
    a = [1, 1, 1, 1, 1, 0, 1, 0]
    b = [0, 0, 0, 0, 0, 1, 1, 0]
    r = mcnemar(a, b)
    assert (r["a_only"], r["b_only"], r["both"], r["neither"]) == (5, 1, 1, 1)
    assert r["p_value"] == pytest.approx(14 / 64)
    assert mcnemar([1, 0], [1, 0])["p_value"] == 1.0
    with pytest.raises(ValueError, match="equally long"):
        mcnemar([1, 0], [1])


def test_paired_comparison_matches_by_view_and_seed():
    a = [{"azimuth_deg": az, "seed": s, "success": True} for az in (0.0, 5.0) for s in (1, 2)]
    b = [{"azimuth_deg": az, "seed": s, "success": az == 0.0} for az in (0.0, 5.0, 10.0) for s in (2, 1)]
    r = paired_comparison(a, b)
    assert r["n"] == 4 and r["a_only"] == 2 and r["b_only"] == 0
    assert paired_comparison(a, b, azimuths=[0.0])["a_only"] == 0
    with pytest.raises(ValueError, match="share no"):
        paired_comparison(a, [{"azimuth_deg": 90.0, "seed": 1, "success": True}])


def test_format_rate():
    assert format_rate(None) == "n/a"
    assert format_rate(0.5) == "50.0%"
    assert format_rate(0.5, ci=(0.4, 0.6)) == "50.0% [40.0, 60.0]"


def test_clustered_interval_is_wilson_for_independent_episodes_and_wider_for_clusters():
    y = [True] * 45 + [False] * 5
    flat = clustered_interval(y, range(50))
    assert flat["deff"] == 1.0 and np.allclose(flat["ci95"], wilson_interval(45, 50))
    # the same 50 outcomes as 5 placements x 10 views, one placement failing on every view
    clustered = clustered_interval(y, [i // 10 for i in range(50)])
    assert clustered["clusters"] == 5 and clustered["deff"] > 5
    assert clustered["ci95"][0] < flat["ci95"][0] - 0.1
    with pytest.raises(ValueError, match="50 and 3"):
        clustered_interval(y, [0, 1, 2])


def test_sign_flip_test_is_mcnemar_with_one_pair_per_cluster_and_weaker_with_clusters():
    rng = np.random.default_rng(3)
    a, b = rng.random(40) < 0.8, rng.random(40) < 0.5
    assert math.isclose(sign_flip_test(a, b, range(40))["p_value"], mcnemar(a, b)["p_value"])
    # 12 discordant pairs all favouring a: p = 2 / 2**12 unclustered, but from 2 placements only 2 / 2**2
    a, b = [True] * 12, [False] * 12
    assert math.isclose(sign_flip_test(a, b, range(12))["p_value"], 2 / 2**12)
    assert math.isclose(sign_flip_test(a, b, [i % 2 for i in range(12)])["p_value"], 0.5)
    # beyond 20 clusters: seeded random sign patterns, the same answer every call
    a, b = rng.random(300) < 0.9, rng.random(300) < 0.8
    first = sign_flip_test(a, b, range(300))["p_value"]
    assert first == sign_flip_test(a, b, range(300))["p_value"]
    assert abs(first - mcnemar(a, b)["p_value"]) < 0.01


def test_paired_comparison_reports_the_placement_clustered_p_value():
    a = [{"azimuth_deg": az, "seed": s, "success": True} for az in (0.0, 5.0, 10.0) for s in (1, 2)]
    b = [{"azimuth_deg": az, "seed": s, "success": s == 2} for az in (0.0, 5.0, 10.0) for s in (1, 2)]
    out = paired_comparison(a, b)
    assert (out["a_only"], out["placements"]) == (3, 2)
    assert math.isclose(out["p_value"], 0.25) and math.isclose(out["p_value_placements"], 1.0)
