"""Why a pick-and-place policy fails: replay evaluation episodes and measure the grasp (a diagnostic).

Re-runs episodes of an evaluation (``results.json`` of ``evaluate.py``, ``bc.py`` or
``ppo_finetune.py``: same views, same placements, same policy) with a probe of the simulator state
after every step, and classifies each episode:

- ``success``;
- ``never_reached``: the gripper never came within 3 cm of the cube;
- ``missed``: it reached the cube but the cube never rose 1 cm (a grasp that closed on air or
  pushed the cube);
- ``slipped``: the cube rose at least 1 cm, then fell or stalled below the success height.

PickPlaceCan splits a lifted can that failed by where it ended:

- ``not_released``: in its quadrant of the second bin, but the hand stayed within robosuite's
  4.2 cm of it (robosuite's success needs the hand gone);
- ``held``: still in the hand (within 4.2 cm), elsewhere: carried, but never set down;
- ``dropped``: out of the hand, outside its quadrant.

NutAssemblySquare splits a lifted nut that failed the same way, with ``at_peg`` in place of
``not_released``: within robosuite's 3 cm of the square peg in x and y, but not down on it (jammed
on the peg's top, or still held there). For the nut the reach is measured to its handle (where the
expert grasps), and each episode also records the nut's final distance to the peg in the plane
(``peg_xy_cm``) and its heading error to the nearest of the peg's four symmetric headings
(``yaw_err_deg``, 0-45): the square hole slides on only within a few degrees.

The grasped object is Lift's cube, Stack's red cube (``cubeA``), PickPlaceCan's can or
NutAssemblySquare's square nut.

For every episode it also measures the **first grasp**: the gripper-to-cube offset (cm; to the
nut's handle for the nut) at the first step the gripper command turns to closing, split into the
component along the camera's ray to the cube (``depth_cm``, positive = the gripper beyond the cube,
as seen from the camera) and the component across it (``lateral_cm``). A camera-frame policy whose
failures sit at the extreme views with a large depth offset misjudges the cube's distance from the
camera, not its direction. The final object position (``final_pos``, world m) and hand distance
(``final_dist_cm``) are kept, and how far the hand turned after the first grasp (``hand_turn_deg``,
the largest angle from its orientation then): a scripted expert holds it within 2 deg, so a policy
that turns further is off its demos (PickPlaceCan's state policy: see docs/competence.md).

For a BC policy with an auxiliary object head (``policy.aux_object``, the recipe's default) each
episode also records what the image features believed (``perception``): at every new chunk, the
head's estimate of the object's position and of the object relative to the hand against the
simulator's, on the observation the chunk is decided on; ``at_grasp`` is the last chunk before the
first grasp. A policy that closes the gripper 4 cm from the object while its head puts the object
in the hand was misled by what it saw; one whose head saw the 4 cm did not act on it.

Usage:
    python experiments/failure_modes.py --results <eval_dir>/results.json --policy <run>/train/policy.pt
    python experiments/failure_modes.py --results <ppo run>/eval_after/results.json --ppo-run <ppo run>
    # options: --episodes failed|all (default failed) --azimuths 65 70 ... --out DIR

The replay is pixel-exact (same seeds, deterministic policy), so each replayed episode must end as
recorded; a mismatch is reported (and counted) rather than hidden. Lift, Stack, PickPlaceCan and
NutAssemblySquare; other tasks raise.
Writes ``<out>/failure_modes.json`` (per episode) and ``<out>/failure_modes.md`` (per class and view).
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from camvla_suite import geometry  # noqa: E402

log = logging.getLogger("failure_modes")

#: thresholds of the classes (metres)
REACH_M, LIFT_M = 0.03, 0.01
HELD_M = 0.0424  # robosuite PickPlace: the hand is "at" the object while 1 - tanh(10 d) >= 0.6
CLASSES = ("success", "never_reached", "missed", "slipped", "not_released", "at_peg", "held", "dropped")
PLACEMENT_CLASSES = CLASSES[4:]  # PickPlaceCan's and NutAssemblySquare's split of a lifted object's failure


def columns(rows) -> tuple[str, ...]:
    """The classes a table of ``rows`` shows: the first four always, the placement ones that occur."""
    found = {r["class"] for r in rows}
    return tuple(c for c in CLASSES if c not in PLACEMENT_CLASSES or c in found)


def peg_errors(rs, nut_body: int) -> dict[str, float]:
    """The square nut against its peg: distance in the plane (cm) and heading error (deg, 0-45)."""
    nut, peg = rs.sim.data.body_xpos[nut_body], rs.sim.data.body_xpos[rs.peg1_body_id]
    R_nut = np.array(rs.sim.data.body_xmat[nut_body]).reshape(3, 3)
    R_peg = np.array(rs.sim.data.body_xmat[rs.peg1_body_id]).reshape(3, 3)
    yaw = math.degrees(math.atan2(R_nut[1, 0], R_nut[0, 0]) - math.atan2(R_peg[1, 0], R_peg[0, 0]))
    err = abs((yaw + 45.0) % 90.0 - 45.0)  # the square's four headings are equivalent
    return {"peg_xy_cm": float(100 * np.linalg.norm(nut[:2] - peg[:2])), "yaw_err_deg": float(err)}


@dataclass(frozen=True)
class Grasped:
    """What the probe measures on one task: everything task-specific lives in its entry of GRASPED."""

    body: Callable  # rs -> body id of the object the expert grasps
    placed: Callable | None = None  # (rs, pos) -> whether a position is where the task wants the object
    at_goal: str = "not_released"  # the class of a lifted object that failed where ``placed``
    reach_site: Callable | None = None  # rs -> the site the gripper must reach (the body's origin if None)
    final: Callable | None = None  # (rs, body id) -> measures of the episode's end
    # robosuite's observables of the object's position and of it relative to the hand (object-state)
    observables: tuple[str, str] = ("", "")


GRASPED = {
    "Lift": Grasped(lambda rs: rs.cube_body_id, observables=("cube_pos", "gripper_to_cube_pos")),
    "Stack": Grasped(lambda rs: rs.cubeA_body_id, observables=("cubeA_pos", "gripper_to_cubeA")),
    "PickPlaceCan": Grasped(
        lambda rs: rs.obj_body_id["Can"],
        lambda rs, pos: not rs.not_in_bin(pos, rs.object_id),
        observables=("Can_pos", "Can_to_robot0_eef_pos"),
    ),
    "NutAssemblySquare": Grasped(
        lambda rs: rs.obj_body_id[rs.nuts[rs.nut_id].name],
        lambda rs, pos: bool(np.all(np.abs(pos[:2] - rs.sim.data.body_xpos[rs.peg1_body_id][:2]) < 0.03)),
        at_goal="at_peg",
        reach_site=lambda rs: rs.nuts[rs.nut_id].important_sites["handle"],
        final=peg_errors,
        observables=("SquareNut_pos", "SquareNut_to_robot0_eef_pos"),
    ),
}


def _check_task(task: str, where: str) -> None:
    if task not in GRASPED:
        raise ValueError(f"failure_modes measures the grasp of {sorted(GRASPED)}; {where} is {task!r}")


def grasped(rs) -> Grasped:
    """The GRASPED entry of a robosuite env (its task class, under any subclass the env factory made)."""
    task = next((c.__name__ for c in type(rs).__mro__ if c.__name__ in GRASPED), type(rs).__name__)
    _check_task(task, "this env")
    return GRASPED[task]


class GraspProbe:
    """An ``on_step`` probe of :func:`evaluation.rollout`: grasped object, gripper, first grasp.

    Given a policy with an auxiliary object head (``policy.aux_object``), it also reads what the
    image features believe at every new chunk: the head's estimate of the object's position and of
    the object relative to the hand, against the simulator's, on the observation the chunk is
    decided on (``perception``).
    """

    def __init__(self, env, policy=None):
        rs = env.unwrapped.rs_env
        self.spec = grasped(rs)
        self.rs, self.body = rs, self.spec.body(rs)
        self.site = rs.robots[0].eef_site_id["right"]
        reach = self.spec.reach_site
        self.reach_site = None if reach is None else rs.sim.model.site_name2id(reach(rs))
        self.z0 = None
        self.min_dist = np.inf
        self.max_rise = -np.inf
        self.final_pos, self.final_dist = None, None
        self.grasp = None
        self.R_grasp, self.hand_turn = None, 0.0
        self.t = 0
        self.policy = policy if getattr(policy, "object_head", None) is not None else None
        self.perception: list[dict[str, float]] = []
        if self.policy is not None:
            layout = env.unwrapped.object_layout()
            self.pos_slice, self.rel_slice = (layout[name] for name in self.spec.observables)

    def cube(self) -> np.ndarray:
        """The grasped object's position (world, m)."""
        return np.array(self.rs.sim.data.body_xpos[self.body])

    def __call__(self, env, action, obs, info) -> None:
        self.t += 1
        cube, eef = self.cube(), np.array(self.rs.sim.data.site_xpos[self.site])
        if self.z0 is None:
            self.z0 = cube[2]
        self.final_pos, self.final_dist = cube, float(np.linalg.norm(eef - cube))
        target = cube if self.reach_site is None else np.array(self.rs.sim.data.site_xpos[self.reach_site])
        self.min_dist = min(self.min_dist, float(np.linalg.norm(eef - target)))
        self.max_rise = max(self.max_rise, float(cube[2] - self.z0))
        R_eef = np.array(self.rs.sim.data.site_xmat[self.site], dtype=np.float64).reshape(3, 3)
        if self.R_grasp is not None:
            turn = math.degrees(geometry.rotation_angle(self.R_grasp.T @ R_eef))
            self.hand_turn = max(self.hand_turn, turn)
        if self.grasp is None and float(action[-1]) > 0.0:  # robosuite: +1 closes the gripper
            self.R_grasp = R_eef
            T_world_cam = np.asarray(env.unwrapped.T_world_cam(), np.float64)
            ray = target - T_world_cam[:3, 3]  # to where the gripper should close (the nut's handle)
            ray /= np.linalg.norm(ray)
            offset = eef - target
            depth = float(offset @ ray)
            self.grasp = {
                "step": self.t,
                "offset_cm": (100 * offset).round(2).tolist(),
                "dist_cm": float(100 * np.linalg.norm(offset)),
                "depth_cm": 100 * depth,
                "lateral_cm": float(100 * np.linalg.norm(offset - depth * ray)),
            }
        if self.policy is not None and self.policy.reads_next_image():  # obs starts the next chunk
            self._perceive(env, obs)

    def _perceive(self, env, obs) -> None:
        truth, estimate = env.unwrapped.object_state(), self.policy.predict_object_state(obs)
        rel, pos = self.rel_slice, self.pos_slice
        self.perception.append(
            {
                "step": self.t,  # the observation after this many steps
                "dist_cm": float(100 * np.linalg.norm(truth[rel])),
                "estimated_dist_cm": float(100 * np.linalg.norm(estimate[rel])),
                "rel_err_cm": float(100 * np.linalg.norm(estimate[rel] - truth[rel])),
                "pos_err_cm": float(100 * np.linalg.norm(estimate[pos] - truth[pos])),
            }
        )

    def perception_summary(self) -> dict | None:
        """The head against the simulator: at the last chunk decided before the first grasp
        (``at_grasp``, None if the grasp came in the first chunk), mean errors on the approach (the
        chunks before it; the whole episode without a grasp), and the trace of every chunk."""
        if self.policy is None:
            return None
        end = self.grasp["step"] if self.grasp else self.t + 1
        approach = [p for p in self.perception if p["step"] < end]
        return {
            "at_grasp": approach[-1] if approach and self.grasp else None,
            "approach_rel_err_cm": float(np.mean([p["rel_err_cm"] for p in approach])) if approach else None,
            "approach_pos_err_cm": float(np.mean([p["pos_err_cm"] for p in approach])) if approach else None,
            "trace": self.perception,
        }

    def classify(self, success: bool) -> str:
        if success:
            return "success"
        if self.min_dist > REACH_M:
            return "never_reached"
        if self.max_rise < LIFT_M:
            return "missed"
        if self.spec.placed is None:
            return "slipped"
        if self.spec.placed(self.rs, self.final_pos):
            return self.spec.at_goal
        return "held" if self.final_dist < HELD_M else "dropped"

    def final_measures(self) -> dict[str, float]:
        """Task-specific measures of the episode's end (NutAssemblySquare: the nut against its peg)."""
        return {} if self.spec.final is None else self.spec.final(self.rs, self.body)


