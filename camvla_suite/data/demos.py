"""Demonstration files: scripted-expert rollouts saved in robomimic's HDF5 layout.

The physics runs once per demo; no image is rendered while collecting. Images for any set of
views are rendered afterwards from the saved states (:mod:`camvla_suite.data.render`).

Layout (what robomimic's tools read, plus a few camvla attributes)::

    data/                       attrs: env_args (JSON), total, camvla_format, instruction, next_episode
      demo_<i>/                 attrs: num_samples, model_file (XML), seed, success
        states   (T, S)         MuJoCo state [time, qpos, qvel] at each observation, before its action
        actions  (T, 7)         base-frame OSC_POSE delta [dp, dr, g] in [-1, 1]
        rewards  (T,)  dones (T,)
        obs/proprio (T, 6+n)    base-frame eef position, axis-angle, gripper qpos (float32)
        obs/object  (T, d)      the task's object state
        obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos   robosuite's world-frame keys
        model_body_pos (B, 3), model_body_quat (B, 4)   bodies the task moved in the *model* at reset
    mask/train, mask/valid      demo names (split by demo)

Writing is atomic: each commit copies the file to a temporary sibling, appends whole demos there,
and renames it over the original, so a crash leaves the previous file intact and never a half
demo; ``resume=True`` appends to an existing file. Two processes collecting into one file (two
campaign runners starting on the same task) take turns: the second waits for the first's
:func:`file_lock`, then finds the demos there instead of appending a second copy of each.

Example::

    from camvla_suite.data.demos import collect_demos, open_demos
    report = collect_demos("Lift", n_demos=100, path="data/Lift_Panda.hdf5")   # or experiments/collect.py
    with open_demos("data/Lift_Panda.hdf5") as f:
        actions = f["data/demo_0/actions"][()]                                # (T, 7), base frame
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from camvla_suite.logs import progress as progress_bar

log = logging.getLogger(__name__)

#: Written to ``data.attrs["camvla_format"]``; files without it are refused as foreign.
FORMAT = "camvla_demos/1"
#: robomimic's env type for robosuite.
ROBOSUITE_ENV_TYPE = 1


class DemoFileError(ValueError):
    """A file that is not (or no longer) a camvla demo file: foreign, corrupt or mismatched."""


@dataclass
class EnvSpec:
    """What rebuilds the collection env exactly (same model, same cube size): make_env's arguments."""

    task: str
    robot: str = "Panda"
    seed: int = 0
    base_yaw_deg: float = 0.0
    horizon: int = 300
    control_freq: float = 20

    def make(self, camera: str | None = None, image_size: int = 84, **kwargs):
        from camvla_suite.envs import make_env

        return make_env(
            self.task,
            robot=self.robot,
            camera=camera,
            image_size=image_size,
            seed=self.seed,
            base_yaw_deg=self.base_yaw_deg,
            horizon=self.horizon,
            control_freq=self.control_freq,
            **kwargs,
        )

    def env_args(self, rs_env) -> dict[str, Any]:
        """robomimic's ``env_args``: name, type and the robosuite kwargs, plus our own spec."""
        robot = rs_env.robots[0]
        return {
            "env_name": self.task,
            "type": ROBOSUITE_ENV_TYPE,
            "env_kwargs": {
                "robots": [self.robot],
                "controller_configs": _jsonable(robot.composite_controller_config),
                "control_freq": self.control_freq,
                "horizon": self.horizon,
                "has_renderer": False,
                "has_offscreen_renderer": False,
                "use_camera_obs": False,
                "use_object_obs": True,
                "ignore_done": True,
                "hard_reset": False,
                "seed": self.seed,
            },
            "camvla": self.__dict__.copy(),
        }


@dataclass
class CollectReport:
    path: str
    demos_in_file: int
    demos_added: int
    episodes_tried: int
    successes: int
    mean_length: float
    failed_seeds: list[int] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        return self.successes / max(self.episodes_tried, 1)


