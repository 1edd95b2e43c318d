"""experiments/compare.py: two evaluations paired by (view, placement), split by seen and unseen views."""

from __future__ import annotations

import json
import sys

import pytest

from camvla_suite.stats import mcnemar
from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "experiments"))
import compare  # noqa: E402


def results(outcomes: dict[tuple[float, int], bool], seen: set[float], task: str = "Lift", path: str = "x") -> dict:
    views = sorted({az for az, _ in outcomes})
    return {
        "_path": path,
        "env": {"task": task},
        "per_view": [{"azimuth_deg": az, "seen": az in seen} for az in views],
        "episodes": [{"azimuth_deg": az, "seed": s, "success": ok} for (az, s), ok in outcomes.items()],
    }


def test_pairs_by_view_and_placement_and_splits_by_a_s_training_views():
    keys = [(az, seed) for az in (0.0, 15.0, 30.0) for seed in range(10)]
    a = {k: True for k in keys}
    b = {k: k[1] >= 4 for k in keys}  # B fails placements 0-3 on every view
    b[(30.0, 9)] = True
    b[(99.0, 0)] = False  # a view only B ran: not paired
    c = compare.compare(results(a, {0.0}), results(b, {0.0, 15.0}))
    assert c["all"]["n"] == 30 and c["all"]["a_only"] == 12 and c["all"]["b_only"] == 0
    assert c["all"]["p_value"] == pytest.approx(mcnemar([True] * 12, [False] * 12)["p_value"])
    assert c["all"]["placements"] == 10  # the 4 failing placements are one cluster each over 3 views
    assert c["all"]["p_value_placements"] > c["all"]["p_value"]
    assert c["seen"]["n"] == 10 and c["unseen"]["n"] == 20
    assert c["seen_differs_deg"] == [15.0]
    lo, hi = c["all"]["ci95_b"]
    assert lo < 0.6 < hi and hi - lo > 0.3  # 20 placements' worth of evidence, not 30 episodes'
    assert "| unseen | 20 | 10 |" in compare.markdown(c)


def test_one_kind_of_view_reports_all_only():
    keys = {(az, s): s % 2 == 0 for az in (0.0, 15.0) for s in range(4)}
    c = compare.compare(results(keys, {0.0, 15.0}), results(keys, {0.0, 15.0}))
    assert "seen" not in c and "unseen" not in c
    assert c["all"]["p_value"] == 1.0 and c["all"]["a_only"] == c["all"]["b_only"] == 0


def test_bad_inputs_are_refused_by_name(tmp_path, capsys):
    a = results({(0.0, 1): True}, {0.0})
    with pytest.raises(ValueError, match="different tasks \\('Lift' and 'Door'\\)"):
        compare.compare(a, results({(0.0, 1): True}, {0.0}, task="Door"))
    with pytest.raises(ValueError, match="share no \\(azimuth, seed\\) episode"):
        compare.compare(a, results({(0.0, 2): True}, {0.0}))
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    (run / "eval" / "results.json").write_text(json.dumps({k: v for k, v in a.items() if k != "_path"}))
    assert compare.load_results(run)["_path"] == str(run / "eval" / "results.json")
    (tmp_path / "plain.json").write_text("{}")
    with pytest.raises(SystemExit):
        compare.main([str(run), str(tmp_path / "plain.json")])
    assert "plain.json is not an evaluation's results.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        compare.main([str(run), str(tmp_path / "missing")])
    assert "no evaluation results at" in capsys.readouterr().err
    out = tmp_path / "c.json"
    compare.main([str(run), str(run), "--json", str(out)])
    assert json.loads(out.read_text())["all"]["n"] == 1
