"""Training distribution and the four generalisation levels, as constructor arguments per task.

Mirrors VIMA-Bench's partition YAMLs (spec/vima-bench.md §3-§4): a level changes a task only through the shape
and texture sets it samples from. L1 repeats training's sets (new seeds only), L2 swaps the dragged and base
texture sets, L3 swaps in the unseen shapes and falls back to the code-default textures (ten of which never occur
in training), L4 holds out whole tasks and uses every code default."""

from __future__ import annotations

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.tasks.novel_adj import without_block
from midas.bench.tasks.same_texture import shorter_block_for_block
from midas.contract import LEVEL_LONG_NAMES, LEVEL_TASKS, TRAIN_TASKS

PARTITIONS = ("train", "L1", "L2", "L3", "L4")
LONG_NAMES = {long: level for level, long in LEVEL_LONG_NAMES.items()}
# Suites outside VIMA's levels (midas-paper.tex Sec. 5, Appendix D). Both run on L4's code defaults, since every
# task in them is held out from training: "icl" is the paper's in-context L4 (T9, T10, T11), trained on
# ICL_TRAIN_TASKS; "new" holds the paper's four new one-shot imitation tasks (T18-T21).
SUITES = {
    "new": ("move_then_rotate", "rotate_then_move", "move_then_stack", "stack_then_move"),
    "icl": ("twist", "follow_motion", "follow_order"),
}
SUITE_PARTITION = {"new": "L4", "icl": "L4"}
ICL_TRAIN_TASKS = tuple(t for t in TRAIN_TASKS if t not in ("twist", "follow_order"))


def resolve_partition(name: str) -> str:
    """Short level name for a short or long (VIMA) name; unknown names list the valid ones."""
    key = LONG_NAMES.get(name, name)
    key = {"l1": "L1", "l2": "L2", "l3": "L3", "l4": "L4"}.get(key, key)
    if key not in PARTITIONS:
        valid = ", ".join(list(PARTITIONS) + list(LONG_NAMES))
        raise ValueError(f"unknown partition {name!r}; valid partitions: {valid}")
    return key


def resolve_suite(name: str) -> tuple[str, tuple[str, ...]]:
    """(partition, tasks) for a level or a suite name: "L2" -> ("L2", its 13 tasks), "new" -> ("L4", T18-T21).

    Suites are not partitions (they change which tasks run, not a task's constructor arguments), so
    `resolve_partition` keeps rejecting them."""
    if name in SUITES:
        return SUITE_PARTITION[name], SUITES[name]
    level = resolve_partition(name)
    return level, LEVEL_TASKS[level]


def _put_sets(dragged_shapes, base_shapes, dragged_tex, base_tex) -> dict:
    return {
        "dragged_shapes": dragged_shapes,
        "base_shapes": base_shapes,
        "dragged_textures": dragged_tex,
        "base_textures": base_tex,
    }


def _sweep_sets(dragged_tex, base_tex) -> dict:
    return {
        "swept_textures": dragged_tex,
        "distractor_textures": dragged_tex,
        "bounds_textures": base_tex,
        "constraint_textures": base_tex,
    }


def _train_like(dragged_tex: tuple[str, ...], base_tex: tuple[str, ...]) -> dict[str, dict]:
    put = _put_sets(S.TRAIN_DRAGGED, S.TRAIN_BASE, dragged_tex, base_tex)
    return {
        "visual_manipulation": put,
        "rotate": {"dragged_shapes": S.TRAIN_ASYMMETRIC, "dragged_textures": dragged_tex},
        "rearrange": {"dragged_shapes": S.TRAIN_DRAGGED, "dragged_textures": dragged_tex},
        "sweep_without_exceeding": _sweep_sets(dragged_tex, base_tex),
    }


def _suite_a(dragged_tex: tuple[str, ...], base_tex: tuple[str, ...], t6_tex: tuple[str, ...]) -> dict[str, dict]:
    """T2, T5, T6, T7, T15, T16, T17 at train/L1/L2; T6 has its own dragged set (colours with dark versions)."""
    put = _put_sets(S.TRAIN_DRAGGED, S.TRAIN_BASE, dragged_tex, base_tex)
    no_block = _put_sets(without_block(S.TRAIN_DRAGGED), S.TRAIN_BASE, dragged_tex, base_tex)
    return {
        "scene_understanding": put,
        "rearrange_then_restore": {"dragged_shapes": S.TRAIN_DRAGGED, "dragged_textures": dragged_tex},
        "novel_adj": _put_sets(without_block(S.TRAIN_DRAGGED), S.TRAIN_BASE, t6_tex, base_tex),
        "novel_noun": put,
        "same_shape": _put_sets(shorter_block_for_block(S.TRAIN_DRAGGED), S.TRAIN_BASE, dragged_tex, base_tex),
        "manipulate_old_neighbor": put,
        "pick_in_order_then_restore": no_block,
    }


_L3_SUITE_A: dict[str, dict] = {
    "scene_understanding": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": S.L3_BASE},
    "rearrange_then_restore": {"dragged_shapes": S.L3_DRAGGED},
    "novel_adj": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": S.L3_BASE},
    "novel_noun": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": S.L3_BASE},
    "same_shape": {"dragged_shapes": ("shorter block",) + S.L3_DRAGGED, "base_shapes": S.L3_BASE},
    "manipulate_old_neighbor": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": S.L3_BASE},
    "pick_in_order_then_restore": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": ("pallet",)},
}


def _suite_b(dragged_tex: tuple[str, ...]) -> dict[str, dict]:
    """T9 (asymmetric shapes, as T3) and T11 (its shape set feeds the distractor) at train/L1/L2."""
    return {
        "twist": {"dragged_shapes": S.TRAIN_ASYMMETRIC, "dragged_textures": dragged_tex},
        "follow_order": {"dragged_shapes": S.TRAIN_DRAGGED, "dragged_textures": dragged_tex},
    }


_L3_SUITE_B: dict[str, dict] = {
    "twist": {"dragged_shapes": ("letter R",)},
    "follow_order": {"dragged_shapes": S.L3_DRAGGED},
}

_SPECS: dict[str, dict[str, dict]] = {
    "train": {
        **_train_like(X.COLOR_SET_1, X.COLOR_SET_2),
        **_suite_a(X.COLOR_SET_1, X.COLOR_SET_2, X.T6_TRAIN),
        **_suite_b(X.COLOR_SET_1),
    },
    "L1": {
        **_train_like(X.COLOR_SET_1, X.COLOR_SET_2),
        **_suite_a(X.COLOR_SET_1, X.COLOR_SET_2, X.T6_TRAIN),
        **_suite_b(X.COLOR_SET_1),
    },
    "L2": {
        **_train_like(X.COLOR_SET_2, X.COLOR_SET_1),
        **_suite_a(X.COLOR_SET_2, X.COLOR_SET_1, X.T6_L2),
        **_suite_b(X.COLOR_SET_2),
    },
    "L3": {
        "visual_manipulation": {"dragged_shapes": S.L3_DRAGGED, "base_shapes": S.L3_BASE},
        "rotate": {"dragged_shapes": ("letter R",)},
        "rearrange": {"dragged_shapes": S.L3_DRAGGED},
        **_L3_SUITE_A,
        **_L3_SUITE_B,
    },
    "L4": {},
}


def task_kwargs(partition: str, task: str) -> dict:
    """Constructor arguments of `task` at `partition` ({} means the task's code defaults, as in VIMA's L4)."""
    return dict(_SPECS[resolve_partition(partition)].get(task, {}))
