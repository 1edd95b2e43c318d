"""Regenerate ``reports/`` from finished runs, without retraining or re-evaluating.

Usage:
    python experiments/report.py                       # reads outputs/bc and outputs/ppo
    python experiments/report.py --bc outputs/bc --ppo outputs/ppo --out reports

Reads every ``<bc>/<task>_<robot>/<run>/eval/results.json`` and every
``<ppo>/<task>_<robot>/<run>/{eval_before,eval_after}/results.json`` + ``learning_curve.csv``, and
writes ``<out>/README.md`` (one page linking every table and plot) with:

- per task, the BC table (success seen / unseen, relative drop, hand-eye errors) and a plot of
  success vs azimuth with every variant on it;
- per task, the paper's Table 5: relative drop per training interval, for each variant;
- per task, the hand-eye rotation / translation error vs azimuth of the variants with a head;
- PPO: success before and after fine-tuning per action frame, and the learning curves (success
  and return vs env steps) of every run on one figure.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from camvla_suite.evaluation import format_table, plot_success_vs_azimuth  # noqa: E402


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


def load_bc(root: Path) -> dict[str, list[dict]]:
    """task_robot -> results of every BC run (sorted: baseline first, then by name)."""
    runs = defaultdict(list)
    for path in sorted(root.glob("*/*/eval/results.json")):
        res = json.loads(path.read_text())
        res["_run"] = path.parent.parent.name
        runs[path.parent.parent.parent.name].append(res)
    for group in runs.values():
        group.sort(key=lambda r: (r["_run"] != "baseline", r["_run"]))
    return dict(runs)


def load_ppo(root: Path) -> dict[str, list[dict]]:
    runs = defaultdict(list)
    for run in sorted(p for p in root.glob("*/*") if (p / "eval_after" / "results.json").is_file()):
        entry = {"name": run.name, "after": json.loads((run / "eval_after" / "results.json").read_text())}
        before = run / "eval_before" / "results.json"
        entry["before"] = json.loads(before.read_text()) if before.is_file() else None
        curve = run / "learning_curve.csv"
        entry["curve"] = list(csv.DictReader(open(curve))) if curve.is_file() else []
        runs[run.parent.name].append(entry)
    return dict(runs)


def drop_table(results: list[dict]) -> str:
    """Paper Table 5: one row per training interval, seen / unseen / drop per variant."""
    names = [r["policy"]["label"] for r in results]
    head = "| interval | " + " | ".join(f"{n} seen | {n} unseen | {n} drop" for n in names) + " |"
    lines = [head, "|---|" + "---|---|---|" * len(names)]
    intervals = [tuple(d["interval"]) for d in results[0]["relative_drops"]]
    by = [{tuple(d["interval"]): d for d in r["relative_drops"]} for r in results]
    for interval in intervals:
        cells = []
        for table in by:
            d = table.get(interval)
            cells += ["n/a"] * 3 if d is None else [_pct(d["seen"]), _pct(d["unseen"]), _pct(d["drop"])]
        lines.append(f"| [{interval[0]:+.0f}, {interval[1]:+.0f}] | " + " | ".join(cells) + " |")
    mean = []
    for r in results:
        s = r["summary"]
        rows = r["relative_drops"]
        seen = sum(d["seen"] for d in rows) / len(rows) if rows else None
        unseen = sum(d["unseen"] for d in rows) / len(rows) if rows else None
        mean += [_pct(seen), _pct(unseen), _pct(s["relative_drop_mean"])]
    lines.append("| **mean** | " + " | ".join(mean) + " |")
    return "\n".join(lines)


def _two_panels(path: Path, title: str, xlabel: str, ylabels: tuple[str, str], draw) -> Path:
    """A 1x2 figure: ``draw(axes)`` plots; then the labels, grids and legends, and the file."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    draw(axes)
    for ax, ylabel in zip(axes, ylabels, strict=True):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_hand_eye(results: list[dict], path: Path) -> Path | None:
    with_head = [r for r in results if r["summary"]["rot_err_deg"] is not None]
    if not with_head:
        return None

    def draw(axes):
        for i, r in enumerate(with_head):
            az = [v["azimuth_deg"] for v in r["per_view"]]
            label = r["policy"]["label"]
            axes[0].plot(az, [v["rot_err_deg"] for v in r["per_view"]], "o-", color=f"C{i}", label=label)
            trans = [v["trans_err_cm"] for v in r["per_view"]]
            if all(t is not None for t in trans):
                axes[1].plot(az, trans, "o-", color=f"C{i}", label=label)

    return _two_panels(
        path,
        "hand-eye error of the geometric head in closed-loop rollouts (mean over steps)",
        "camera azimuth (deg)",
        ("rotation error (deg)", "translation error (cm)"),
        draw,
    )


