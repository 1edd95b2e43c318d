"""camvla_suite: study and fix the viewpoint brittleness of visuomotor policies in robosuite.

Implements CamVLA ("From Fixed to Free Cameras"): camera-frame actions composed into the robot
base frame through a hand-eye rotation that is ground truth, noisy, or predicted by the policy.
Frames and conventions are stated once, in :mod:`camvla_suite.geometry`.

Importing this package sets ``MUJOCO_GL=egl`` unless already set (offscreen rendering).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first mujoco import

from camvla_suite.envs import SUPPORTED_ROBOTS, make_env, make_orbit  # noqa: E402
from camvla_suite.views import DriftingCamera, Orbit, View, ViewGrid, ViewSampler  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "SUPPORTED_ROBOTS",
    "DriftingCamera",
    "Orbit",
    "View",
    "ViewGrid",
    "ViewSampler",
    "make_env",
    "make_orbit",
]
