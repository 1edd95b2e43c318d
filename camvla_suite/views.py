"""Camera views: orbit poses about a vertical axis through a pivot, always looking at the pivot.

A :class:`View` is azimuth, elevation, radius, roll and fovy. Fields left ``None`` take the value
of the task's canonical camera (e.g. ``agentview``). An :class:`Orbit` turns a view into a
camera pose for one env: it is built from the canonical camera and a pivot; ``View()`` is the
canonical camera's position, aimed at the pivot. The default pivot is the workspace centre (10 cm
above the table top's centre), so every azimuth keeps the objects in frame; with the pivot where the
canonical camera's optical axis meets the table (``pivot="optical_axis"``), ``View()``
reproduces the canonical camera exactly; the paper's pivot, the robot base, is ``pivot="base"``
(see :func:`camvla_suite.envs.make_orbit`).

Conventions: world z is up; azimuth is measured counter-clockwise seen from above, relative to the
canonical camera's azimuth about the pivot; elevation is the angle of the camera above the
pivot's horizontal plane; roll rotates the camera about its optical axis (see
:func:`camvla_suite.geometry.look_at`); angles in degrees, lengths in metres. Poses are
``T_world_cam`` in OpenCV axes.

The paper's protocol: train on azimuths -90..90 every 15 deg (30 and 45 for the density
ablation), test on the 5-deg grid, where "seen" means a training azimuth.

Example:
    >>> from camvla_suite.views import ViewGrid
    >>> grid = ViewGrid.test(train_interval_deg=15)
    >>> len(grid), sum(v.seen for v in grid)
    (37, 13)
    >>> [v.azimuth_deg for v in ViewGrid.train(interval_deg=45)]
    [-90.0, -45.0, 0.0, 45.0, 90.0]
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from camvla_suite import geometry

#: Training intervals of the paper's density ablation.
TRAIN_INTERVALS_DEG = (15, 30, 45)


@dataclass(frozen=True)
class View:
    """One camera view. ``None`` fields mean "as the canonical camera".

    Attributes:
        azimuth_deg: rotation about the vertical axis through the pivot, relative to the canonical camera.
        elevation_deg: angle above the pivot's horizontal plane.
        radius: distance from the pivot (m).
        roll_deg: extra rotation about the optical axis.
        fovy_deg: vertical field of view.
        look_at_offset: offset of the looked-at point from the pivot, world frame (m).
        seen: whether the azimuth is in the training grid (None: not on a grid).
        radius_scale: multiplies the radius (the canonical one when ``radius`` is None).
    """

    azimuth_deg: float = 0.0
    elevation_deg: float | None = None
    radius: float | None = None
    roll_deg: float = 0.0
    fovy_deg: float | None = None
    look_at_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seen: bool | None = None
    radius_scale: float = 1.0

    def __post_init__(self):
        for name in ("azimuth_deg", "elevation_deg", "radius", "roll_deg", "fovy_deg"):
            value = getattr(self, name)
            if value is not None and not np.isfinite(value):
                raise ValueError(f"View.{name} must be finite, got {value}")
        if self.elevation_deg is not None and not -90.0 < self.elevation_deg < 90.0:
            raise ValueError(f"View.elevation_deg must be in (-90, 90), got {self.elevation_deg}")
        if self.radius is not None and self.radius <= 0:
            raise ValueError(f"View.radius must be > 0, got {self.radius}")
        if not (np.isfinite(self.radius_scale) and self.radius_scale > 0):
            raise ValueError(f"View.radius_scale must be a finite number > 0, got {self.radius_scale}")
        if self.fovy_deg is not None and not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"View.fovy_deg must be in (0, 180), got {self.fovy_deg}")
        offset = tuple(float(x) for x in self.look_at_offset)
        if len(offset) != 3 or not np.all(np.isfinite(offset)):
            raise ValueError(f"View.look_at_offset must be 3 finite numbers, got {self.look_at_offset}")
        object.__setattr__(self, "look_at_offset", offset)

    def replace(self, **changes) -> View:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Orbit:
    """The orbit of one env's camera: turns :class:`View` into ``T_world_cam``.

    Attributes:
        pivot: (3,) world point the orbit turns about and the camera looks at.
        azimuth0_deg: world azimuth (about +z, from +x) of the canonical camera around the pivot.
        elevation_deg, radius, fovy_deg: the canonical camera's values.
        roll0_deg: the canonical camera's roll relative to a level look-at camera.
    """

    pivot: tuple[float, float, float]
    azimuth0_deg: float
    elevation_deg: float
    radius: float
    fovy_deg: float
    roll0_deg: float = 0.0

    @classmethod
    def from_camera(
        cls,
        T_world_cam: np.ndarray,
        fovy_deg: float,
        pivot: np.ndarray | None = None,
        surface_height: float | None = None,
    ) -> Orbit:
        """Orbit through a canonical camera pose.

        Args:
            T_world_cam: canonical camera pose (OpenCV axes).
            fovy_deg: its field of view.
            pivot: the pivot; when None, the point where the optical axis meets the horizontal
                plane ``z = surface_height`` (so the canonical camera looks straight at the pivot).
            surface_height: height of the work surface, needed when ``pivot`` is None.

        Raises:
            ValueError: the optical axis never reaches the surface, or the camera sits on the pivot axis.
        """
        eye = np.asarray(T_world_cam[:3, 3], dtype=np.float64)
        forward = np.asarray(T_world_cam[:3, 2], dtype=np.float64)
        if pivot is None:
            if surface_height is None:
                raise ValueError("give either a pivot or the surface height to intersect the optical axis with")
            if forward[2] > -1e-3:
                raise ValueError(f"the canonical camera does not look down (forward = {forward}); give a pivot")
            pivot = eye + forward * (surface_height - eye[2]) / forward[2]
        pivot = np.asarray(pivot, dtype=np.float64)
        offset = eye - pivot
        horizontal = float(np.hypot(offset[0], offset[1]))
        if horizontal < 1e-6:
            raise ValueError("the canonical camera is on the vertical axis through the pivot; azimuth is undefined")
        radius = float(np.linalg.norm(offset))
        elevation = float(np.degrees(np.arctan2(offset[2], horizontal)))
        azimuth0 = float(np.degrees(np.arctan2(offset[1], offset[0])))
        level = geometry.look_at(eye, pivot)
        # Residual rotation about the optical axis: 0 for a level canonical camera looking at the pivot.
        R_level_cam = level.T @ np.asarray(T_world_cam[:3, :3])
        roll0 = float(np.degrees(np.arctan2(R_level_cam[1, 0], R_level_cam[0, 0])))
        return cls(tuple(pivot.tolist()), azimuth0, elevation, radius, float(fovy_deg), roll0)

    def resolve(self, view: View) -> View:
        """The view with every ``None`` replaced by the canonical value (and ``radius_scale`` applied)."""
        return view.replace(
            elevation_deg=self.elevation_deg if view.elevation_deg is None else view.elevation_deg,
            radius=(self.radius if view.radius is None else view.radius) * view.radius_scale,
            radius_scale=1.0,
            fovy_deg=self.fovy_deg if view.fovy_deg is None else view.fovy_deg,
        )

    def camera_pose(self, view: View) -> tuple[np.ndarray, float]:
        """``(T_world_cam (4, 4), fovy_deg)`` of a view."""
        view = self.resolve(view)
        azimuth = np.radians(self.azimuth0_deg + view.azimuth_deg)
        elevation = np.radians(view.elevation_deg)
        pivot = np.asarray(self.pivot)
        direction = np.array(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        )
        eye = pivot + view.radius * direction
        target = pivot + np.asarray(view.look_at_offset)
        R_world_cam = geometry.look_at(eye, target, roll_deg=self.roll0_deg + view.roll_deg)
        return geometry.make_pose(R_world_cam, eye), float(view.fovy_deg)


class ViewGrid(Sequence):
    """An ordered, named set of views (the paper's training and test grids).

    Args:
        views: the views.
        name: a short name used in reports and file names, e.g. ``"train15"``.
    """

    def __init__(self, views: Sequence[View], name: str = "custom"):
        self.views = tuple(views)
        if not self.views:
            raise ValueError("a ViewGrid needs at least one view")
        if not all(isinstance(v, View) for v in self.views):
            raise TypeError("ViewGrid takes View objects")
        self.name = name

    @classmethod
    def train(cls, interval_deg: int = 15, span_deg: float = 90.0) -> ViewGrid:
        """Training azimuths ``-span..span`` every ``interval_deg`` (15, 30 or 45 in the paper)."""
        azimuths = _azimuths(interval_deg, span_deg)
        return cls([View(azimuth_deg=a, seen=True) for a in azimuths], name=f"train{int(interval_deg)}")

    @classmethod
    def test(cls, train_interval_deg: int = 15, step_deg: float = 5.0, span_deg: float = 90.0) -> ViewGrid:
        """The test grid ``-span..span`` every ``step_deg``, each view marked seen/unseen."""
        seen = set(_azimuths(train_interval_deg, span_deg))
        views = [View(azimuth_deg=a, seen=a in seen) for a in _azimuths(step_deg, span_deg)]
        return cls(views, name=f"test{_fmt(step_deg)}_vs_train{int(train_interval_deg)}")

    @classmethod
    def named(cls, name: str) -> ViewGrid:
        """A grid by name: ``train15/30/45``, ``test`` (5-deg vs train15), ``test_vs_trainN``, ``canonical``.

        Off the training orbit: a suffix ``_el<deg>`` moves every view of the grid to that elevation,
        ``_r<scale>`` scales its distance from the pivot (``train15_el25``, ``test_vs_train15_r0.8``:
        80% of the canonical radius); the seen marks keep meaning "a training azimuth".
        """
        match = _GRID_NAME.fullmatch(name) if isinstance(name, str) else None
        if match is None:
            raise ValueError(
                f"unknown view grid {name!r}; use train15/train30/train45, test, test_vs_trainN or canonical, "
                f"optionally with _el<deg> and/or _r<radius scale> (e.g. train15_el25, train15_r0.8)"
            )
        base, elevation, radius = match.group("base", "el", "r")
        if base == "canonical":
            grid = cls([View(seen=True)], name="canonical")
        elif base == "test":
            grid = cls.test()
        elif base.startswith("test_vs_train"):
            grid = cls.test(train_interval_deg=int(base[13:]))
        else:
            grid = cls.train(int(base[5:]))
        if elevation is None and radius is None:
            return grid
        changes = {}
        if elevation is not None:
            changes["elevation_deg"] = float(elevation)
        if radius is not None:
            changes["radius_scale"] = float(radius)
        return cls([v.replace(**changes) for v in grid], name=name)

    def __getitem__(self, index):
        return self.views[index]

    def __len__(self) -> int:
        return len(self.views)

    def __iter__(self) -> Iterator[View]:
        return iter(self.views)

    def __repr__(self) -> str:
        return f"ViewGrid({self.name!r}, {len(self)} views)"

    @property
    def seen(self) -> list[View]:
        return [v for v in self.views if v.seen]

    @property
    def unseen(self) -> list[View]:
        return [v for v in self.views if v.seen is False]


_GRID_NAME = re.compile(
    r"(?P<base>canonical|test|test_vs_train\d+|train\d+)(?:_el(?P<el>-?\d+(?:\.\d+)?))?(?:_r(?P<r>\d+(?:\.\d+)?))?"
)


def _azimuths(step_deg: float, span_deg: float) -> list[float]:
    if step_deg <= 0 or span_deg < 0 or not np.isclose(span_deg / step_deg, round(span_deg / step_deg)):
        raise ValueError(f"the interval {step_deg} deg must be > 0 and divide the span {span_deg} deg")
    n = int(round(span_deg / step_deg))
    return [float(k * step_deg) for k in range(-n, n + 1)]


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


@dataclass(frozen=True)
class ViewSampler:
    """Continuous random views: uniform azimuth plus jitter of elevation, radius, roll, look-at and fovy.

    Jitters are half-widths of uniform ranges around the canonical values; zero disables one.
    ``train_interval_deg`` marks sampled views as seen when they land on that grid (they almost never do).
    """

    azimuth_range_deg: tuple[float, float] = (-90.0, 90.0)
    elevation_jitter_deg: float = 0.0
    radius_jitter: float = 0.0
    roll_jitter_deg: float = 0.0
    look_at_jitter: float = 0.0
    fovy_jitter_deg: float = 0.0

    def __post_init__(self):
        low, high = self.azimuth_range_deg
        if not low <= high:
            raise ValueError(f"azimuth_range_deg must be (low, high) with low <= high, got {self.azimuth_range_deg}")
        for f in dataclasses.fields(self)[1:]:
            if not getattr(self, f.name) >= 0:
                raise ValueError(f"ViewSampler.{f.name} must be >= 0, got {getattr(self, f.name)}")

    def sample(self, rng: np.random.Generator, orbit: Orbit) -> View:
        def jitter(half_width: float) -> float:
            return float(rng.uniform(-half_width, half_width)) if half_width > 0 else 0.0

        return View(
            azimuth_deg=float(rng.uniform(*self.azimuth_range_deg)),
            elevation_deg=float(np.clip(orbit.elevation_deg + jitter(self.elevation_jitter_deg), -89.0, 89.0)),
            radius=max(orbit.radius + jitter(self.radius_jitter), 1e-3),
            roll_deg=jitter(self.roll_jitter_deg),
            fovy_deg=float(np.clip(orbit.fovy_deg + jitter(self.fovy_jitter_deg), 1.0, 179.0)),
            look_at_offset=tuple(jitter(self.look_at_jitter) for _ in range(3)),
        )


@dataclass(frozen=True)
class DriftingCamera:
    """A hand-held camera: the view drifts smoothly during the episode.

    Each view parameter follows a sum of sinusoids with random frequencies (periods between
    ``period_steps`` bounds) and phases, starting at zero offset so the first observation shows
    the episode's base view. Offsets never exceed ``2 * amplitude``; the per-step change is bounded
    by ``2 * pi * amplitude / min period``.

    Attributes:
        azimuth_deg, elevation_deg, radius, roll_deg: drift amplitudes.
        period_steps: (shortest, longest) period in control steps.
    """

    azimuth_deg: float = 10.0
    elevation_deg: float = 3.0
    radius: float = 0.03
    roll_deg: float = 2.0
    period_steps: tuple[float, float] = (80.0, 300.0)
    n_components: int = 3

    def __post_init__(self):
        shortest, longest = self.period_steps
        if not 0 < shortest <= longest:
            raise ValueError(
                f"period_steps must be (shortest, longest) with 0 < shortest <= longest, got {self.period_steps}"
            )
        if self.n_components < 1:
            raise ValueError(f"n_components must be >= 1, got {self.n_components}")
        for name in ("azimuth_deg", "elevation_deg", "radius", "roll_deg"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"DriftingCamera.{name} must be >= 0, got {getattr(self, name)}")

    def track(self, rng: np.random.Generator, base: View, orbit: Orbit) -> CameraTrack:
        """A random smooth track around ``base`` (resolved against ``orbit``)."""
        shortest, longest = self.period_steps
        shape = (4, self.n_components)
        frequencies = 1.0 / rng.uniform(shortest, longest, size=shape)
        phases = rng.uniform(0.0, 2.0 * np.pi, size=shape)
        amplitudes = np.array([self.azimuth_deg, self.elevation_deg, self.radius, self.roll_deg])
        return CameraTrack(orbit.resolve(base), amplitudes, frequencies, phases)


@dataclass(frozen=True)
class CameraTrack:
    """One episode's drifting-camera track; :meth:`view_at` gives the view at a control step."""

    base: View
    amplitudes: np.ndarray  # (4,) azimuth, elevation, radius, roll
    frequencies: np.ndarray  # (4, K) cycles per step
    phases: np.ndarray  # (4, K)

    def offsets(self, step: int) -> np.ndarray:
        angle = 2.0 * np.pi * self.frequencies * step + self.phases
        return self.amplitudes * (np.sin(angle) - np.sin(self.phases)).mean(axis=1)

    def view_at(self, step: int) -> View:
        d_az, d_el, d_r, d_roll = self.offsets(step)
        base = self.base
        return base.replace(
            azimuth_deg=base.azimuth_deg + d_az,
            elevation_deg=float(np.clip(base.elevation_deg + d_el, -89.0, 89.0)),
            radius=max(base.radius + d_r, 1e-3),
            roll_deg=base.roll_deg + d_roll,
            seen=None,
        )
