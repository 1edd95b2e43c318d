"""Regenerate ``reports/`` from finished runs, without retraining or re-evaluating.

Usage:
    python experiments/report.py              # reads outputs/bc, outputs/ablations and outputs/ppo
    python experiments/report.py --bc outputs/bc --ablations outputs/ablations --ppo outputs/ppo --out reports

Reads every ``<bc>/<task>_<robot>/<run>/eval/results.json``, the evaluation-only ablations under
``<ablations>/{noise,drift,off_orbit}/<task>_<robot>/<run>/`` and the PPO runs under
``<ppo>/<task>_<robot>/<run>/seed<k>/`` (:mod:`report_ppo`), and writes ``<out>/README.md`` (one
page linking every table and plot) with:

- per task, the BC table (success seen / unseen, relative drop, hand-eye errors) and a plot of
  success vs azimuth with every variant on it;
- per task, the paper's Table 5: relative drop per training interval, for each variant;
- per task, the hand-eye rotation / translation error vs azimuth of the variants with a head;
- a link to ``ppo.md`` (:mod:`report_ppo`: before / start / after over seeds, curves, diagnostics);

and one page per ablation of ``experiments/conf/ablation/`` (a markdown table and a PNG each):
``variants.md`` (Table 6), ``density.md`` (Table 4, with Table 5 per interval), ``multitask.md``
(Table 1), ``noise.md``, ``pose_features.md``, ``drift.md`` and ``off_orbit.md``. A page whose runs
are missing says which, and the command that completes them.
"""

from __future__ import annotations

import argparse
import json
import os
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import report_ablations as ablations  # noqa: E402
import report_competence  # noqa: E402
import report_ppo  # noqa: E402

from camvla_suite.stats import format_rate  # noqa: E402
from evaluation import format_table, load_results, plot_success_vs_azimuth  # noqa: E402


def run_identity(info: dict) -> str:
    """What a run is, from its ``run.json``: its explicit ``name=``, or the variant and the ablation
    options of its config (bc.py's naming rules, :func:`bc.run_name`), whatever its folder is called."""
    if info["config"].get("name"):
        return str(info["config"]["name"])
    import bc
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    global _REFERENCE
    if _REFERENCE is None:
        with initialize_config_dir(config_dir=str(Path(bc.__file__).parent / "conf"), version_base="1.3"):
            _REFERENCE = bc.reference_config(None)
    policy = dict(info["config"]["policy"])
    policy["variant"] = bc.variant_name(policy)
    return bc.run_name(OmegaConf.create(info["config"]), policy, _REFERENCE)


_REFERENCE = None  # bc.yaml's defaults, composed once


def _evaluations(root: Path) -> dict[tuple[Path, str | None], list[Path]]:
    """``{(run folder, task of a multi-task run or None): [results.json of each finished seed]}``
    (lowest seed first; a one-training run: its own). The layouts of ``bc.py``:
    ``<group>/<run>/[seed<k>/]eval/results.json``, and for a multi-task run (group ``A+B_<robot>``)
    ``<group>/<run>/[seed<k>/]eval/<task>/results.json``."""
    found: dict[tuple[Path, str | None], list[tuple[int, Path]]] = defaultdict(list)
    for path in root.glob("*/*/**/eval/**/results.json"):
        parts = path.relative_to(root).parts
        group, run, rest = parts[0], root / parts[0] / parts[1], parts[2:]
        seed = -1
        if rest[0].startswith("seed") and rest[0][4:].isdigit():
            seed, rest = int(rest[0][4:]), rest[1:]
        multi = "+" in group
        if rest == ("eval", "results.json") and not multi:
            found[(run, None)].append((seed, path))
        elif multi and len(rest) == 3 and rest[0] == "eval":
            found[(run, rest[1])].append((seed, path))
    return {key: [p for _, p in sorted(paths)] for key, paths in sorted(found.items(), key=lambda kv: str(kv[0]))}


def _wall_seconds(run_json: Path) -> tuple[float | None, bool]:
    """A training's wall time (data, training with selection, evaluation: ``run.json``'s ``stages_s``),
    and whether it is the whole of it: a training resumed across sessions counts its earlier calls
    only where its training records ``seconds_total`` (None, or absent in runs from before that
    record: only the calls since the last resume that did not know the earlier time)."""
    if not run_json.is_file():
        return None, False
    info = json.loads(run_json.read_text())
    stages = info.get("stages_s")
    whole = bool(info.get("train_reused_from")) or info.get("train", {}).get("seconds_total") is not None
    return (float(sum(stages.values())) if stages else None), whole


