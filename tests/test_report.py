"""reports/ regeneration from tiny fake finished runs (no training, no rollouts)."""

import json
import sys
from pathlib import Path

from camvla_suite.evaluation import summarize
from camvla_suite.views import ViewGrid

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import report  # noqa: E402


def fake_results(label: str, success_of, with_head: bool) -> dict:
    grid = ViewGrid.test(train_interval_deg=45, step_deg=15)
    episodes = [
        {
            "view_index": i,
            "success": ep < round(4 * success_of(v.azimuth_deg)),
            "length": 50,
            "rot_err_deg": 3.0 if with_head else None,
            "trans_err_cm": 2.0 if with_head else None,
        }
        for i, v in enumerate(grid)
        for ep in range(4)
    ]
    action_frame = "camera" if with_head else "base"
    return {
        "policy": {
            "label": label,
            "hand_eye_at_execution": "predicted" if with_head else "none",
            "action_frame": action_frame,
        },
        "env": {"task": "Lift"},
        "train_azimuths": [v.azimuth_deg for v in grid.seen],
        **summarize(episodes, grid, [v.azimuth_deg for v in grid.seen]),
    }


def write(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def test_report_from_fake_runs(tmp_path):
    bc, ppo = tmp_path / "bc", tmp_path / "ppo"
    write(
        bc / "Lift_Panda" / "baseline" / "eval" / "results.json",
        fake_results("baseline", lambda a: 1.0 if a % 45 == 0 else 0.5, with_head=False),
    )
    write(
        bc / "Lift_Panda" / "camvla" / "eval" / "results.json", fake_results("camvla", lambda a: 0.75, with_head=True)
    )
    run = ppo / "Lift_Panda" / "camera_bc"
    write(run / "eval_before" / "results.json", fake_results("camera before", lambda a: 0.5, with_head=True))
    write(run / "eval_after" / "results.json", fake_results("camera after", lambda a: 0.75, with_head=True))
    (run / "learning_curve.csv").write_text(
        "timesteps,ep_return_mean,ep_length_mean,success_rate,episodes\n512,10.0,80,0.5,6\n1024,12.0,70,0.75,12\n"
    )
    index = report.write_report(bc, ppo, tmp_path / "reports")
    page = index.read_text()
    # the BC table, baseline first, with the numbers of the fake runs
    assert page.index("| baseline | none | 100.0% | 50.0% | 50.0% |") < page.index("| camvla | predicted | 75.0% |")
    # Table 5: the baseline drops by half inside every interval, CamVLA not at all
    assert "| [-90, -45] | 100.0 | 50.0 | 50.0 | 75.0 | 75.0 | 0.0 |" in page
    assert "| camera_bc | camera | 50.0% | 50.0% | 75.0% | 75.0% | 1024 |" in page
    for png in (
        "bc_Lift_Panda_success_vs_azimuth.png",
        "bc_Lift_Panda_hand_eye_error.png",
        "ppo_Lift_Panda_learning_curves.png",
    ):
        assert f"]({png})" in page
        assert (tmp_path / "reports" / png).stat().st_size > 5000