def plot_curves(entries: list[dict], path: Path) -> Path | None:
    entries = [e for e in entries if e["curve"]]
    if not entries:
        return None

    def draw(axes):
        for i, e in enumerate(entries):
            steps = [int(r["timesteps"]) for r in e["curve"]]
            success = [float(r["success_rate"]) * 100 if r["success_rate"] else float("nan") for r in e["curve"]]
            axes[0].plot(steps, success, "-", color=f"C{i}", label=e["name"])
            axes[1].plot(steps, [float(r["ep_return_mean"]) for r in e["curve"]], "-", color=f"C{i}", label=e["name"])

    return _two_panels(
        path,
        "PPO fine-tuning: camera-frame vs base-frame actions",
        "env steps",
        ("training success (%), last 100 episodes", "episode return (shaped), last 100 episodes"),
        draw,
    )


def ppo_table(entries: list[dict]) -> str:
    lines = [
        "| run | action frame | seen before | unseen before | seen after | unseen after | env steps |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        b = e["before"]["summary"] if e["before"] else {"success_seen": None, "success_unseen": None}
        a = e["after"]["summary"]
        steps = e["curve"][-1]["timesteps"] if e["curve"] else "n/a"
        frame = e["after"]["policy"]["action_frame"]
        lines.append(
            f"| {e['name']} | {frame} | {_pct(b['success_seen'])}% | {_pct(b['success_unseen'])}% | "
            f"{_pct(a['success_seen'])}% | {_pct(a['success_unseen'])}% | {steps} |"
        )
    return "\n".join(lines)


def write_report(bc_root: Path, ppo_root: Path, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    page = ["# camvla_suite results", "", "Regenerated by `python experiments/report.py` from finished runs.", ""]
    for group, results in load_bc(bc_root).items():
        r0 = results[0]
        eps = r0["per_view"][0]["episodes"] if r0["per_view"] else 0
        page += [
            f"## Behaviour cloning: {group}",
            "",
            f"{r0['summary']['views']} test views ({r0['summary']['views_seen']} seen in training, "
            f"{r0['summary']['views_unseen']} unseen) x {eps} episodes; means are over views.",
            "",
            format_table(results),
            "",
        ]
        plot = plot_success_vs_azimuth(results, out / f"bc_{group}_success_vs_azimuth.png")
        page += [f"![success vs azimuth]({plot.name})", ""]
        page += [f"### Relative drop per training interval ({group}; paper Table 5)", "", drop_table(results), ""]
        he = plot_hand_eye(results, out / f"bc_{group}_hand_eye_error.png")
        if he is not None:
            page += [f"### Hand-eye error vs azimuth ({group})", "", f"![hand-eye error]({he.name})", ""]
    for group, entries in load_ppo(ppo_root).items():
        page += [f"## PPO fine-tuning: {group}", "", ppo_table(entries), ""]
        curves = plot_curves(entries, out / f"ppo_{group}_learning_curves.png")
        if curves is not None:
            page += [f"![learning curves]({curves.name})", ""]
    index = out / "README.md"
    index.write_text("\n".join(page))
    return index


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bc", default="outputs/bc", type=Path)
    parser.add_argument("--ppo", default="outputs/ppo", type=Path)
    parser.add_argument("--out", default="reports", type=Path)
    args = parser.parse_args(argv)
    print(f"wrote {write_report(args.bc, args.ppo, args.out)}")


if __name__ == "__main__":
    main()
