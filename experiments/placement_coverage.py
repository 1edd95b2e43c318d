"""Does a policy fail where its demos are sparse? Success per test placement against the distance to
the nearest demo placements (a diagnostic).

A placement is a reset seed: with shared placements (the test grid) episode j of every view starts
from the same one, which then has a success rate over the views; with distinct placements (the
selection rollouts) each episode is its own placement, a success or a failure. This script puts the
grasped object (``failure_modes.grasped``: Lift's cube, Stack's red cube, PickPlaceCan's can,
NutAssemblySquare's square nut) where each test placement and each demo starts and measures, in the
table plane, the mean distance from a test placement to its ``k`` nearest demo placements. A policy
limited by the demos' coverage of the placements fails more the farther a placement is from them;
one limited by something else (a view, a grasp) does not.

Writes ``<out>/coverage.json`` (per placement), ``coverage.md`` (the table, Pearson's r and
Spearman's rho with a two-sided permutation p) and ``coverage.png`` (the placements in the plane
coloured by success, over the demo placements; and success against the distance).

Usage:
    python experiments/placement_coverage.py --results <run>/eval/results.json
    # options: --demos data/<file>.hdf5 (default: the run's, from run.json) --k 3 --out DIR
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from failure_modes import grasped  # noqa: E402

log = logging.getLogger("placement_coverage")


def _grasped_body(env) -> int:
    rs = env.unwrapped.rs_env
    return grasped(rs).body(rs)


def demo_placements(demo_path: str | os.PathLike) -> np.ndarray:
    """(N, 3) world position of the grasped object at the first step of each demo (sorted by index)."""
    from camvla_suite.data.demos import demo_names, open_demos, read_spec
    from camvla_suite.data.render import restore

    with open_demos(demo_path) as f:
        env = read_spec(f).make(camera=None)
        env.reset(seed=0)
        body, adapter = _grasped_body(env), env.unwrapped
        out = []
        for name in sorted(demo_names(f), key=lambda n: int(n.split("_")[1])):
            demo = f["data"][name]
            body_pos = demo["model_body_pos"][()] if "model_body_pos" in demo else None
            body_quat = demo["model_body_quat"][()] if "model_body_quat" in demo else None
            restore(adapter, demo["states"][0], body_pos, body_quat)
            out.append(np.array(adapter.sim.data.body_xpos[body]))
        env.close()
    return np.asarray(out)


def eval_placements(spec, seeds) -> np.ndarray:
    """(M, 3) world position of the grasped object after ``env.reset(seed)`` for each seed; the
    placement depends on the seed only, not on the camera or the view (``tests/test_placement_coverage.py``)."""
    env = spec.make(camera=None)
    body = _grasped_body(env)
    out = []
    for seed in seeds:
        env.reset(seed=int(seed))
        out.append(np.array(env.unwrapped.sim.data.body_xpos[body]))
    env.close()
    return np.asarray(out)


def nearest_distances(test_xy: np.ndarray, demo_xy: np.ndarray, k: int) -> np.ndarray:
    """(M,) mean distance from each test point to its ``k`` nearest demo points (same units)."""
    test_xy, demo_xy = np.asarray(test_xy, float), np.asarray(demo_xy, float)
    if not 1 <= int(k) <= len(demo_xy):
        raise ValueError(f"k must be between 1 and the number of demo placements ({len(demo_xy)}), got {k}")
    d = np.linalg.norm(test_xy[:, None, :] - demo_xy[None, :, :], axis=-1)
    return np.sort(d, axis=1)[:, : int(k)].mean(axis=1)


def correlations(success: np.ndarray, distance: np.ndarray, permutations: int = 20000, seed: int = 0) -> dict:
    """Pearson's r, Spearman's rho and the two-sided permutation p of rho (shuffling success)."""
    success, distance = np.asarray(success, float), np.asarray(distance, float)
    if len(success) != len(distance) or len(success) < 3:
        raise ValueError(f"need >= 3 paired values, got {len(success)} and {len(distance)}")
    if np.ptp(success) == 0 or np.ptp(distance) == 0:
        return {"pearson_r": None, "spearman_rho": None, "p_value": None, "n": len(success)}
    from scipy.stats import rankdata

    rs, rd = rankdata(success), rankdata(distance)  # ties share their mean rank
    rho = float(np.corrcoef(rs, rd)[0, 1])
    rng = np.random.default_rng(seed)
    null = np.array([np.corrcoef(rng.permutation(rs), rd)[0, 1] for _ in range(int(permutations))])
    p = float((np.sum(np.abs(null) >= abs(rho) - 1e-12) + 1) / (len(null) + 1))
    return {
        "pearson_r": float(np.corrcoef(success, distance)[0, 1]),
        "spearman_rho": rho,
        "p_value": p,
        "n": len(success),
    }


def coverage(results: dict, demo_path: str | os.PathLike, k: int = 3) -> dict:
    """Per placement (reset seed) of an evaluation: position, success over the views that started
    from it (every view with ``eval.placements=shared``, one with ``distinct``), distance to the demos."""
    from camvla_suite.data.demos import EnvSpec

    spec = EnvSpec(
        **{key: results["env"][key] for key in ("task", "robot", "seed", "base_yaw_deg", "horizon", "control_freq")}
    )
    outcomes = collections.defaultdict(list)  # by reset seed: a shared placement spans the views
    for e in results["episodes"]:
        outcomes[int(e["seed"])].append(bool(e["success"]))
    seeds = sorted(outcomes)
    demos = demo_placements(demo_path)
    tests = eval_placements(spec, seeds)
    dist = nearest_distances(tests[:, :2], demos[:, :2], k)
    rows = [
        {
            "seed": seed,
            "position": tests[i].round(4).tolist(),
            "success": float(np.mean(outcomes[seed])),
            "views": len(outcomes[seed]),
            "nearest_demos_cm": float(100 * dist[i]),
        }
        for i, seed in enumerate(seeds)
    ]
    stats = correlations([r["success"] for r in rows], [r["nearest_demos_cm"] for r in rows])
    return {
        "k": int(k),
        "demos": str(demo_path),
        "demo_positions": demos.round(4).tolist(),
        "placements": rows,
        **stats,
    }


def summary_markdown(cov: dict, source: str) -> str:
    def fmt(v, spec):
        return "n/a" if v is None else format(v, spec)

    rows = sorted(cov["placements"], key=lambda r: r["nearest_demos_cm"])
    lines = [
        f"# Placement coverage: {source}",
        "",
        f"{len(rows)} test placements against {len(cov['demo_positions'])} demo placements "
        f"({cov['demos']}); distance: mean of the {cov['k']} nearest demo placements in the table plane.",
        "",
        f"Pearson r = {fmt(cov['pearson_r'], '.2f')}, Spearman rho = {fmt(cov['spearman_rho'], '.2f')} "
        f"(permutation p = {fmt(cov['p_value'], '.3g')}): success against the distance, over the placements.",
        "",
        "| placement (reset seed) | x m | y m | nearest demos cm | success (episodes) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        x, y = r["position"][:2]
        lines.append(
            f"| {r['seed']} | {x:+.3f} | {y:+.3f} | {r['nearest_demos_cm']:.1f} | {r['success']:.0%} ({r['views']}) |"
        )
    return "\n".join(lines + ["", "![coverage](coverage.png)", ""])


def plot(cov: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos = np.asarray(cov["demo_positions"])
    pos = np.array([r["position"] for r in cov["placements"]])
    succ = np.array([r["success"] for r in cov["placements"]])
    dist = np.array([r["nearest_demos_cm"] for r in cov["placements"]])
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.2))
    ax0.scatter(demos[:, 0], demos[:, 1], s=10, c="0.6")
    sc = ax0.scatter(pos[:, 0], pos[:, 1], s=60, c=succ, cmap="RdYlGn", vmin=0, vmax=1, edgecolors="k")
    fig.colorbar(sc, ax=ax0, label="success")
    title = "grasped object's start: demos (grey), evaluation (success)"
    ax0.set(xlabel="x (m, world)", ylabel="y (m, world)", title=title, aspect="equal")
    ax1.scatter(dist, succ, c="C0")
    ax1.set(
        xlabel=f"mean distance to the {cov['k']} nearest demo placements (cm)",
        ylabel="success",
        ylim=(-0.03, 1.03),
        title=f"Spearman rho = {cov['spearman_rho']:.2f}" if cov["spearman_rho"] is not None else "",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_demos(results_path: Path) -> str:
    """The demo file of the run an evaluation belongs to (``run.json`` one or two folders up)."""
    for folder in (results_path.parent.parent, results_path.parent):
        info = folder / "run.json"
        if info.is_file():
            demos = json.loads(info.read_text()).get("demos")
            if demos:
                if len(demos) != 1:
                    raise ValueError(f"{info} trained on {len(demos)} demo files (multi-task): pass --demos")
                return demos[0]
    raise FileNotFoundError(f"no bc.py run.json beside {results_path}: pass --demos")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", required=True, help="an evaluation's results.json")
    p.add_argument("--demos", help="the demo file (default: the run's own, from its run.json)")
    p.add_argument("--k", type=int, default=3, help="nearest demo placements averaged (default 3)")
    p.add_argument("--out", help="output folder (default: beside results.json)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    results_path = Path(args.results)
    results = json.loads(results_path.read_text())
    demos = args.demos or run_demos(results_path)
    cov = coverage(results, demos, args.k)
    out = Path(args.out or results_path.parent)
    out.mkdir(parents=True, exist_ok=True)
    from camvla_suite.logs import write_json

    write_json(out / "coverage.json", {"results": str(results_path), **cov})
    source = f"--results {args.results}" + (f" --demos {args.demos}" if args.demos else "") + f" --k {args.k}"
    (out / "coverage.md").write_text(summary_markdown(cov, source))
    plot(cov, out / "coverage.png")
    log.info("wrote %s (Spearman rho %s)", out / "coverage.md", cov["spearman_rho"])
    return cov


if __name__ == "__main__":
    main()
