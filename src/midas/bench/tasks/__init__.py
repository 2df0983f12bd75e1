"""Task registry under VIMA's names, their old aliases, and the paper's T-numbers."""

from __future__ import annotations

from midas.bench.tasks.base import Scene, Task
from midas.bench.tasks.follow_motion import FollowMotion
from midas.bench.tasks.follow_order import FollowOrder
from midas.bench.tasks.manipulate_old_neighbor import ManipulateOldNeighbor
from midas.bench.tasks.move_then_rotate import MoveThenRotate
from midas.bench.tasks.move_then_stack import MoveThenStack
from midas.bench.tasks.novel_adj import NovelAdj
from midas.bench.tasks.novel_adj_and_noun import NovelAdjAndNoun
from midas.bench.tasks.novel_noun import NovelNoun
from midas.bench.tasks.pick_in_order_then_restore import PickInOrderThenRestore
from midas.bench.tasks.rearrange import Rearrange
from midas.bench.tasks.rearrange_then_restore import RearrangeThenRestore
from midas.bench.tasks.rotate import Rotate
from midas.bench.tasks.rotate_then_move import RotateThenMove
from midas.bench.tasks.same_shape import SameShape
from midas.bench.tasks.same_texture import SameTexture
from midas.bench.tasks.scene_understanding import SceneUnderstanding
from midas.bench.tasks.stack_then_move import StackThenMove
from midas.bench.tasks.sweep import SweepWithoutExceeding
from midas.bench.tasks.sweep_without_touching import SweepWithoutTouching
from midas.bench.tasks.twist import Twist
from midas.bench.tasks.visual_manipulation import VisualManipulation
from midas.contract import TASK_NUMBERS

TASKS: dict[str, type[Task]] = {
    cls.name: cls
    for cls in (
        VisualManipulation,
        Rotate,
        Rearrange,
        SweepWithoutExceeding,
        SceneUnderstanding,
        RearrangeThenRestore,
        NovelAdj,
        NovelNoun,
        NovelAdjAndNoun,
        SameTexture,
        SameShape,
        ManipulateOldNeighbor,
        PickInOrderThenRestore,
        Twist,
        FollowMotion,
        FollowOrder,
        SweepWithoutTouching,
        MoveThenRotate,
        RotateThenMove,
        MoveThenStack,
        StackThenMove,
    )  # fmt: skip
}

if set(TASKS) != set(TASK_NUMBERS):  # the registry and the contract name the same 21 tasks, or nothing runs
    raise ImportError(
        f"task classes and midas.contract.TASK_NUMBERS disagree: {sorted(set(TASKS) ^ set(TASK_NUMBERS))}"
    )


def resolve_task(name: str) -> str:
    """Canonical task name for a VIMA name, an old alias, a `group/name` key or a T-number ("T3", "3")."""
    key = name.strip().split("/")[-1]
    if key.upper().startswith("T") and key[1:].isdigit():
        key = key[1:]
    if key.isdigit():
        by_number = {n: t for t, n in TASK_NUMBERS.items()}
        key = by_number.get(int(key), key)
    for cls in TASKS.values():
        if key in cls.aliases:
            key = cls.name
    if key not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS)}")
    return key


def make_task(name: str, **kwargs) -> Task:
    return TASKS[resolve_task(name)](**kwargs)


__all__ = ["TASKS", "TASK_NUMBERS", "Scene", "Task", "make_task", "resolve_task"]