def load_policy(args):
    """The policy the evaluation ran: a BC checkpoint, or a PPO run's fine-tuned policy."""
    if args.ppo_run:
        from policies.ppo import PPOConfig, finetuned_policy

        run = json.loads((Path(args.ppo_run) / "run.json").read_text())
        fields = {**run["ppo_config"], "out_dir": str(args.ppo_run), "resume": False}
        return finetuned_policy(PPOConfig(**fields))
    from policies.camvla_lite import CamVLALite

    return CamVLALite.load(args.policy).eval()


def replay(args) -> list[dict]:
    import dataclasses

    from camvla_suite.data.demos import EnvSpec
    from evaluation import EvalConfig, make_eval_env, rollout

    results = json.loads(Path(args.results).read_text())
    _check_task(results["env"]["task"], str(args.results))
    fields = {f.name for f in dataclasses.fields(EvalConfig)}
    cfg = EvalConfig(**{**{k: v for k, v in results["config"].items() if k in fields}, "workers": 1, "out_dir": None})
    spec = EnvSpec(
        **{k: results["env"][k] for k in ("task", "robot", "seed", "base_yaw_deg", "horizon", "control_freq")}
    )
    if cfg.horizon is not None:
        spec = dataclasses.replace(spec, horizon=int(cfg.horizon))
    policy = load_policy(args)
    env, predictor = make_eval_env(spec, policy, cfg, results["instruction"])
    wanted = [
        e
        for e in results["episodes"]
        if (args.episodes == "all" or not e["success"])
        and (not args.azimuths or any(abs(e["azimuth_deg"] - a) < 1e-6 for a in args.azimuths))
    ]
    from camvla_suite.logs import progress

    rows = []
    bar = progress(len(wanted), desc="replay", unit="episode")
    for e in wanted:
        probe = GraspProbe(env, policy)
        out = rollout(
            env,
            policy,
            cfg,
            e["view_index"],
            e["episode"],
            results["instruction"],
            spec.horizon,
            predictor=predictor,
            on_step=probe,
        )
        rows.append(
            {
                "view_index": e["view_index"],
                "azimuth_deg": e["azimuth_deg"],
                "episode": e["episode"],
                "recorded_success": bool(e["success"]),
                "success": out["success"],
                "length": out["length"],
                "class": probe.classify(out["success"]),
                "min_dist_cm": 100 * probe.min_dist,
                "max_rise_cm": 100 * probe.max_rise,
                "final_pos": None if probe.final_pos is None else probe.final_pos.round(4).tolist(),
                "final_dist_cm": None if probe.final_dist is None else 100 * probe.final_dist,
                "hand_turn_deg": probe.hand_turn if probe.R_grasp is not None else None,
                "grasp": probe.grasp,
                "perception": probe.perception_summary(),
                **probe.final_measures(),
            }
        )
        bar.update(1)
    bar.close()
    return rows


