"""The competence page of ``reports/``: the BC ladder on Lift, with intervals, seeds and paired tests.

Reads every finished ``bc.py`` run under a root (``<root>/<task>_<robot>/<name>/run.json``, or a
``seeds=[...]`` run: ``<name>/seeds.json`` over ``<name>/seed<k>/run.json``) and writes one table:
what each run is (read from its ``run.json`` config, not its folder name), its success on the views
it was trained on and on the unseen ones with 95% intervals (Wilson for one training; mean +- std
over seeds and the t-interval of the mean for several), and the head's closed-loop hand-eye error.
Pairs of runs evaluated on the same episodes get an exact McNemar test (seed k against seed k).

Usage (also called by ``experiments/report.py``)::

    python experiments/report_competence.py --root outputs/bc --out reports
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from camvla_suite.stats import (
    format_rate,
    format_seeds,
    mcnemar,
    mean_difference,
    paired_seeds,
    seed_summary,
    sign_flip_test,
    wilson_interval,
)
from evaluation import load_results


def load_rows(root: Path, task: str | None = None) -> list[dict]:
    """One entry per run (a seeds run counts once): its name, config and per-seed results; only the
    runs of ``task`` (the ``<task>_<robot>`` folder under ``root``) unless it is None."""
    rows = []
    skip = ("hydra", "multirun")
    for task_dir in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in skip and task in (None, p.name)):
        for run in sorted(p for p in task_dir.iterdir() if p.is_dir()):
            seeds = run / "seeds.json"
            if seeds.is_file():
                seed_list = json.loads(seeds.read_text())["seeds"]
                dirs = [run / f"seed{s}" for s in seed_list]
            elif any(run.glob("seed*/run.json")):  # a seeds run still under way: its finished seeds
                dirs = sorted((p.parent for p in run.glob("seed*/run.json")), key=lambda d: int(d.name[4:]))
            elif (run / "run.json").is_file():
                dirs = [run]
            else:
                continue
            infos = [json.loads((d / "run.json").read_text()) for d in dirs]
            evals = [_results(d) for d in dirs]
            if any(e is None for e in evals):
                continue
            rows.append({"group": task_dir.name, "name": run.name, "dirs": dirs, "info": infos, "results": evals})
            if len(dirs) == 1:  # further evaluations of a one-seed run: eval_<what>/ (e.g. eval_last)
                for extra in sorted(run.glob("eval_*/results.json")):
                    if extra.parent.name == "eval_more":
                        continue
                    results = load_results(extra)
                    name = f"{run.name} ({extra.parent.name[5:]})"
                    rows.append({**rows[-1], "name": name, "results": [results], "extra": extra.parent.name})
    return rows


def _results(run_dir: Path) -> dict | None:
    """The run's main evaluation: ``eval/results.json`` or, for a run evaluated again on more
    placements, ``eval_more/results.json`` (preferred)."""
    for name in ("eval_more", "eval"):
        path = run_dir / name / "results.json"
        if path.is_file():
            return load_results(path)
    return None


def describe(info: dict) -> dict:
    """What a run is, from its resolved config."""
    config = info["config"]
    policy = info["policy"]
    return {
        "variant": policy["variant"],
        "observation": policy.get("observation", "image"),
        "train_views": config["data"]["train_views"] if policy.get("observation", "image") == "image" else "none",
        "steps": config["train"]["steps"],
        "ema": config["train"].get("ema", 0.0),
        "temperature": f"{policy.get('keypoint_temperature', 1.0):g}"
        + (" learned" if policy.get("learn_temperature", False) else ""),
        "n_demos": config["data"]["n_demos"],
    }


def _pooled_wins(result: dict, key: str) -> tuple[int, int]:
    """Successes and episodes of one seed's ``key`` (seen, unseen or all views), pooled over its views."""
    seen = {"success_seen": True, "success_unseen": False, "success_all": None}[key]
    episodes = _episodes(result, seen)
    return sum(bool(e["success"]) for e in episodes), len(episodes)


