"""The PPO fine-tuning page: before / start / after with intervals, curves over seeds, diagnostics.

Reads the runs of ``experiments/ppo_finetune.py`` (``<root>/<task>_<robot>/<name>/seed<k>/``) and
writes ``ppo.md`` with

- the before / start / after table: BC on the test grid as trained (``eval_before``), the starting
  point on the curve episodes next to BC on the same episodes (``eval_start_check``: they must agree),
  the fine-tuned policy on the test grid (``eval_after``); mean +- std over seeds [95% t-interval];
  the failure rate's change; the paired tests (after vs before on identical test episodes: McNemar
  pooled over seeds and a paired t over seeds);
- ``ppo_<group>_success.png``: deterministic success vs env steps on training views and on unseen
  views, mean over seeds with a 95% band (t over seeds; Wilson for one seed), every run on one figure;
- ``ppo_<group>_views.png``: the test grid's failure rate per azimuth before and after PPO, pooled over
  seeds, one panel per run: where fine-tuning removes failures and where it adds them;
- ``ppo_<group>_diagnostics.png``: the critic's explained variance (on each fresh rollout, before it
  is fitted), the approximate KL and the clip fraction per update.

- recipe experiments (``--recipe``, runs with ``test=false``): BC -> fine-tuned on the training views
  PPO skipped and on those it trained on, and the recipes against each other on the same episodes.

Usage:
    python experiments/report_ppo.py --ppo outputs/ppo --recipe outputs/ppo_recipe --out reports
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter

sys.path.insert(0, str(Path(__file__).parent))
import report_ablations as ablations  # noqa: E402

from camvla_suite.stats import (  # noqa: E402
    format_rate,
    format_seeds,
    matched_episodes,
    mcnemar,
    mean_difference,
    paired_seeds,
    seed_summary,
    sign_flip_test,
    wilson_interval,
)
from evaluation import load_results  # noqa: E402

SPLITS = ("train_views", "unseen_views")
#: where ``ppo_finetune.py ... test=false out_root=outputs/ppo_recipe`` keeps the recipe experiments
RECIPE_ROOT = Path("outputs/ppo_recipe")
#: runs whose gains (after - before on the test grid) are compared, seed k against seed k: the two
#: action frames (uniform view draw, and the hard-view curriculum), the residual read in the base frame
#: against the camera frame's own, and the curriculum against the uniform draw in each frame
GAIN_PAIRS = (
    ("camera_residual", "base_residual"),
    ("camera_residual_hardviews", "base_residual_hardviews"),
    ("camera_baseresidual", "camera_residual"),
    ("camera_residual_hardviews", "camera_residual"),
    ("base_residual_hardviews", "base_residual"),
)


def _csv(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _json(path: Path):
    if not path.is_file():
        return None
    return load_results(path) if path.name == "results.json" else json.loads(path.read_text())


def load_runs(root: Path) -> dict[str, dict[str, list[dict]]]:
    """``{group (task_robot): {run name: [seed entries, by seed]}}``; a seed entry holds its curves
    and evaluations (None where a stage has not run yet)."""
    groups: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for seed_dir in sorted(root.glob("*/*/seed*")):
        if not (seed_dir / "eval_curve.csv").is_file():
            continue
        run = _json(seed_dir / "run.json") or {}
        entry = {
            "dir": seed_dir,
            "seed": int(seed_dir.name.removeprefix("seed")),
            "before": _json(seed_dir / "eval_before" / "results.json"),
            "after": _json(seed_dir / "eval_after" / "results.json"),
            # a run extended to a larger budget keeps its earlier test evaluations: eval_after_<steps>/
            "budgets": {
                int(p.parent.name.removeprefix("eval_after_")): _json(p)
                for p in seed_dir.glob("eval_after_*/results.json")
            },
            # the training-view selection set (eval_select/): BC, and the fine-tuned policy per budget
            "select_bc": _json(seed_dir / "eval_select" / "bc" / "results.json"),
            "select_after": _json(seed_dir / "eval_select" / "after" / "results.json"),
            "select_budgets": {
                int(p.parent.parent.name.removeprefix("eval_select_")): _json(p)
                for p in seed_dir.glob("eval_select_*/after/results.json")
            },
            # the test grid again, every episode its own placement (eval_test_iid/): BC and fine-tuned
            "iid_bc": _json(seed_dir / "eval_test_iid" / "bc" / "results.json"),
            "iid_after": _json(seed_dir / "eval_test_iid" / "after" / "results.json"),
            "start_check": _json(seed_dir / "eval_start_check" / "rows.json"),
            # experiments/failure_modes.py replays, beside the evaluation they replay
            "failure_modes": {p.parent.name: _json(p) for p in sorted(seed_dir.glob("eval_*/failure_modes.json"))},
            "curve": _csv(seed_dir / "eval_curve.csv"),
            "train_log": _csv(seed_dir / "train_log.csv"),
            "seconds": run.get("train_seconds"),
            "timesteps": run.get("timesteps"),
            "config": run.get("ppo_config", {}),
        }
        groups[seed_dir.parent.parent.name][seed_dir.parent.name].append(entry)
    for runs in groups.values():
        for entries in runs.values():
            entries.sort(key=lambda e: e["seed"])
    return {g: dict(r) for g, r in groups.items()}


def _curve_at(entry: dict, step: int) -> dict[str, tuple[int, int]]:
    return {
        r["split"]: (int(r["successes"]), int(r["episodes"])) for r in entry["curve"] if int(r["timesteps"]) == step
    }


def _seeds_cell(entries: list[dict], stage: str, key: str) -> str:
    """Mean +- std over seeds [t-interval], or one seed's rate with its (placement-clustered) interval."""
    summaries = [e[stage]["summary"] for e in entries if e.get(stage) is not None]
    if not summaries:
        return "n/a"
    if len(summaries) > 1:
        return format_seeds(seed_summary([s[key] for s in summaries]))
    return format_rate(summaries[0][key], ci=summaries[0][f"{key}_ci95"])


