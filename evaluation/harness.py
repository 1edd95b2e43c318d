"""Closed-loop evaluation of a policy over a view grid (DESIGN.md "Metrics").

``evaluate(policy, spec, EvalConfig(...))`` rolls the policy out for ``episodes`` episodes on
every view of a grid (by default the paper's 5-deg test grid, each view marked seen/unseen against
the training interval), in ``workers`` env processes, and returns (and writes) the results:

- per view: success rate, mean episode length, and for a policy with a geometric head the hand-eye
  rotation error (deg) and translation error (cm) of its prediction against the ground truth,
  averaged over the episode's steps (the rotation actually used at each step);
- the mean success over seen and over unseen views;
- the relative drop per training interval ``[a1, a2]``:
  ``(max(S_a1, S_a2) - S_unseen) / max(S_a1, S_a2)`` with ``S_unseen`` the mean success of the
  unseen views strictly inside it (the paper's Table 5), and their average;
- files in ``out_dir``: ``results.json`` (config, summary, per view, per episode), ``per_view.csv``,
  ``success_vs_azimuth.png`` (seen views filled, unseen hollow) and ``videos/*.mp4``.

An evaluation with an ``out_dir`` survives being killed: each finished episode is appended to
``out_dir/episodes.partial.jsonl`` as it arrives, and a later call with the same policy file (by
checksum), env and options runs only the episodes it lacks (a journal of other options is started
afresh). The journal is removed once ``results.json`` is written.

The executed action follows the policy's variant: base-frame actions go straight to the env;
camera-frame actions go through :class:`wrappers.CameraCentricAction` with the rotation from
``hand_eye``: ``"policy"`` (the variant's own source: the geometric head's prediction from the
same forward pass that produced the action, or the ground truth for the dagger variants),
``"predicted"``, ``"ground_truth"``, or ``"noisy"`` (ground truth turned by ``noise_deg`` about a
random axis, re-sampled every step). The calibrated-state variants see the proprio in the camera
frame (:class:`wrappers.CameraFrameProprio`). ``drift=True`` moves the camera during the episode
(:class:`camvla_suite.views.DriftingCamera`).

The policy is a CamVLA-lite checkpoint (a path, loaded in every worker) or any object with
``reset(instruction)`` and ``select_action(obs) -> (7,)`` (:class:`EvalPolicy`): its
``action_frame`` / ``state_frame`` (default ``"base"``), ``image_size`` (default 84) and, for
camera-frame actions, ``hand_eye`` (its own rotation source, ``"predicted"`` or ``"ground_truth"``)
say how the env is stacked; an optional ``predict_T_base_cam(obs) -> (4, 4)`` is its hand-eye
predictor (measured every step, executed for ``"predicted"``). An object is pickled to each worker
process (``workers=1`` runs it in-process).

Episode ``j`` of every view resets with the same seed ``seed + j`` (disjoint from the demo seeds),
so views are compared on the same initial object placements (``placements="distinct"`` gives every
rollout its own placement instead, for checkpoint selection).

Example (a tiny run; see ``experiments/evaluate.py`` for the CLI):
    >>> cfg = EvalConfig(views="test", episodes=2, workers=1)
    >>> cfg.grid().name, len(cfg.grid())
    ('test5_vs_train15', 37)
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from camvla_suite import geometry
from camvla_suite.logs import progress, write_json
from camvla_suite.stats import clustered_interval, format_rate, wilson_interval
from camvla_suite.views import DriftingCamera, View, ViewGrid
from wrappers.hand_eye import HAND_EYE_SOURCES

__all__ = [
    "EVAL_SEED",
    "EvalConfig",
    "EvalPolicy",
    "add_intervals",
    "evaluate",
    "episode_seed",
    "format_table",
    "load_results",
    "make_eval_env",
    "plot_success_vs_azimuth",
    "relative_drops",
    "rollout",
    "summarize",
    "write_results",
]

log = logging.getLogger(__name__)

#: finished episodes of an evaluation under way, in its ``out_dir`` (see the module docstring)
EPISODE_JOURNAL = "episodes.partial.jsonl"
#: options that do not change an episode's outcome: a journal written under other values is reused
_JOURNAL_FREE_OPTIONS = ("workers", "progress", "out_dir", "videos", "video_scale")

#: Default first evaluation seed: far from the demo seeds (``spec.seed * 100003 + k``).
EVAL_SEED = 1_000_000
#: "policy": the policy's own source; otherwise one of the shared sources (wrappers.hand_eye)
HAND_EYE_CHOICES = ("policy", *(s for s in HAND_EYE_SOURCES if s != "none"))


@runtime_checkable
class EvalPolicy(Protocol):
    """What :func:`evaluate` needs of a policy object (a CamVLA-lite checkpoint path works too).

    Optional attributes: ``action_frame`` and ``state_frame`` (``"base"`` or ``"camera"``; default
    base), ``image_size`` (the env renders ``image_size`` px; default 84), ``hand_eye`` (a camera-frame
    policy's own rotation source: ``"predicted"`` or ``"ground_truth"``; default ground truth),
    ``needs_object_state`` (the env adds ``obs["object"]``), ``label``, ``predict_T_base_cam(obs)``
    (its hand-eye prediction, (4, 4), OpenCV camera axes, base frame) and ``reads_next_image()``
    (False: the next step's frame need not be rendered; see :func:`rollout`).
    """

    def reset(self, instruction: str) -> None: ...

    def select_action(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


@dataclass(frozen=True)
class _PolicyInfo:
    """How a policy is executed: read from a CamVLA-lite config, or from an object's attributes."""

    label: str
    action_frame: str
    state_frame: str
    image_size: int
    object_obs: bool
    hand_eye: str  # the policy's own source: predicted / ground_truth / none (base frame)

    @classmethod
    def of(cls, policy) -> _PolicyInfo:
        from policies.camvla_lite import CamVLALite

        if isinstance(policy, CamVLALite):
            pc = policy.config
            object_obs = pc.observation == "state"
            return cls(pc.variant, pc.action_frame, pc.state_frame, pc.image_size, object_obs, pc.hand_eye)
        for method in ("reset", "select_action"):
            if not callable(getattr(policy, method, None)):
                raise TypeError(
                    f"evaluate needs a policy path or an object with reset(instruction) and select_action(obs); "
                    f"{type(policy).__name__} has no {method}()"
                )
        frames = {k: getattr(policy, k, "base") for k in ("action_frame", "state_frame")}
        for key, frame in frames.items():
            if frame not in ("base", "camera"):
                raise ValueError(f"{type(policy).__name__}.{key} must be 'base' or 'camera', got {frame!r}")
        hand_eye = getattr(policy, "hand_eye", "ground_truth") if frames["action_frame"] == "camera" else "none"
        name = type(policy).__name__
        if hand_eye not in ("predicted", "ground_truth", "none"):
            raise ValueError(f"{name}.hand_eye must be 'predicted' or 'ground_truth', got {hand_eye!r}")
        if hand_eye == "predicted" and not _predicts_hand_eye(policy):
            raise ValueError(f"{name}.hand_eye='predicted' needs a predict_T_base_cam(obs) method")
        size = getattr(policy, "image_size", 84)
        if isinstance(size, bool) or not isinstance(size, int) or size < 8:
            raise ValueError(f"{name}.image_size must be an integer >= 8, got {size!r}")
        label = str(getattr(policy, "label", name))
        object_obs = bool(getattr(policy, "needs_object_state", False))
        return cls(label, frames["action_frame"], frames["state_frame"], size, object_obs, hand_eye)


def _predicts_hand_eye(policy) -> bool:
    """Whether ``policy`` predicts T_base_cam (a CamVLA-lite policy: when it has a geometric head)."""
    if not callable(getattr(policy, "predict_T_base_cam", None)):
        return False
    return getattr(policy, "geometric_head", True) is not None


def _load(policy):
    """A policy object: loaded from a CamVLA-lite checkpoint path, unpickled from bytes (a worker's
    copy), or the object as it is."""
    if isinstance(policy, (str, os.PathLike)):
        from policies.camvla_lite import CamVLALite

        return CamVLALite.load(policy).eval()
    if isinstance(policy, bytes):
        import pickle

        return pickle.loads(policy)
    return policy


@dataclass
class EvalConfig:
    """Options of :func:`evaluate`, validated on construction.

    Raises:
        ValueError: naming the field and the bad value.
    """

    views: str | Sequence[float] = "test"  # grid name (see ViewGrid.named) or a list of azimuths (deg)
    train_interval_deg: int = 15  # marks views seen/unseen when `views` is a list of azimuths
    seen_azimuths: Sequence[float] | None = None  # ... or these training azimuths (instead of the interval)
    episodes: int = 10  # episodes per view
    seed: int = EVAL_SEED  # episode j of every view resets with seed + j
    # "shared": episode j starts from the same placement on every view (views compare on the same
    # placements); "distinct": view i's episode j uses seed + i * episodes + j, every rollout its own
    # placement (checkpoint selection: a few episodes per view then cover many placements)
    placements: str = "shared"
    hand_eye: str = "policy"  # policy / predicted / ground_truth / noisy (camera-frame variants only)
    noise_deg: float = 0.0  # rotation noise for hand_eye="noisy", re-sampled every step
    hand_eye_policy: str | None = None  # hand_eye="predicted" from this checkpoint's head (default: the policy's own)
    hand_eye_refresh: str | None = None  # override the policy's: "chunk", "step" or "episode" (None: as trained)
    drift: bool = False  # a hand-held camera that drifts during each episode
    drift_amplitude_deg: float = 10.0  # azimuth drift amplitude (elevation/roll/radius scale with it)
    horizon: int | None = None  # None: the demo spec's horizon
    workers: int = 0  # env processes; 0 = one per CPU core (capped by the number of jobs); 1 = in-process
    videos: int = 4  # rollout videos to write (episode 0 of views spread over the grid)
    video_scale: int = 4  # nearest-neighbour upscaling of the video frames
    pivot: str = "workspace"  # orbit pivot, as for the training views
    camera: str = "agentview"  # the observing camera, as for the training views
    render_quality: str = "fast"
    progress: bool = True
    out_dir: str | os.PathLike | None = None  # None: write nothing

    def __post_init__(self):
        if not isinstance(self.views, str):
            self.views = [float(a) for a in self.views]
            if not self.views:
                raise ValueError("EvalConfig.views is an empty list of azimuths")
        for name, minimum in (("episodes", 1), ("workers", 0), ("videos", 0), ("video_scale", 1)):
            if int(getattr(self, name)) < minimum:
                raise ValueError(f"EvalConfig.{name} must be >= {minimum}, got {getattr(self, name)}")
        if self.hand_eye not in HAND_EYE_CHOICES:
            raise ValueError(f"EvalConfig.hand_eye must be one of {HAND_EYE_CHOICES}, got {self.hand_eye!r}")
        if not (math.isfinite(self.noise_deg) and 0.0 <= self.noise_deg <= 180.0):
            raise ValueError(f"EvalConfig.noise_deg must be in [0, 180], got {self.noise_deg}")
        if self.noise_deg and self.hand_eye != "noisy":
            raise ValueError(f"EvalConfig.noise_deg={self.noise_deg} needs hand_eye='noisy', got {self.hand_eye!r}")
        if self.placements not in ("shared", "distinct"):
            raise ValueError(f"EvalConfig.placements must be 'shared' or 'distinct', got {self.placements!r}")
        if self.hand_eye_refresh not in (None, "chunk", "step", "episode"):
            raise ValueError(
                f"EvalConfig.hand_eye_refresh must be None, 'chunk', 'step' or 'episode', got {self.hand_eye_refresh!r}"
            )
        if self.horizon is not None and int(self.horizon) < 1:
            raise ValueError(f"EvalConfig.horizon must be >= 1 or None, got {self.horizon}")
        if not self.drift_amplitude_deg >= 0:
            raise ValueError(f"EvalConfig.drift_amplitude_deg must be >= 0, got {self.drift_amplitude_deg}")
        self.grid()  # validates the grid name

    def grid(self) -> ViewGrid:
        if isinstance(self.views, str):
            return ViewGrid.named(self.views)
        if self.seen_azimuths is not None:
            seen = {round(float(a), 6) for a in self.seen_azimuths}
        else:
            seen = {round(v.azimuth_deg, 6) for v in ViewGrid.train(self.train_interval_deg)}
        return ViewGrid([View(azimuth_deg=a, seen=round(a, 6) in seen) for a in self.views], name="custom")

    def drifting_camera(self) -> DriftingCamera | None:
        if not self.drift:
            return None
        s = self.drift_amplitude_deg / 10.0
        return DriftingCamera(azimuth_deg=10.0 * s, elevation_deg=3.0 * s, radius=0.03 * s, roll_deg=2.0 * s)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["out_dir"] = None if self.out_dir is None else str(self.out_dir)
        return d


# ----------------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------------
def _mean(values) -> float | None:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(values)) if values else None


def add_intervals(result: dict[str, Any]) -> dict[str, Any]:
    """Sets ``result["summary"]``'s ``success_{all,seen,unseen}_ci95`` from its episodes: the Wilson
    interval at the effective sample size of the placements (:func:`camvla_suite.stats.clustered_interval`
    with one cluster per reset seed), and ``success_*_deff``, the design effect. With shared placements
    every view starts from the same ``episodes`` placements, so its episodes are not independent draws;
    with distinct placements each episode is its own cluster and the interval is Wilson's.

    Results written before this existed (plain Wilson over all episodes) are brought up to date by
    reading them through :func:`load_results`. Returns ``result`` (changed in place).
    """

    def view(row):  # the view index; the azimuth in records written without one
        return row["view_index"] if "view_index" in row else round(float(row["azimuth_deg"]), 6)

    seen = {view(r): r["seen"] for r in result["per_view"]}
    summary = result["summary"]
    for key, keep in (("all", lambda s: True), ("seen", lambda s: s is True), ("unseen", lambda s: s is False)):
        eps = [e for e in result["episodes"] if keep(seen.get(view(e)))]
        if not eps:
            summary[f"success_{key}_ci95"], summary[f"success_{key}_deff"] = None, None
            continue
        clusters = [e.get("seed", ("episode", i)) for i, e in enumerate(eps)]  # no seed: its own cluster
        ci = clustered_interval([bool(e["success"]) for e in eps], clusters)
        summary[f"success_{key}_ci95"], summary[f"success_{key}_deff"] = ci["ci95"], ci["deff"]
    summary["ci95_method"] = "wilson at the effective n of placement clusters"
    return result


def load_results(path: str | os.PathLike) -> dict[str, Any]:
    """An evaluation's ``results.json`` with its summary intervals recomputed by :func:`add_intervals`."""
    import json

    return add_intervals(json.loads(Path(path).read_text()))


def relative_drops(per_view: Sequence[dict[str, Any]], train_azimuths: Sequence[float]) -> list[dict[str, Any]]:
    """The paper's relative drop for every interval between adjacent training azimuths.

    Args:
        per_view: rows with ``azimuth_deg`` and ``success`` (a rate in [0, 1]).
        train_azimuths: the training grid's azimuths.

    Returns:
        One row per interval holding evaluated unseen views: ``interval`` ``[a1, a2]``, ``seen``
        ``max(S_a1, S_a2)``, ``unseen`` (mean over the views inside), ``drop``
        ``(seen - unseen) / seen`` (None when both neighbours failed every episode: undefined).
        Intervals whose end views were not evaluated are skipped.

    >>> rows = [{"azimuth_deg": a, "success": s} for a, s in [(0, 1.0), (5, 0.5), (10, 0.7), (15, 0.8)]]
    >>> r = relative_drops(rows, [0, 15])[0]
    >>> r["interval"], r["seen"], r["unseen"], round(r["drop"], 3)
    ([0.0, 15.0], 1.0, 0.6, 0.4)
    """
    by_azimuth = {round(float(r["azimuth_deg"]), 6): r["success"] for r in per_view}
    train = sorted(float(a) for a in train_azimuths)
    rows = []
    for a1, a2 in zip(train[:-1], train[1:], strict=True):
        s1, s2 = by_azimuth.get(round(a1, 6)), by_azimuth.get(round(a2, 6))
        inside = [s for a, s in by_azimuth.items() if a1 < a < a2]
        if s1 is None or s2 is None or not inside:
            continue
        seen, unseen = max(s1, s2), float(np.mean(inside))
        rows.append(
            {
                "interval": [a1, a2],
                "seen": seen,
                "unseen": unseen,
                "drop": (seen - unseen) / seen if seen > 0 else None,
            }
        )
    return rows


def summarize(episodes: Sequence[dict[str, Any]], grid: ViewGrid, train_azimuths: Sequence[float]) -> dict[str, Any]:
    """Per-view rows and the summary (see the module docstring) from per-episode records."""
    per_view = []
    for index, view in enumerate(grid):
        eps = [e for e in episodes if e["view_index"] == index]
        if not eps:
            continue
        wins = int(sum(bool(e["success"]) for e in eps))
        per_view.append(
            {
                "view_index": index,
                "azimuth_deg": float(view.azimuth_deg),
                "seen": view.seen,
                "episodes": len(eps),
                "successes": wins,
                "success": wins / len(eps),
                "success_ci95": list(wilson_interval(wins, len(eps))),
                "length": float(np.mean([e["length"] for e in eps])),
                "rot_err_deg": _mean(e["rot_err_deg"] for e in eps),
                "rot_err_deg_first": _mean(e.get("rot_err_deg_first") for e in eps),
                "trans_err_cm": _mean(e["trans_err_cm"] for e in eps),
            }
        )
    drops = relative_drops(per_view, train_azimuths)
    seen_rows = [r for r in per_view if r["seen"]]
    unseen_rows = [r for r in per_view if r["seen"] is False]
    summary = {
        "success_all": _mean(r["success"] for r in per_view),
        "success_seen": _mean(r["success"] for r in seen_rows),
        "success_unseen": _mean(r["success"] for r in unseen_rows),
        "relative_drop_mean": _mean(d["drop"] for d in drops),
        "rot_err_deg": _mean(r["rot_err_deg"] for r in per_view),
        "trans_err_cm": _mean(r["trans_err_cm"] for r in per_view),
        "rot_err_deg_unseen": _mean(r["rot_err_deg"] for r in unseen_rows),
        "trans_err_cm_unseen": _mean(r["trans_err_cm"] for r in unseen_rows),
        "views": len(per_view),
        "views_seen": len(seen_rows),
        "views_unseen": len(unseen_rows),
        "episodes": len(episodes),
    }
    # 95% intervals of the pooled episodes (the means above pool equal episodes per view), clustered
    add_intervals({"summary": summary, "per_view": per_view, "episodes": episodes})
    return {"summary": summary, "per_view": per_view, "relative_drops": drops}


# ----------------------------------------------------------------------------------------------
# Rollouts (one worker = one env + one policy copy)
# ----------------------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(policy_source, spec_dict: dict, cfg_dict: dict, instruction: str, threads: int) -> None:
    """Load the policy (a checkpoint path, or the object itself) and build the env of one worker.

    An exception is kept and re-raised by the first episode: raised here, it would make a
    ``multiprocessing.Pool`` restart the worker forever instead of failing the evaluation.
    """
    _WORKER.clear()
    try:
        os.environ.setdefault("MUJOCO_GL", "egl")
        import torch

        from camvla_suite.logs import exit_with_parent

        exit_with_parent()  # a killed evaluation takes its workers with it

        from camvla_suite.data.demos import EnvSpec

        if threads > 0:
            torch.set_num_threads(threads)
        cfg = EvalConfig(**cfg_dict)
        policy = _load(policy_source)
        if cfg.hand_eye_refresh is not None:
            policy.config = policy.config.replace(hand_eye_refresh=cfg.hand_eye_refresh)
        spec = EnvSpec(**spec_dict)
        if cfg.horizon is not None:
            spec = dataclasses.replace(spec, horizon=int(cfg.horizon))
        env, predictor = make_eval_env(spec, policy, cfg, instruction)
        _WORKER.update(
            policy=policy,
            predictor=predictor,
            cfg=cfg,
            grid=cfg.grid(),
            env=env,
            instruction=instruction,
            horizon=int(spec.horizon),
        )
    except Exception as exc:  # noqa: BLE001 - re-raised in _run_episode
        _WORKER["error"] = exc


def make_eval_env(spec, policy, cfg: EvalConfig, instruction: str | None = None):
    """adapter -> camera over the grid (drifting optionally) -> [camera-frame proprio] -> [camera actions].

    Returns:
        ``(env, predictor)``: the policy whose head's hand-eye is measured (and, for
        ``hand_eye="predicted"``, executed): ``policy`` itself unless ``cfg.hand_eye_policy`` is set;
        None for a policy that predicts none.
    """
    from wrappers.stack import camera_stack

    info = _PolicyInfo.of(policy)
    predictor = policy if _predicts_hand_eye(policy) else None
    env = spec.make(
        camera=cfg.camera,
        image_size=info.image_size,
        render_quality=cfg.render_quality,
        terminate_on_success=True,
        object_obs=info.object_obs,  # the privileged bound reads obs["object"] (and ignores the image)
    )
    hand_eye, noise_deg = None, None
    if info.action_frame == "camera":
        hand_eye = cfg.hand_eye
        if hand_eye == "policy":
            hand_eye = info.hand_eye
        if hand_eye == "predicted":
            if cfg.hand_eye_policy is not None:  # e.g. the frozen BC head a PPO-tuned policy trained with
                predictor = _load(cfg.hand_eye_policy)
                predictor.reset(instruction)
            if predictor is None or not _predicts_hand_eye(predictor):
                label = _PolicyInfo.of(predictor or policy).label
                raise ValueError(f"hand_eye='predicted' but {label!r} predicts no hand-eye")
            # CamVLA-lite's own predictor reuses the acting pass (and honours hand_eye_refresh)
            hand_eye = getattr(predictor, "predict_hand_eye", predictor.predict_T_base_cam)
        elif hand_eye == "noisy":
            noise_deg = cfg.noise_deg
    elif cfg.hand_eye != "policy":
        raise ValueError(
            f"hand_eye={cfg.hand_eye!r} needs a camera-frame policy; {info.label!r} acts in the base frame"
        )
    env = camera_stack(
        env,
        cfg.grid(),
        pivot=cfg.pivot,
        drift=cfg.drifting_camera(),
        state_frame=info.state_frame,
        action_frame=info.action_frame,
        hand_eye=hand_eye,
        noise_deg=noise_deg,
    )
    return env, predictor


def _hand_eye_errors(policy, obs, info) -> tuple[float, float]:
    T_pred = policy.predict_T_base_cam(obs)
    T_gt = np.asarray(info["T_base_cam"], dtype=np.float64)
    rot = math.degrees(geometry.rotation_angle(T_pred[:3, :3].T @ T_gt[:3, :3]))
    trans = 100.0 * float(np.linalg.norm(T_pred[:3, 3] - T_gt[:3, 3]))  # NaN for a rotation-only head
    return rot, trans


def episode_seed(cfg: EvalConfig, view_index: int, episode: int) -> int:
    """The reset seed of ``episode`` on view ``view_index`` (see ``EvalConfig.placements``)."""
    offset = view_index * int(cfg.episodes) if cfg.placements == "distinct" else 0
    return int(cfg.seed) + int(episode) + offset


def rollout(
    env,
    policy,
    cfg: EvalConfig,
    view_index: int,
    episode: int,
    instruction: str,
    horizon: int,
    predictor=None,
    video_path: str | None = None,
    on_step: Callable[[Any, np.ndarray, dict, dict], None] | None = None,
    grid: ViewGrid | None = None,
) -> dict[str, Any]:
    """One evaluation episode on an env of :func:`make_eval_env`: the row ``results["episodes"]`` holds.

    ``on_step(env, action, obs, info)``, if given, is called after every env step (a diagnostic's
    probe of the simulator state; it must not change the env). ``grid``: ``cfg.grid()``, when the
    caller already holds it (built once per worker, not per episode).

    A policy with ``reads_next_image() -> bool`` (CamVLA-lite: its chunk's actions are queued) lets
    the env skip rendering the frames it will not read; ``obs["image"]`` is then the last rendered
    frame. Not with a video, an ``on_step`` probe or a separate hand-eye predictor, which may read
    every frame.
    """
    grid = cfg.grid() if grid is None else grid
    seed = episode_seed(cfg, view_index, episode)
    start = time.perf_counter()
    obs, info = env.reset(seed=seed, options={"view_index": view_index})
    policy.reset(instruction)
    if predictor is not None and predictor is not policy:
        predictor.reset(instruction)
    frames = [obs["image"]] if video_path else None
    skip_renders = (
        hasattr(policy, "reads_next_image")
        and hasattr(env.unwrapped, "reuse_images_next_step")
        and video_path is None
        and on_step is None
        and predictor in (None, policy)
    )
    rot_errs, trans_errs = [], []
    success, ret, length = False, 0.0, 0
    for _ in range(horizon):
        action = policy.select_action(obs)
        if predictor is not None:
            rot, trans = _hand_eye_errors(predictor, obs, info)
            rot_errs.append(rot)
            trans_errs.append(trans)
        if skip_renders and not policy.reads_next_image():
            env.unwrapped.reuse_images_next_step()  # rendering is ~1/5 of a step (docs/measurements.md)
        obs, reward, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(env, action, obs, info)
        ret += float(reward)
        length += 1
        if frames is not None:
            frames.append(obs["image"])
        if info.get("success", False):
            success = True
        if terminated or truncated:
            break
    if video_path:
        _write_video(video_path, frames, cfg.video_scale)
    return {
        "view_index": view_index,
        "azimuth_deg": float(grid[view_index].azimuth_deg),  # the base view's, when drifting
        "episode": episode,
        "seed": seed,
        "success": bool(success),
        "length": length,
        "return": ret,
        "rot_err_deg": float(np.mean(rot_errs)) if rot_errs else None,
        # the first step's error: the arm at its start pose, as in every demo (no closed-loop shift yet)
        "rot_err_deg_first": float(rot_errs[0]) if rot_errs else None,
        "rot_err_deg_max": float(np.max(rot_errs)) if rot_errs else None,
        "trans_err_cm": float(np.mean(trans_errs)) if trans_errs and not np.isnan(trans_errs).any() else None,
        "seconds": time.perf_counter() - start,
        "video": video_path,
    }


def _run_episode(job: tuple[int, int, str | None]) -> dict[str, Any]:
    view_index, episode, video_path = job
    w = _WORKER
    if "error" in w:
        raise RuntimeError(f"evaluation worker failed to start: {w['error']!r}") from w["error"]
    return rollout(
        w["env"],
        w["policy"],
        w["cfg"],
        view_index,
        episode,
        w["instruction"],
        w["horizon"],
        predictor=w["predictor"],
        video_path=video_path,
        grid=w["grid"],
    )


def _write_video(path: str, frames: list[np.ndarray], scale: int) -> None:
    import imageio.v2 as imageio

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(path).with_name(Path(path).stem + ".tmp.mp4")
    with imageio.get_writer(tmp, fps=20, macro_block_size=1) as writer:
        for frame in frames:
            writer.append_data(np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1))
    os.replace(tmp, path)


