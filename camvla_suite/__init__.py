"""camvla_suite: study and fix the viewpoint brittleness of visuomotor policies in robosuite.

Implements CamVLA ("From Fixed to Free Cameras"): camera-frame actions composed into the robot
base frame through a hand-eye rotation that is ground truth, noisy, or predicted by the policy.
Frames and conventions are stated once, in :mod:`camvla_suite.geometry`.

Importing this package sets two process-wide defaults, unless already set: ``MUJOCO_GL=egl``
(offscreen rendering) and ``OMP_WAIT_POLICY=PASSIVE`` (torch's OpenMP threads sleep rather than spin
while they wait; read when torch loads, so import this package, or :mod:`policies`, first).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first mujoco import
# Must precede the first torch import. With the default (spin, then sleep) a torch thread whose
# partner is descheduled spins at every parallel region: beside another job on 2 cores a 2-thread
# training step ran 2.4x slower (image policy, 30 vs 74 samples/s) and the state policy's 55x (258 vs
# 5 ms); alone the passive policy costs < 1% (138 vs 137 samples/s). docs/measurements.md.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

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