def _start_cell(entries: list[dict], split: str) -> str:
    """The step-0 rollouts (the starting point) and BC itself on the same episodes, pooled over seeds."""
    k0 = n0 = kb = nb = 0
    for e in entries:
        start = _curve_at(e, 0).get(split)
        bc = {r["split"]: (r["successes"], r["episodes"]) for r in (e["start_check"] or [])}.get(split)
        if start is None or bc is None:
            continue
        k0, n0, kb, nb = k0 + start[0], n0 + start[1], kb + bc[0], nb + bc[1]
    if not n0:
        return "n/a"
    return f"{format_rate(k0 / n0, n0)} (BC: {k0 if (k0, n0) == (kb, nb) else kb}/{nb})"


def _select_cell(entries: list[dict]) -> str:
    """BC -> fine-tuned on the training-view selection set, episodes pooled over the seeds that have both."""
    have = [e for e in entries if e.get("select_bc") and e.get("select_after")]
    if not have:
        return "n/a"
    counts = []
    for stage in ("select_bc", "select_after"):
        episodes = [ep for e in have for ep in e[stage]["episodes"]]
        counts.append((sum(bool(ep["success"]) for ep in episodes), len(episodes)))
    (kb, n), (ka, _) = counts
    seeds = f"{len(have)} seed{'s' * (len(have) != 1)}"
    return f"{100 * kb / n:.1f}% -> {format_rate(ka / n, n)} ({kb} -> {ka} of {n}, {seeds})"


def _failure_change(entries: list[dict], key: str, before: str = "before", after: str = "after") -> str:
    done = [e for e in entries if e.get(before) and e.get(after)]
    if not done:
        return "n/a"
    was = np.mean([1 - e[before]["summary"][key] for e in done])
    now = np.mean([1 - e[after]["summary"][key] for e in done])
    return f"{100 * was:.1f}% -> {100 * now:.1f}% ({now / was:.2f}x)" if was > 0 else "no failures"