def _video_views(grid: ViewGrid, n: int) -> list[int]:
    """``n`` view indices spread over the grid (ends and middle first)."""
    if n <= 0:
        return []
    return sorted({int(round(i)) for i in np.linspace(0, len(grid) - 1, min(n, len(grid)))})


# ----------------------------------------------------------------------------------------------
# Entry point
# ----------------------------------------------------------------------------------------------
def evaluate(
    policy: str | os.PathLike | EvalPolicy,
    spec,
    cfg: EvalConfig,
    instruction: str | None = None,
    train_azimuths: Sequence[float] | None = None,
    label: str | None = None,
) -> dict[str, Any]:
    """Evaluate a policy on ``cfg``'s view grid (see the module docstring).

    Args:
        policy: a :meth:`policies.camvla_lite.CamVLALite.save` file, or an :class:`EvalPolicy` object.
        spec: the demos' :class:`camvla_suite.data.demos.EnvSpec` (same model, horizon, base yaw).
        cfg: the options.
        instruction: the task instruction (default: the task's registered one).
        train_azimuths: the training views (default: the grid's seen views); defines the intervals.
        label: the policy's name in the plot (default: its variant, or the object's ``label`` or class).

    Raises:
        TypeError: an object without ``reset`` / ``select_action``; ValueError: bad frames or
            hand-eye options (naming the value); a policy object that cannot be pickled to the
            worker processes (use ``workers=1``).

    Returns:
        ``{"config", "policy", "summary", "per_view", "relative_drops", "episodes"}``; with
        ``cfg.out_dir`` also written there (``results.json``, ``per_view.csv``, the plot, videos).
    """

    import pickle

    from camvla_suite.tasks import get_task
    from policies.config import PolicyConfig

    path = Path(policy) if isinstance(policy, (str, os.PathLike)) else None
    loaded = _load(policy)  # fail here, not in a worker, on a bad file
    info = _PolicyInfo.of(loaded)
    if cfg.hand_eye_refresh is not None and not isinstance(getattr(loaded, "config", None), PolicyConfig):
        raise ValueError(
            f"EvalConfig.hand_eye_refresh={cfg.hand_eye_refresh!r} re-configures a CamVLA-lite policy; "
            f"{info.label} is a {type(loaded).__name__}"
        )
    instruction = instruction or get_task(spec.task).instruction
    grid = cfg.grid()
    if train_azimuths is None:
        train_azimuths = [v.azimuth_deg for v in grid.seen]
    out_dir = Path(cfg.out_dir) if cfg.out_dir is not None else None
    video_views = set(_video_views(grid, cfg.videos)) if out_dir is not None else set()
    jobs = [
        (
            vi,
            ep,
            str(out_dir / "videos" / f"view{vi:02d}_az{grid[vi].azimuth_deg:+04.0f}_ep{ep}.mp4")
            if ep == 0 and vi in video_views
            else None,
        )
        for ep in range(cfg.episodes)
        for vi in range(len(grid))
    ]
    workers = cfg.workers or min(os.cpu_count() or 1, len(jobs))
    spec_dict = dataclasses.asdict(spec)
    # one torch thread per env process; in-process, torch's default
    source = str(path) if path is not None else policy
    if path is None and workers > 1:
        # Plain pickle bytes, not the Pool's own pickling: that moves torch tensors into shared
        # memory, which frees their storage under any numpy view of it (the policy's own arrays
        # read garbage afterwards, in the parent and in the workers).
        try:
            source = pickle.dumps(policy)
        except Exception as exc:  # noqa: BLE001 - any pickling failure means the same to the user
            raise ValueError(
                f"{info.label}: a policy object is pickled to {workers} worker processes, and this one cannot be "
                f"({exc!r}); pass EvalConfig(workers=1) to evaluate it in-process"
            ) from exc
    init_args = (source, spec_dict, cfg.to_dict(), instruction, 1 if workers > 1 else 0)
    start = time.perf_counter()
    journal = _Journal.open(out_dir, path, spec_dict, cfg, instruction)
    episodes: list[dict[str, Any]] = list(journal.episodes)
    done = {(e["view_index"], e["episode"]) for e in episodes}
    jobs = [job for job in jobs if (job[0], job[1]) not in done]
    total = len(jobs) + len(episodes)
    bar = progress(total, f"eval {label or info.label}", unit="ep", initial=len(episodes), enabled=cfg.progress)
    if jobs and workers <= 1:
        _init_worker(*init_args)
        if "error" in _WORKER:
            raise _WORKER.pop("error")
        try:
            for job in jobs:
                episodes.append(journal.add(_run_episode(job), time.perf_counter() - start))
                bar.update()
        finally:
            _WORKER["env"].close()
            _WORKER.clear()
    elif jobs:
        ctx = mp.get_context("spawn")  # no forked GL contexts or torch thread pools
        with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=init_args) as pool:
            for record in pool.imap_unordered(_run_episode, jobs):
                episodes.append(journal.add(record, time.perf_counter() - start))
                bar.update()
                bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.2f}", refresh=False)
    bar.close()
    episodes.sort(key=lambda e: (e["view_index"], e["episode"]))
    results = {
        "config": cfg.to_dict(),
        "policy": {
            "path": None if path is None else str(path),
            "variant": info.label,
            "label": label or info.label,
            "action_frame": info.action_frame,
            "state_frame": info.state_frame,
            "hand_eye_at_execution": _execution_source(info, cfg),
        },
        "env": spec_dict,
        "instruction": instruction,
        "train_azimuths": [float(a) for a in train_azimuths],
        "grid": grid.name,
        **summarize(episodes, grid, train_azimuths),
        "episodes": episodes,
        "seconds": journal.earlier_s + time.perf_counter() - start,  # the killed calls' seconds included
        "workers": workers,
    }
    if out_dir is not None:
        write_results(results, out_dir)
    journal.remove()
    return results


