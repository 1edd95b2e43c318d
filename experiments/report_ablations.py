"""The ablation pages of ``reports/`` (one markdown table and one PNG per ablation), from finished runs.

Each ``*_page`` function takes the loaded runs and the output folder and returns the page's
markdown, or ``None`` when no run of that ablation exists yet. Runs are found by the names
``experiments/bc.py`` gives them (:func:`bc.run_name`): ``camvla-train30``, ``camvla-fused-detach``,
``camvla_dagger-noise5-train30``, ``baseline-drift``, ``camvla-train15_el25``. A page lists the runs
its table still lacks, with the command that completes them.

Comparisons between an evaluation-only ablation and the default runs (noise, drift, off-orbit) are
on matched episodes: the same azimuths and the same evaluation seeds (the same object placements).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import report_competence as competence

from camvla_suite import tasks as camvla_tasks
from camvla_suite.stats import format_rate, wilson_interval

VARIANTS = ("baseline", "camvla", "camvla_dagger", "camvla_star", "camvla_ddagger")
DENSITY_VARIANTS = ("baseline", "camvla", "camvla_dagger")
INTERVALS = (15, 30, 45)
TASKS = tuple(camvla_tasks.TASKS)  # the registry's order (paper Table 1)
HEAD_VARIANTS = ("camvla", "camvla-rotonly", "camvla-detach", "camvla-fused", "camvla-fused-detach")
OFF_ORBIT = ("train15_el25", "train15_el60", "train15_r0.9", "train15_r1.25")
OFF_ORBIT_LABELS = {
    "train15_el25": "elevation 25",
    "train15_el60": "elevation 60",
    "train15_r0.9": "radius x0.9",
    "train15_r1.25": "radius x1.25",
}

#: page -> (title, the command that makes its runs)
NOT_RUN = {
    "variants.md": (
        "State / action / hand-eye-source variants (paper Table 6)",
        "python experiments/bc.py -m ablation=variants",
    ),
    "density.md": (
        "Training-view density (paper Table 4; Table 5 per interval)",
        "python experiments/bc.py -m ablation=density",
    ),
    "multitask.md": (
        "Tasks (paper Table 1): single- and multi-task policies, state bound, seen and unseen views",
        "python experiments/bc.py -m ablation=multitask",
    ),
    "noise.md": ("Robustness to hand-eye rotation noise", "python experiments/bc.py -m ablation=noise"),
    "pose_features.md": (
        "Pose representation and feature source of the geometric head",
        "python experiments/bc.py -m ablation=pose && python experiments/bc.py -m ablation=features",
    ),
    "drift.md": ("A drifting hand-held camera (beyond the paper)", "python experiments/bc.py -m ablation=drift"),
    "off_orbit.md": (
        "Views off the training orbit (beyond the paper)",
        "python experiments/bc.py -m ablation=off_orbit",
    ),
}
Runs = dict[str, dict]  # run name -> results.json of one task group
HEAD_NOTE = (
    "rot / trans err: the geometric head's prediction against info['T_base_cam'] along the rollouts, "
    "also when the executed rotation is the ground truth (dagger variants)."
)


def num(x, fmt: str = ".2f") -> str:
    return "n/a" if x is None else format(x, fmt)


def matched_success(results: dict, like: dict, azimuths: Iterable[float] | None = None) -> float | None:
    """Success of ``results`` on the episodes ``like`` also ran (same azimuth, same seed), optionally
    only those at ``azimuths``; None when ``results`` lacks one of them."""
    keep = None if azimuths is None else {round(a, 6) for a in azimuths}
    keys = {
        (round(e["azimuth_deg"], 6), e["seed"])
        for e in like["episodes"]
        if keep is None or round(e["azimuth_deg"], 6) in keep
    }
    hits = [e["success"] for e in results["episodes"] if (round(e["azimuth_deg"], 6), e["seed"]) in keys]
    return float(np.mean(hits)) if keys and len(hits) == len(keys) else None


def _rate(summary: dict, key: str) -> str:
    """A success rate of a run's summary with its Wilson interval (as evaluated)."""
    return format_rate(summary[key], ci=summary.get(f"{key}_ci95"))