def load_bc(root: Path) -> dict[str, list[dict]]:
    """task_robot -> results of every BC run (sorted: baseline first, then by name). A run is named
    by its ``run.json`` (:func:`run_identity`); the folder name only for a run without one. A
    ``seeds=[...]`` run enters the single-run pages with its lowest finished seed (labelled so), and
    carries every finished seed's results in ``_seeds`` (lowest first; a one-training run: itself)
    for the pages that aggregate seeds (density, tasks; ``report_competence`` reads its own). Each
    task of a multi-task run enters that task's group as ``<name>-multitask``."""
    runs = defaultdict(list)
    for (run_dir, task), paths in _evaluations(root).items():
        res = load_results(paths[0])
        res["_seeds"] = [res, *(load_results(p) for p in paths[1:])]
        for seed_res, path in zip(res["_seeds"], paths, strict=True):  # each training's folder and wall time
            seed_res["_dir"] = str(path.parents[2] if task else path.parents[1])
            seed_res["_wall_s"], seed_res["_wall_whole"] = _wall_seconds(Path(seed_res["_dir"]) / "run.json")
        seed_dir = paths[0].parents[2] if task else paths[0].parents[1]  # the run folder or its seed<k>
        is_seed = seed_dir != run_dir
        info_path = seed_dir / "run.json"
        info = json.loads(info_path.read_text()) if info_path.is_file() else None
        name = run_identity(info) if info is not None else run_dir.name
        name = name.removesuffix(f"/{seed_dir.name}") if is_seed else name  # a seed's explicit name: <run>/seed<k>
        group = run_dir.parent.name
        if task is not None:
            name, group = f"{name}-multitask", f"{task}_{group.rsplit('_', 1)[-1]}"
        res["_run"], res["_config"] = name, None if info is None else info["config"]
        if is_seed:
            res["policy"] = {**res["policy"], "label": f"{name} ({seed_dir.name})"}
        runs[group].append(res)
    for group in runs.values():
        group.sort(key=lambda r: (r["_run"] != "baseline", r["_run"]))
    return dict(runs)


def drop_table(results: list[dict]) -> str:
    """Paper Table 5, one row per run: the relative drop inside each training interval
    ``(max(S_a1, S_a2) - S_unseen) / max(S_a1, S_a2)`` and their mean."""
    intervals = [tuple(d["interval"]) for d in results[0]["relative_drops"]]
    head = "| run | mean drop | " + " | ".join(f"[{a:+.0f}, {b:+.0f}]" for a, b in intervals) + " |"
    lines = [head, "|---|---|" + "---|" * len(intervals)]
    for r in results:
        drops = {tuple(d["interval"]): d["drop"] for d in r["relative_drops"]}
        cells = [format_rate(drops.get(interval)) for interval in intervals]
        name = r["policy"]["label"]
        lines.append(f"| {name} | **{format_rate(r['summary']['relative_drop_mean'])}** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _two_panels(path: Path, title: str, xlabel: str, ylabels: tuple[str, str], draw) -> Path:
    """A 1x2 figure: ``draw(axes)`` plots; then the axis labels (grids, legends: :func:`ablations.figure`)."""

    def labelled(axes):
        draw(axes)
        for ax, ylabel in zip(axes, ylabels, strict=True):
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)

    return ablations.figure(path, 2, labelled, title)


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


def _by_run(groups: dict[str, list[dict]]) -> dict[str, dict[str, dict]]:
    return {group: {r["_run"]: r for r in results} for group, results in groups.items()}


#: Pairs of competence runs compared on identical episodes (run names under the competence root).
COMPETENCE_PAIRS = [
    ("camvla", "baseline"),  # the main comparison (outputs/competence, seed k vs seed k)
    ("camvla", "camvla_dagger"),  # Table 6: predicted vs ground-truth rotation, the same weights
    ("camvla_star", "camvla"),  # calibrated (camera-frame) state vs base-frame state
    ("camvla_ddagger", "camvla_star"),
    ("camvla_dagger", "baseline"),  # camera-frame actions with a perfect hand-eye vs base-frame actions
    ("e6_baseline_aux", "e3_baseline_t01 (last)"),  # the auxiliary object loss (outputs/exp)
    ("e3_baseline_t01 (last)", "e4_camvla_t01"),
    ("e4_camvla_t01", "e1_camvla_12k"),  # the keypoint temperature
    ("e1_camvla_12k (refresh_episode)", "e1_camvla_12k"),  # keeping the first frame's hand-eye
]


