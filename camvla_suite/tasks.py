"""The task registry: everything the project knows about a task, in one place.

A :class:`Task` is a robosuite task name with its scripted expert, the language instruction the
demos carry, the episode horizon (20 Hz control steps, room for the expert's retries), a note on
where robosuite places its objects and the std of the action noise its demos are collected with.
The demo collector, the experts, the env configs of the experiments (``env=<task>``, registered
from here), the evaluation's default instruction, PPO and the reports all read it. Adding a task is
one :func:`register` call (an expert class with its ``task`` name, and a :class:`Task`).

Example:
    >>> from camvla_suite.tasks import TASKS, get_task
    >>> list(TASKS)
    ['Lift', 'Stack', 'PickPlaceCan', 'Door', 'NutAssemblySquare']
    >>> get_task("Lift").instruction, get_task("Lift").horizon
    ('lift the red cube', 150)
    >>> get_task("Reach")
    Traceback (most recent call last):
    ...
    ValueError: unknown task 'Reach'; registered tasks: ['Door', 'Lift', 'NutAssemblySquare', 'PickPlaceCan', 'Stack']
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from camvla_suite.experts.base import ScriptedExpert
from camvla_suite.experts.door import DoorExpert
from camvla_suite.experts.tabletop import LiftExpert, NutAssemblySquareExpert, PickPlaceCanExpert, StackExpert

__all__ = ["TASKS", "Task", "get_task", "register"]


@dataclass(frozen=True)
class Task:
    """One task (see the module docstring).

    Raises:
        ValueError: an empty instruction, a horizon < 1, or an expert written for another task.
    """

    name: str  # the robosuite environment name
    expert: type[ScriptedExpert]  # its scripted expert (privileged state, base-frame actions)
    instruction: str  # the language instruction of its demos (robosuite's colours)
    horizon: int  # episode length in 20 Hz control steps
    placements: str  # where robosuite places the objects at reset (what a policy must generalise over)
    # std of the Gaussian noise added to the expert's actions in its demos (executed and recorded;
    # the closed-loop expert corrects it), so that the demos show the way back from small errors.
    # 0 = noiseless demos, which a long task's BC policy drifts off (docs/competence.md, PickPlaceCan)
    demo_noise: float = 0.0

    def __post_init__(self):
        if getattr(self.expert, "task", None) != self.name:
            raise ValueError(f"Task {self.name!r}: expert {self.expert.__name__} is for {self.expert.task!r}")
        if not self.instruction.strip():
            raise ValueError(f"Task {self.name!r}: the instruction is empty")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"Task {self.name!r}: horizon must be an integer >= 1, got {self.horizon!r}")
        noise = self.demo_noise
        if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not (math.isfinite(noise) and noise >= 0):
            raise ValueError(f"Task {self.name!r}: demo_noise must be a finite std >= 0, got {noise!r}")


#: Every registered task, by robosuite name, in the order of the paper's Table 1.
TASKS: dict[str, Task] = {}


def register(task: Task) -> Task:
    """Add a task (or replace one of the same name); returns it."""
    if not isinstance(task, Task):
        raise TypeError(f"register() takes a Task, got {type(task).__name__}")
    TASKS[task.name] = task
    return task


def get_task(name: str) -> Task:
    """The registered task ``name``.

    Raises:
        ValueError: an unknown name (the registered ones are listed).
    """
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; registered tasks: {sorted(TASKS)}")
    return TASKS[name]


for _task in (
    Task("Lift", LiftExpert, "lift the red cube", 150, "one cube, uniform in +-3 cm about the table centre"),
    Task(
        "Stack",
        StackExpert,
        "stack the red cube on the green cube",
        250,
        "two cubes, each uniform in +-8 cm about the table centre, not overlapping",
    ),
    # noiseless demos hold the hand within 2 deg while carrying; the state policy's hand turned 11+ deg
    # and it set the can down short: 54% -> 100% on 39 training-view rollouts with 0.1
    Task(
        "PickPlaceCan",
        PickPlaceCanExpert,
        "put the can in its bin",
        300,
        "the can anywhere in the first bin",
        demo_noise=0.1,
    ),
    Task("Door", DoorExpert, "open the door", 200, "the door frame within 2 cm and 14 deg of its nominal pose"),
    Task(
        "NutAssemblySquare",
        NutAssemblySquareExpert,
        "fit the square nut onto the square peg",
        400,
        "the nut in a 0.5 x 11.5 cm strip beside the pegs, any yaw",
    ),
):
    register(_task)