def mean_success(results: dict) -> float:
    return float(np.mean([e["success"] for e in results["episodes"]]))


def compute_note(runs: Iterable[dict]) -> list[str]:
    """How long the finished runs behind a table took on this machine: the sum of their wall times
    (a multi-task training counted once), how many had none recorded, and whether it is a lower bound
    (runs from before trainings resumed across sessions recorded their earlier sessions)."""
    seeds = {r["_dir"]: r for run in runs for r in run.get("_seeds", [run]) if "_dir" in r}
    known = [r for r in seeds.values() if r.get("_wall_s") is not None]
    if not known:
        return []
    unknown = len(seeds) - len(known)
    partial = sum(not r.get("_wall_whole", True) for r in known)
    runs_text = f"{len(known)} run{'s' * (len(known) != 1)}"
    note = (
        f"Compute: {runs_text} (one per training seed; an evaluation-only run on another's weights counts its "
        f"evaluation), {sum(r['_wall_s'] for r in known) / 3600:.1f} h of wall time on the 2-core CPU (data, "
        "training with checkpoint selection, evaluation" + (f"; {unknown} runs without a record)." if unknown else ").")
    )
    if partial:
        note += (
            f" A lower bound: {partial} of these trained before a resumed training recorded its earlier "
            "sessions, and any of them that was resumed counts only its last session's training."
        )
    return [note, ""]


def missing_note(missing: Iterable[str], command: str) -> list[str]:
    missing = list(missing)
    if not missing:
        return []
    return [f"Not run yet: {', '.join(missing)}. `{command}` runs them (finished runs are skipped).", ""]


def figure(path: Path, panels: int, draw: Callable, title: str, width: float = 5.0) -> Path:
    """A 1 x ``panels`` figure: ``draw(axes)`` plots, then grids, legends and the title; saved to ``path``."""
    fig, axes = plt.subplots(1, panels, figsize=(width * panels, 3.6), squeeze=False)
    draw(axes[0])
    for ax in axes[0]:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0] and ax.get_legend() is None:  # draw() may place its own
            ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bars(
    ax, groups: list[str], series: dict[str, list], ylabel: str, scale: float = 100.0, intervals: dict | None = None
) -> None:
    """Grouped bars, one colour per series; ``intervals[label][i]`` = ``(low, high)`` (or None) draws
    that bar's 95% interval as an error bar."""
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(groups))
    for i, (label, values) in enumerate(series.items()):
        heights = np.array([np.nan if v is None else scale * v for v in values])
        xs = x + (i - (len(series) - 1) / 2) * width
        ax.bar(xs, heights, width, label=label, color=f"C{i}")
        spans = (intervals or {}).get(label)
        if spans:
            lo = [np.nan if s is None else scale * s[0] for s in spans]
            hi = [np.nan if s is None else scale * s[1] for s in spans]
            yerr = np.array([heights - lo, hi - heights])
            ax.errorbar(xs, heights, yerr=np.nan_to_num(yerr), fmt="none", ecolor="k", capsize=2, lw=0.8)
    ax.set_xticks(x, groups, fontsize=8)
    ax.set_ylabel(ylabel)


def _row(cells: Iterable) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header: list[str], rows: list[list]) -> list[str]:
    return [_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows), ""]


def _groups_with(bc: dict[str, Runs], names: Iterable[str]):
    """``(group, runs, present)`` for every task group holding at least two of ``names`` (in order)."""
    names = list(names)
    for group, runs in bc.items():
        present = [runs[n] for n in names if n in runs]
        if len(present) >= 2:
            yield group, runs, present