def _tests(entries: list[dict], seen: bool, before: str = "before", after: str = "after") -> str:
    """McNemar on the episodes pooled over seeds, the same test clustered by (seed, placement) (the
    test grid shares its placements across views), and the paired t over seeds."""
    done = [e for e in entries if e.get(before) and e.get(after)]
    if not done:
        return "n/a"
    a, b, clusters = [], [], []
    for e in done:
        views = [v["azimuth_deg"] for v in e[after]["per_view"] if v["seen"] == seen]
        keys, ea, eb = matched_episodes(e[after]["episodes"], e[before]["episodes"], views)
        a, b, clusters = a + ea, b + eb, clusters + [(e["seed"], k[1]) for k in keys]
    pair = mcnemar(a, b)
    text = f"McNemar {pair['a_only']} vs {pair['b_only']} discordant, p = {pair['p_value']:.2g}"
    text += f"; by placement p = {sign_flip_test(a, b, clusters)['p_value']:.2g}"
    if len(done) >= 2:
        key = "success_seen" if seen else "success_unseen"
        t = paired_seeds([e[after]["summary"][key] for e in done], [e[before]["summary"][key] for e in done])
        lo, hi = (100 * x for x in t["ci95"])
        text += f"; t over seeds {100 * t['mean']:+.1f} points [{lo:+.1f}, {hi:+.1f}], p = {t['p_value']:.2g}"
    return text


def _minutes_cell(minutes: list[float]) -> str:
    """Mean wall time per seed, with the range when seeds differ (cores shared by other jobs)."""
    if not minutes:
        return "n/a"
    if max(minutes) - min(minutes) < 1:
        return f"{np.mean(minutes):.0f} min"
    return f"{np.mean(minutes):.0f} min ({min(minutes):.0f}-{max(minutes):.0f})"


def _steps_axis(ax) -> None:
    """Env steps in thousands: 200,704 reads as 200k, not as a run-together 200000."""
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
    ax.set_xlabel("env steps")


def before_after_table(runs: dict[str, list[dict]]) -> str:
    header = [
        "run",
        "seeds",
        "before: BC (test grid) seen / unseen",
        "start: step 0 (curve episodes) train views / unseen views",
        "after PPO (test grid) seen / unseen",
        "failure rate seen, unseen",
        "training-view selection set: BC -> after",
        "env steps",
        "PPO wall time / seed",
    ]
    rows = []

    def both(entries, stage):
        return f"{_seeds_cell(entries, stage, 'success_seen')} / {_seeds_cell(entries, stage, 'success_unseen')}"

    tests = []
    for name, entries in runs.items():
        budgets = by_budget(entries)
        running = len(entries) - sum(1 for e in entries if e["after"])
        for i, (steps, done) in enumerate(budgets.items() or [(None, [])]):
            label = name if len(budgets) < 2 else f"{name} @ {steps:,}"
            minutes = [e["seconds"] / 60 for e in done if e["seconds"]]
            last = i == len(budgets) - 1 or not budgets
            rows.append(
                [
                    label,
                    f"{len(done)}" + (f" (+{running} running)" if running and last else ""),
                    both(done, "before") if done else "n/a",
                    f"{_start_cell(entries, 'train_views')} / {_start_cell(entries, 'unseen_views')}",
                    both(done, "after") if done else "n/a",
                    f"{_failure_change(done, 'success_seen')}, {_failure_change(done, 'success_unseen')}",
                    _select_cell(done),
                    f"{steps:,}" if steps else "running",
                    _minutes_cell(minutes),
                ]
            )
            if any(e["before"] for e in done):  # a from-scratch run (init=none) has no BC to pair with
                tests.append(f"- {label}: seen {_tests(done, True)}; unseen {_tests(done, False)}")
    lines = ablations._table(header, rows)
    lines += ["Paired tests, after vs before on identical test episodes (seed k's PPO vs seed k's BC):", ""]
    return "\n".join(lines + tests)


def iid_table(runs: dict[str, list[dict]]) -> str:
    """BC and the fine-tuned policy on the test grid again, every episode its own placement (the main
    test grid's episodes share ``eval.episodes`` placements across all views, so they are clustered)."""
    header = ["run", "seeds", "BC seen / unseen", "after PPO seen / unseen", "failure rate seen, unseen"]
    rows, tests = [], []
    for name, entries in runs.items():
        done = [e for e in entries if e.get("iid_bc") and e.get("iid_after")]
        if not done:
            continue

        def both(stage, done=done):
            return f"{_seeds_cell(done, stage, 'success_seen')} / {_seeds_cell(done, stage, 'success_unseen')}"

        change = [_failure_change(done, f"success_{k}", "iid_bc", "iid_after") for k in ("seen", "unseen")]
        rows.append([name, len(done), both("iid_bc"), both("iid_after"), ", ".join(change)])
        seen, unseen = (_tests(done, flag, "iid_bc", "iid_after") for flag in (True, False))
        tests.append(f"- {name}: seen {seen}; unseen {unseen}")
    if not rows:
        return ""
    lines = ablations._table(header, rows)
    return "\n".join([*lines, "Paired tests, after vs BC on the same episodes:", "", *tests])


