"""Render any set of views of saved demos by replaying their states: one physics run, many cameras.

For each view, every demo's saved states are restored (``set_state`` + ``forward``) and the moved
camera renders them. The live env renders its observation from exactly that state (the adapter
calls ``forward`` before rendering), so a replayed image equals, pixel for pixel, the image the
live env showed at that step from the same camera (``tests/test_data.py`` checks it).

Each view goes to its own file beside the demo file, so a dataset gains views later without
touching what exists (and without re-running physics); each file is written atomically, by one
process at a time: processes rendering the same views (two campaign runners starting on one task)
split them, each skipping the views another is rendering and waiting for those at the end::

    <demos>.views/<view key>.hdf5    attrs: camvla_format, view (JSON), image_size, demos_fingerprint
      intrinsics (3, 3)
      demo_<i>/images (T, H, W, 3) uint8 (chunked per frame, gzip)   T_base_cam (T, 4, 4)

A drifting (hand-held) camera is rendered the same way from a per-step pose track; its key starts
with ``drift``.

Example:
    >>> from camvla_suite.data.render import render_views
    >>> render_views("data/Lift_Panda.hdf5", "train15")  # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import h5py
import numpy as np

from camvla_suite import geometry
from camvla_suite.data.demos import atomic_hdf5, demo_names, file_lock, open_demos, read_spec
from camvla_suite.logs import progress as progress_bar
from camvla_suite.views import DriftingCamera, View, ViewGrid

log = logging.getLogger(__name__)

VIEWS_FORMAT = "camvla_views/1"


def views_dir(demo_path: str | os.PathLike) -> Path:
    demo_path = Path(demo_path)
    return demo_path.with_name(demo_path.stem + ".views")


def view_key(
    view: View,
    image_size: tuple[int, int],
    drift: DriftingCamera | None = None,
    drift_seed: int = 0,
    render_quality: str = "fast",
) -> str:
    """File-name key of a resolved view (all fields set) at an image size and render quality."""
    key = (
        f"az{view.azimuth_deg:+07.2f}_el{view.elevation_deg:05.2f}_r{view.radius:.3f}"
        f"_roll{view.roll_deg:+06.2f}_fov{view.fovy_deg:05.2f}"
    )
    if any(view.look_at_offset):
        key += "_at" + "_".join(f"{x:+.3f}" for x in view.look_at_offset)
    key += f"_{image_size[0]}x{image_size[1]}"
    if render_quality != "fast":
        key += f"_{render_quality}"
    if drift is not None:
        digest = hashlib.sha1(json.dumps(asdict(drift), sort_keys=True).encode()).hexdigest()[:8]
        key = f"drift{digest}s{drift_seed}_{key}"
    return key


def demos_fingerprint(f: h5py.File) -> str:
    """Names and lengths of the demos: a views file is only valid for the demo file it came from."""
    items = [(n, int(f["data"][n].attrs["num_samples"])) for n in sorted(demo_names(f))]
    return hashlib.sha1(json.dumps(items).encode()).hexdigest()


def restore(adapter, state: np.ndarray, body_pos: np.ndarray | None = None, body_quat: np.ndarray | None = None):
    """Put the simulator in a saved state (and the per-episode model edits), then forward."""
    sim = adapter.sim
    if body_pos is not None:
        sim.model.body_pos[:] = body_pos
        sim.model.body_quat[:] = body_quat
    sim.set_state_from_flattened(state)
    sim.forward()


def render_demo(adapter, demo: h5py.Group, camera_poses: Sequence[tuple[np.ndarray, float]]):
    """Images (T, H, W, 3) uint8 and T_base_cam (T, 4, 4) of one demo, one camera pose per step."""
    states = demo["states"][()]
    body_pos = demo["model_body_pos"][()] if "model_body_pos" in demo else None
    body_quat = demo["model_body_quat"][()] if "model_body_quat" in demo else None
    images = np.empty((len(states), *adapter.image_size, 3), dtype=np.uint8)
    T_base_cam = np.empty((len(states), 4, 4))
    for t, state in enumerate(states):
        if t < len(camera_poses):  # a fixed view moves the camera once; a drift track every step
            T_world_cam, fovy = camera_poses[t]
            adapter.set_camera_pose(T_world_cam, fovy_deg=fovy)
        restore(adapter, state, body_pos if t == 0 else None, body_quat if t == 0 else None)
        images[t] = adapter.render_camera(adapter.camera)
        T_base_cam[t] = adapter.T_base_cam()
    return images, T_base_cam


def render_views(
    demo_path: str | os.PathLike,
    views: str | ViewGrid | Sequence[View] | View,
    *,
    image_size: int = 84,
    pivot: str | Sequence[float] = "workspace",
    drift: DriftingCamera | None = None,
    drift_seed: int = 0,
    render_quality: str = "fast",
    overwrite: bool = False,
    progress: bool = True,
    workers: int = 0,
    paths_only: bool = False,
) -> list[Path]:
    """Render views of every demo in a demo file; returns the view files (existing ones are kept).

    Args:
        demo_path: a demo file from :func:`camvla_suite.data.demos.collect_demos`.
        views: a grid name (``"train15"``, ``"test"``, ...), a grid, views, or one view.
        image_size: square image side in pixels.
        pivot: orbit pivot (see :func:`camvla_suite.envs.make_orbit`).
        drift: render a drifting camera around each view instead of a fixed one.
        drift_seed: seed of the drift tracks (demo ``i`` uses ``[drift_seed, i]``).
        render_quality: ``"fast"`` or ``"full"``.
        overwrite: re-render views whose file exists.
        progress: show a progress bar.
        workers: processes rendering views side by side (each its own env and files); 0 = one per
            CPU core, capped by the number of views to render; 1 = in this process.
        paths_only: return the views' files, rendering none (a file may not exist yet).

    Raises:
        DemoFileError: not a demo file. ValueError: a bad view spec.
    """

    if isinstance(views, str):
        views = ViewGrid.named(views)
    elif isinstance(views, View):
        views = [views]
    if int(workers) < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    out_dir = views_dir(demo_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = (int(image_size), int(image_size))
    options = {"size": size, "pivot": pivot, "drift": drift, "drift_seed": drift_seed, "render_quality": render_quality}
    written: list[Path] = []
    todo: list[tuple[View, Path]] = []
    with _Renderer(demo_path, **options) as renderer:  # resolving a view needs the env's orbit
        fingerprint, frames = renderer.fingerprint, int(renderer.file["data"].attrs["total"])
        for view in views:
            resolved = renderer.orbit.resolve(view)
            path = out_dir / f"{view_key(resolved, size, drift, drift_seed, render_quality)}.hdf5"
            written.append(path)
            if paths_only:
                continue
            if path.exists() and not overwrite:
                check_views_file(path, fingerprint)
                continue
            todo.append((resolved, path))
        bar = progress_bar(frames * len(todo), f"render {Path(demo_path).name}", unit="img", enabled=progress)

        def render(tasks: list[tuple[View, Path]], wait: bool) -> list[tuple[View, Path]]:
            """Render the tasks not claimed by another process (all, with ``wait``); returns the rest."""
            n_workers = min(int(workers) or (os.cpu_count() or 1), len(tasks))
            if n_workers <= 1:
                claims = [renderer.render_claimed(*task, bar.update, wait, overwrite) for task in tasks]
            else:
                claims = _render_in_workers(demo_path, options, tasks, n_workers, bar.update, wait, overwrite)
            return [task for task, frames in zip(tasks, claims, strict=True) if frames is None]

        busy = render(todo, wait=False)
        if busy:
            log.info("%d of %d views are being rendered by another process: waiting for them", len(busy), len(todo))
            render(busy, wait=True)
        bar.close()
    log.info("%d view files for %s in %s (%d rendered now)", len(written), demo_path, out_dir, len(todo))
    return written


def _render_in_workers(
    demo_path, options: dict, todo: list[tuple[View, Path]], n_workers: int, progress, wait: bool, overwrite: bool
) -> list[int | None]:
    """:meth:`_Renderer.render_claimed` of each view in ``n_workers`` processes, one file per task
    (the next goes to the first free worker), each worker with its own env; ``progress(frames)`` as
    demos finish, polled here. Returns each task's frames (None: claimed by another process)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no forked GL contexts
    frames = ctx.Value("q", 0)  # frames rendered by all workers, counted as each demo finishes
    tasks = [(v.to_dict(), str(p), wait, overwrite) for v, p in todo]
    with ctx.Pool(n_workers, initializer=_start_worker, initargs=(str(demo_path), options, frames)) as pool:
        result, shown = pool.map_async(_render_task, tasks, chunksize=1), 0
        while not result.ready():
            result.wait(1.0)
            done = frames.value
            progress(done - shown)
            shown = done
        claims = result.get()  # re-raises a worker's error
        progress(frames.value - shown)
    return claims