# ------------------------------------------------------------------------------------------------
# Table 6: the five variants
# ------------------------------------------------------------------------------------------------
def variants_page(bc: dict[str, Runs], out: Path, plot_success) -> str | None:
    lines = [f"# {NOT_RUN['variants.md'][0]}", ""]
    found = False
    for group, runs, have in _groups_with(bc, VARIANTS):
        found = True
        rows = []
        for r in have:
            p, s = r["policy"], r["summary"]
            rows.append(
                [
                    r["_run"],
                    p.get("state_frame", "base"),
                    p["action_frame"],
                    p["hand_eye_at_execution"],
                    _rate(s, "success_seen"),
                    _rate(s, "success_unseen"),
                    format_rate(s["relative_drop_mean"]),
                    num(s["rot_err_deg"]),
                    num(s["trans_err_cm"]),
                ]
            )
        header = ["variant", "state frame", "action frame", "hand-eye at execution", "success seen"]
        header += ["success unseen", "relative drop", "rot err (deg)", "trans err (cm)"]
        plot = plot_success(have, out / f"variants_{group}.png")
        lines += [f"## {group}", "", HEAD_NOTE, "", *_table(header, rows), f"![success vs azimuth]({plot.name})", ""]
        lines += missing_note([v for v in VARIANTS if v not in runs], "python experiments/bc.py -m ablation=variants")
    return "\n".join(lines) if found else None


# ------------------------------------------------------------------------------------------------
# Table 4: training-view density
# ------------------------------------------------------------------------------------------------
def _density_name(variant: str, interval: int) -> str:
    return variant if interval == 15 else f"{variant}-train{interval}"


def density_page(bc: dict[str, Runs], out: Path, drop_table) -> str | None:
    """Table 4 over every finished training seed (mean +- std [t-interval]; one seed: its clustered Wilson), Table 5
    per interval, and the paired tests of the paper's claims on identical episodes."""
    lines = [f"# {NOT_RUN['density.md'][0]}", ""]
    found = False
    for group, runs in bc.items():
        if not any(_density_name(v, i) in runs for v in DENSITY_VARIANTS for i in (30, 45)):
            continue
        found = True
        rows, missing, seeded = [], [], []
        for interval in INTERVALS:
            for v in DENSITY_VARIANTS:
                name = _density_name(v, interval)
                if name not in runs:
                    missing.append(name)
                    continue
                results = runs[name].get("_seeds", [runs[name]])
                seeded.append({"name": name, "results": results})
                rot = competence.mean_present(r["summary"]["rot_err_deg"] for r in results)
                trans = competence.mean_present(r["summary"]["trans_err_cm"] for r in results)
                rows.append(
                    [
                        f"{interval} deg",
                        v,
                        len(results),
                        competence.rate_cell(results, "success_seen"),
                        competence.rate_cell(results, "success_unseen"),
                        competence.drop_over_seeds(results),
                        num(rot),
                        num(trans),
                    ]
                )
        header = ["training interval", "variant", "seeds", "success seen", "success unseen", "relative drop"]
        header += ["rot err (deg)", "trans err (cm)"]

        def draw(axes, runs=runs):
            for i, v in enumerate(DENSITY_VARIANTS):
                got = [(k, runs[_density_name(v, k)]) for k in INTERVALS if _density_name(v, k) in runs]
                got = [(k, r.get("_seeds", [r])) for k, r in got]
                xs = [k for k, _ in got]
                unseen = [100 * np.array([r["summary"]["success_unseen"] for r in rs]) for _, rs in got]
                std = [u.std(ddof=1) if u.size > 1 else 0.0 for u in unseen]
                shifted = [x + (i - 1) * 0.6 for x in xs]  # side by side: the bars do not overlap
                axes[0].errorbar(
                    shifted, [u.mean() for u in unseen], yerr=std, fmt="o-", color=f"C{i}", capsize=3, label=v
                )
                err = [(k, competence.mean_present(r["summary"]["rot_err_deg"] for r in rs)) for k, rs in got]
                err = [(k, e) for k, e in err if e is not None]
                if err:
                    axes[1].plot(*zip(*err, strict=True), "o-", color=f"C{i}", label=v)
            labels = ("unseen-view success (%)", "hand-eye rotation error (deg)")
            for ax, label in zip(axes, labels, strict=True):
                ax.set_xticks(INTERVALS)
                ax.set_xlabel("training-view interval (deg)")
                ax.set_ylabel(label)

        title = f"{group}: fewer training views (mean +- std over seeds)"
        plot = figure(out / f"density_{group}.png", 2, draw, title)
        lines += [f"## {group}", "", HEAD_NOTE, "", *_table(header, rows), f"![density]({plot.name})", ""]
        pairs = [(_density_name("camvla", i), _density_name("baseline", i)) for i in INTERVALS]
        pairs += [(_density_name("camvla_dagger", i), _density_name("camvla", i)) for i in INTERVALS]
        pairs += [(v, _density_name(v, i)) for v in DENSITY_VARIANTS for i in (30, 45)]
        tests = competence.comparisons(seeded, pairs)
        if tests:
            lines += [
                "### Paired tests of the paper's claims",
                "",
                "CamVLA vs the baseline and predicted vs ground-truth rotation at each density; denser vs sparser",
                "training views per variant. Episodes are matched by view and placement, seed k against seed k:",
                "`seen` are the views both runs trained on, `unseen` the views neither did (so for 15 vs 30 deg",
                "the unseen row is the views off the 15-deg grid).",
                "",
                tests,
                "",
            ]
        for interval in (30, 45):
            have = [runs[_density_name(v, interval)] for v in DENSITY_VARIANTS if _density_name(v, interval) in runs]
            if have:
                lines += [f"### Relative drop per {interval}-deg interval (lowest seed)", "", drop_table(have), ""]
        lines += compute_note(runs[n] for n in (r["name"] for r in seeded))
        lines += missing_note(missing, "python experiments/bc.py -m ablation=density")
    return "\n".join(lines) if found else None


