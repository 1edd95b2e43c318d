"""reports/ regeneration from tiny fake finished runs (no training, no rollouts)."""

import json
import sys
from pathlib import Path

from camvla_suite.views import ViewGrid
from evaluation import summarize

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import report  # noqa: E402


def fake_results(label: str, success_of, with_head: bool, grid=None, **config) -> dict:
    grid = grid or ViewGrid.test(train_interval_deg=45, step_deg=15)
    episodes = [
        {
            "view_index": i,
            "azimuth_deg": v.azimuth_deg,
            "seed": 1_000_000 + ep,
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
        "config": {"noise_deg": 0.0, "drift_amplitude_deg": 10.0, **config},
        "train_azimuths": [v.azimuth_deg for v in grid.seen],
        "episodes": episodes,
        **summarize(episodes, grid, [v.azimuth_deg for v in grid.seen]),
    }


def write(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def fake_ppo_runs(root: Path) -> None:
    """Two seeds of a camera-frame run (before 50%, after 75%) and one of a base-frame run."""
    for name, seeds, head in (("camera_residual", (0, 1), True), ("base_residual", (0,), False)):
        for seed in seeds:
            run = root / "Lift_Panda" / name / f"seed{seed}"
            after = 0.75 if seed == 0 else 1.0
            write(run / "eval_before" / "results.json", fake_results("before", lambda a: 0.5, with_head=head))
            write(run / "eval_after" / "results.json", fake_results("after", lambda a, s=after: s, with_head=head))
            write(
                run / "eval_start_check" / "rows.json",
                [{"split": split, "successes": 5, "episodes": 10, "success": 0.5} for split in SPLITS],
            )
            curve = ["timesteps,split,successes,episodes,success"]
            curve += [f"{t},{split},{k},10,{k / 10}" for t, k in ((0, 5), (512, 7), (1024, 8)) for split in SPLITS]
            (run / "eval_curve.csv").write_text("\n".join(curve) + "\n")
            (run / "train_log.csv").write_text(
                "timesteps,phase,ev_rollout,explained_variance,value_loss,policy_gradient_loss,approx_kl,"
                "clip_fraction,entropy_loss,std\n512,warmup,0.1,0.1,1.0,,,,,\n1024,ppo,0.7,0.7,0.5,0.0,0.01,0.1,-3,0.3\n"
            )
            write(run / "run.json", {"train_seconds": 600.0, "timesteps": 1024, "ppo_config": {}})
            if head:  # the training-view selection set: BC 50%, after 75% (10 of 20 -> 15 of 20 per seed)
                for who, rate in (("bc", 0.5), ("after", 0.75)):
                    write(run / "eval_select" / who / "results.json", fake_results(who, lambda a, r=rate: r, True))


SPLITS = ("train_views", "unseen_views")


def test_ppo_page_from_fake_runs(tmp_path):
    import report_ppo

    fake_ppo_runs(tmp_path / "ppo")
    page = report_ppo.page(tmp_path / "ppo", tmp_path)
    # 2 seeds: before 50/50 seen and unseen; after 75 and 100 (mean 87.5 +- 17.7); start = BC (5 of 10 each)
    row = next(line for line in page.splitlines() if line.startswith("| camera_residual |"))
    assert "| 2 | 50.0% +- 0.0 [50.0, 50.0] / 50.0% +- 0.0 [50.0, 50.0] |" in row
    assert "50.0% [29.9, 70.1] (BC: 10/20)" in row
    assert "87.5% +- 17.7" in row and "50.0% -> 12.5% (0.25x)" in row and "| 1,024 | 10 min |" in row
    assert "| 50.0% -> 75.0% [65.9, 82.3] (52 -> 78 of 104, 2 seeds) |" in row  # 2 seeds x 13 views x 4 placements
    base = next(line for line in page.splitlines() if line.startswith("| base_residual |"))
    assert "| 1 | 50.0% [" in base  # one seed: a Wilson interval over its episodes
    assert "- camera_residual: seen McNemar" in page and "t over seeds +37.5 points" in page
    # the frames' gains, over the seeds both have (seed 0: +25 points each)
    assert "| camera_residual | base_residual | 1,024 | seen | 1 | +25.0 | +25.0 | n/a | n/a |" in page
    for png in ("ppo_Lift_Panda_success.png", "ppo_Lift_Panda_diagnostics.png", "ppo_Lift_Panda_views.png"):
        assert (tmp_path / png).stat().st_size > 5000
    assert "![failures per view](ppo_Lift_Panda_views.png)" in page
    # per view (15 deg grid, training views every 45), pooled over the 2 seeds: before 2 + 2 of 8 fail;
    # after 1 (seed 0: 3 of 4) + 0 (seed 1)
    camera = report_ppo.load_runs(tmp_path / "ppo")["Lift_Panda"]["camera_residual"]
    azimuths, before, seen = report_ppo.view_failures(camera, "before")
    assert len(azimuths) == 13 and set(before) == {50.0} and len(seen) == 5 and seen < set(azimuths)
    assert set(report_ppo.view_failures(camera, "after")[1]) == {12.5}


def test_ppo_page_keeps_each_budget_of_an_extended_run_apart(tmp_path):
    """Seed 0 extended 512 -> 1,024 env steps keeps its 512-step test evaluation: one row per budget,
    never a row mixing seeds evaluated at different budgets."""
    import report_ppo

    fake_ppo_runs(tmp_path / "ppo")
    seed0 = tmp_path / "ppo" / "Lift_Panda" / "camera_residual" / "seed0"
    write(seed0 / "eval_after_512" / "results.json", fake_results("after", lambda a: 0.25, with_head=True))
    rows = {line.split(" | ")[0]: line for line in report_ppo.page(tmp_path / "ppo", tmp_path).splitlines()}
    early, final = rows["| camera_residual @ 512"], rows["| camera_residual @ 1,024"]
    assert "| 1 | 50.0% [" in early and "| 25.0% [" in early and "50.0% -> 75.0% (1.50x)" in early
    assert "| 2 | 50.0% +- 0.0" in final and "87.5% +- 17.7" in final and "| 512 | n/a |" in early
    assert "| base_residual |" in rows["| base_residual"]  # a run with one budget keeps its plain name


def test_report_from_fake_runs(tmp_path):
    bc, ppo = tmp_path / "bc", tmp_path / "ppo"
    write(
        bc / "Lift_Panda" / "baseline" / "eval" / "results.json",
        fake_results("baseline", lambda a: 1.0 if a % 45 == 0 else 0.5, with_head=False),
    )
    write(
        bc / "Lift_Panda" / "camvla" / "eval" / "results.json", fake_results("camvla", lambda a: 0.75, with_head=True)
    )
    fake_ppo_runs(ppo)
    index = report.write_report(bc, ppo, tmp_path / "reports", ppo_recipe_root=tmp_path / "ppo_recipe")
    page = index.read_text()
    # the BC table, baseline first, with the numbers of the fake runs
    # (4 episodes per view: 20/20 seen, 16/32 unseen; intervals clustered by placement: the unseen
    # views' 32 episodes come from 4 placements, 2 of which always succeed, so they count as 3, not 32)
    baseline_row = "| baseline | none | 100.0% [83.9, 100.0] | 50.0% [12.5, 87.5] | 50.0% |"
    assert page.index(baseline_row) < page.index("| camvla | predicted | 75.0% [")
    # Table 5: the baseline drops by half inside every interval, CamVLA not at all
    assert "| run | mean drop | [-90, -45] | [-45, +0] | [+0, +45] | [+45, +90] |" in page
    assert "| baseline | **50.0%** | 50.0% | 50.0% | 50.0% | 50.0% |" in page
    assert "| camvla | **0.0%** | 0.0% | 0.0% | 0.0% | 0.0% |" in page
    assert "- [Residual PPO on the BC policies, camera vs base frame](ppo.md)" in page
    # no ablation has run: each page says so, with the command that runs it
    assert "- [Training-view density (paper Table 4; Table 5 per interval)](density.md) (not run yet)" in page
    assert "`python experiments/bc.py -m ablation=density`" in (tmp_path / "reports" / "density.md").read_text()
    for png in (
        "bc_Lift_Panda_success_vs_azimuth.png",
        "bc_Lift_Panda_hand_eye_error.png",
    ):
        assert f"]({png})" in page
        assert (tmp_path / "reports" / png).stat().st_size > 5000
    ppo_page = (tmp_path / "reports" / "ppo.md").read_text()
    for png in ("ppo_Lift_Panda_success.png", "ppo_Lift_Panda_diagnostics.png"):
        assert f"]({png})" in ppo_page
        assert (tmp_path / "reports" / png).stat().st_size > 5000


def test_ablation_pages_from_fake_runs(tmp_path):
    bc, ab = tmp_path / "bc", tmp_path / "ablations"
    lift = bc / "Lift_Panda"
    for name, success, head in (
        ("baseline", 0.5, False),
        ("camvla", 0.75, True),
        ("camvla_dagger", 1.0, True),
        ("camvla-train30", 0.5, True),
        ("camvla-rotonly", 0.25, True),
        ("camvla-fused", 0.75, True),
        ("camvla-fused-detach", 0.5, True),
    ):
        write(lift / name / "eval" / "results.json", fake_results(name, lambda a, s=success: s, with_head=head))
    hour = {"stages_s": {"train_s": 3600.0}, "train": {"seconds_total": 1.0}}
    hour["config"] = {"name": "camvla-rotonly", "policy": {"geo_rotation_only": True}}
    write(lift / "camvla-rotonly" / "run.json", hour)  # the pose page says what its runs took
    for seed, success in ((0, 0.25), (1, 0.75)):  # a seeds=[0,1] run
        res = fake_results("baseline-train30", lambda a, s=success: s, with_head=False)
        write(lift / "baseline-train30" / f"seed{seed}" / "eval" / "results.json", res)
    stages = {"data_s": 60.0, "train_s": 1800.0, "eval_s": 300.0}  # seed 1's wall time: 36 min
    write(lift / "baseline-train30" / "seed1" / "run.json", {"name": "baseline-train30/seed1", "stages_s": stages})
    # seed 0 was trained since resumed trainings record their earlier sessions (seconds_total): 24 min
    whole = {"config": {"name": "baseline-train30"}, "stages_s": {"train_s": 1440.0}, "train": {"seconds_total": 1.0}}
    write(lift / "baseline-train30" / "seed0" / "run.json", whole)
    for name, success in (("baseline", 0.25), ("camvla", 0.5)):
        write(
            bc / "Stack_Panda" / name / "eval" / "results.json",
            fake_results(name, lambda a, s=success: s, name != "baseline"),
        )
    write(lift / "state-custom_views" / "eval" / "results.json", fake_results("state", lambda a: 1.0, False))
    # a task with only its state bound so far (3 seeds): Table 1 lists it, the index has no table for it
    for seed in range(3):
        res = fake_results("state", lambda a: 0.75, False)
        write(bc / "Door_Panda" / "state-custom_views" / f"seed{seed}" / "eval" / "results.json", res)
    recipe = {"data": {"n_demos": 300, "noise": 0.0}, "train": {"steps": 50000}, "name": "state-custom_views"}
    recipe["policy"] = {"hidden": [512, 512], "head_hidden": [512], "object_rotation": "matrix"}
    write(bc / "Door_Panda" / "state-custom_views" / "seed0" / "run.json", {"config": recipe})
    multi = bc / "Lift+Stack_Panda" / "camvla"  # one multi-task policy, evaluated per task
    for task, success in (("Lift", 0.5), ("Stack", 0.25)):
        write(multi / "seed0" / "eval" / task / "results.json", fake_results("camvla", lambda a, s=success: s, True))
    train45 = ViewGrid.train(45)
    for noise, success in ((0, 1.0), (10, 0.75), (20, 0.25)):
        name = f"camvla_dagger-noise{noise}-train45"
        res = fake_results(name, lambda a, s=success: s, True, grid=train45, noise_deg=float(noise))
        write(ab / "noise" / "Lift_Panda" / name / "eval" / "results.json", res)
    drift = fake_results("camvla-drift", lambda a: 0.25, True)
    write(ab / "drift" / "Lift_Panda" / "camvla-drift" / "eval" / "results.json", drift)
    off = fake_results("camvla-train15_el25", lambda a: 0.5, True, grid=train45)
    write(ab / "off_orbit" / "Lift_Panda" / "camvla-train15_el25" / "eval" / "results.json", off)

    out = tmp_path / "reports"
    index = report.write_report(bc, tmp_path / "ppo", out, ab, ppo_recipe_root=tmp_path / "ppo_recipe").read_text()
    pages = {p.name: p.read_text() for p in out.glob("*.md") if p.name != "README.md"}
    assert "(not run yet)" not in index
    assert set(pages) == {
        "variants.md",
        "density.md",
        "multitask.md",
        "noise.md",
        "pose_features.md",
        "drift.md",
        "off_orbit.md",
    }
    for name in pages:
        assert f"]({name})" in index
    # the main BC table leaves the ablation runs to their pages
    assert "| camvla-train30 |" not in index and "| camvla_dagger | ground_truth |" not in index.replace(
        "predicted", ""
    )
    assert (
        "| camvla_dagger | base | camera | predicted | 100.0% [83.9, 100.0] | 100.0% [89.3, 100.0] |"
        in pages["variants.md"]
    )
    assert "Not run yet: camvla_star, camvla_ddagger." in pages["variants.md"]
    density = pages["density.md"]
    # one seed: the run's own interval, Wilson at the effective n of its placements (the fake grid's
    # views share 4 placements and fail on the same ones: n_eff = 4), not Wilson over the pooled 20
    assert "| 30 deg | camvla | 1 | 50.0% [12.5, 87.5] (10/20) | 50.0% [12.5, 87.5] (16/32) |" in density
    assert "| 30 deg | baseline | 2 | 50.0% +- 35.4 [0.0, 100.0] | 50.0% +- 35.4 [0.0, 100.0] |" in density
    # the paired tests: CamVLA vs baseline at 30 deg, seed 0 vs seed 0 (50% vs 25%: 5 vs 0 discordant
    # of 20 seen episodes), and 15 vs 30 deg on the views neither trained on
    assert "| camvla-train30 | baseline-train30 | seen | 20 | 5 | 0 | 50.0% | 25.0% | 0.062 | 1 |" in density
    assert "| baseline | baseline-train30 | unseen |" in density
    assert "Compute: 2 runs (" in density and "1.0 h of wall time" in density
    assert "; 4 runs without a record)" in density
    assert "A lower bound: 1 of these trained before a resumed training recorded its earlier sessions" in density
    assert (
        "Not run yet: camvla_dagger-train30, baseline-train45, camvla-train45, camvla_dagger-train45."
        in pages["density.md"]
    )
    tasks = pages["multitask.md"]
    # state bound, baseline seen / unseen, CamVLA seen / unseen, multi-task baseline / CamVLA unseen
    lift_row = "| Lift | 1 / 1 / 1 | 100.0% [83.9, 100.0] (20/20) | 50.0% [12.5, 87.5] (10/20) | "
    lift_row += "50.0% [12.5, 87.5] (16/32) |"
    assert lift_row in tasks
    assert "| 75.0% [25.6, 96.3] (24/32) | n/a | 50.0% [12.5, 87.5] (16/32) | met / met |" in tasks
    assert "| Door | 3 / 0 / 0 | 75.0% +- 0.0 [75.0, 75.0] | n/a |" in tasks and "Door_Panda" not in index
    # each state bound's recipe, read from its run.json (the Lift run has none)
    recipes = "Lift: recipe not recorded; Door: 300 demos, 50,000 steps, 512x512 / 512, object rotation matrix."
    assert recipes in tasks
    assert "| Stack | 0 / 1 / 1 | n/a |" in tasks and "| n/a / **not met** (50%) |" in tasks  # CamVLA 50% < 70%
    # like for like: each pair over the tasks both have run (the multi-task CamVLA's Lift run has no
    # multi-task baseline beside it, so it enters no mean)
    mean_row = "| **mean over the tasks both ran** (single-task: Lift, Stack; multi-task: none) |  |  |  | 37.5% "
    assert mean_row + "|  | 62.5% | n/a | n/a |  |" in tasks
    assert "| Lift: camvla-multitask | Lift: camvla | unseen | 32 | 0 | 8 |" in tasks
    assert "Not run yet: Lift/baseline-multitask, " in tasks
    # noise: one row per level; the baseline's level on the same episodes (5 views x 4 seeds)
    assert "| 10 | 75.0% [53.1, 88.8] |\n" in pages["noise.md"]  # 20 rollouts per level, Wilson
    assert "baseline 50.0% [29.9, 70.1], camvla 75.0% [53.1, 88.8]" in pages["noise.md"]
    head = pages["pose_features.md"]
    assert "| camvla-rotonly | rotation only | encoder | no | 1 | 25.0% [3.7, 74.4] (5/20) |" in head
    assert "| camvla-rotonly | camvla | seen | 20 | 0 | 10 |" in head  # 25% vs 75%, paired
    assert "Compute: 1 run (" in head and "1.0 h of wall time" in head and "A lower bound" not in head
    assert "| camvla-fused-detach | camvla-fused | seen | 20 | 0 | 5 |" in head  # detach within fused features
    assert "| camvla | 75.0% | 75.0% | 25.0% | 25.0% |" in pages["drift.md"]
    assert "| camvla | 75.0% | 50.0% (3.0 deg) | n/a |" in pages["off_orbit.md"]
    for png in out.glob("*.png"):
        assert png.stat().st_size > 5000, png
    assert {p.name for p in out.glob("*.png")} >= {
        "variants_Lift_Panda.png",
        "density_Lift_Panda.png",
        "multitask.png",
        "noise_Lift_Panda.png",
        "pose_features_Lift_Panda.png",
        "drift_Lift_Panda.png",
        "off_orbit_Lift_Panda.png",
    }


def test_a_run_is_named_by_its_run_json_not_its_folder(tmp_path):
    """A density run in a folder called anything is found as baseline-train30 (and an explicit name= wins)."""
    from policies import PolicyConfig

    def run_json(name=None, train_views="train30"):
        return {
            "name": "whatever",
            "config": {
                "name": name,
                "policy": PolicyConfig.baseline().to_dict(),
                "data": {"train_views": train_views},
                "eval": {"hand_eye": "policy", "noise_deg": 0.0, "drift": False, "views": None},
            },
        }

    bc = tmp_path / "bc" / "Lift_Panda"
    for folder, info in (("copied_by_hand", run_json()), ("x", run_json(name="my_label", train_views="train15"))):
        write(bc / folder / "run.json", info)
        write(bc / folder / "eval" / "results.json", fake_results("baseline", lambda a: 1.0, with_head=False))
    assert sorted(r["_run"] for r in report.load_bc(tmp_path / "bc")["Lift_Panda"]) == ["baseline-train30", "my_label"]


def test_ppo_page_tables_the_replayed_failure_modes(tmp_path):
    import report_ppo

    fake_ppo_runs(tmp_path / "ppo")
    seed0 = tmp_path / "ppo" / "Lift_Panda" / "camera_residual" / "seed0"

    def episode(az, cls, depth, recorded=None):
        success = cls == "success"
        grasp = {"depth_cm": depth, "lateral_cm": 1.0, "dist_cm": 2.0} if depth is not None else None
        recorded = success if recorded is None else recorded
        return {"azimuth_deg": az, "class": cls, "success": success, "recorded_success": recorded, "grasp": grasp}

    episodes = [episode(90, "never_reached", -3.0), episode(-75, "missed", -2.0), episode(0, "slipped", None)]
    episodes += [episode(85, "success", -1.0), episode(30, "never_reached", -4.0, recorded=True)]
    write(seed0 / "eval_before" / "failure_modes.json", {"episodes": episodes})
    page = report_ppo.page(tmp_path / "ppo", tmp_path)
    assert "### Failure modes" in page
    row = next(line for line in page.splitlines() if line.startswith("| camera_residual seed0 | eval_before |"))
    # 5 replayed, one ended otherwise than recorded; 2 never reached, 1 missed, 1 slipped; 2 of 4 failures at the sides
    # grasp depth of the failures: az <= -65 (one, -2.0), middle (30 deg: -4.0; 0 deg: no grasp), az >= 65 (-3.0)
    assert (
        "| 5 (1 ended otherwise than recorded) | 1 | 2 | 1 | 1 | 2 / 4 | -2.0 (1) | -4.0 (1) | -3.0 (1) | -1.0 (1) |"
        in row
    )


def test_ppo_page_tables_the_recipe_experiments_on_held_out_training_views(tmp_path):
    """Runs with test=false (PPO on train90's 3 views, checked on train45's 5): BC -> after on the 2
    views PPO skipped and on the 3 it trained on, and the two recipes against each other."""
    import report_ppo

    from evaluation import EvalConfig

    grid = EvalConfig(views=[-90.0, -45.0, 0.0, 45.0, 90.0], seen_azimuths=[-90.0, 0.0, 90.0]).grid()
    for name, held_out in (("heldout_residual", 0.75), ("heldout_residual_noimage", 1.0)):
        run = tmp_path / "recipe" / "Lift_Panda" / name / "seed2"
        write(run / "eval_select" / "bc" / "results.json", fake_results("bc", lambda a: 0.5, True, grid=grid))
        after = fake_results("after", lambda a, h=held_out: 1.0 if a in (-90, 0, 90) else h, True, grid=grid)
        write(run / "eval_select" / "after" / "results.json", after)
        (run / "eval_curve.csv").write_text("timesteps,split,successes,episodes,success\n0,train_views,5,10,0.5\n")
        write(run / "run.json", {"train_seconds": 1200.0, "timesteps": 1024, "ppo_config": {}})
    page = report_ppo.page(tmp_path / "ppo", tmp_path, tmp_path / "recipe")
    assert "## Recipe experiments, Lift_Panda" in page
    row = next(line for line in page.splitlines() if line.startswith("| heldout_residual | 2 |"))
    assert "| 4/8 -> 75.0% [" in row and "failures 0.50x; p = 0.5 |" in row  # held out: 4 -> 6 of 8
    assert "| 6/12 -> 100.0% [" in row and "failures 0.00x" in row and "| 20 min |" in row  # trained on
    assert "heldout_residual 6/8 vs heldout_residual_noimage 8/8, 0 vs 2 discordant, McNemar p = 0.5" in page


def test_rate_interval_is_the_cells_interval_one_seed_the_runs_own_several_the_t_interval():
    import report_competence as competence

    from camvla_suite.stats import seed_summary, wilson_interval

    one = fake_results("camvla", lambda az: 0.75, True)  # 4 episodes per view, 3 of them successes
    wins, n = competence._pooled_wins(one, "success_seen")
    assert (wins, n) == (3 * n // 4, n) and n > 0
    one["summary"].pop("success_seen_ci95", None)  # a run without its own interval: plain Wilson
    assert competence.rate_interval([one], "success_seen") == (wins / n, *wilson_interval(wins, n))
    # the run's placement-clustered interval (wider than Wilson over the pooled episodes) wins
    one["summary"]["success_seen_ci95"] = [0.5, 0.9]
    assert competence.rate_interval([one], "success_seen") == (wins / n, 0.5, 0.9)
    assert competence.rate_cell([one], "success_seen") == f"75.0% [50.0, 90.0] ({wins}/{n})"
    seeds = [{"summary": {"success_seen": v}} for v in (0.6, 0.8, 0.9)]
    s = seed_summary([0.6, 0.8, 0.9])
    assert competence.rate_interval(seeds, "success_seen") == (s["mean"], *s["ci95"])
    assert competence.rate_interval([{"summary": {"success_seen": None}}], "success_seen") is None
    assert competence.rate_interval([], "success_seen") is None