def gains_table(runs: dict[str, list[dict]]) -> str:
    """For each pair of :data:`GAIN_PAIRS` present: the mean gain in success of each run and the
    difference of gains over the seeds both finished at a budget both reached (one-sample t of
    ``gain_A(k) - gain_B(k)``; a test of which fine-tuning improves more, not of which policy is better)."""
    rows = []
    for a, b in GAIN_PAIRS:
        if a not in runs or b not in runs:
            continue
        budgets_a, budgets_b = by_budget(runs[a]), by_budget(runs[b])
        for steps in sorted(set(budgets_a) & set(budgets_b)):
            ea = {e["seed"]: e for e in budgets_a[steps]}
            eb = {e["seed"]: e for e in budgets_b[steps]}
            seeds = sorted(set(ea) & set(eb))
            for key in ("success_seen", "success_unseen"):

                def gain(e, key=key):
                    return e["after"]["summary"][key] - e["before"]["summary"][key]

                ga, gb = [gain(ea[k]) for k in seeds], [gain(eb[k]) for k in seeds]
                test = "n/a"
                if len(seeds) >= 2:
                    t = mean_difference(np.subtract(ga, gb))
                    lo, hi = (100 * x for x in t["ci95"])
                    test = f"{100 * t['mean']:+.1f} [{lo:+.1f}, {hi:+.1f}] | {t['p_value']:.2g}"
                else:
                    test += " | n/a"
                rows.append(
                    [a, b, f"{steps:,}", key.removeprefix("success_"), len(seeds)]
                    + [f"{100 * np.mean(ga):+.1f}", f"{100 * np.mean(gb):+.1f}", test]
                )
    if not rows:
        return ""
    header = ["A", "B", "env steps", "views", "seeds", "A's gain (points)", "B's gain (points)"]
    header += ["A - B over seeds [95% t]", "p"]
    return "\n".join(ablations._table(header, rows))


def _select_split(after: dict, against: dict, seen: bool):
    """``(a, b)``: the outcomes of two selection-set evaluations on their shared episodes, on the views PPO
    trained on (``seen``) or on the training views of BC it skipped (not ``seen``), as labelled in ``after``."""
    views = [v["azimuth_deg"] for v in after["per_view"] if v["seen"] == seen]
    if not views:
        return [], []
    _, a, b = matched_episodes(after["episodes"], against["episodes"], views)
    return a, b


def _paired_cell(a: list[bool], b: list[bool]) -> str:
    """``b``'s successes -> ``a``'s rate [Wilson], the failure rate's change and McNemar's p (every
    selection-set episode has its own placement, so the episodes are independent pairs)."""
    if not a:
        return "n/a"
    n, kb, ka = len(a), sum(b), sum(a)
    change = f", failures {(n - ka) / (n - kb):.2f}x" if kb < n else ""
    return f"{kb}/{n} -> {format_rate(ka / n, n)}{change}; p = {mcnemar(a, b)['p_value']:.2g}"


def recipe_table(runs: dict[str, list[dict]]) -> str:
    """Recipe experiments (``test=false``): judged on BC's training views alone (``eval_select/``), split
    into the views PPO trained on and those it skipped (``select.views`` wider than ``ppo.views``), BC
    against the fine-tuned policy on the same episodes; then every two runs of one seed against each other."""
    header = ["run", "seed", "env steps", "held-out training views: BC -> after", "PPO's training views: BC -> after"]
    header += ["PPO wall time"]
    rows, done = [], defaultdict(dict)
    for name, entries in runs.items():
        for e in entries:
            if not (e["select_bc"] and e["select_after"]):
                continue
            done[e["seed"]][name] = e
            cells = [_paired_cell(*_select_split(e["select_after"], e["select_bc"], seen)) for seen in (False, True)]
            minutes = _minutes_cell([e["seconds"] / 60] if e["seconds"] else [])
            rows.append([name, e["seed"], f"{e['timesteps']:,}" if e["timesteps"] else "n/a", *cells, minutes])
    if not rows:
        return ""
    lines = ablations._table(header, rows)
    pairs = []
    for seed, named in sorted(done.items()):
        names = sorted(named)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                x, y = _select_split(named[a]["select_after"], named[b]["select_after"], False)
                if x:
                    pair = mcnemar(x, y)
                    pairs.append(
                        f"- seed {seed}, held-out views: {a} {sum(x)}/{len(x)} vs {b} {sum(y)}/{len(y)}, "
                        f"{pair['a_only']} vs {pair['b_only']} discordant, McNemar p = {pair['p_value']:.2g}"
                    )
    if pairs:
        lines += ["The recipes against each other on the same held-out episodes:", "", *pairs]
    return "\n".join(lines)