# ---------------------------------------------------------------------------------------------- writing
@contextlib.contextmanager
def atomic_hdf5(path: str | os.PathLike, copy_existing: bool) -> Iterator[h5py.File]:
    """An ``h5py.File`` on a temporary sibling of ``path`` that replaces ``path`` only on success.

    With ``copy_existing`` the temporary file starts as a copy of ``path`` (append); otherwise empty.
    On any exception the temporary file is deleted and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make the dataset private to its writer
    try:
        if copy_existing and path.exists():
            shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a" if copy_existing else "w") as f:
            yield f
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def file_lock(path: str | os.PathLike, *, blocking: bool = True) -> Iterator[bool]:
    """Hold an exclusive lock on writing ``path`` between processes; yields whether it is held.

    The lock is an ``flock`` on a hidden sibling ``.<name>.lock``, which its holder deletes on
    release (a process that was waiting on the deleted file sees that and locks the new one); the
    kernel releases it if the process dies, so a killed writer never leaves ``path`` locked.
    ``blocking=False`` yields False at once when another holder has it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = path.with_name(f".{path.name}.lock")
    fh = _hold_lock(lock, blocking)
    if fh is None:
        yield False
        return
    try:
        yield True
    finally:
        os.unlink(lock)  # still held: a process waiting on this file will retry on a fresh one
        fh.close()


def _hold_lock(lock: Path, blocking: bool):
    """An open handle holding the flock of ``lock``; None when another holds it and not ``blocking``."""
    while True:
        fh = open(lock, "a")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            fh.close()
            return None
        with contextlib.suppress(FileNotFoundError):
            if os.stat(lock).st_ino == os.fstat(fh.fileno()).st_ino:
                return fh  # the file that is there, not one its last holder deleted meanwhile
        fh.close()


def write_demo(data: h5py.Group, name: str, episode: dict[str, Any]) -> None:
    """Write one whole demo group (called inside :func:`atomic_hdf5`)."""
    group = data.create_group(name)
    for key in ("states", "actions", "rewards", "dones", "model_body_pos", "model_body_quat"):
        group.create_dataset(key, data=episode[key], compression="gzip")
    obs = group.create_group("obs")
    for key, value in episode["obs"].items():
        obs.create_dataset(key, data=value, compression="gzip")
    group.attrs["num_samples"] = len(episode["actions"])
    group.attrs["model_file"] = episode["model_file"]
    group.attrs["seed"] = episode["seed"]
    group.attrs["success"] = episode["success"]


def write_masks(f: h5py.File, valid_fraction: float = 0.1) -> None:
    """(Re)write ``mask/train`` and ``mask/valid``: a fixed split by demo.

    Every ``round(1 / valid_fraction)``-th demo is a validation demo, so demos added later do not
    move old ones across the split; a file with fewer demos than that (but at least 2) keeps its
    last demo for validation.
    """
    names = sorted(demo_names(f), key=lambda n: int(n.split("_")[1]))
    step = max(int(round(1 / valid_fraction)), 2)
    valid = [n for i, n in enumerate(names) if i % step == step - 1]
    if not valid and len(names) >= 2:
        valid = names[-1:]
    train = [n for n in names if n not in valid]
    if "mask" in f:
        del f["mask"]
    mask = f.create_group("mask")
    mask.create_dataset("train", data=np.array(train, dtype="S"))
    mask.create_dataset("valid", data=np.array(valid, dtype="S"))


def demo_names(f: h5py.File) -> list[str]:
    return [n for n in f["data"].keys() if n.startswith("demo_")]