def rate_interval(results: list[dict], key: str) -> tuple[float, float, float] | None:
    """``(rate, low, high)`` of ``key``: over seeds the mean and its 95% t-interval; one seed the
    pooled episodes' rate with the run's own interval (Wilson at the effective n of its placement
    clusters: the test grid's views share placements), or plain Wilson where the run has none;
    None when a seed lacks the key."""
    values = [r["summary"][key] for r in results]
    if not values or any(v is None for v in values):
        return None
    if len(values) == 1:
        wins, n = _pooled_wins(results[0], key)
        ci = results[0]["summary"].get(f"{key}_ci95")
        return (wins / n, *(ci if ci is not None else wilson_interval(wins, n)))
    s = seed_summary(values)
    return (s["mean"], *s["ci95"])


def rate_cell(results: list[dict], key: str) -> str:
    interval = rate_interval(results, key)
    if interval is None:
        return "n/a"
    if len(results) == 1:
        rate, low, high = interval
        wins, n = _pooled_wins(results[0], key)
        return f"{format_rate(rate, ci=(low, high))} ({wins}/{n})"
    return format_seeds(seed_summary([r["summary"][key] for r in results]))


def mean_present(values) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def _episodes(results: dict, seen: bool | None) -> list[dict]:
    views = {round(v["azimuth_deg"], 6): v["seen"] for v in results["per_view"]}
    return [e for e in results["episodes"] if seen is None or bool(views[round(e["azimuth_deg"], 6)]) == seen]


def paired(a: dict, b: dict, seen: bool | None) -> dict | None:
    """McNemar of run ``a`` vs run ``b`` on the episodes both ran (same view, same placement),
    pairing seed k of one with seed k of the other, and ``p_value_placements``, the same test with the
    episodes clustered by (seed pair, placement) (:func:`camvla_suite.stats.sign_flip_test`); None
    when they share no episode."""
    xs, ys, clusters = [], [], []
    for k, (ra, rb) in enumerate(zip(a["results"], b["results"], strict=False)):
        ib = {(round(e["azimuth_deg"], 6), e["seed"]): e["success"] for e in _episodes(rb, seen)}
        for e in _episodes(ra, seen):
            key = (round(e["azimuth_deg"], 6), e["seed"])
            if key in ib:
                xs.append(bool(e["success"]))
                ys.append(bool(ib[key]))
                clusters.append((k, e["seed"]))
    if not xs:
        return None
    return {**mcnemar(xs, ys), "p_value_placements": sign_flip_test(xs, ys, clusters)["p_value"]}


def _wall_minutes(row: dict) -> str:
    """Mean wall time of a seed (data + train and selection + evaluation, from ``run.json``'s
    ``stages_s``; runs saved before it was recorded: n/a). A run on another's weights only evaluates."""
    times = [sum(i["stages_s"].values()) / 60 for i in row["info"] if i.get("stages_s")]
    if not times or "extra" in row:
        return "n/a"
    return f"{sum(times) / len(times):.0f}"