# ------------------------------------------------------------------------------------------------
# Table 1: tasks
# ------------------------------------------------------------------------------------------------
#: paper Table 1's competence targets on a task's training views, before its comparison is read
STATE_TARGET, CAMVLA_TARGET = 0.90, 0.70
MULTI_COMMAND = "python experiments/bc.py tasks=[Lift,Stack,PickPlaceCan,Door,NutAssemblySquare] policy=<variant>"
STATE_COMMAND = 'python experiments/bc.py env=<task> policy=state train.steps=5000 "eval.views=[0]" eval.episodes=100'


def _state_bound(runs: Runs) -> dict | None:
    """The privileged-state run of a task group (``policy=state``, any evaluation views)."""
    return next((r for name, r in sorted(runs.items()) if name.startswith("state")), None)


def _seeds_of(r: dict | None) -> list[dict]:
    return [] if r is None else r.get("_seeds", [r])


def _state_recipe(r: dict) -> str:
    """What a state-bound run trained on, from its run.json config: demos (and their noise), steps,
    widths and the object rotation input, e.g. ``300 demos, 50,000 steps, 512x512 / 512, object rotation matrix``."""
    config = r.get("_config")
    if config is None:
        return "recipe not recorded"
    data, p = config["data"], config["policy"]
    demos = f"{data['n_demos']} demos" + (f" (noise {data['noise']:g})" if data.get("noise") else "")
    widths = f"{'x'.join(map(str, p['hidden']))} / {'x'.join(map(str, p['head_hidden']))}"
    return f"{demos}, {config['train']['steps']:,} steps, {widths}, object rotation {p.get('object_rotation', 'quat')}"


