"""The benchmark's contract with every package above it, defined once: what an action is, what an observation
looks like, which tasks exist and at which level, and which seeds belong to evaluation.

These are facts of VIMA-Bench (`../shared/spec/vima-bench.md` §0, §1, §3, §5, §6, §8) that data, policy and
evaluation must agree on with the simulator; a copy that drifts (an action bound, a task list) makes data that
trains a policy for another benchmark. numpy only and no other midas import, so every package, a data-loader
worker included, can read it without loading pybullet or torch. The task registry (`midas.bench.tasks`) checks
itself against `TASK_NUMBERS` at import."""

from __future__ import annotations

import numpy as np

# The revision of the scenes the simulator draws: bumped whenever what an episode of a seed looks like or does
# changes (a mesh, a camera, a task's sampling), so that data made before and after never mix. It is part of a
# generated folder's origin (a rerun into an older folder is refused) and of an experiment's data key (a new
# revision generates anew). 1: the first wave; 2: the original's camera, lighting and T11 stacks (issue 21);
# 3: objects drawn at the original's sizes (issue 19); 4: its kitting shapes collide as their convex hulls (issue 19);
# 5: the letter T, the triangle, the pentagon and the star lie in their body frames as the original's meshes do
# (issue 34, docs/benchmark.md "Shape frames"); 6: textures show the part of their image, and the pattern layout,
# that the original's do (docs/benchmark.md "Texture scale"); 7: T10, T16 and T17 spawn their objects in the
# original's order, which is the order of the policy's object slots (docs/benchmark.md "Object order"); 8: T11 draws
# its moves as the original does, onto empty spots too (docs/benchmark.md "T11's moves"); 9: the observation after
# reset and the prompt's scene pictures show the kitting shapes where the original spawns them, half their nominal
# height above the table, and T11's pieces stand unturned (docs/benchmark.md "The first observation"); 10: T9's
# demonstration frames and T10's objects (scene and frames) at the heights the original gives those two tasks.
SCENE_VERSION = 10

# The revision of the tasks' rules and of what an action does: what ends an episode as success or failure, and
# when (docs/benchmark.md "Task rules, side by side"), and what a pick holds. A change of these changes evaluation
# outcomes but neither the scenes nor the oracle's demonstrations (checked on generated episodes when it is
# bumped), so it is recorded in results.json's settings next to SCENE_VERSION (and `midas compare` warns when two
# runs differ in it) without forcing new data. 1: the rules until issue 34; 2: every original task's rules read off
# the original (issue 34: T10/T11 strict per step, T16, T17, distractor and latching rules); 3: the suction's reach,
# a pick just outside an object's edge holds it as in the original (issue 34, `midas.bench.primitives.PICK_REACH`).
RULES_VERSION = 3

# Actions: two poses (pick/push-start, place/push-end), each a table-plane position and an (x, y, z, w) quaternion.
ACTION_KEYS = ("pose0_position", "pose0_rotation", "pose1_position", "pose1_rotation")
ACTION_LOW = np.array([0.25, -0.5], dtype=np.float32)  # metres, x then y (§6)
ACTION_HIGH = np.array([0.75, 0.5], dtype=np.float32)

# A rotation is given as any quaternion q and means q / |q|: pybullet builds rotations that way, and VIMA's decoder
# relies on it (w = 1 decodes to 0.96). Below this norm q has no usable direction (the zero quaternion is NaN in
# pybullet), so the env refuses it and the action tokenizer never decodes one. The smallest norm a decoded grid
# value can have is 0.04, so 0.1 keeps every meaningful decode and refuses only near-zero ones.
MIN_QUATERNION_NORM = 0.1


def is_rotation(q: np.ndarray) -> np.ndarray:
    """Per quaternion (last axis of 4), whether it names a rotation: finite and of norm >= MIN_QUATERNION_NORM."""
    q = np.asarray(q, np.float64)
    return np.all(np.isfinite(q), axis=-1) & (np.linalg.norm(q, axis=-1) >= MIN_QUATERNION_NORM)


# Observations: two RGB + segmentation views of H x W pixels.
VIEWS = ("front", "top")
IMAGE_SHAPE = (128, 256)  # H, W (§5)

# Tasks by the paper's T-number (T1-T17 VIMA-Bench's, T18-T21 the MIDAS paper's new one-shot imitation tasks).
TASK_NUMBERS = {
    "visual_manipulation": 1, "scene_understanding": 2, "rotate": 3, "rearrange": 4, "rearrange_then_restore": 5,
    "novel_adj": 6, "novel_noun": 7, "novel_adj_and_noun": 8, "twist": 9, "follow_motion": 10, "follow_order": 11,
    "sweep_without_exceeding": 12, "sweep_without_touching": 13, "same_texture": 14, "same_shape": 15,
    "manipulate_old_neighbor": 16, "pick_in_order_then_restore": 17, "move_then_rotate": 18,
    "rotate_then_move": 19, "move_then_stack": 20, "stack_then_move": 21,
}  # fmt: skip
TASK_NAMES = tuple(TASK_NUMBERS)
VIMA_TASKS = tuple(t for t, n in TASK_NUMBERS.items() if n <= 17)

# Levels (§3): the 13 training tasks are L1-L3's; L3 drops T12 (its sweep objects have no unseen version); L4 holds
# out four whole tasks.
TRAIN_TASKS = tuple(t for t, n in TASK_NUMBERS.items() if n in (1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 15, 16, 17))
L4_TASKS = ("novel_adj_and_noun", "follow_motion", "sweep_without_touching", "same_texture")
LEVEL_TASKS = {
    "train": TRAIN_TASKS,
    "L1": TRAIN_TASKS,
    "L2": TRAIN_TASKS,
    "L3": tuple(t for t in TRAIN_TASKS if t != "sweep_without_exceeding"),
    "L4": L4_TASKS,
}
LEVEL_LONG_NAMES = {
    "L1": "placement_generalization",
    "L2": "combinatorial_generalization",
    "L3": "novel_object_generalization",
    "L4": "novel_task_generalization",
}

# Seeds: training data stays below EVAL_SEED_BASE, so no evaluation episode can have been trained on (§7, §8).
TRAIN_SEED_BASE = 0
EVAL_SEED_BASE = 10_000_000

BONUS_STEPS = 2  # VIMA's evaluation cap: the oracle's max steps + 2 (§8)
