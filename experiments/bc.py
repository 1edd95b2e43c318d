"""Behaviour cloning of CamVLA-lite, end to end: demos -> views -> training -> view-grid evaluation.

Usage:
    python experiments/bc.py env=Lift                       # CamVLA, the default run
    python experiments/bc.py env=Lift policy=baseline       # the base-frame baseline
    python experiments/bc.py env=Lift policy.hand_eye=ground_truth    # CamVLA-dagger
    python experiments/bc.py env=Lift debug=smoke           # smoke run with tiny sizes
    python experiments/bc.py env=Lift resume=true           # continue a killed run
    python experiments/bc.py tasks=[Lift,Stack]             # one multi-task policy
    torchrun --nproc_per_node=2 experiments/bc.py env=Lift  # data-parallel training
    python experiments/bc.py -m ablation=density            # one of the paper's ablations (conf/ablation/)

Steps (each skipped when its output already exists):
1. collect ``data.n_demos`` expert demos per task (``data/<task>_<robot>_n<N>.hdf5``, shared by runs);
2. render the training views (``data.train_views``) beside them;
3. train (``<out_root>/<task>_<robot>/<name>/train``: checkpoint.pt, policy.pt, tb/);
4. evaluate on the 5-deg test grid, seen/unseen against the training interval (``.../eval``:
   results.json, per_view.csv, success_vs_azimuth.png, videos/);
5. print the results table and write it to ``.../results.md``; ``run.json`` records everything.

Runs are named after their variant plus every ablation option that differs from the default
(``camvla-fused-detach``, ``baseline-train30``, ``camvla_dagger-noise5``; see :func:`run_name`).
The defaults are the dataclasses' (``experiments/defaults.py``); ``conf/`` sets only what differs.
``weights=<run>`` evaluates a finished run's weights instead of training, executed with this run's
options (hand-eye source, chunk execution): CamVLA-dagger is ``policy=camvla_dagger
weights=outputs/bc/Lift_Panda/camvla``. The two training recipes must agree (:func:`training_recipe`;
the differences are named otherwise); with ``seeds``, seed k takes ``<run>/seed<k>``; run.json
records the source. The ablations state theirs in ``conf/ablation/*.yaml``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import logging  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import hydra  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import defaults  # noqa: E402

defaults.register()
log = logging.getLogger("bc")


def variant_name(policy_cfg: dict) -> str:
    """The preset a config's frames and hand-eye source match (``policy.hand_eye=ground_truth`` on
    ``camvla`` is ``camvla_dagger``), else its own ``variant`` label."""
    from policies.config import PRESETS

    keys = ("observation", "action_frame", "state_frame", "hand_eye")
    for name, preset in PRESETS.items():
        if all(policy_cfg.get(k, "image") == preset.get(k, "image") for k in keys):
            return name
    return policy_cfg["variant"]


#: TrainConfig fields that change only logging and checkpoint cadence.
BOOKKEEPING = ("checkpoint_every", "log_every", "eval_every")


def run_name(cfg: DictConfig, policy_cfg: dict, reference: DictConfig) -> str:
    """The variant, then a tag for each ablation option away from its default, joined by ``-``:
    ``camvla-rotonly``, ``camvla-fused-detach``, ``baseline-train30``, ``camvla_dagger-noise5``,
    ``camvla-drift``, ``camvla-train15_el25`` (evaluated on that grid).

    ``reference`` is the config the views are compared with (:func:`reference_config`: the defaults
    with the same ``debug`` choice, so a smoke run's small grids do not rename it)."""
    ref_views = (reference.data.train_views, reference.eval.views)
    tags = [variant_name(policy_cfg)]
    tags += [tag for key, tag in (("geo_rotation_only", "rotonly"), ("geo_detach", "detach")) if policy_cfg.get(key)]
    if policy_cfg.get("geo_features", "encoder") != "encoder":
        tags.insert(1, str(policy_cfg["geo_features"]))
    if policy_cfg.get("geo_reference", "identity") != "identity":
        tags.append(f"{policy_cfg['geo_reference']}ref")
    if cfg.data.train_views != ref_views[0]:
        tags.append(str(cfg.data.train_views))
    if cfg.eval.hand_eye == "noisy":
        tags.append(f"noise{float(cfg.eval.noise_deg):g}")
    elif cfg.eval.hand_eye != "policy":
        tags.append(f"exec_{cfg.eval.hand_eye}")
    if cfg.eval.drift:
        tags.append("drift")
    if cfg.eval.views is not None and cfg.eval.views != ref_views[1]:
        tags.append(str(cfg.eval.views) if isinstance(cfg.eval.views, str) else "custom_views")
    return "-".join(tags)


def reference_config(debug: str | None) -> DictConfig:
    """bc.yaml's defaults with the given ``debug`` choice (inside a Hydra app or an initialised
    ``hydra.initialize_config_dir``): what :func:`run_name` compares a run's views with."""
    from hydra import compose

    return compose("bc", overrides=[f"debug={debug}"] if debug else [])


def training_recipe(config: dict) -> dict:
    """What a run's weights depend on, from its resolved config (``run.json["config"]``): demos,
    views, network, optimisation and seed, with defaults filled in (so runs saved before an option
    existed still match) and without the execution-only and bookkeeping fields."""
    from policies import PolicyConfig

    fields = dict(config["policy"])
    if fields.get("observation") == "state" and not fields.get("object_dim"):
        fields["object_dim"] = 1  # set from the data at training (0 in the resolved config): a placeholder
    policy = PolicyConfig.from_saved(fields).network()
    policy.pop("instructions", None)
    train = {k: v for k, v in config["train"].items() if k not in BOOKKEEPING}
    data = {k: config["data"][k] for k in ("n_demos", "seed", "noise", "path", "train_views")}
    data["path"] = Path(str(data["path"])).name  # the same demo file, named relative or absolute
    return {
        "policy": policy,
        "train": train,
        "data": data,
        "seed": config["seed"],
        # the env's demo_noise is only the default of data.noise (runs saved before it have none)
        "env": {k: v for k, v in config["env"].items() if k != "demo_noise"},
        "tasks": config.get("tasks"),
    }


def recipe_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """``key: a vs b`` for every leaf where two :func:`training_recipe` dicts differ."""
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += recipe_differences(x, y, f"{prefix}{key}.")
        elif x != y:
            out.append(f"{prefix}{key}: {x!r} vs {y!r}")
    return out


def weights_source(cfg: DictConfig) -> Path | None:
    """The finished run ``weights=<run>`` names (None: train).

    Raises:
        FileNotFoundError: the run is not finished (no ``run.json`` and ``train/policy.pt``).
        ValueError: its training recipe differs from this config's (the differences are listed).
    """
    import json

    from policies.training import POLICY_NAME

    if cfg.weights is None:
        return None
    source = Path(hydra.utils.to_absolute_path(str(cfg.weights)))
    if not ((source / "run.json").is_file() and (source / "train" / POLICY_NAME).is_file()):
        raise FileNotFoundError(
            f"weights={cfg.weights}: {source} is not a finished bc.py run (run.json and train/{POLICY_NAME}); "
            "train it first, or weights=null to train this one"
        )
    theirs = training_recipe(json.loads((source / "run.json").read_text())["config"])
    differences = recipe_differences(theirs, training_recipe(OmegaConf.to_container(cfg, resolve=True)))
    if differences:
        raise ValueError(
            f"weights={source} was trained with another recipe than this run's (theirs vs this run's): "
            + "; ".join(differences)
        )
    return source


def task_envs(cfg: DictConfig) -> list[DictConfig]:
    """The env configs of the run: ``env`` alone, or each of ``tasks`` (registered tasks, with
    ``env``'s robot and base yaw)."""
    from camvla_suite.tasks import TASKS

    if not cfg.tasks:
        return [cfg.env]
    unknown = [t for t in cfg.tasks if t not in TASKS]
    if unknown:
        raise ValueError(f"tasks: unknown task(s) {unknown}; registered tasks: {sorted(TASKS)}")
    robot = {"robot": cfg.env.robot, "base_yaw_deg": cfg.env.base_yaw_deg}
    return [OmegaConf.create({**defaults.env_node(task), **robot}) for task in cfg.tasks]


def task_data(cfg: DictConfig, env: DictConfig) -> DictConfig:
    """``cfg.data`` as it resolves for one task of the run: the defaults of ``data.noise`` and
    ``data.path`` follow ``env`` (each task's demo noise and file); a value set on the command line
    is the same for every task, a literal path with this task's name and robot put in."""
    if not cfg.tasks:
        return cfg.data
    per_task = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    per_task.env = env
    data = per_task.data
    if str(data.path) == str(cfg.data.path) and env.task != cfg.env.task:  # a literal path
        path = str(cfg.data.path).replace(str(cfg.env.task), str(env.task))
        data.path = path.replace(str(cfg.env.robot), str(env.robot))
    return data


def demo_path(cfg: DictConfig, env: DictConfig) -> Path:
    """The cached demo file of one task."""
    return _absolute(task_data(cfg, env).path)


def _absolute(path) -> Path:
    return Path(hydra.utils.to_absolute_path(str(path)))


def prepare_data(cfg: DictConfig, env: DictConfig, render: bool = True) -> tuple[Path, list[Path]]:
    """Collect (or top up) the demos and render the training views (``render=False``: only name
    their files, for a run that trains no further); returns both paths."""
    from camvla_suite.data.demos import collect_demos
    from camvla_suite.data.render import render_views

    data = task_data(cfg, env)
    path = _absolute(data.path)
    report = collect_demos(
        env.task,
        cfg.data.n_demos,
        path,
        robot=env.robot,
        seed=cfg.data.seed,
        base_yaw_deg=env.base_yaw_deg,
        horizon=env.horizon,
        noise=float(data.noise),
        resume=True,  # top up what is there (or what a runner beside this one collects meanwhile)
    )
    log.info("%s: %d demos (%d new)", path, report.demos_in_file, report.demos_added)
    if report.demos_in_file > cfg.data.n_demos:  # the dataset reads every demo in the file
        raise ValueError(
            f"{path} holds {report.demos_in_file} demos, not data.n_demos={cfg.data.n_demos}: training would "
            "read them all; delete the file (it is re-collected) or point data.path at a file of that size"
        )
    if cfg.policy.observation == "state":  # the privileged bound sees no image: nothing to render
        return path, []
    views = render_views(path, cfg.data.train_views, image_size=cfg.policy.image_size, paths_only=not render)
    return path, views


def build_datasets(cfg: DictConfig, data: list[tuple[Path, list[Path]]]):
    from torch.utils.data import ConcatDataset

    from camvla_suite.data.dataset import DemoDataset

    def make(split):
        parts = [
            DemoDataset(
                path,
                views,
                chunk=cfg.policy.chunk,
                action_frame=cfg.policy.action_frame,
                state_frame=cfg.policy.state_frame,
                split=split,
                in_memory=cfg.data.in_memory,
                images=cfg.policy.observation == "image",
                object_state=cfg.policy.observation == "state" or cfg.policy.aux_object > 0,
            )
            for path, views in data
        ]
        return parts[0] if len(parts) == 1 else ConcatDataset(parts), parts

    (train_ds, parts), (valid_ds, _) = make("train"), make("valid")
    return train_ds, valid_ds, [p.instruction for p in parts], _object_dim(parts)


def _object_dim(parts) -> int:
    """The object-state width of the datasets (0 when they carry none); tasks must agree."""
    dims = {p.object_dim for p in parts if p.object_state}
    if len(dims) > 1:
        raise ValueError(
            f"the tasks' object states have different widths {sorted(dims)}: one state policy cannot read them"
        )
    return dims.pop() if dims else 0


def object_quat_slots(envs: list[DictConfig]) -> tuple[int, ...]:
    """Where the tasks' object state holds quaternions: the start of each object observable named
    ``*_quat`` (:attr:`RobosuiteAdapter.object_slices`); the tasks must agree."""
    from camvla_suite import make_env

    found = set()
    for e in envs:
        env = make_env(e.task, robot=e.robot, camera=None, object_obs=True, base_yaw_deg=e.base_yaw_deg)
        try:
            slices = env.unwrapped.object_slices
        finally:
            env.close()
        found.add(tuple(s.start for name, s in slices.items() if name.endswith("_quat") and s.stop - s.start == 4))
    if len(found) > 1:
        raise ValueError(f"the tasks' object states hold quaternions at different places {sorted(found)}")
    return found.pop()


def train_azimuths(cfg: DictConfig) -> list[float]:
    from camvla_suite.views import ViewGrid

    return [v.azimuth_deg for v in ViewGrid.named(cfg.data.train_views)]


def eval_config(cfg: DictConfig, out_dir: Path):
    from evaluation import EvalConfig

    options = OmegaConf.to_container(cfg.eval, resolve=True)
    if options["views"] is None:
        name = str(cfg.data.train_views)
        if not (name.startswith("train") and name[5:].isdigit()):
            raise ValueError(f"eval.views=null needs data.train_views=trainN, got {name!r}; set eval.views")
        options["views"] = f"test_vs_train{name[5:]}"
    else:
        options["seen_azimuths"] = train_azimuths(cfg)
    return EvalConfig(**options, out_dir=out_dir)


def is_rank_zero() -> bool:
    return int(os.environ.get("RANK", "0")) == 0


@hydra.main(config_path="conf", config_name="bc", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    from camvla_suite.logs import setup_logging

    setup_logging()
    policy_dict = OmegaConf.to_container(cfg.policy, resolve=True)
    policy_dict["variant"] = variant_name(policy_dict)
    debug = HydraConfig.get().runtime.choices.get("debug")
    name = cfg.name or run_name(cfg, policy_dict, reference_config(debug))
    envs = task_envs(cfg)
    group = envs[0].task if len(envs) == 1 else "+".join(e.task for e in envs)
    run_dir = Path(hydra.utils.to_absolute_path(cfg.out_root)) / f"{group}_{envs[0].robot}" / name
    if cfg.seeds is None:
        return run_one(cfg, policy_dict, name, envs, run_dir)
    seeds = check_seeds(cfg.seeds)
    if run_dir.exists() and cfg.overwrite:
        shutil.rmtree(run_dir)
    for seed in seeds:  # one run per training seed; a finished seed is kept, an interrupted one resumed
        seed_dir = run_dir / f"seed{seed}"
        seed_cfg = cfg.copy()
        OmegaConf.update(seed_cfg, "seed", seed)
        OmegaConf.update(seed_cfg, "skip_done", True)
        OmegaConf.update(seed_cfg, "overwrite", False)
        OmegaConf.update(seed_cfg, "resume", seed_dir.exists() and not (seed_dir / "run.json").is_file())
        if cfg.weights is not None:  # seed k evaluates the weights of seed k
            OmegaConf.update(seed_cfg, "weights", str(Path(str(cfg.weights)) / f"seed{seed}"))
        log.info("seed %d of %s: %s", seed, list(seeds), seed_dir)
        run_one(seed_cfg, policy_dict, f"{name}/seed{seed}", envs, seed_dir)
    if not is_rank_zero():
        return {}
    return aggregate_seeds(run_dir, name, seeds)


def check_seeds(seeds) -> list[int]:
    """``seeds=[0,1,2]``: distinct integers, at least one.

    Raises:
        ValueError: naming the bad value.
    """
    values = list(seeds) if not isinstance(seeds, (str, int)) else None
    if values is None:
        raise ValueError(f"seeds must be a list of integers such as [0,1,2], got {seeds!r}")
    if not values:
        raise ValueError("seeds=[] is empty: give at least one training seed, e.g. seeds=[0,1,2] (or seeds=null)")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"seeds must be integers, got {v!r} in {values}")
    if len(set(values)) != len(values):
        raise ValueError(f"seeds has duplicates: {values}")
    return [int(v) for v in values]


def aggregate_seeds(run_dir: Path, name: str, seeds: list[int]) -> dict:
    """``seeds.json`` and ``results.md`` over the per-seed runs: mean +- std and the 95% t-interval
    over seeds of each success rate, next to each seed's own rate and Wilson interval."""
    import json

    from camvla_suite.logs import write_json
    from camvla_suite.stats import format_rate, format_seeds, seed_summary

    per_seed = {}  # seed -> {row label without the seed: summary}; a multi-task run has one row per task
    for s in seeds:
        summary = json.loads((run_dir / f"seed{s}" / "run.json").read_text())["summary"]
        per_seed[s] = {label.replace(f"{name}/seed{s}", name): row for label, row in summary.items()}
    tasks = list(per_seed[seeds[0]])
    aggregate = {}
    lines = [
        f"{name}: {len(seeds)} training seeds {seeds}; mean +- std over seeds [95% t-interval of the mean]",
        "",
        "| run | metric | over seeds | " + " | ".join(f"seed {s} [Wilson 95%]" for s in seeds) + " |",
        "|---|---|---|" + "---|" * len(seeds),
    ]
    for task in tasks:
        aggregate[task] = {}
        for key in ("success_seen", "success_unseen", "success_all"):
            values = [per_seed[s][task][key] for s in seeds]
            if any(v is None for v in values):
                continue
            summary = seed_summary(values)
            aggregate[task][key] = summary
            cells = [format_seeds(summary)]
            cells += [format_rate(per_seed[s][task][key], ci=per_seed[s][task].get(f"{key}_ci95")) for s in seeds]
            lines.append(f"| {task} | {key} | " + " | ".join(cells) + " |")
        for key in ("rot_err_deg", "trans_err_cm"):
            values = [per_seed[s][task].get(key) for s in seeds]
            if all(v is not None for v in values):
                aggregate[task][key] = {"mean": sum(values) / len(values), "values": values}
    write_json(run_dir / "seeds.json", {"name": name, "seeds": seeds, "aggregate": aggregate, "per_seed": per_seed})
    (run_dir / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines) + f"\n\nrun folder: {run_dir}")
    return {"run_dir": str(run_dir), "aggregate": aggregate}