class _Journal:
    """The finished episodes of an evaluation, one JSON line each, under ``out_dir``: a killed
    evaluation resumed with the same policy, env and options runs only what it lacks."""

    def __init__(self, path: Path | None, episodes: list[dict[str, Any]], earlier_s: float):
        self.path, self.episodes, self.earlier_s = path, episodes, earlier_s

    @classmethod
    def open(cls, out_dir: Path | None, policy_path: Path | None, spec: dict, cfg: EvalConfig, instruction: str):
        """The journal of this evaluation (none without an ``out_dir`` or for a policy object,
        which has no checksum); a journal of another policy file, env or options is discarded."""
        import hashlib
        import json

        if out_dir is None or policy_path is None:
            return cls(None, [], 0.0)
        options = {k: v for k, v in cfg.to_dict().items() if k not in _JOURNAL_FREE_OPTIONS}
        digest = hashlib.sha256(policy_path.read_bytes()).hexdigest()
        key = json.loads(
            json.dumps({"policy_sha256": digest, "env": spec, "options": options, "instruction": instruction})
        )
        path = out_dir / EPISODE_JOURNAL
        episodes: list[dict[str, Any]] = []
        earlier_s = 0.0
        if path.is_file():
            lines = path.read_text().splitlines()
            try:
                header = json.loads(lines[0]) if lines else {}
            except json.JSONDecodeError:
                header = {}
            if header.get("key") == key:
                for line in lines[1:]:
                    try:
                        entry = json.loads(line)
                    except json.JSONDecodeError:  # a line cut short by the kill: that episode runs again
                        break
                    episodes.append(entry["episode"])
                    earlier_s = float(entry["elapsed_s"])
                log.info("%s: %d finished episodes resumed (%.0f s)", path, len(episodes), earlier_s)
            else:
                log.warning("%s: written for another policy file, env or options; starting afresh", path)
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")  # rewritten whole: no cut-off line is kept
        entries = [{"key": key}] + [{"episode": e, "elapsed_s": earlier_s} for e in episodes]
        tmp.write_text("".join(json.dumps(entry) + "\n" for entry in entries))
        os.replace(tmp, path)
        return cls(path, episodes, earlier_s)

    def add(self, episode: dict[str, Any], seconds: float) -> dict[str, Any]:
        """Append a finished episode (``seconds``: this call's so far) and return it."""
        import json

        if self.path is not None:
            with open(self.path, "a") as f:
                f.write(json.dumps({"episode": episode, "elapsed_s": self.earlier_s + seconds}) + "\n")
                f.flush()
        return episode

    def remove(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)