def _mean(values) -> str:
    values = [v for v in values if v is not None]
    return f"{np.mean(values):.1f} ({len(values)})" if values else "-"


def perception_markdown(rows: list[dict]) -> list[str]:
    """What the auxiliary head believed per class: at the chunk decided before the first grasp, and
    on the approach (means over episodes)."""
    lines = [
        "The policy's auxiliary object head against the simulator, on the observation each chunk was"
        " decided on (at the grasp: the last chunk before the first grasp):",
        "",
        "| class | episodes | object to hand at the grasp: true cm | head's estimate cm | head's error there cm "
        "| head's hand-to-object error on the approach cm | head's object position error on the approach cm |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in columns(rows):
        sel = [r["perception"] for r in rows if r["class"] == c and r.get("perception")]
        if not sel:
            continue
        at = [p["at_grasp"] for p in sel if p["at_grasp"]]
        lines.append(
            f"| {c} | {len(sel)} | {_mean(a['dist_cm'] for a in at)} | {_mean(a['estimated_dist_cm'] for a in at)} "
            f"| {_mean(a['rel_err_cm'] for a in at)} | {_mean(p['approach_rel_err_cm'] for p in sel)} "
            f"| {_mean(p['approach_pos_err_cm'] for p in sel)} |"
        )
    return lines


def summary_markdown(rows: list[dict], source: str) -> str:
    mismatched = sum(r["success"] != r["recorded_success"] for r in rows)
    counts = collections.Counter(r["class"] for r in rows)
    nut = any("yaw_err_deg" in r for r in rows)  # NutAssemblySquare: the nut against its peg at the end
    lines = [
        f"# Failure modes: {source}",
        "",
        f"{len(rows)} replayed episodes; {mismatched} ended differently from the recorded evaluation.",
        "",
        "| class | episodes | first-grasp offset cm | depth cm (along the camera ray) | lateral cm | hand turn deg |"
        + (" nut to peg cm | nut heading error deg |" if nut else ""),
        "|---|---|---|---|---|---|" + ("---|---|" if nut else ""),
    ]
    shown = columns(rows)
    for c in shown:
        sel = [r for r in rows if r["class"] == c]
        if not sel:
            continue
        grasps = [r["grasp"] for r in sel if r["grasp"]]
        line = (
            f"| {c} | {counts[c]} | {_mean(g['dist_cm'] for g in grasps)} | "
            f"{_mean(g['depth_cm'] for g in grasps)} | {_mean(g['lateral_cm'] for g in grasps)} | "
            f"{_mean(r.get('hand_turn_deg') for r in sel)} |"
        )
        if nut:
            line += f" {_mean(r.get('peg_xy_cm') for r in sel)} | {_mean(r.get('yaw_err_deg') for r in sel)} |"
        lines.append(line)
    if any(r.get("perception") for r in rows):
        lines += [""] + perception_markdown(rows)
    lines += ["", "Per view (azimuth deg): episodes by class, mean first-grasp depth offset cm", ""]
    lines += ["| azimuth | " + " | ".join(shown) + " | depth cm |", "|---" * (len(shown) + 2) + "|"]
    for az in sorted({r["azimuth_deg"] for r in rows}):
        sel = [r for r in rows if r["azimuth_deg"] == az]
        by = collections.Counter(r["class"] for r in sel)
        depth = _mean(r["grasp"]["depth_cm"] for r in sel if r["grasp"])
        lines.append(f"| {az:+.0f} | " + " | ".join(str(by[c]) for c in shown) + f" | {depth} |")
    lines += ["", "(n) = episodes with a grasp. Regenerate: `python experiments/failure_modes.py " + source + "`", ""]
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", required=True, help="an evaluation's results.json")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", help="the BC checkpoint (policy.pt) the evaluation ran")
    who.add_argument("--ppo-run", help="the PPO run folder whose fine-tuned policy the evaluation ran")
    p.add_argument("--episodes", choices=("failed", "all"), default="failed")
    p.add_argument("--azimuths", type=float, nargs="*", help="only these views (deg)")
    p.add_argument("--out", help="output folder (default: beside results.json)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    rows = replay(args)
    out = Path(args.out or Path(args.results).parent)
    out.mkdir(parents=True, exist_ok=True)
    from camvla_suite.logs import write_json

    write_json(out / "failure_modes.json", {"results": str(args.results), "episodes": rows})
    source = f"--results {args.results} " + (f"--ppo-run {args.ppo_run}" if args.ppo_run else f"--policy {args.policy}")
    (out / "failure_modes.md").write_text(summary_markdown(rows, source))
    log.info("wrote %s", out / "failure_modes.md")
    return rows


if __name__ == "__main__":
    main()
