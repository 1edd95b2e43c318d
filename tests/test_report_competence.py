"""The competence page: seeds runs (finished or still under way), several roots, paired tests."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import report_competence  # noqa: E402

VIEWS = [(0.0, True), (5.0, False)]


def _run(folder: Path, variant: str, wins: dict[float, list[bool]], seed: int = 0, drop: float | None = None) -> None:
    """A finished bc.py run: run.json and eval/results.json with per-episode outcomes."""
    episodes = [
        {"azimuth_deg": az, "seed": 1_000_000 + j, "success": ok}
        for az, outcomes in wins.items()
        for j, ok in enumerate(outcomes)
    ]
    per_view = [{"azimuth_deg": az, "seen": seen, "episodes": len(wins[az])} for az, seen in VIEWS]
    rate = {seen: sum(wins[az]) / len(wins[az]) for az, seen in VIEWS}
    summary = {"success_seen": rate[True], "success_unseen": rate[False], "success_all": None, "views": 2}
    summary["rot_err_deg"] = 2.0 if variant == "camvla" else None
    summary["relative_drop_mean"] = drop
    (folder / "eval").mkdir(parents=True)
    (folder / "eval" / "results.json").write_text(
        json.dumps({"summary": summary, "per_view": per_view, "episodes": episodes})
    )
    config = {"data": {"train_views": "train15", "n_demos": 100}, "train": {"steps": 12000, "ema": 0.0}, "seed": seed}
    policy = {"variant": variant, "observation": "image", "keypoint_temperature": 0.1, "learn_temperature": True}
    (folder / "run.json").write_text(
        json.dumps({"config": config, "policy": policy, "train": {"selected_step": 12000}})
    )


@pytest.fixture
def roots(tmp_path):
    main, exp = tmp_path / "competence" / "Lift_Panda", tmp_path / "exp" / "Lift_Panda"
    # seed 0: camvla wins 4/4 seen, baseline 2/4; seed 1: both 3/4 on the same placements
    _run(main / "camvla" / "seed0", "camvla", {0.0: [True] * 4, 5.0: [True, True, False, True]})
    _run(main / "baseline" / "seed0", "baseline", {0.0: [True, False, True, False], 5.0: [True] * 4})
    _run(main / "camvla" / "seed1", "camvla", {0.0: [True, True, True, False], 5.0: [True] * 4}, seed=1)
    _run(main / "baseline" / "seed1", "baseline", {0.0: [True, True, True, False], 5.0: [False] * 4}, seed=1)
    (main / "baseline" / "seed2" / "train").mkdir(parents=True)  # seed 2 still training: not counted
    _run(exp / "e1", "camvla", {0.0: [False] * 4, 5.0: [False] * 4})
    return [main.parent, exp.parent]


def test_seeds_under_way_are_aggregated_over_their_finished_seeds(roots):
    rows = {row["name"]: row for row in report_competence.load_rows(roots[0])}
    assert sorted(rows) == ["baseline", "camvla"]
    assert [d.name for d in rows["baseline"]["dirs"]] == ["seed0", "seed1"]


def test_page_has_a_table_per_root_and_the_paired_test(roots):
    text = report_competence.page(roots, [("camvla", "baseline")])
    assert f"## Runs in `{roots[0]}`" in text and f"## Runs in `{roots[1]}`" in text
    camvla = next(line for line in text.splitlines() if line.startswith("| camvla |"))
    # seen: seeds 1.0 and 0.75 -> mean 87.5% +- 17.7 (std of the two seeds)
    assert "| 2 |" in camvla and "87.5%" in camvla
    # seen episodes pair seed k with seed k: camvla-only wins 2 (seed 0, placements 1 and 3), baseline-only 0
    seen = next(line for line in text.splitlines() if line.startswith("| camvla | baseline | seen |"))
    assert seen.split("|")[4:7] == [" 8 ", " 2 ", " 0 "]
    cells = [c.strip() for c in seen.strip().strip("|").split("|")]
    assert cells[8] == "0.5"  # exact McNemar: 2 vs 0 discordant, p = 2 * 0.5^2
    # by placement: the two discordant pairs are two (seed, placement) clusters: the same 2 * 0.5^2 here
    assert cells[9] == "0.5"
    # over seeds: differences +50 and 0 points -> mean +25, t = 1 on 1 dof, p = 0.5
    assert cells[10:] == ["2", "+25.0 [-292.7, +342.7]", "0.5"]


def test_page_without_runs_is_none(tmp_path):
    assert report_competence.page([tmp_path / "nothing"]) is None


def test_other_tasks_runs_of_the_same_name_stay_off_the_page(roots):
    """outputs/competence holds every task of the tasks table, and their run names repeat: Stack's
    camvla (all failures here) must not stand in for Lift's in the rows, Table 6 or the pairs."""
    stack = roots[0] / "Stack_Panda"
    for seed in (0, 1):
        for variant in ("camvla", "baseline"):
            _run(stack / variant / f"seed{seed}", variant, {0.0: [False] * 4, 5.0: [False] * 4}, seed=seed)
    text = report_competence.page(roots, [("camvla", "baseline")])
    assert text == report_competence.page(roots, [("camvla", "baseline")], task="Lift_Panda")
    camvla = next(line for line in text.splitlines() if line.startswith("| camvla |"))
    assert "87.5%" in camvla and "0.0%" not in camvla
    seen = next(line for line in text.splitlines() if line.startswith("| camvla | baseline | seen |"))
    assert seen.split("|")[4:7] == [" 8 ", " 2 ", " 0 "]
    assert "87.5%" not in report_competence.page(roots, [("camvla", "baseline")], task="Stack_Panda")


def test_a_relative_drop_over_seeds_may_be_negative_and_its_interval_is_not_clipped(tmp_path):
    """The unseen views may do better than their neighbours (a negative drop): the mean +- std and the
    t-interval of two seeds' drops, -2% and +10%, are printed as they are."""
    lift = tmp_path / "competence" / "Lift_Panda"
    outcomes = {0.0: [True] * 4, 5.0: [True] * 4}
    _run(lift / "camvla" / "seed0", "camvla", outcomes, drop=-0.02)
    _run(lift / "camvla" / "seed1", "camvla", outcomes, seed=1, drop=0.10)
    _run(lift / "baseline" / "seed0", "baseline", outcomes, drop=0.0)
    table = report_competence.variants_table(report_competence.load_rows(lift.parent))
    line = next(line for line in table.splitlines() if line.startswith("| camvla |"))
    # mean 4.0%, std 8.5 points, t(1 dof) half-width 12.706 * 8.485 / sqrt(2) = 76.2 points
    assert "4.0% +- 8.5 [-72.2, 80.2]" in line
    with pytest.raises(ValueError, match="rates must be in"):
        report_competence.over_seeds([-0.02, 0.10])  # a success rate below 0 is still bad input
