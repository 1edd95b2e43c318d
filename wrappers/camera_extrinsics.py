"""Randomise the observing camera's extrinsics per episode (and, optionally, during it).

Changes: where the observing camera is. On every ``reset`` a view is drawn (from a grid, a
continuous sampler or a fixed view) and the camera is moved in place before the first observation
is rendered; with ``drift`` the camera also moves smoothly every step (a hand-held camera), before
the step's observation is rendered. Spaces are unchanged. ``info`` gains ``view`` (the realised
view as a dict: azimuth, elevation, radius, roll, fovy, look-at offset, seen) and ``T_world_cam``;
``T_base_cam`` and ``intrinsics`` (from the adapter) describe the camera that took ``obs``. The
observation never contains the hand-eye.

Works around :func:`camvla_suite.make_env` (whose adapter reports ``T_base_cam``), robosuite's own
``GymWrapper`` and a raw robosuite env (adapted with ``GymWrapper``, logged). For a stock env the
camera to move is an argument (default: its first camera), the move is re-applied inside robosuite's
reset before the first observation is rendered (:meth:`camvla_suite.adapter.CameraRig.keep_across_resets`),
and ``info`` gains ``T_base_cam`` of that camera, read from the live simulation exactly as the
adapter reads it (:class:`wrappers.stock_env.LiveFrames`).

Example:
    >>> import camvla_suite
    >>> from wrappers import RandomizeCameraExtrinsics
    >>> env = camvla_suite.make_env("Lift", image_size=64)
    >>> env = RandomizeCameraExtrinsics(env, views=camvla_suite.ViewGrid.train(interval_deg=45))
    >>> obs, info = env.reset(seed=0)
    >>> info["view"]["azimuth_deg"] in (-90.0, -45.0, 0.0, 45.0, 90.0)
    True
    >>> obs, info = env.reset(options={"view": camvla_suite.View(azimuth_deg=30.0)})
    >>> info["view"]["azimuth_deg"], info["view"]["seen"]
    (30.0, None)
    >>> env.close()
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from camvla_suite.adapter import CameraRig, RobosuiteAdapter, camera_pose
from camvla_suite.envs import make_orbit, orbit_around
from camvla_suite.views import DriftingCamera, View, ViewGrid, ViewSampler
from wrappers.stock_env import LiveFrames, as_gymnasium, find_robosuite_env


class RandomizeCameraExtrinsics(gym.Wrapper):
    """Move the observing camera to a random view on every reset (see the module docstring).

    Args:
        env: our env (a :class:`RobosuiteAdapter` underneath), robosuite's ``GymWrapper``, or a raw
            robosuite env.
        views: a :class:`ViewGrid` or sequence of views (one drawn uniformly per episode), a
            :class:`ViewSampler` (continuous), or a single :class:`View` (fixed).
        pivot: orbit pivot, ``"workspace"`` (default), ``"base"`` or a world point; see
            :func:`camvla_suite.envs.make_orbit`.
        drift: a :class:`DriftingCamera` to move the camera during the episode, or None.
        camera: the camera to move (default: our env's observing camera; a stock env's first camera).

    Raises:
        TypeError: ``env`` is neither our env nor a robosuite env (or wraps none), or ``views`` has
            the wrong type.
        ValueError: an empty view list, a bad pivot, an unknown camera or one that cannot move; a
            stock env whose arm is not a single delta OSC_POSE in the base or world frame.

    ``reset(options={"view": View(...)})`` or ``options={"view_index": i}`` picks the episode's view
    (evaluation over a grid does this).
    """

    def __init__(
        self,
        env: gym.Env,
        views: ViewGrid | Sequence[View] | ViewSampler | View,
        pivot: str | Sequence[float] = "workspace",
        drift: DriftingCamera | None = None,
        camera: str | None = None,
    ):
        env = as_gymnasium(env)
        super().__init__(env)
        adapter = env.unwrapped if isinstance(env.unwrapped, RobosuiteAdapter) else None
        rs_env = None if adapter is not None else find_robosuite_env(env)
        if adapter is None and rs_env is None:
            raise TypeError(
                "RandomizeCameraExtrinsics needs our env (make_env), robosuite's GymWrapper or a robosuite env, "
                f"got {type(env.unwrapped).__name__}"
            )
        if isinstance(views, View):
            views = ViewGrid([views], name="fixed")
        elif isinstance(views, Sequence) and not isinstance(views, ViewGrid):
            views = ViewGrid(list(views))
        if not isinstance(views, (ViewGrid, ViewSampler)):
            raise TypeError(
                f"views must be a ViewGrid, a sequence of View, a ViewSampler or a View, got {type(views).__name__}"
            )
        if drift is not None and not isinstance(drift, DriftingCamera):
            raise TypeError(f"drift must be a DriftingCamera or None, got {type(drift).__name__}")
        self.views = views
        self.drift = drift
        #: The live hand-eye of a stock robosuite env (None for ours: its adapter reports it).
        self.frames = LiveFrames(rs_env, camera) if rs_env is not None else None
        if adapter is not None:
            self.camera = camera or adapter.camera
            if self.camera is None:
                raise ValueError("RandomizeCameraExtrinsics needs a camera to move; the env was made with camera=None")
            self.rig = adapter.rig
            self.orbit = make_orbit(env, self.camera, pivot)
        else:
            self.camera = self.frames.camera
            self.rig = CameraRig(rs_env)
            self.rig.keep_across_resets()  # robosuite's reset renders the first observation itself
            self.orbit = orbit_around(rs_env, *self.rig.canonical_pose(self.camera), pivot)
        self._rs_env = rs_env if adapter is None else adapter.rs_env
        self._rng = np.random.default_rng()
        self._track = None
        self._view: View | None = None
        self._t = 0

    @property
    def view(self) -> View | None:
        """The view the current observation was taken from."""
        return self._view

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            # Own stream, derived from the seed but independent of the task's (robosuite's) one.
            self._rng = np.random.default_rng([seed, 0xCA3])
        options = dict(options or {})
        view = self._choose(options.pop("view", None), options.pop("view_index", None))
        view = self.orbit.resolve(view)
        self._track = self.drift.track(self._rng, view, self.orbit) if self.drift is not None else None
        self._t = 0
        self._move(view)
        obs, info = self.env.reset(seed=seed, options=options or None)
        return obs, self._annotate(info)

    def step(self, action):
        if self._track is not None:
            # The camera moves before the step so the step's observation shows the new pose.
            self._move(self._track.view_at(self._t + 1))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        return obs, reward, terminated, truncated, self._annotate(info)

    def _choose(self, view: View | None, index: int | None) -> View:
        if view is not None and index is not None:
            raise ValueError("give options['view'] or options['view_index'], not both")
        if view is not None:
            if not isinstance(view, View):
                raise TypeError(f"options['view'] must be a View, got {type(view).__name__}")
            return view
        if isinstance(self.views, ViewSampler):
            if index is not None:
                raise ValueError("options['view_index'] needs a view grid, not a continuous ViewSampler")
            return self.views.sample(self._rng, self.orbit)
        if index is None:
            index = int(self._rng.integers(len(self.views)))
        if not 0 <= int(index) < len(self.views):
            raise ValueError(f"options['view_index'] = {index} is outside the grid of {len(self.views)} views")
        return self.views[int(index)]

    def _move(self, view: View):
        T_world_cam, fovy = self.orbit.camera_pose(view)
        self.rig.set_pose(self.camera, T_world_cam, fovy_deg=fovy)
        self._view = view

    def _annotate(self, info: dict[str, Any]) -> dict[str, Any]:
        info = dict(info)
        info["view"] = self._view.to_dict()
        info["T_world_cam"] = camera_pose(self._rs_env.sim, self.camera)
        if self.frames is not None:  # a stock env reports no hand-eye: the moved camera's, from the live state
            info["T_base_cam"] = self.frames.T_base_cam()
        elif self.camera != self.env.unwrapped.camera:  # the adapter's hand-eye describes its observing camera
            info[f"T_base_cam_{self.camera}"] = self.env.unwrapped.T_base_cam(self.camera)
        return info