def _execution_source(pc: _PolicyInfo, cfg: EvalConfig) -> str:
    if pc.action_frame == "base":
        return "none"
    if cfg.hand_eye == "policy":
        return pc.hand_eye
    return f"noisy({cfg.noise_deg:g} deg)" if cfg.hand_eye == "noisy" else cfg.hand_eye


def write_results(results: dict[str, Any], out_dir: str | os.PathLike) -> None:
    """``results.json``, ``per_view.csv`` and ``success_vs_azimuth.png`` in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "results.json", results)
    columns = [
        "view_index",
        "azimuth_deg",
        "seen",
        "episodes",
        "success",
        "success_ci95_low",
        "success_ci95_high",
        "length",
        "rot_err_deg",
        "trans_err_cm",
    ]
    tmp = out_dir / "per_view.csv.tmp"
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in results["per_view"]:
            low, high = row["success_ci95"]
            writer.writerow(
                {**{k: row[k] for k in columns if k in row}, "success_ci95_low": low, "success_ci95_high": high}
            )
    os.replace(tmp, out_dir / "per_view.csv")
    plot_success_vs_azimuth([results], out_dir / "success_vs_azimuth.png")


def plot_success_vs_azimuth(results: Sequence[dict[str, Any]], path: str | os.PathLike, title: str | None = None):
    """Success rate vs azimuth, one line per evaluated policy; seen views filled, unseen hollow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for i, res in enumerate(results):
        rows = res["per_view"]
        color = f"C{i}"
        s = res["summary"]
        name = res["policy"]["label"]
        unseen = "n/a" if s["success_unseen"] is None else f"{100 * s['success_unseen']:.0f}%"
        seen_txt = "n/a" if s["success_seen"] is None else f"{100 * s['success_seen']:.0f}%"
        az = [r["azimuth_deg"] for r in rows]
        ax.plot(
            az, [100 * r["success"] for r in rows], "-", color=color, label=f"{name} (seen {seen_txt}, unseen {unseen})"
        )
        for seen, marker_face in ((True, color), (False, "white")):
            sel = [r for r in rows if bool(r["seen"]) == seen]
            ax.plot(
                [r["azimuth_deg"] for r in sel],
                [100 * r["success"] for r in sel],
                "o",
                color=color,
                markerfacecolor=marker_face,
                markersize=6 if seen else 5,
            )
    for a in results[0]["train_azimuths"] if results else []:
        ax.axvline(a, color="0.9", zorder=0, linewidth=0.8)
    episodes = results[0]["per_view"][0]["episodes"] if results and results[0]["per_view"] else 0
    ax.set_xlabel("camera azimuth (deg); filled = seen in training, hollow = unseen")
    ax.set_ylabel(f"success (%) over {episodes} episodes")
    ax.set_ylim(-3, 103)
    ax.set_title(title or f"{results[0]['env']['task'] if results else ''}: success vs camera azimuth")
    ax.legend(loc="lower center", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """A markdown table: one row per evaluated policy."""
    lines = [
        "| policy | hand-eye at execution | success seen [95% CI] | success unseen [95% CI] | relative drop | "
        "rot err (deg) | trans err (cm) | episodes |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def num(x, fmt="{:.2f}"):
        return "n/a" if x is None else fmt.format(x)

    for res in results:
        s = res["summary"]
        lines.append(
            f"| {res['policy']['label']} | {res['policy']['hand_eye_at_execution']} | "
            f"{format_rate(s['success_seen'], ci=s.get('success_seen_ci95'))} | "
            f"{format_rate(s['success_unseen'], ci=s.get('success_unseen_ci95'))} | "
            f"{format_rate(s['relative_drop_mean'])} | {num(s['rot_err_deg'])} | "
            f"{num(s['trans_err_cm'])} | {s['episodes']} |"
        )
    return "\n".join(lines)