def run_one(cfg: DictConfig, policy_dict: dict, name: str, envs, run_dir: Path) -> dict:
    """One training seed end to end in ``run_dir`` (see the module docstring)."""
    if (run_dir / "run.json").is_file() and cfg.skip_done and not (cfg.resume or cfg.overwrite):
        import json

        log.info("%s is finished (skip_done=true): nothing to do", run_dir)
        return {"run_dir": str(run_dir), "summary": json.loads((run_dir / "run.json").read_text())["summary"]}
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    stages: dict[str, float] = {}  # wall-clock seconds per stage, written to run.json
    if distributed:  # torchrun: one process per device; rank 0 prepares the data, all train
        import torch
        import torch.distributed as dist

        nccl = _cuda() and cfg.device != "cpu"
        if nccl:
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        dist.init_process_group("nccl" if nccl else "gloo")
    try:
        if is_rank_zero():
            if run_dir.exists() and not cfg.resume:
                if not cfg.overwrite:
                    raise FileExistsError(
                        f"{run_dir} exists: pass resume=true to continue (or re-evaluate) it, overwrite=true to "
                        f"start again, or name=<other> for a new run"
                    )
                shutil.rmtree(run_dir)
            source, trained = training_source(cfg, run_dir)
            start = time.perf_counter()
            data = [prepare_data(cfg, env, render=source is None and trained is None) for env in envs]
            stages["data_s"] = round(time.perf_counter() - start, 1)
        if distributed:
            dist.barrier()  # rank 0 has collected and rendered
            if not is_rank_zero():
                source, trained = training_source(cfg, run_dir)
                train_again = source is None and trained is None
                data = [(demo_path(cfg, env), _rendered(cfg, env) if train_again else []) for env in envs]
        return _train_and_evaluate(cfg, policy_dict, name, envs, run_dir, data, stages, source, trained)
    finally:
        if distributed:
            dist.destroy_process_group()


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def _rendered(cfg, env):
    from camvla_suite.data.render import render_views

    return render_views(demo_path(cfg, env), cfg.data.train_views, image_size=cfg.policy.image_size, progress=False)