_WORKER: dict = {}


def _start_worker(demo_path: str, options: dict, frames) -> None:
    """Pool initializer: one renderer per worker process. An error is kept and raised by the first
    task (raised here, it would make the pool restart the worker forever)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER.clear()
    _WORKER["frames"] = frames
    try:
        _WORKER["renderer"] = _Renderer(demo_path, **options)  # lives as long as the worker
    except Exception as exc:  # noqa: BLE001 - re-raised in _render_task
        _WORKER["error"] = exc


def _render_task(task: tuple[dict, str, bool, bool]) -> int | None:
    """Worker: render one view file unless another process has claimed it (None)."""
    if "error" in _WORKER:
        raise RuntimeError(f"render worker failed to start: {_WORKER['error']!r}") from _WORKER["error"]
    view, path, wait, overwrite = task
    counter = _WORKER["frames"]

    def count(n: int) -> None:
        with counter.get_lock():
            counter.value += n

    return _WORKER["renderer"].render_claimed(View(**view), Path(path), count, wait, overwrite)


class _Renderer:
    """One env replaying a demo file's states from any view (a context manager: closes the env)."""

    def __init__(self, demo_path, size, pivot, drift, drift_seed, render_quality):
        from camvla_suite.envs import make_orbit

        self.demo_path, self.size, self.pivot = demo_path, size, pivot
        self.drift, self.drift_seed, self.render_quality = drift, drift_seed, render_quality
        self.file = open_demos(demo_path)
        self.names = sorted(demo_names(self.file), key=lambda n: int(n.split("_")[1]))
        self.fingerprint = demos_fingerprint(self.file)
        self.env = read_spec(self.file).make(camera="agentview", image_size=size[0], render_quality=render_quality)
        # robosuite applies its visual settings (e.g. hides the gripper's sites) on reset, not on
        # construction: reset once so replayed frames look exactly like live ones.
        self.env.reset(seed=0)
        self.adapter = self.env.unwrapped
        self.orbit = make_orbit(self.env, pivot=pivot)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.env.close()
        self.file.close()

    def render_claimed(self, resolved: View, path: Path, progress, wait: bool, overwrite: bool) -> int | None:
        """Render ``path`` holding its lock; None if another process holds it (and not ``wait``).

        A file that another process finished while this one waited is checked and counted as done.
        """
        with file_lock(path, blocking=wait) as held:
            if not held:
                return None
            if path.exists() and not overwrite:
                check_views_file(path, self.fingerprint)
                progress(int(self.file["data"].attrs["total"]))
                return 0
            return self.render_file(resolved, path, progress)

    def render_file(self, resolved: View, path: Path, progress=None) -> int:
        """Render every demo from ``resolved`` into ``path`` (atomically); returns the frames."""
        drift, pivot, frames = self.drift, self.pivot, 0
        with atomic_hdf5(path, copy_existing=False) as out:
            out.attrs["camvla_format"] = VIEWS_FORMAT
            out.attrs["view"] = json.dumps(resolved.to_dict())
            out.attrs["drift"] = json.dumps(asdict(drift)) if drift is not None else ""
            out.attrs["image_size"] = self.size
            out.attrs["render_quality"] = self.render_quality
            out.attrs["demos_fingerprint"] = self.fingerprint
            out.attrs["pivot"] = json.dumps(pivot if isinstance(pivot, str) else list(map(float, pivot)))
            # drift moves the camera, never its field of view: one K per file
            K = geometry.intrinsics_from_fovy(resolved.fovy_deg, self.size[1], self.size[0])
            out.create_dataset("intrinsics", data=K)
            for i, name in enumerate(self.names):
                demo = self.file["data"][name]
                n = int(demo.attrs["num_samples"])
                if drift is None:
                    poses = [self.orbit.camera_pose(resolved)]
                else:
                    track = drift.track(np.random.default_rng([self.drift_seed, i]), resolved, self.orbit)
                    poses = [self.orbit.camera_pose(track.view_at(t)) for t in range(n)]
                images, T_base_cam = render_demo(self.adapter, demo, poses)
                group = out.create_group(name)
                group.create_dataset(
                    "images", data=images, chunks=(1, *images.shape[1:]), compression="gzip", compression_opts=4
                )
                group.create_dataset("T_base_cam", data=T_base_cam)
                frames += n
                if progress is not None:
                    progress(n)
        return frames


def check_views_file(path: str | os.PathLike, fingerprint: str) -> dict:
    """The view (as a dict) of a views file, or ValueError if it is foreign or for other demos."""
    with h5py.File(path, "r") as f:
        if f.attrs.get("camvla_format") != VIEWS_FORMAT:
            raise ValueError(f"{path} is not a camvla views file")
        if f.attrs.get("demos_fingerprint") != fingerprint:
            raise ValueError(f"{path} was rendered for other demos (the demo file changed); re-render it")
        return json.loads(f.attrs["view"])