#: a side view, for the failure table: where the camera-frame policy's failures concentrate
SIDE_VIEW_DEG = 65.0


def failure_table(runs: dict[str, list[dict]]) -> str | None:
    """The failure modes of every replayed evaluation (``experiments/failure_modes.py``), per seed."""
    import failure_modes

    shown = failure_modes.columns(
        [
            r
            for entries in runs.values()
            for e in entries
            for found in e["failure_modes"].values()
            for r in found["episodes"]
        ]
    )
    header = ["run", "evaluation", "replayed", *shown, f"failures at abs(az) >= {SIDE_VIEW_DEG:.0f}"]
    side = f"{SIDE_VIEW_DEG:.0f}"
    header += [f"grasp depth cm, failures at az <= -{side}", f"abs(az) < {side}", f"az >= +{side}", "successes"]
    rows = []
    for name, entries in runs.items():
        for e in entries:
            for stage, found in e["failure_modes"].items():
                eps = found["episodes"]
                counts = {c: sum(r["class"] == c for r in eps) for c in shown}
                failed = [r for r in eps if r["class"] != "success"]
                side = sum(abs(r["azimuth_deg"]) >= SIDE_VIEW_DEG for r in failed)
                parts = (
                    lambda r: r["azimuth_deg"] <= -SIDE_VIEW_DEG,
                    lambda r: abs(r["azimuth_deg"]) < SIDE_VIEW_DEG,
                    lambda r: r["azimuth_deg"] >= SIDE_VIEW_DEG,
                )

                def depth(rows):
                    values = [r["grasp"]["depth_cm"] for r in rows if r["grasp"]]
                    return f"{np.mean(values):+.1f} ({len(values)})" if values else "-"

                succeeded = [r for r in eps if r["class"] == "success"]
                differ = sum(r["success"] != r["recorded_success"] for r in eps)
                replayed = f"{len(eps)}" + (f" ({differ} ended otherwise than recorded)" if differ else "")
                rows.append(
                    [f"{name} seed{e['seed']}", stage, replayed, *(str(counts[c]) for c in shown)]
                    + [f"{side} / {len(failed)}", *(depth([r for r in failed if part(r)]) for part in parts)]
                    + [depth(succeeded)]
                )
    if not rows:
        return None
    lines = ablations._table(header, rows)
    lines += [
        "Replays of the recorded test episodes (`experiments/failure_modes.py`: same views, placements and policy;",
        "a replay that ends otherwise than recorded is flagged in its row). never_reached:",
        "the gripper never came within 3 cm of the cube; missed: the cube never rose 1 cm; slipped: it rose and fell.",
        "Grasp depth: the gripper-to-cube offset along the camera's ray when the gripper first closes (negative:",
        "short of the cube, seen from the camera), mean (episodes with a grasp).",
    ]
    return "\n".join(lines)


def by_budget(entries: list[dict]) -> dict[int, list[dict]]:
    """``{env steps: the seeds evaluated on the test grid after that many steps}`` (sorted), each seed
    with ``after`` set to that evaluation: a run extended to a larger budget appears at each one
    (its earlier ones without a wall time), so that a row never mixes budgets."""
    out: dict[int, list[dict]] = defaultdict(list)
    for e in entries:
        for steps, results in e["budgets"].items():
            select = e["select_budgets"].get(steps)
            out[steps].append({**e, "after": results, "select_after": select, "timesteps": steps, "seconds": None})
        if e["after"] and e["timesteps"]:
            out[e["timesteps"]].append(e)
    return {steps: sorted(out[steps], key=lambda e: e["seed"]) for steps in sorted(out)}


