"""Does evaluation A beat evaluation B? The paired test on the episodes both ran.

Two evaluations (``results.json`` of ``bc.py`` / ``evaluate.py`` / ``ppo_finetune.py``) are paired by
(view azimuth, reset seed): the same camera and the same placement under two policies. For all
shared episodes, and for the seen and unseen views separately (the training views as A's evaluation
marks them), it prints each side's success with its 95% interval (Wilson at the effective n of the
placements, :func:`camvla_suite.stats.clustered_interval`), the discordant pairs, the
exact McNemar p and the same test clustered by placement (``p_value_placements``, the one to trust
when every view shares the placements). A comparison on episodes that are not shared is refused.

Usage:
    python experiments/compare.py A B      # results.json files, or folders that hold eval/results.json
    # options: --json OUT (the comparison as JSON)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from camvla_suite.stats import format_rate, paired_comparison  # noqa: E402


def load_results(path: str | Path) -> dict:
    """An evaluation's ``results.json``; a run folder resolves to its ``eval/results.json``."""
    p = Path(path)
    if p.is_dir():
        p = p / "eval" / "results.json"
    if not p.is_file():
        raise FileNotFoundError(f"no evaluation results at {p} (give a results.json or a run folder with eval/)")
    results = json.loads(p.read_text())
    if "episodes" not in results or "per_view" not in results:
        raise ValueError(f"{p} is not an evaluation's results.json (it has no per-episode records)")
    results["_path"] = str(p)
    return results


def compare(a: dict, b: dict) -> dict[str, Any]:
    """Paired comparisons of two evaluations, for all shared views and for A's seen / unseen views.

    Raises:
        ValueError: different tasks, or no shared episode.
    """
    task_a, task_b = a.get("env", {}).get("task"), b.get("env", {}).get("task")
    if task_a != task_b:
        raise ValueError(f"the evaluations are of different tasks ({task_a!r} and {task_b!r}): nothing to pair")
    seen = {round(float(v["azimuth_deg"]), 6): bool(v["seen"]) for v in a["per_view"]}
    seen_b = {round(float(v["azimuth_deg"]), 6): bool(v["seen"]) for v in b["per_view"]}
    disagree = sorted(az for az in seen.keys() & seen_b.keys() if seen[az] != seen_b[az])
    out: dict[str, Any] = {"a": a["_path"], "b": b["_path"], "task": task_a, "seen_differs_deg": disagree}
    seen_views = [az for az, s in seen.items() if s]
    splits = {"all": None, "seen": seen_views, "unseen": [az for az in seen if az not in seen_views]}
    if not splits["seen"] or not splits["unseen"]:  # one kind of view only: "all" says it
        splits = {"all": None}
    for split, azimuths in splits.items():
        try:
            out[split] = paired_comparison(a["episodes"], b["episodes"], azimuths)
        except ValueError:
            if split == "all":
                raise
    return out


def markdown(c: dict[str, Any]) -> str:
    lines = [
        f"A: {c['a']}",
        f"B: {c['b']}",
        "",
        "| views | shared episodes | placements | A | B | A only | B only | McNemar p | by placement p |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for split in ("all", "seen", "unseen"):
        r = c.get(split)
        if r is None:
            continue
        lines.append(
            f"| {split} | {r['n']} | {r['placements']} | {format_rate(r['rate_a'], ci=r['ci95_a'])} "
            f"| {format_rate(r['rate_b'], ci=r['ci95_b'])} | {r['a_only']} | {r['b_only']} | {r['p_value']:.2g} "
            f"| {r['p_value_placements']:.2g} |"
        )
    if c["seen_differs_deg"]:
        lines.append(f"\nSeen/unseen split as A's; B trained on other views ({c['seen_differs_deg']} deg differ).")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("a", help="evaluation A: results.json or a run folder")
    parser.add_argument("b", help="evaluation B: results.json or a run folder")
    parser.add_argument("--json", help="also write the comparison here")
    args = parser.parse_args(argv)
    try:
        c = compare(load_results(args.a), load_results(args.b))
    except (OSError, ValueError) as e:
        parser.error(str(e))
    print(markdown(c))
    if args.json:
        Path(args.json).write_text(json.dumps(c, indent=2))
    return c


if __name__ == "__main__":
    main()