def multitask_page(bc: dict[str, Runs], out: Path) -> str | None:
    """Paper Table 1: per task, the state bound, the single-task baseline and CamVLA on seen and unseen
    views (over seeds), the multi-task policies, whether the competence targets are met, and the
    paired tests (CamVLA vs baseline; multi- vs single-task) on identical episodes."""
    by_task = {g.rsplit("_", 1)[0]: runs for g, runs in bc.items() if "_" in g and "+" not in g}
    if sum(t in by_task for t in TASKS) < 2:
        return None
    columns = [("baseline", "success_seen"), ("baseline", "success_unseen"), ("camvla", "success_seen")]
    columns += [("camvla", "success_unseen"), ("baseline-multitask", "success_unseen")]
    columns += [("camvla-multitask", "success_unseen")]
    rows, missing, tested = [], [], []
    series = {v: [] for v in ("baseline", "camvla", "baseline-multitask", "camvla-multitask")}
    intervals = {v: [] for v in series}
    state_bounds = []  # (rate, low, high) per task, or None
    for task in TASKS:
        runs = by_task.get(task, {})
        state = _state_bound(runs)
        cells = [competence.rate_cell(_seeds_of(state), "success_seen") if state else "n/a"]
        for variant, key in columns:
            results = _seeds_of(runs.get(variant))
            cells.append(competence.rate_cell(results, key) if results else "n/a")
        for v in series:
            results = _seeds_of(runs.get(v))
            span = competence.rate_interval(results, "success_unseen")
            series[v].append(None if span is None else span[0])
            intervals[v].append(None if span is None else span[1:])
            if not results:
                missing.append(f"{task}/{v}")
            else:
                tested.append({"name": f"{task}: {v}", "results": results})
        if state is None:
            missing.append(f"{task}/state")
        state_ok = None if state is None else np.mean([r["summary"]["success_seen"] for r in _seeds_of(state)])
        camvla = _seeds_of(runs.get("camvla"))
        camvla_ok = np.mean([r["summary"]["success_seen"] for r in camvla]) if camvla else None
        verdict = [
            "n/a" if x is None else ("met" if x >= target else f"**not met** ({100 * x:.0f}%)")
            for x, target in ((state_ok, STATE_TARGET), (camvla_ok, CAMVLA_TARGET))
        ]
        state_bounds.append(competence.rate_interval(_seeds_of(state), "success_seen"))
        seeds = " / ".join(str(len(_seeds_of(r))) for r in (state, runs.get("baseline"), runs.get("camvla")))
        rows.append([task, seeds, *cells, " / ".join(verdict)])
    # the mean over tasks of the unseen columns (the table's point), like for like: baseline and CamVLA
    # over the tasks both single-task rows have run, the two multi-task rows over those both have run
    means, shared = [], []
    for pair in (("baseline", "camvla"), ("baseline-multitask", "camvla-multitask")):
        both = [i for i in range(len(TASKS)) if all(series[v][i] is not None for v in pair)]
        means += [format_rate(np.mean([series[v][i] for i in both])) if both else "n/a" for v in pair]
        shared.append(", ".join(TASKS[i] for i in both) or "none")
    label = f"**mean over the tasks both ran** (single-task: {shared[0]}; multi-task: {shared[1]})"
    rows.append([label, "", "", "", means[0], "", means[1], means[2], means[3], ""])

    def draw(axes):
        _bars(axes[0], list(TASKS), series, "success on unseen views (%)", intervals=intervals)
        x = [i for i, b in enumerate(state_bounds) if b is not None]
        if x:  # the privileged-state bound as a bar-wide mark over each task's group
            y = [100 * state_bounds[i][0] for i in x]
            label = "state bound (object state, no image)"
            axes[0].hlines(y, np.array(x) - 0.4, np.array(x) + 0.4, colors="k", linestyles="--", label=label)
        axes[0].set_xlim(-0.5, len(TASKS) - 0.5)
        axes[0].set_ylim(0, 105)
        axes[0].legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=5, frameon=False)

    plot = figure(out / "multitask.png", 1, draw, "single- and multi-task policies per task (unseen views)", width=8)
    header = ["task", "seeds: state / baseline / CamVLA", "state bound", "baseline seen", "baseline unseen"]
    header += ["CamVLA seen", "CamVLA unseen"]
    header += ["multi-task baseline unseen", "multi-task CamVLA unseen", "targets: state >= 90% / CamVLA seen >= 70%"]
    lines = [f"# {NOT_RUN['multitask.md'][0]}", ""]
    lines += [
        "Single-task policies per task and one language-conditioned multi-task policy over the five, each on",
        "its task's test grid. Cells over seeds: mean +- std [95% t-interval]; one seed: the run's Wilson",
        "interval at the effective n of its placements (every view shares them), with the pooled episodes.",
        "The state bound reads the object state, no image (its evaluation views as run).",
        "",
    ]
    lines += _table(header, rows) + [f"![tasks]({plot.name})", ""]
    recipes = [f"{t}: {_state_recipe(s)}" for t in TASKS for s in [_state_bound(by_task.get(t, {}))] if s is not None]
    if recipes:
        lines += ["State-bound recipes (trunk / head widths): " + "; ".join(recipes) + ".", ""]
    pairs = [(f"{t}: camvla", f"{t}: baseline") for t in TASKS]
    pairs += [(f"{t}: {v}-multitask", f"{t}: {v}") for t in TASKS for v in ("baseline", "camvla")]
    tests = competence.comparisons(tested, pairs)
    if tests:
        lines += ["Paired tests on identical episodes (seed k against seed k; exact McNemar):", "", tests, ""]
    used = [by_task[t][v] for t in TASKS for v in (*series, "state") if v in by_task.get(t, {})]
    used += [s for t in TASKS for s in [_state_bound(by_task.get(t, {}))] if s is not None]
    lines += compute_note(used)
    lines += missing_note(missing, "python experiments/bc.py -m ablation=multitask")
    if any(m.endswith("-multitask") for m in missing):
        state_note = "each task's exact command is in experiments/campaigns/tables.yaml; NutAssemblySquare's differs"
        lines += [f"The multi-task rows: `{MULTI_COMMAND}`; the state bound: `{STATE_COMMAND}` ({state_note}).", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# Noise sweep
# ------------------------------------------------------------------------------------------------
def noise_page(noise: dict[str, Runs], bc: dict[str, Runs], out: Path) -> str | None:
    lines = [f"# {NOT_RUN['noise.md'][0]}", ""]
    found = False
    for group, runs in noise.items():
        sweep = sorted(runs.values(), key=lambda r: r["config"]["noise_deg"])
        if not sweep:
            continue
        found = True
        levels = [r["config"]["noise_deg"] for r in sweep]
        success = [mean_success(r) for r in sweep]
        refs = {name: bc.get(group, {}).get(name) for name in ("baseline", "camvla")}
        refs = {n: matched_success(r, sweep[0]) for n, r in refs.items() if r is not None}
        eps = len(sweep[0]["episodes"])
        rows = [[f"{d:g}", format_rate(s, len(r["episodes"]))] for d, s, r in zip(levels, success, sweep, strict=True)]
        views = sweep[0]["summary"]["views"]

        def draw(axes, levels=levels, success=success, refs=refs, sweep=sweep):
            ax = axes[0]
            n = [len(r["episodes"]) for r in sweep]
            ci = [wilson_interval(round(s * k), k) for s, k in zip(success, n, strict=True)]
            err = [[100 * (s - lo) for s, (lo, _) in zip(success, ci, strict=True)],
                   [100 * (hi - s) for s, (_, hi) in zip(success, ci, strict=True)]]  # fmt: skip
            ax.errorbar(levels, [100 * s for s in success], yerr=err, fmt="o-", color="C1", capsize=2,
                        label="CamVLA, ground truth + noise (95% Wilson)")  # fmt: skip
            styles = {"baseline": ("C0", "--"), "camvla": ("C2", ":")}
            for n, level in refs.items():
                if level is not None:
                    label = {"baseline": "baseline", "camvla": "CamVLA, own head"}[n]
                    ax.axhline(100 * level, color=styles[n][0], ls=styles[n][1], label=f"{label} ({100 * level:.0f}%)")
            ax.set_xlabel("injected rotation noise (deg, re-sampled every step)")
            ax.set_ylabel("success (%)")
            ax.set_ylim(0, 100)

        plot = figure(out / f"noise_{group}.png", 1, draw, f"{group}: {views} views x {eps // views} episodes", 8)
        ref_text = ", ".join(f"{n} {format_rate(v, eps)}" for n, v in refs.items() if v is not None)
        lines += [
            f"## {group}",
            "",
            f"{views} views x {eps // views} episodes per level ({eps} rollouts); on the same episodes: {ref_text}.",
            "The executed rotation is the ground truth turned by exactly the level about a random axis, drawn anew "
            "every step (tests/test_evaluation.py checks the angle).",
            "",
            *_table(["noise (deg)", "success"], rows),
            f"![noise]({plot.name})",
            "",
        ]
    return "\n".join(lines) if found else None


# ------------------------------------------------------------------------------------------------
# Pose representation and feature source
# ------------------------------------------------------------------------------------------------
def _policy_options(r: dict) -> dict:
    """The head options of a run: from its run.json config, or (a run saved without one) its name."""
    config = r.get("_config")
    if config is not None:
        p = config["policy"]
        return {
            k: p.get(k, d)
            for k, d in (("geo_rotation_only", False), ("geo_features", "encoder"), ("geo_detach", False))
        }
    name = r["_run"]
    return {"geo_rotation_only": "rotonly" in name, "geo_features": "fused" if "fused" in name else "encoder",
            "geo_detach": "detach" in name}  # fmt: skip


def pose_features_page(bc: dict[str, Runs], out: Path) -> str | None:
    lines = [f"# {NOT_RUN['pose_features.md'][0]}", ""]
    found = False
    for group, runs, have in _groups_with(bc, HEAD_VARIANTS):
        found = True
        rows, unseen, rot_err = [], [], []
        for r in have:
            seeds = _seeds_of(r)
            p = _policy_options(r)
            unseen.append(competence.rate_interval(seeds, "success_unseen"))  # the plot's bars: the table's cells
            rot_err.append(competence.mean_present(x["summary"]["rot_err_deg"] for x in seeds))
            rows.append(
                [
                    r["_run"],
                    "rotation only" if p["geo_rotation_only"] else "6-DoF",
                    p["geo_features"],
                    "yes" if p["geo_detach"] else "no",
                    len(seeds),
                    competence.rate_cell(seeds, "success_seen"),
                    competence.rate_cell(seeds, "success_unseen"),
                    num(rot_err[-1]),
                    num(competence.mean_present(x["summary"]["trans_err_cm"] for x in seeds)),
                ]
            )
        header = ["run", "pose", "features", "detach", "seeds", "success seen", "success unseen"]
        header += ["rot err (deg)", "trans err (cm)"]
        names = [r["_run"] for r in have]

        def draw(axes, names=names, unseen=unseen, rot_err=rot_err):
            rates = [None if u is None else u[0] for u in unseen]
            spans = [None if u is None else u[1:] for u in unseen]
            _bars(axes[0], names, {"unseen": rates}, "success unseen (%)", intervals={"unseen": spans})
            _bars(axes[1], names, {"rotation": rot_err}, "closed-loop rot err (deg)", 1.0)
            for ax in axes:
                ax.tick_params(axis="x", labelrotation=20)

        plot = figure(out / f"pose_features_{group}.png", 2, draw, f"{group}: geometric-head ablations", 6)
        lines += [f"## {group}", "", *_table(header, rows), f"![head ablations]({plot.name})", ""]
        seeded = [{"name": r["_run"], "results": _seeds_of(r)} for r in have]
        tests = competence.comparisons(seeded, [(n, "camvla") for n in HEAD_VARIANTS[1:]])
        if tests:
            lines += ["Against CamVLA (6-DoF, encoder features, no detach), on identical episodes:", "", tests, ""]
        detach = competence.comparisons(seeded, [("camvla-fused-detach", "camvla-fused")])
        if detach:
            lines += ["Detach with fused features (the other half of features x detach):", "", detach, ""]
        lines += compute_note(have)
        missing = [n for n in HEAD_VARIANTS if n not in runs]
        lines += missing_note([n for n in missing if "rotonly" in n], "python experiments/bc.py -m ablation=pose")
        lines += missing_note(
            [n for n in missing if "rotonly" not in n], "python experiments/bc.py -m ablation=features"
        )
    return "\n".join(lines) if found else None


# ------------------------------------------------------------------------------------------------
# Beyond the paper: drift, off-orbit views
# ------------------------------------------------------------------------------------------------
def drift_page(drift: dict[str, Runs], bc: dict[str, Runs], out: Path) -> str | None:
    lines = [f"# {NOT_RUN['drift.md'][0]}", ""]
    found = False
    for group, runs in drift.items():
        pairs = [
            (n, runs[f"{n}-drift"], bc.get(group, {}).get(n)) for n in ("baseline", "camvla") if f"{n}-drift" in runs
        ]
        if not pairs:
            continue
        found = True
        rows = []
        for name, moving, static in pairs:
            s = moving["summary"]
            still = [None, None]
            if static is not None:
                views = moving["per_view"]
                still = [
                    matched_success(static, moving, [v["azimuth_deg"] for v in views if v["seen"] == b])
                    for b in (True, False)
                ]
            rows.append(
                [
                    name,
                    format_rate(still[0]),
                    format_rate(still[1]),
                    format_rate(s["success_seen"]),
                    format_rate(s["success_unseen"]),
                    num(s["rot_err_deg"]),
                ]
            )
        header = [
            "policy",
            "static seen",
            "static unseen",
            "drifting seen",
            "drifting unseen",
            "rot err drifting (deg)",
        ]
        amplitude = pairs[0][1]["config"].get("drift_amplitude_deg")

        def draw(axes, pairs=pairs):
            for i, (name, moving, static) in enumerate(pairs):
                az = [v["azimuth_deg"] for v in moving["per_view"]]
                success = [100 * v["success"] for v in moving["per_view"]]
                axes[0].plot(az, success, "o--", color=f"C{i}", label=f"{name} drifting")
                if static is not None:
                    still = [matched_success(static, moving, [a]) for a in az]
                    axes[0].plot(
                        az,
                        [np.nan if x is None else 100 * x for x in still],
                        "-",
                        color=f"C{i}",
                        alpha=0.6,
                        label=f"{name} static",
                    )
            axes[0].set_xlabel("camera azimuth at reset (deg)")
            axes[0].set_ylabel("success (%)")
            axes[0].set_ylim(0, 100)

        title = f"{group}: camera drifting during the episode (azimuth amplitude {amplitude:g} deg)"
        plot = figure(out / f"drift_{group}.png", 1, draw, title, 8)
        lines += [
            f"## {group}",
            "",
            f"{pairs[0][1]['summary']['views']} views, {len(pairs[0][1]['episodes'])} rollouts per policy; static = "
            "the same episodes with the camera still (the default runs).",
            "",
            *_table(header, rows),
            f"![drift]({plot.name})",
            "",
        ]
        lines += missing_note(
            [f"{n}-drift" for n in ("baseline", "camvla") if f"{n}-drift" not in runs],
            "python experiments/bc.py -m ablation=drift",
        )
    return "\n".join(lines) if found else None


def off_orbit_page(off: dict[str, Runs], bc: dict[str, Runs], out: Path) -> str | None:
    lines = [f"# {NOT_RUN['off_orbit.md'][0]}", ""]
    found = False
    for group, runs in off.items():
        if not runs:
            continue
        found = True
        rows, series, missing = [], {}, []
        for name in ("baseline", "camvla"):
            cells, values = [name], []
            like = next((runs[f"{name}-{g}"] for g in OFF_ORBIT if f"{name}-{g}" in runs), None)
            static = bc.get(group, {}).get(name)
            on = None if like is None or static is None else matched_success(static, like)
            cells.append(format_rate(on))
            values.append(on)
            for grid in OFF_ORBIT:
                r = runs.get(f"{name}-{grid}")
                if r is None:
                    missing.append(f"{name}-{grid}")
                value = None if r is None else mean_success(r)
                err = (
                    ""
                    if r is None or r["summary"]["rot_err_deg"] is None
                    else f" ({r['summary']['rot_err_deg']:.1f} deg)"
                )
                cells.append(format_rate(value) + err)
                values.append(value)
            rows.append(cells)
            series[name] = values
        conditions = ["on the orbit", *(OFF_ORBIT_LABELS[g] for g in OFF_ORBIT)]

        def draw(axes, series=series, conditions=conditions):
            _bars(axes[0], conditions, series, "success (%)")

        plot = figure(out / f"off_orbit_{group}.png", 1, draw, f"{group}: the 13 training azimuths off the orbit", 8)
        lines += [
            f"## {group}",
            "",
            "Success over the 13 training azimuths, same episodes in every column (CamVLA's hand-eye rotation "
            "error in brackets). On the orbit = the default runs on those episodes.",
            "",
            *_table(["policy", *conditions], rows),
            f"![off orbit]({plot.name})",
            "",
        ]
        lines += missing_note(missing, "python experiments/bc.py -m ablation=off_orbit")
    return "\n".join(lines) if found else None