# ---------------------------------------------------------------------------------------------- reading
def open_demos(path: str | os.PathLike) -> h5py.File:
    """Open a demo file read-only, refusing foreign or corrupt files with a clear error."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no demo file at {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as error:
        raise DemoFileError(f"{path} is not a readable HDF5 file ({error})") from error
    try:
        check_demo_file(f, path)
    except BaseException:
        f.close()
        raise
    return f


def check_demo_file(f: h5py.File, path: Path | str) -> None:
    if "data" not in f or f["data"].attrs.get("camvla_format") != FORMAT:
        raise DemoFileError(f"{path} is not a camvla demo file (no data.attrs['camvla_format'] == {FORMAT!r})")
    for name in demo_names(f):
        group = f["data"][name]
        missing = [k for k in ("states", "actions", "rewards", "dones", "obs") if k not in group]
        if missing or group.attrs.get("num_samples") != len(group["actions"]):
            raise DemoFileError(f"{path}: demo {name} is corrupt (missing {missing} or wrong num_samples)")


def read_spec(f: h5py.File) -> EnvSpec:
    env_args = json.loads(f["data"].attrs["env_args"])
    return EnvSpec(**env_args["camvla"])


def expert_noise(f: h5py.File) -> float:
    """The std of the expert's action noise the file's demos were collected with (files from before
    it was recorded were all collected without noise)."""
    return float(f["data"].attrs.get("expert_noise", 0.0))


# ---------------------------------------------------------------------------------------------- collecting
def rollout(env, expert, seed: int, max_steps: int, extra_steps_after_success: int = 5) -> dict[str, Any]:
    """One expert episode, recording what a demo stores (no rendering needed)."""
    adapter = env.unwrapped
    obs, info = env.reset(seed=seed)
    expert.reset()
    model = adapter.sim.model
    record: dict[str, list] = {"states": [], "actions": [], "rewards": [], "dones": []}
    obs_keys: dict[str, list] = {}
    success_at = None
    for t in range(max_steps):
        record["states"].append(adapter.sim.get_state().flatten())
        for key, value in _obs_to_store(adapter, obs).items():
            obs_keys.setdefault(key, []).append(value)
        action = np.asarray(expert.act(obs), dtype=np.float64)
        obs, reward, terminated, truncated, info = env.step(action)
        record["actions"].append(action)
        record["rewards"].append(reward)
        if info["success"] and success_at is None:
            success_at = t
        done = success_at is not None and t >= success_at + extra_steps_after_success
        record["dones"].append(bool(done or terminated or truncated))
        if record["dones"][-1]:
            break
    episode = {key: np.asarray(value) for key, value in record.items()}
    episode["dones"] = episode["dones"].astype(np.int64)
    episode["obs"] = {key: np.asarray(value) for key, value in obs_keys.items()}
    episode["model_body_pos"] = np.array(model.body_pos)
    episode["model_body_quat"] = np.array(model.body_quat)
    episode["model_file"] = adapter.sim.model.get_xml()
    episode["seed"] = int(seed)
    episode["success"] = success_at is not None
    return episode


def _obs_to_store(adapter, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    rs_obs = adapter.rs_env._get_observations(force_update=True)
    out = {"proprio": np.asarray(obs["proprio"], dtype=np.float32)}
    for key in ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"):
        if key in rs_obs:
            out[key] = np.asarray(rs_obs[key], dtype=np.float64)
    if "object-state" in rs_obs:
        out["object"] = np.asarray(rs_obs["object-state"], dtype=np.float32)
    return out


def collect_demos(
    task: str,
    n_demos: int,
    path: str | os.PathLike,
    *,
    robot: str = "Panda",
    seed: int = 0,
    base_yaw_deg: float = 0.0,
    horizon: int | None = None,
    noise: float = 0.0,
    keep_failed: bool = False,
    resume: bool = False,
    commit_every: int = 10,
    max_episodes: int | None = None,
    progress: bool = True,
) -> CollectReport:
    """Roll out the task's scripted expert until the file holds ``n_demos`` demos.

    Args:
        task: a registered task (:data:`camvla_suite.tasks.TASKS`).
        n_demos: demos the file must hold at the end (with ``resume``, counting those already there).
        path: the HDF5 file.
        robot: robot name.
        seed: env seed (fixes the model, e.g. Lift's cube size); episode ``k`` resets with ``seed * 100003 + k``.
        base_yaw_deg: rotate the robot base (frames tests).
        horizon: max control steps per episode (the task's default from the expert when None).
        noise: expert action noise (std), for diversity.
        keep_failed: also keep failed episodes (by default only successes are kept).
        resume: append to an existing file (which must have been made with the same env spec).
        commit_every: demos per atomic commit (a crash loses at most this many new demos).
        max_episodes: give up after this many episodes (default ``3 * n_demos + 10``).
        progress: show a progress bar.

    Raises:
        ValueError: unknown task, bad sizes; DemoFileError: a foreign/corrupt/mismatched file to resume.
        FileExistsError: ``path`` exists and ``resume`` is False.
    """

    from camvla_suite.tasks import get_task

    registered = get_task(task)  # raises for an unknown task, naming the registered ones
    if int(n_demos) < 1:
        raise ValueError(f"n_demos must be >= 1, got {n_demos}")
    if int(commit_every) < 1:
        raise ValueError(f"commit_every must be >= 1, got {commit_every}")
    path = Path(path)
    spec = EnvSpec(task, robot, int(seed), float(base_yaw_deg), int(horizon or registered.horizon))
    with file_lock(path):  # another process collecting into this file finishes first
        return _collect(
            registered, spec, int(n_demos), path, noise, keep_failed, resume, commit_every, max_episodes, progress
        )


def _collect(
    registered,
    spec: EnvSpec,
    n_demos: int,
    path: Path,
    noise: float,
    keep_failed: bool,
    resume: bool,
    commit_every: int,
    max_episodes: int | None,
    progress: bool,
) -> CollectReport:
    """:func:`collect_demos` once its arguments are checked and the file is locked."""
    from camvla_suite.experts import make_expert

    task = spec.task
    start_episode, existing = 0, 0
    if path.exists():
        if not resume:
            raise FileExistsError(f"{path} exists; pass resume=True to append to it, or choose another path")
        with open_demos(path) as f:
            if read_spec(f) != spec:
                raise DemoFileError(f"{path} was collected with {read_spec(f)}, not {spec}; cannot resume")
            if expert_noise(f) != float(noise):
                raise DemoFileError(
                    f"{path} was collected with expert noise {expert_noise(f):g}, not {float(noise):g}: "
                    "its demos would mix two expert behaviours; collect into another file (data.path)"
                )
            existing = len(demo_names(f))
            start_episode = int(f["data"].attrs["next_episode"])
    env = spec.make(camera=None)
    rng = np.random.default_rng([spec.seed, start_episode, 0xE4])
    expert = make_expert(task, env, noise=noise, rng=rng)
    max_episodes = int(max_episodes or 3 * n_demos + 10)
    report = CollectReport(str(path), existing, 0, 0, 0, 0.0)
    lengths: list[int] = []
    pending: list[dict[str, Any]] = []
    episode_index = start_episode
    bar = progress_bar(n_demos, f"collect {task}", unit="demo", initial=existing, enabled=progress)

    def commit():
        copy = path.exists()
        with atomic_hdf5(path, copy_existing=copy) as f:
            data = f.require_group("data")
            if not copy:
                data.attrs["camvla_format"] = FORMAT
                data.attrs["env_args"] = json.dumps(spec.env_args(env.unwrapped.rs_env))
                data.attrs["instruction"] = registered.instruction
                data.attrs["expert_noise"] = float(noise)
                data.attrs["total"] = 0
            n = len(demo_names(f))
            for i, episode in enumerate(pending):
                write_demo(data, f"demo_{n + i}", episode)
                data.attrs["total"] = int(data.attrs["total"]) + len(episode["actions"])
            data.attrs["next_episode"] = episode_index
            write_masks(f)
        pending.clear()

    try:
        while existing + report.demos_added + len(pending) < n_demos and report.episodes_tried < max_episodes:
            episode_seed = spec.seed * 100003 + episode_index
            episode = rollout(env, expert, episode_seed, spec.horizon)
            episode_index += 1
            report.episodes_tried += 1
            report.successes += int(episode["success"])
            if not episode["success"]:
                report.failed_seeds.append(episode_seed)
            if episode["success"] or keep_failed:
                pending.append(episode)
                lengths.append(len(episode["actions"]))
                bar.update(1)
                if len(pending) >= commit_every:
                    report.demos_added += len(pending)
                    commit()
        if pending or not path.exists():
            report.demos_added += len(pending)
            commit()
    finally:
        bar.close()
        env.close()
    report.demos_in_file = existing + report.demos_added
    report.mean_length = float(np.mean(lengths)) if lengths else 0.0
    if report.demos_in_file < n_demos:
        log.warning("only %d of %d demos after %d episodes", report.demos_in_file, n_demos, report.episodes_tried)
    if report.episodes_tried:
        log.info(
            "%s: %d demos in file (+%d), expert success %.1f%% over %d episodes",
            path,
            report.demos_in_file,
            report.demos_added,
            100 * report.success_rate,
            report.episodes_tried,
        )
    else:  # the file already held them: no rollout, so no success rate to state
        log.info("%s: %d demos in file, none needed", path, report.demos_in_file)
    return report


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
