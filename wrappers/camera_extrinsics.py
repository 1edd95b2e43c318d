"""Randomise the observing camera's extrinsics per episode (and, optionally, during it).

Changes: where the observing camera is. On every ``reset`` a view is drawn (from a grid, a
continuous sampler or a fixed view) and the camera is moved in place before the first observation
is rendered; with ``drift`` the camera also moves smoothly every step (a hand-held camera), before
the step's observation is rendered. Spaces are unchanged. ``info`` gains ``view`` (the realised
view as a dict: azimuth, elevation, radius, roll, fovy, look-at offset, seen) and ``T_world_cam``;
``T_base_cam`` and ``intrinsics`` (from the adapter) describe the camera that took ``obs``. The
observation never contains the hand-eye.

Needs: an env whose ``unwrapped`` is a :class:`camvla_suite.adapter.RobosuiteAdapter`.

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

from camvla_suite.adapter import RobosuiteAdapter
from camvla_suite.envs import make_orbit
from camvla_suite.views import DriftingCamera, View, ViewGrid, ViewSampler


class RandomizeCameraExtrinsics(gym.Wrapper):
    """Move the observing camera to a random view on every reset (see the module docstring).

    Args:
        env: env whose ``unwrapped`` is a :class:`RobosuiteAdapter`.
        views: a :class:`ViewGrid` or sequence of views (one drawn uniformly per episode), a
            :class:`ViewSampler` (continuous), or a single :class:`View` (fixed).
        pivot: orbit pivot, ``"workspace"`` (default), ``"base"`` or a world point; see
            :func:`camvla_suite.envs.make_orbit`.
        drift: a :class:`DriftingCamera` to move the camera during the episode, or None.
        camera: the camera to move (default: the observing camera).

    Raises:
        TypeError: ``env`` does not sit on a RobosuiteAdapter, or ``views`` has the wrong type.
        ValueError: an empty view list, a bad pivot, or a camera that cannot move.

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
        super().__init__(env)
        if not isinstance(env.unwrapped, RobosuiteAdapter):
            raise TypeError(
                f"RandomizeCameraExtrinsics needs a RobosuiteAdapter underneath, got {type(env.unwrapped).__name__}"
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
        self.camera = camera or env.unwrapped.camera
        if self.camera is None:
            raise ValueError("RandomizeCameraExtrinsics needs a camera to move; the env was made with camera=None")
        self.orbit = make_orbit(env, self.camera, pivot)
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
        self.env.unwrapped.set_camera_pose(T_world_cam, fovy_deg=fovy, camera=self.camera)
        self._view = view

    def _annotate(self, info: dict[str, Any]) -> dict[str, Any]:
        adapter = self.env.unwrapped
        info = dict(info)
        info["view"] = self._view.to_dict()
        info["T_world_cam"] = adapter.T_world_cam(self.camera)
        if self.camera != adapter.camera:  # the adapter's hand-eye describes its observing camera
            info[f"T_base_cam_{self.camera}"] = adapter.T_base_cam(self.camera)
        return info