def training_source(cfg: DictConfig, run_dir: Path) -> tuple[Path | None, dict | None]:
    """Where the run's weights come from: ``(the finished run it evaluates, None)`` (``weights=``, or
    a run saved with another's weights), ``(None, its own finished training's metrics)`` (a resumed
    run whose evaluation was interrupted) or ``(None, None)``: train. Only the last needs the rendered
    training views."""
    import json

    from policies.training import finished_training

    source = weights_source(cfg)
    if source is None and (run_dir / "train" / "reused.json").is_file():
        source = Path(json.loads((run_dir / "train" / "reused.json").read_text())["from"])
    if source is not None or not cfg.resume:
        return source, None
    return None, finished_training(run_dir / "train", cfg.train.steps)


def _train_and_evaluate(cfg, policy_dict, name, envs, run_dir, data, stages: dict, source, trained) -> dict:
    """Train on every task's demos (unless :func:`training_source` found the weights), then (rank 0)
    evaluate per task and write the tables (and the seconds each stage took into ``stages``)."""
    from camvla_suite.data.demos import open_demos, read_spec
    from camvla_suite.logs import write_json
    from evaluation import evaluate, format_table, plot_success_vs_azimuth
    from policies import CamVLALite, PolicyConfig, TrainConfig, seeded_policy, train
    from policies.training import CHECKPOINT_NAME, POLICY_NAME

    resume = bool(cfg.resume) and (run_dir / "train" / CHECKPOINT_NAME).is_file()
    start = time.perf_counter()
    earlier_s = 0.0  # a resumed training's wall seconds before this call (0 where they are unknown)
    if source is not None or trained is not None:
        if not is_rank_zero():
            return {}
        instructions = [demo_instruction(path) for path, _ in data]
        if source is not None:
            policy_cfg, train_metrics = reuse_weights(source, policy_dict, run_dir / "train")
        else:
            log.info("%s: trained to step %d already; evaluating its policy", name, trained["steps"])
            policy_cfg, train_metrics = CamVLALite.load(run_dir / "train" / POLICY_NAME).config, trained
            earlier_s = train_metrics["seconds_total"] or 0.0
    else:
        train_ds, valid_ds, instructions, object_dim = build_datasets(cfg, data)
        extra = {"object_dim": object_dim} if object_dim else {}
        if policy_dict.get("object_rotation") == "matrix":
            extra["object_quat_slots"] = object_quat_slots(envs)
        policy_cfg = PolicyConfig(**{**policy_dict, **extra, "instructions": tuple(dict.fromkeys(instructions))})
        policy = seeded_policy(policy_cfg, cfg.seed)  # a resumed run loads its checkpoint's weights over these
        train_cfg = TrainConfig(
            **OmegaConf.to_container(cfg.train, resolve=True),
            seed=cfg.seed,
            device=cfg.device,
            out_dir=run_dir / "train",
        )
        log.info(
            "%s: %d train / %d valid samples, %s params, %d steps",
            name,
            len(train_ds),
            len(valid_ds),
            f"{policy.parameter_counts()['total']:,}",
            train_cfg.steps,
        )
        selector = make_selector(cfg, envs, data, instructions, run_dir) if train_cfg.select_every else None
        train_metrics = train(policy, train_ds, train_cfg, valid_dataset=valid_ds, resume=resume, selector=selector)
        if not is_rank_zero():
            return {}
        if train_metrics["seconds_total"] is not None:
            earlier_s = train_metrics["seconds_total"] - train_metrics["seconds"]
    stages["train_s"] = round(time.perf_counter() - start + earlier_s, 1)  # training and checkpoint selection
    start = time.perf_counter()
    policy_path = run_dir / "train" / POLICY_NAME
    results = []
    for env, (path, _), instruction in zip(envs, data, instructions, strict=True):
        with open_demos(path) as f:
            spec = read_spec(f)
        out = run_dir / "eval" if len(envs) == 1 else run_dir / "eval" / env.task
        results.append(
            evaluate(
                policy_path,
                spec,
                eval_config(cfg, out),
                instruction=instruction,
                train_azimuths=train_azimuths(cfg),
                label=f"{name} ({env.task})" if len(envs) > 1 else name,
            )
        )
    if len(results) > 1:
        plot_success_vs_azimuth(results, run_dir / "eval" / "success_vs_azimuth.png")
    # the rollouts' seconds, those of a killed evaluation that this one resumed included
    stages["eval_s"] = round(max(time.perf_counter() - start, sum(r["seconds"] for r in results)), 1)
    table = format_table(results)
    header = (
        f"{' + '.join(e.task for e in envs)} / {envs[0].robot}: {cfg.data.n_demos} demos x "
        f"{len(data[0][1])} views ({cfg.data.train_views}), {cfg.train.steps} steps of batch {cfg.train.batch_size}; "
        f"{results[0]['summary']['views']} test views x {cfg.eval.episodes} episodes"
    )
    (run_dir / "results.md").write_text(f"{header}\n\n{table}\n")
    write_json(
        run_dir / "run.json",
        {
            "name": name,
            "config": OmegaConf.to_container(cfg, resolve=True),
            "policy": policy_cfg.to_dict(),
            "demos": [str(p) for p, _ in data],
            "views": [[str(v) for v in views] for _, views in data],
            "train_azimuths": train_azimuths(cfg),
            "train": train_metrics,
            "train_reused_from": None if source is None else str(source),
            "stages_s": stages,
            "summary": {r["policy"]["label"]: r["summary"] for r in results},
        },
    )
    took = ", ".join(f"{k[:-2]} {v / 60:.1f} min" for k, v in stages.items())
    print(f"\n{header}\n\n{table}\n\nstages: {took}\nrun folder: {run_dir}")
    return {"run_dir": str(run_dir), "results": results}