def _curve_series(entries: list[dict], split: str):
    """Env steps present in every seed, the mean rate and its 95% band."""
    per_seed = [
        {int(r["timesteps"]): (int(r["successes"]), int(r["episodes"])) for r in e["curve"] if r["split"] == split}
        for e in entries
    ]
    steps = sorted(set.intersection(*(set(s) for s in per_seed))) if per_seed else []
    mean, lo, hi = [], [], []
    for step in steps:
        rates = [s[step][0] / s[step][1] for s in per_seed]
        if len(rates) > 1:
            summary = seed_summary(rates)
            band = summary["ci95"]
        else:
            band = wilson_interval(*per_seed[0][step])
            summary = {"mean": rates[0]}
        mean.append(100 * summary["mean"])
        lo.append(100 * band[0])
        hi.append(100 * band[1])
    return steps, mean, lo, hi


def plot_success(runs: dict[str, list[dict]], path: Path) -> Path:
    def draw(axes):
        for ax, split in zip(axes, SPLITS, strict=True):
            for i, (name, entries) in enumerate(runs.items()):
                steps, mean, lo, hi = _curve_series(entries, split)
                if not steps:
                    continue
                ax.plot(steps, mean, "o-", color=f"C{i}", label=f"{name} (seeds: {len(entries)})")
                ax.fill_between(steps, lo, hi, color=f"C{i}", alpha=0.2)
            ax.set_title(split.replace("_", " "))
            _steps_axis(ax)
            ax.set_ylabel("success (%), exploration off")

    return ablations.figure(path, 2, draw, "PPO fine-tuning: deterministic success vs env steps (mean, 95% band)")


def view_failures(entries: list[dict], stage: str) -> tuple[list[float], list[float], set[float]]:
    """The azimuths of ``stage``'s evaluation (``"before"`` / ``"after"``), the failure rate (%) at each
    pooled over ``entries`` (seeds), and the training (seen) azimuths."""
    counts: dict[float, list[int]] = defaultdict(lambda: [0, 0])
    seen = set()
    for e in entries:
        for row in e[stage]["per_view"]:
            az = float(row["azimuth_deg"])
            counts[az][0] += int(row["episodes"]) - int(row["successes"])
            counts[az][1] += int(row["episodes"])
            if row["seen"]:
                seen.add(az)
    azimuths = sorted(counts)
    return azimuths, [100 * counts[a][0] / counts[a][1] for a in azimuths], seen


def plot_views(runs: dict[str, list[dict]], path: Path) -> Path | None:
    """Failure rate per azimuth on the test grid, BC (before) and after PPO, pooled over seeds."""
    shown = {name: [e for e in entries if e["before"] and e["after"]] for name, entries in runs.items()}
    shown = {name: entries for name, entries in shown.items() if entries}
    if not shown:
        return None

    def draw(axes):
        for ax, (name, entries) in zip(axes, shown.items(), strict=True):
            for stage, style, label in (("before", "s--", "BC (before)"), ("after", "o-", "after PPO")):
                azimuths, rates, seen = view_failures(entries, stage)
                ax.plot(azimuths, rates, style, ms=3.5, label=label)
            for a in seen:
                ax.axvline(a, color="0.6", lw=0.6, zorder=0)
            ax.set_title(f"{name} (seeds: {len(entries)})", fontsize=10)
            ax.set_xlabel("camera azimuth (deg); grey lines: training views")
            ax.set_ylabel("failures (%), test grid")

    title = "Where PPO removes and adds failures: the test grid per view, pooled over seeds"
    return ablations.figure(path, len(shown), draw, title, width=5.5)


def plot_diagnostics(runs: dict[str, list[dict]], path: Path) -> Path:
    keys = (
        ("ev_rollout", "explained variance (fresh rollout)"),
        ("approx_kl", "approx KL"),
        ("clip_fraction", "clip fraction"),
    )

    def draw(axes):
        for ax, (key, label) in zip(axes, keys, strict=True):
            for i, (name, entries) in enumerate(runs.items()):
                for j, e in enumerate(entries):
                    rows = [r for r in e["train_log"] if r.get(key) not in ("", None)]
                    ax.plot(
                        [int(r["timesteps"]) for r in rows],
                        [float(r[key]) for r in rows],
                        "-",
                        color=f"C{i}",
                        alpha=0.7,
                        label=name if j == 0 else None,
                    )
            if key == "ev_rollout":
                ax.axhline(0.5, color="k", lw=0.8, ls="--")
                ax.set_ylim(-1, 1)
            _steps_axis(ax)
            ax.set_ylabel(label)

    return ablations.figure(path, 3, draw, "PPO diagnostics per update (every seed)", width=4.5)


