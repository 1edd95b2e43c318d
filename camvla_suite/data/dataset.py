"""Training samples from demos and their rendered views (a torch ``Dataset``).

One sample is one (view, demo, step):

=================  ==================  =======================================================
key                shape, dtype        meaning
=================  ==================  =======================================================
image              (3, H, W) uint8     the view's image at step t (CHW; augmentation is the policy's)
proprio            (P,) float32        eef position, axis-angle, gripper: base or camera frame
action             (H, 7) float32      actions t .. t+H-1: base frame, or camera frame ``R_k^T a_k``
action_is_pad      (H,) bool           True past the episode end (the last action is repeated there)
tau, omega         (3,) float32        hand-eye label: translation and axis-angle of ``T_base_cam``
T_base_cam         (4, 4) float32      the full hand-eye at step t
instruction        str                 the task's language instruction
view_id            int                 index of the view file in :attr:`DemoDataset.view_files`
azimuth_deg        float               the view's azimuth
object             (d,) float32        the task's object state (``object_state=True`` only)
=================  ==================  =======================================================

``images=False`` (the privileged state policy) needs no rendered view: one sample per (demo, step)
without ``image``, hand-eye or view keys, and with ``object``.

Camera-frame labels are computed here, never stored: ``a_c = [R^T dp, R^T dr, g]`` with the
rotation of the step the action is executed at (what :class:`wrappers.CameraCentricAction` uses).
Splits are by demo (the file's ``mask/train`` / ``mask/valid``). ``in_memory=True`` loads every
image up front (small datasets); ``in_memory=False`` reads images lazily per sample, opening files
once per worker process, so memory stays flat for large ones. Low-dimensional arrays are always
in memory.

Example:
    >>> from camvla_suite.data.dataset import DemoDataset
    >>> ds = DemoDataset("data/Lift_Panda.hdf5", chunk=10, action_frame="camera")  # doctest: +SKIP
    >>> ds[0]["action"].shape  # doctest: +SKIP
    torch.Size([10, 7])
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from camvla_suite import geometry
from camvla_suite.data.demos import demo_names, open_demos
from camvla_suite.data.render import check_views_file, demos_fingerprint, views_dir

FRAMES = ("base", "camera")
SPLITS = ("train", "valid", "all")


def camera_frame_proprio(proprio_base: np.ndarray, T_base_cam: np.ndarray) -> np.ndarray:
    """(N, 6+n) base-frame proprio -> camera frame, with per-row hand-eyes (N, 4, 4)."""
    R = T_base_cam[:, :3, :3]
    R_T = np.swapaxes(R, -1, -2)
    p_cam = np.einsum("nij,nj->ni", R_T, proprio_base[:, :3] - T_base_cam[:, :3, 3])
    R_cam_eef = R_T @ geometry.axis_angle_to_matrix(proprio_base[:, 3:6])
    return np.concatenate([p_cam, geometry.matrix_to_axis_angle(R_cam_eef), proprio_base[:, 6:]], axis=1)


class DemoDataset(Dataset):
    """Samples of a demo file and its rendered views (see the module docstring).

    Args:
        demo_path: demo file (:mod:`camvla_suite.data.demos`).
        views: view files to use: None for every file in ``<demos>.views/`` rendered for these
            demos (drift files included only with ``drift=True``), or a list of paths.
        chunk: action chunk length H.
        action_frame: ``"base"`` or ``"camera"``.
        state_frame: ``"base"`` or ``"camera"`` (the calibrated-state variants).
        split: ``"train"``, ``"valid"`` or ``"all"`` (by demo).
        in_memory: load all images now (True) or read them per sample (False).
        azimuths: keep only views with these azimuths (degrees, to 1e-6).
        drift: with ``views=None``, use the drifting-camera files instead of the fixed ones.
        object_state: add ``object``, the demos' privileged object state.
        images: False: no views at all (see the module docstring); implies ``object_state``.

    Raises:
        FileNotFoundError / DemoFileError: missing or foreign files. ValueError: bad options, no views,
        a views file rendered for other demos, or views of different image sizes.
    """

    def __init__(
        self,
        demo_path: str | os.PathLike,
        views: Sequence[str | os.PathLike] | None = None,
        *,
        chunk: int = 10,
        action_frame: str = "base",
        state_frame: str = "base",
        split: str = "train",
        in_memory: bool = True,
        azimuths: Sequence[float] | None = None,
        drift: bool = False,
        object_state: bool = False,
        images: bool = True,
    ):
        if action_frame not in FRAMES:
            raise ValueError(f"action_frame must be one of {FRAMES}, got {action_frame!r}")
        if state_frame not in FRAMES:
            raise ValueError(f"state_frame must be one of {FRAMES}, got {state_frame!r}")
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if int(chunk) < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.demo_path = Path(demo_path)
        self.chunk = int(chunk)
        self.action_frame, self.state_frame, self.split = action_frame, state_frame, split
        self.in_memory = bool(in_memory)
        with open_demos(self.demo_path) as f:
            self.instruction = str(f["data"].attrs["instruction"])
            self.task = json.loads(f["data"].attrs["env_args"])["env_name"]
            fingerprint = demos_fingerprint(f)
            names = sorted(demo_names(f), key=lambda n: int(n.split("_")[1]))
            if split != "all":
                chosen = {n.decode() for n in f["mask"][split][()]}
                names = [n for n in names if n in chosen]
            if not names:
                raise ValueError(f"{self.demo_path} has no demos in split {split!r}")
            self.demos = names
            # Every per-step array is stored flat (all demos end to end); the per-demo dicts are
            # views into it, and batches are gathered from it in one indexing operation.
            lengths = [int(f["data"][n].attrs["num_samples"]) for n in names]
            self._offset = dict(zip(names, np.cumsum([0, *lengths[:-1]]).tolist(), strict=True))
            self._length = dict(zip(names, lengths, strict=True))
            self._flat_actions = np.concatenate([f["data"][n]["actions"][()] for n in names]).astype(np.float64)
            self._flat_proprio = np.concatenate([f["data"][n]["obs"]["proprio"][()] for n in names]).astype(np.float64)
            self._actions = self._per_demo(self._flat_actions)
            self._proprio = self._per_demo(self._flat_proprio)
            self.object_state = bool(object_state) or not images
            self._object = {}
            if self.object_state:
                if "object" not in f["data"][names[0]]["obs"]:
                    raise ValueError(f"{self.demo_path} stores no obs/object: the state policy needs the object state")
                self._flat_object = np.concatenate([f["data"][n]["obs"]["object"][()] for n in names]).astype(
                    np.float32
                )
                self._object = self._per_demo(self._flat_object)
        self.images = bool(images)
        if not self.images:
            if action_frame != "base" or state_frame != "base":
                raise ValueError(
                    f"images=False has no camera: it needs action_frame='base' and state_frame='base', got "
                    f"{action_frame!r} and {state_frame!r}"
                )
            self.view_files, self.views, self._images, self.image_size = [], [], None, None
            self._index = [(None, n, t) for n in names for t in range(len(self._actions[n]))]
            self._handles = {}
            return
        self.view_files = self._find_views(views, fingerprint, azimuths, drift)
        self.views: list[dict[str, Any]] = []
        sizes = set()
        for path in self.view_files:
            with h5py.File(path, "r") as vf:
                self.views.append(json.loads(vf.attrs["view"]))
                sizes.add(tuple(int(s) for s in vf.attrs["image_size"]))
        if len(sizes) > 1:
            raise ValueError(f"view files have different image sizes {sorted(sizes)}; pass views of one size")
        self.image_size = sizes.pop()
        total = len(self._flat_actions)
        self._flat_T = np.empty((len(self.view_files), total, 4, 4))
        self._flat_images = (
            np.empty((len(self.view_files), total, *self.image_size, 3), np.uint8) if self.in_memory else None
        )
        for v, path in enumerate(self.view_files):
            with h5py.File(path, "r") as vf:
                for n in names:
                    rows = slice(self._offset[n], self._offset[n] + self._length[n])
                    self._flat_T[v, rows] = vf[n]["T_base_cam"][()]
                    if self._flat_images is not None:
                        vf[n]["images"].read_direct(self._flat_images[v], dest_sel=np.s_[rows])
        self._T_base_cam = [self._per_demo(self._flat_T[v]) for v in range(len(self.view_files))]
        self._images = None
        if self._flat_images is not None:
            self._images = [self._per_demo(self._flat_images[v]) for v in range(len(self.view_files))]
        self._index = [
            (v, n, t) for v in range(len(self.view_files)) for n in names for t in range(len(self._actions[n]))
        ]
        self._handles: dict[int, dict[int, h5py.File]] = {}

    def _find_views(self, views, fingerprint: str, azimuths, drift: bool) -> list[Path]:
        if views is None:
            folder = views_dir(self.demo_path)
            candidates = sorted(folder.glob("*.hdf5")) if folder.is_dir() else []
            candidates = [p for p in candidates if p.name.startswith("drift") == drift]
        else:
            candidates = [Path(p) for p in views]
        chosen = []  # (azimuth, path): view ids follow the azimuth
        for path in candidates:
            azimuth = check_views_file(path, fingerprint)["azimuth_deg"]
            if azimuths is None or any(abs(azimuth - a) < 1e-6 for a in azimuths):
                chosen.append((azimuth, path))
        if not chosen:
            raise ValueError(
                f"no rendered views for {self.demo_path} (looked in {views_dir(self.demo_path)}); "
                "run experiments/render_views.py first"
            )
        return [path for _, path in sorted(chosen)]

    def _per_demo(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """Per-demo views (no copies) of a flat per-step array."""
        return {n: flat[self._offset[n] : self._offset[n] + self._length[n]] for n in self.demos}

    @property
    def object_dim(self) -> int:
        """Width of ``object`` (0 without ``object_state``)."""
        return int(self._object[self.demos[0]].shape[-1]) if self.object_state else 0

    def __len__(self) -> int:
        return len(self._index)

    def _image(self, v: int, name: str, t: int) -> np.ndarray:
        if self._images is not None:
            return self._images[v][name][t]
        handles = self._handles.setdefault(os.getpid(), {})  # h5py handles must not cross a fork
        if v not in handles:
            handles[v] = h5py.File(self.view_files[v], "r")
        return handles[v][name]["images"][t]

    def sample(self, index: int) -> dict[str, Any]:
        """The sample as numpy arrays (``__getitem__`` converts to torch)."""
        v, name, t = self._index[index]
        if not self.images:
            return self._state_sample(name, t)
        actions = self._actions[name]
        T_all = self._T_base_cam[v][name]
        steps = np.arange(t, t + self.chunk)
        is_pad = steps >= len(actions)
        steps = np.minimum(steps, len(actions) - 1)
        action = actions[steps]
        if self.action_frame == "camera":
            action = geometry.base_to_camera_action(T_all[steps, :3, :3], action)
        proprio = self._proprio[name][t : t + 1]
        if self.state_frame == "camera":
            proprio = camera_frame_proprio(proprio, T_all[t : t + 1])
        T_base_cam = T_all[t]
        return {
            "image": np.ascontiguousarray(self._image(v, name, t).transpose(2, 0, 1)),
            "proprio": proprio[0].astype(np.float32),
            "action": action.astype(np.float32),
            "action_is_pad": is_pad,
            "tau": T_base_cam[:3, 3].astype(np.float32),
            "omega": geometry.matrix_to_axis_angle(T_base_cam[:3, :3]).astype(np.float32),
            "T_base_cam": T_base_cam.astype(np.float32),
            "instruction": self.instruction,
            "view_id": v,
            "azimuth_deg": float(self.views[v]["azimuth_deg"]),
            **({"object": self._object[name][t]} if self.object_state else {}),
        }

    def _state_sample(self, name: str, t: int) -> dict[str, Any]:
        """A sample without image or view: base-frame proprio, object state and the action chunk."""
        actions = self._actions[name]
        steps = np.arange(t, t + self.chunk)
        return {
            "proprio": self._proprio[name][t].astype(np.float32),
            "object": self._object[name][t],
            "action": actions[np.minimum(steps, len(actions) - 1)].astype(np.float32),
            "action_is_pad": steps >= len(actions),
            "instruction": self.instruction,
        }

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.sample(index)
        return {k: torch.from_numpy(x) if isinstance(x, np.ndarray) else x for k, x in sample.items()}

    def __getitems__(self, indices: Sequence[int]) -> dict[str, Any] | list[dict[str, Any]]:
        """A whole batch at once (torch's ``DataLoader`` calls this with a batch's indices): with the
        images in memory, one gather per array instead of a Python loop over samples, already
        collated (:func:`collate` passes it through); otherwise the samples, one by one."""
        if self.images and self._flat_images is None:
            return [self[int(i)] for i in indices]
        return self.batch(indices)

    def batch(self, indices: Sequence[int]) -> dict[str, Any]:
        """The collated batch of ``indices``: equal to ``default_collate([self[i] for i in indices])``
        (tested), computed with vectorised gathers (images must be in memory)."""
        if self.images and self._flat_images is None:
            raise ValueError("DemoDataset.batch needs the images in memory (in_memory=True)")
        if not hasattr(self, "_flat_index"):
            flat = [(v or 0, self._offset[n] + t, self._offset[n] + self._length[n]) for v, n, t in self._index]
            self._flat_index = np.asarray(flat, dtype=np.int64).reshape(-1, 3)
        rows = self._flat_index[np.asarray(indices, dtype=np.int64)]
        v, frame, end = rows[:, 0], rows[:, 1], rows[:, 2]
        steps = frame[:, None] + np.arange(self.chunk)
        is_pad = steps >= end[:, None]
        steps = np.minimum(steps, end[:, None] - 1)
        action = self._flat_actions[steps]
        proprio = self._flat_proprio[frame]
        out: dict[str, Any] = {}
        if self.images:
            T = self._flat_T[v, frame]
            if self.action_frame == "camera":
                action = geometry.base_to_camera_action(self._flat_T[v[:, None], steps][..., :3, :3], action)
            if self.state_frame == "camera":
                proprio = camera_frame_proprio(proprio, T)
            out["image"] = torch.from_numpy(np.ascontiguousarray(self._flat_images[v, frame].transpose(0, 3, 1, 2)))
        out["proprio"] = torch.from_numpy(proprio.astype(np.float32))
        out["action"] = torch.from_numpy(action.astype(np.float32))
        out["action_is_pad"] = torch.from_numpy(is_pad)
        if self.images:
            out["tau"] = torch.from_numpy(T[:, :3, 3].astype(np.float32))
            out["omega"] = torch.from_numpy(geometry.matrix_to_axis_angle(T[:, :3, :3]).astype(np.float32))
            out["T_base_cam"] = torch.from_numpy(T.astype(np.float32))
        out["instruction"] = [self.instruction] * len(rows)
        if self.images:
            out["view_id"] = torch.from_numpy(v.copy())
            out["azimuth_deg"] = torch.tensor([float(self.views[i]["azimuth_deg"]) for i in v], dtype=torch.float64)
        if self.object_state:
            out["object"] = torch.from_numpy(self._flat_object[frame])
        return out

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_handles"] = {}  # open files stay with the process that opened them
        return state


def collate(batch: Any) -> Any:
    """``default_collate``, passing through a batch that :meth:`DemoDataset.__getitems__` collated."""
    if isinstance(batch, dict):
        return batch
    return torch.utils.data.default_collate(batch)