def write_report(
    bc_root: Path,
    ppo_root: Path,
    out: Path,
    ablations_root: Path | None = None,
    competence_roots: list[Path] | None = None,
    ppo_recipe_root: Path | None = None,
) -> Path:
    """Write ``out/README.md`` and the ablation pages it links; returns the index's path."""
    out.mkdir(parents=True, exist_ok=True)
    page = [
        "# camvla_suite results",
        "",
        f"Regenerated by `python experiments/report.py --bc {bc_root} --ablations {ablations_root}` from finished",
        "runs. A `seeds=[...]` run enters the single-run tables below and the ablation pages with its lowest",
        "seed (labelled); [competence.md](competence.md) aggregates every seed, with paired tests.",
        "",
    ]
    competence = report_competence.page(competence_roots, COMPETENCE_PAIRS) if competence_roots else None
    if competence is not None:
        (out / "competence.md").write_text(competence)
        page += ["- [Behaviour-cloning competence on Lift: the ladder, seeds, paired tests](competence.md)", ""]
    bc_groups = load_bc(bc_root)
    bc = _by_run(bc_groups)
    extra = {name: {} for name in ("noise", "drift", "off_orbit")}
    if ablations_root is not None:
        extra = {name: _by_run(load_bc(ablations_root / name)) for name in extra}
    pages = {
        "variants.md": ablations.variants_page(bc, out, plot_success_vs_azimuth),
        "density.md": ablations.density_page(bc, out, drop_table),
        "multitask.md": ablations.multitask_page(bc, out),
        "noise.md": ablations.noise_page(extra["noise"], bc, out),
        "pose_features.md": ablations.pose_features_page(bc, out),
        "drift.md": ablations.drift_page(extra["drift"], bc, out),
        "off_orbit.md": ablations.off_orbit_page(extra["off_orbit"], bc, out),
    }
    for name, text in pages.items():
        if text is None:  # no finished run yet: say how to make them
            title, command = ablations.NOT_RUN[name]
            text = f"# {title}\n\nNo finished runs yet: `{command}`, then `python experiments/report.py`.\n"
        (out / name).write_text(text)
    page += ["## Ablations", ""]
    for name, text in pages.items():
        title = ablations.NOT_RUN[name][0]
        page.append(f"- [{title}]({name})" + ("" if text is not None else " (not run yet)"))
    page += [""]
    for group, results in bc_groups.items():
        main_runs = [r for r in results if "-" not in r["_run"]]  # the ablation pages show the others
        if not main_runs:  # e.g. a task with only its state bound so far (Table 1 shows it)
            continue
        r0 = main_runs[0]
        eps = r0["per_view"][0]["episodes"] if r0["per_view"] else 0
        page += [
            f"## Behaviour cloning: {group}",
            "",
            f"{r0['summary']['views']} test views ({r0['summary']['views_seen']} seen in training, "
            f"{r0['summary']['views_unseen']} unseen) x {eps} episodes; means are over views.",
            "",
            format_table(main_runs),
            "",
        ]
        plot = plot_success_vs_azimuth(main_runs, out / f"bc_{group}_success_vs_azimuth.png")
        page += [f"![success vs azimuth]({plot.name})", ""]
        page += [f"### Relative drop per training interval ({group}; paper Table 5)", "", drop_table(main_runs), ""]
        he = plot_hand_eye(main_runs, out / f"bc_{group}_hand_eye_error.png")
        if he is not None:
            page += [f"### Hand-eye error vs azimuth ({group})", "", f"![hand-eye error]({he.name})", ""]
    ppo = report_ppo.page(ppo_root, out, ppo_recipe_root or report_ppo.RECIPE_ROOT)
    if ppo is not None:
        (out / "ppo.md").write_text(ppo + "\n")
        page += ["## PPO fine-tuning", "", "- [Residual PPO on the BC policies, camera vs base frame](ppo.md)", ""]
    index = out / "README.md"
    index.write_text("\n".join(page))
    return index


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bc", default="outputs/bc", type=Path)
    parser.add_argument("--ablations", default="outputs/ablations", type=Path)
    parser.add_argument("--ppo", default="outputs/ppo", type=Path)
    parser.add_argument("--ppo-recipe", default=None, type=Path, help="PPO recipe experiments (test=false)")
    parser.add_argument(
        "--competence",
        nargs="+",
        default=[Path("outputs/competence"), Path("outputs/exp")],
        type=Path,
        help="folders of competence runs: the main comparison first, then the ladder and diagnostics",
    )
    parser.add_argument("--out", default="reports", type=Path)
    args = parser.parse_args(argv)
    print(f"wrote {write_report(args.bc, args.ppo, args.out, args.ablations, args.competence, args.ppo_recipe)}")


if __name__ == "__main__":
    main()