def make_selector(cfg: DictConfig, envs, data, instructions, run_dir: Path):
    """Scores a training snapshot by rollouts on the *training* views, on placements (``select.seed``
    onwards) disjoint from the demos' and from the test episodes' (``eval.seed``): the test views are
    never looked at to choose weights."""
    from camvla_suite.data.demos import open_demos, read_spec
    from evaluation import EvalConfig, evaluate

    n_select = len(train_azimuths(cfg)) * int(cfg.select.episodes)  # distinct placements: one per rollout
    if abs(int(cfg.select.seed) - int(cfg.eval.seed)) < max(int(cfg.eval.episodes), n_select):
        raise ValueError(
            f"select.seed={cfg.select.seed} overlaps the test placements (eval.seed={cfg.eval.seed}, "
            f"{cfg.eval.episodes} episodes): checkpoints must be chosen on other placements"
        )
    specs = []
    for path, _ in data:
        with open_demos(path) as f:
            specs.append(read_spec(f))
    azimuths = train_azimuths(cfg)

    def selector(step: int, policy_path: Path) -> dict:
        rates = []
        for env, spec, instruction in zip(envs, specs, instructions, strict=True):
            out = run_dir / "train" / "selection" / f"step_{step:06d}" / (env.task if len(envs) > 1 else "")
            result = evaluate(
                policy_path,
                spec,
                EvalConfig(
                    views=azimuths,
                    seen_azimuths=azimuths,
                    episodes=int(cfg.select.episodes),
                    seed=int(cfg.select.seed),
                    placements="distinct",  # 13 views x 3 episodes: 39 placements, not 3
                    horizon=cfg.eval.horizon,
                    hand_eye_refresh=cfg.eval.hand_eye_refresh,
                    workers=int(cfg.eval.workers),
                    videos=0,
                    progress=False,
                    out_dir=out,
                ),
                instruction=instruction,
                train_azimuths=azimuths,
            )
            rates.append(result["summary"]["success_all"])
        return {"score": float(sum(rates) / len(rates)), "episodes": len(azimuths) * int(cfg.select.episodes)}

    return selector


def demo_instruction(path: Path) -> str:
    from camvla_suite.data.demos import open_demos

    with open_demos(path) as f:
        return str(f["data"].attrs["instruction"])


def reuse_weights(source: Path, policy_dict: dict, train_dir: Path):
    """Copy a finished run's weights into ``train_dir`` with this run's execution options
    (hand-eye source, chunk execution); returns ``(policy config, the source's training metrics)``."""
    import json

    from camvla_suite.logs import write_json
    from policies import CamVLALite
    from policies.config import EXECUTION_FIELDS
    from policies.training import POLICY_NAME

    policy = CamVLALite.load(source / "train" / POLICY_NAME)
    policy.config = policy.config.executed_as(**{k: policy_dict[k] for k in EXECUTION_FIELDS})
    policy.save(train_dir / POLICY_NAME)
    metrics = json.loads((source / "run.json").read_text())["train"]
    write_json(train_dir / "reused.json", {"from": str(source), "train": metrics})
    log.info("evaluating the weights of %s (weights=...)", source)
    return policy.config, metrics


if __name__ == "__main__":
    main()