def table(rows: list[dict]) -> str:
    lines = [
        "| run | policy | training views | keypoint temperature | steps (chosen) | seeds | test views x placements "
        "| success on training views | success on unseen views | head rot err, closed loop (deg) "
        "| wall time per seed (min) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        d = describe(row["info"][0])
        s0 = row["results"][0]["summary"]
        eps = row["results"][0]["per_view"][0]["episodes"]
        rot = mean_present(r["summary"]["rot_err_deg"] for r in row["results"])
        chosen = [i["train"].get("selected_step") for i in row["info"]]
        steps = f"{d['steps']} ({', '.join(str(c) for c in chosen)})" if all(chosen) else str(d["steps"])
        if row.get("extra") == "eval_last":
            steps = f"{d['steps']} (last)"
        lines.append(
            f"| {row['name']} | {d['variant']} | {d['train_views']} | "
            f"{d['temperature'] if d['observation'] == 'image' else 'n/a'} | {steps} | {len(row['results'])} | "
            f"{s0['views']} x {eps} | {rate_cell(row['results'], 'success_seen')} | "
            f"{rate_cell(row['results'], 'success_unseen')} | {'n/a' if rot is None else f'{rot:.2f}'} | "
            f"{_wall_minutes(row)} |"
        )
    return "\n".join(lines)


#: The paper's Table 6 variants, in its order.
VARIANTS = ("baseline", "camvla", "camvla_dagger", "camvla_star", "camvla_ddagger")


def over_seeds(values: list, signed: bool = False) -> str:
    """A rate over seeds (mean +- std [t-interval]), or one seed's rate; n/a when missing.

    ``signed``: a quantity that may leave [0, 1], such as a relative drop (negative when the unseen
    views did better): its t-interval is not clipped to a rate's range.
    """
    values = [v for v in values if v is not None]
    if not values:
        return "n/a"
    if len(values) == 1:
        return format_rate(values[0])
    return format_seeds(mean_difference(values) if signed else seed_summary(values))


def drop_over_seeds(results: list[dict]) -> str:
    """The mean relative drop of a run's seeds (``summary.relative_drop_mean``), a signed ratio."""
    return over_seeds([r["summary"].get("relative_drop_mean") for r in results], signed=True)


def variants_table(rows: list[dict]) -> str:
    """Paper Table 6 from the runs named after the five variants: frames, execution source, success
    and relative drop over seeds, and the head's closed-loop error."""
    by_name = {r["name"]: r for r in rows if r["name"] in VARIANTS}
    lines = [
        "| variant | state frame | action frame | hand-eye at execution | seeds | success on training views "
        "| success on unseen views | relative drop (mean over intervals) | head rot err, closed loop (deg) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in VARIANTS:
        if name not in by_name:
            continue
        results = by_name[name]["results"]
        trained = by_name[name]["info"][0]["policy"]  # run.json: what the network is and how it ran
        p = {**trained, **results[0].get("policy", {})}
        p.setdefault("hand_eye_at_execution", trained.get("hand_eye", "n/a"))
        cells = [over_seeds([r["summary"][k] for r in results]) for k in ("success_seen", "success_unseen")]
        drop = drop_over_seeds(results)
        rot = mean_present(r["summary"]["rot_err_deg"] for r in results)
        lines.append(
            f"| {name} | {p.get('state_frame', 'base')} | {p.get('action_frame', 'base')} | "
            f"{p['hand_eye_at_execution']} | "
            f"{len(results)} | {cells[0]} | {cells[1]} | {drop} | {'n/a' if rot is None else f'{rot:.2f}'} |"
        )
    return "\n".join(lines) if len(lines) > 3 else ""


def drops_table(rows: list[dict]) -> str:
    """Paper Table 5: the relative drop ``(max(S_a1, S_a2) - S_unseen) / max(S_a1, S_a2)`` inside each
    training interval, per run, averaged over its seeds (the mean column: mean +- std over seeds)."""
    rows = [r for r in rows if r["results"][0].get("relative_drops") and "extra" not in r]
    if not rows:
        return ""
    intervals = [tuple(d["interval"]) for d in rows[0]["results"][0]["relative_drops"]]
    lines = [
        "| run | seeds | mean drop | " + " | ".join(f"[{a:+.0f}, {b:+.0f}]" for a, b in intervals) + " |",
        "|---|---|---|" + "---|" * len(intervals),
    ]
    for row in rows:
        per_seed = [{tuple(d["interval"]): d["drop"] for d in r["relative_drops"]} for r in row["results"]]
        if any(set(d) != set(intervals) for d in per_seed):
            continue  # another training grid: another set of intervals
        cells = [format_rate(mean_present(d[i] for d in per_seed)) for i in intervals]
        mean = drop_over_seeds(row["results"])
        lines.append(f"| {row['name']} | {len(per_seed)} | **{mean}** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _seed_difference(a: dict, b: dict, key: str) -> str:
    """``seeds | mean difference [t-interval] | p`` of the paired t-test over seeds (1 seed: n/a)."""
    n = min(len(a["results"]), len(b["results"]))
    if n < 2:
        return f"{n} | n/a | n/a"
    t = paired_seeds([r["summary"][key] for r in a["results"][:n]], [r["summary"][key] for r in b["results"][:n]])
    lo, hi = t["ci95"]
    return f"{n} | {100 * t['mean']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] | {t['p_value']:.2g}"


def comparisons(rows: list[dict], pairs: list[tuple[str, str]]) -> str:
    by_name = {r["name"]: r for r in rows}
    lines = [
        "| A | B | views | episodes | A only | B only | A | B | McNemar p | by placement p "
        "| seeds | A - B over seeds [95% t] | paired t p |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a, b in pairs:
        if a not in by_name or b not in by_name:
            continue
        for label, seen in (("seen", True), ("unseen", False)):
            t = paired(by_name[a], by_name[b], seen)
            if t is None:
                continue
            seeds = _seed_difference(by_name[a], by_name[b], "success_seen" if seen else "success_unseen")
            lines.append(
                f"| {a} | {b} | {label} | {t['n']} | {t['a_only']} | {t['b_only']} | {100 * t['rate_a']:.1f}% | "
                f"{100 * t['rate_b']:.1f}% | {t['p_value']:.2g} | {t['p_value_placements']:.2g} | {seeds} |"
            )
    return "\n".join(lines) if len(lines) > 2 else ""


#: The task of this page (issue 10's ladder). A root may hold other tasks' runs too (outputs/competence
#: holds the five of the tasks table), whose run names repeat (``camvla``, ``baseline``): they are not
#: read here, or one task's runs would stand in for another's in the variants table and the pairs.
TASK = "Lift_Panda"


def page(roots: Path | list[Path], pairs: list[tuple[str, str]] | None = None, task: str = TASK) -> str | None:
    """The page: one table per root (the first is the main comparison), then the paired tests; only
    the runs of ``task`` (``<task>_<robot>``, the folder under each root)."""
    roots = [roots] if isinstance(roots, Path) else [Path(r) for r in roots]
    by_root = [(root, load_rows(root, task)) for root in roots if root.is_dir()]
    by_root = [(root, rows) for root, rows in by_root if rows]
    if not by_root:
        return None
    text = [
        "# Behaviour-cloning competence on Lift",
        "",
        "Regenerated by `python experiments/report.py` from finished runs. One row per run; with several",
        "training seeds a cell is mean +- std over seeds [95% t-interval of the mean], with one it is the",
        "rate of its episodes with the run's 95% interval: Wilson at the effective n of the placements",
        "(episode j of every view starts from the same placement, so success clusters by placement).",
        "Wall time: data, training with checkpoint selection, and evaluation on 2 cores, from `run.json`; for a",
        "run that was interrupted and resumed, only its last process (runs sharing the cores took longer).",
        "",
    ]
    for root, rows in by_root:
        text += [f"## Runs in `{root}`", "", table(rows), ""]
    main_rows = by_root[0][1]
    variants = variants_table(main_rows)
    if variants:
        text += [
            "## The five variants (paper Table 6)",
            "",
            "From the main runs above. CamVLA-dagger evaluates CamVLA's weights (seed k's) with the ground-truth",
            "rotation, CamVLA-ddagger CamVLA-star's; the head's error is measured either way. Relative drop: the",
            "mean over the 12 training intervals of Table 5 (a negative drop: the unseen views did better).",
            "",
            variants,
            "",
        ]
    drops = drops_table(main_rows)
    if drops:
        text += ["## Relative drop per training interval (paper Table 5)", "", drops, ""]
    rows = [row for _, rows in by_root for row in rows]
    if pairs:
        cmp = comparisons(rows, pairs)
        if cmp:
            text += ["Paired comparisons on identical episodes (seed k vs seed k; exact McNemar):", "", cmp, ""]
    return "\n".join(text)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", action="append", type=Path, help="a folder of runs (repeatable; default outputs/bc)")
    parser.add_argument("--out", default="reports", type=Path)
    parser.add_argument("--pair", nargs=2, action="append", default=[], metavar=("A", "B"))
    args = parser.parse_args(argv)
    roots = args.root or [Path("outputs/bc")]
    text = page(roots, [tuple(p) for p in args.pair])
    if text is None:
        raise SystemExit(f"no finished runs under {', '.join(map(str, roots))}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "competence.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