def page(root: Path, out: Path, recipe_root: Path | None = None) -> str | None:
    groups = load_runs(root)
    recipes = load_runs(recipe_root) if recipe_root is not None and recipe_root.is_dir() else {}
    if not groups and not recipes:
        return None
    lines = [
        "# PPO fine-tuning of the BC policies",
        "",
        "Regenerate: `python experiments/report_ppo.py --ppo outputs/ppo --out reports` (or `experiments/report.py`).",
        "Residual PPO (`policies/residual.py`): the BC policy is frozen and executes its chunks; PPO adds a",
        "zero-initialised per-step residual (`a = a_bc + 0.1 r`). The critic reads the privileged object state",
        "and is warmed up until it explains > 0.5 of the return variance on a fresh rollout; success-only reward.",
        "Before / after: the test grid (37 views x 20 placements, the BC runs' own test episodes). Start: the",
        "step-0 policy on the curve episodes (training views and 12 unseen views, 4 placements each, disjoint",
        "from the test placements), next to BC itself on the same episodes. Selection set: the training views",
        "only, 20 placements each (seed 3,100,000 on), BC and the fine-tuned policy, episodes pooled over seeds:",
        "recipes are compared there, never on the test grid. Cells over seeds: mean +- std [95% t-interval];",
        "one seed: Wilson interval at the effective sample size of the placements (the test grid's episodes",
        "share 20 placements, so they are clustered; `camvla_suite.stats.clustered_interval`), and the paired",
        "tests are also run clustered by placement (`by placement p`). The same grid on independent placements",
        "(10 per view, seed 4,000,000 on, `eval_test_iid/`) is a second test of every run. `*_hardviews`: the",
        "hard-view curriculum (`ppo.view_sampling=failures`, each env worker draws the training views it fails",
        "on more often); the others draw views uniformly.",
        "",
    ]
    for group, runs in groups.items():
        lines += [f"## {group}", "", before_after_table(runs), ""]
        iid = iid_table(runs)
        if iid:
            lines += ["### The test grid on independent placements", "", iid, ""]
        gains = gains_table(runs)
        if gains:
            lines += ["Which fine-tuning gains more (after - before, seed k against seed k):", "", gains]
        failures = failure_table(runs)
        if failures:
            lines += ["### Failure modes", "", failures, ""]
        success = plot_success(runs, out / f"ppo_{group}_success.png")
        diagnostics = plot_diagnostics(runs, out / f"ppo_{group}_diagnostics.png")
        lines += [f"![success]({success.name})", ""]
        views = plot_views(runs, out / f"ppo_{group}_views.png")
        if views:
            lines += [f"![failures per view]({views.name})", ""]
        lines += [f"![diagnostics]({diagnostics.name})", ""]
    for group, runs in recipes.items():
        table = recipe_table(runs)
        if table:
            lines += [f"## Recipe experiments, {group}: training views only ({recipe_root})", "", RECIPE_TEXT, ""]
            lines += [table, ""]
    return "\n".join(lines)


RECIPE_TEXT = (
    "PPO trains on some of BC's training views and is checked on all of them (`select.views`), on the\n"
    "selection set's placements (one per episode): the training views PPO skipped stand in for unseen\n"
    "views without touching the test grid (`test=false`), so a recipe can be chosen there. Cells: BC's\n"
    "successes -> the fine-tuned policy's rate [Wilson], the failure rate's change, McNemar's p (paired by episode)."
)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ppo", default="outputs/ppo", type=Path)
    parser.add_argument("--recipe", default=RECIPE_ROOT, type=Path, help="recipe experiments (test=false)")
    parser.add_argument("--out", default="reports", type=Path)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    text = page(args.ppo, args.out, args.recipe)
    if text is None:
        print(f"no PPO runs under {args.ppo}")
        return
    (args.out / "ppo.md").write_text(text + "\n")
    print(f"wrote {args.out / 'ppo.md'}")


if __name__ == "__main__":
    main()
