"""Training distribution and the four generalisation levels, as constructor arguments per task.

Mirrors VIMA-Bench's partition YAMLs (spec/vima-bench.md §3-§4): a level changes a task only through the shape
and texture sets it samples from. L1 repeats training's sets (new seeds only), L2 swaps the dragged and base
texture sets, L3 swaps in the unseen shapes and falls back to the code-default textures (ten of which never occur
in training), L4 holds out whole tasks and uses every code default."""

from __future__ import annotations

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X

PARTITIONS = ("train", "L1", "L2", "L3", "L4")
LONG_NAMES = {
    "placement_generalization": "L1",
    "combinatorial_generalization": "L2",
    "novel_object_generalization": "L3",
    "novel_task_generalization": "L4",
}

TRAIN_TASKS = (
    "visual_manipulation", "scene_understanding", "rotate", "rearrange", "rearrange_then_restore", "novel_adj",
    "novel_noun", "twist", "follow_order", "sweep_without_exceeding", "same_shape", "manipulate_old_neighbor",
    "pick_in_order_then_restore",
)  # fmt: skip
L4_TASKS = ("novel_adj_and_noun", "follow_motion", "sweep_without_touching", "same_texture")
LEVEL_TASKS = {
    "train": TRAIN_TASKS,
    "L1": TRAIN_TASKS,
    "L2": TRAIN_TASKS,
    "L3": tuple(t for t in TRAIN_TASKS if t != "sweep_without_exceeding"),
    "L4": L4_TASKS,
}


def resolve_partition(name: str) -> str:
    """Short level name for a short or long (VIMA) name; unknown names list the valid ones."""
    key = LONG_NAMES.get(name, name)
    key = {"l1": "L1", "l2": "L2", "l3": "L3", "l4": "L4"}.get(key, key)
    if key not in PARTITIONS:
        valid = ", ".join(list(PARTITIONS) + list(LONG_NAMES))
        raise ValueError(f"unknown partition {name!r}; valid partitions: {valid}")
    return key


def _put_sets(dragged_shapes, base_shapes, dragged_tex, base_tex) -> dict:
    return {"dragged_shapes": dragged_shapes, "base_shapes": base_shapes, "dragged_textures": dragged_tex, "base_textures": base_tex}


def _sweep_sets(dragged_tex, base_tex) -> dict:
    return {"swept_textures": dragged_tex, "distractor_textures": dragged_tex, "bounds_textures": base_tex, "constraint_textures": base_tex}


def _train_like(dragged_tex: tuple[str, ...], base_tex: tuple[str, ...]) -> dict[str, dict]:
    put = _put_sets(S.TRAIN_DRAGGED, S.TRAIN_BASE, dragged_tex, base_tex)
    return {
        "visual_manipulation": put,
        "rotate": {"dragged_shapes": S.TRAIN_ASYMMETRIC, "dragged_textures": dragged_tex},
        "rearrange": {"dragged_shapes": S.TRAIN_DRAGGED, "dragged_textures": dragged_tex},
        "sweep_without_exceeding": _sweep_sets(dragged_tex, base_tex),
    }


_SPECS: dict[str, dict[str, dict]] = {
    "train": _train_like(X.COLOR_SET_1, X.COLOR_SET_2),
    "L1": _train_like(X.COLOR_SET_1, X.COLOR_SET_2),
    "L2": _train_like(X.COLOR_SET_2, X.COLOR_SET_1),
    "L3": {
        "visual_manipulation": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": S.L3_BASE},
        "rotate": {"dragged_shapes": ("letter R",)},
        "rearrange": {"dragged_shapes": S.L3_DRAGGED},
    },
    "L4": {},
}


def task_kwargs(partition: str, task: str) -> dict:
    """Constructor arguments of `task` at `partition` ({} means the task's code defaults, as in VIMA's L4)."""
    return dict(_SPECS[resolve_partition(partition)].get(task, {}))
