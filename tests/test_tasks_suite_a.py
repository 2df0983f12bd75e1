"""Suite A tasks (T2, T5, T6, T7, T8, T14, T15, T16, T17): prompts, prompt assets, partition sets, success rules.

Wrong outcomes are staged by teleporting objects (`World.set_pose`) and asking the task's own `check`, so each
test shows that one specific mistake is rejected; the oracle tests show the right sequence is accepted."""

import re

import numpy as np
import pytest

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.constants import NEUTRAL_GREY
from midas.bench.env import MidasEnv
from midas.bench.partitions import task_kwargs
from midas.bench.runner import run_episode
from midas.bench.tasks.base import Scene
from midas.contract import EVAL_SEED_BASE

# task -> the level its tests run at (T8 and T14 are only evaluated at L4).
SUITE_A = {
    "scene_understanding": "L1",
    "rearrange_then_restore": "L1",
    "novel_adj": "L1",
    "novel_noun": "L1",
    "novel_adj_and_noun": "L4",
    "same_texture": "L4",
    "same_shape": "L1",
    "manipulate_old_neighbor": "L1",
    "pick_in_order_then_restore": "L1",
}
TRAIN_LEVEL_TASKS = [t for t, level in SUITE_A.items() if level == "L1"]

ADJ = r"(?P<adj>daxer|blicker|modier|kobar)"
NOUN = r"(?:dax|blicket|wug|zup)"
DEMOS = r" ".join(rf"\{{demo_blicker_obj_{k}\}} is (?P=adj) than \{{demo_less_blicker_obj_{k}\}}\." for k in (1, 2, 3))


def _definitions(dragged: str) -> str:
    d = rf"This is a (?P<n1>{NOUN}) \{{{dragged}\}}\."
    b = rf"This is a (?P<n2>{NOUN}) \{{base_obj\}}\."
    d2, b2 = d.replace("?P<n1>", "?P<n1b>"), b.replace("?P<n2>", "?P<n2b>")
    return rf"(?:{d} {b}|{b2} {d2})"


PROMPTS = {
    "scene_understanding": r"Put the (?P<dt>[a-z ]+) object in \{scene\} into the (?P<bt>[a-z ]+) object\.",
    "rearrange_then_restore": r"Rearrange objects to this setup \{scene\} and then restore\.",
    "novel_adj": DEMOS.replace("(?P=adj)", ADJ, 1)
    + r" Put the (?:less )?(?P=adj) \{dragged_obj\} into the \{base_obj\}\.",
    "novel_noun": _definitions("dragged_obj_1") + r" Put a (?P<u1>\w+) into a (?P<u2>\w+)\.",
    "novel_adj_and_noun": _definitions("dragged_obj")
    + " "
    + DEMOS.replace("(?P=adj)", ADJ, 1)
    + r" Put the (?:less )?(?P=adj) (?P<u1>\w+) into the (?P<u2>\w+)\.",
    "same_texture": r"Put all objects with the same texture as \{base_obj\} into it\.",
    "same_shape": r"Put all objects with the same profile as \{base_obj\} into it\.",
    "manipulate_old_neighbor": r"First put \{dragged_obj\} into \{base_obj\} then put the object that was previously at its (north|south|west|east) into the same \{base_obj\}\.",
    "pick_in_order_then_restore": r"Put \{dragged_obj\} into \{base_obj_1\} then \{base_obj_2\}\. Finally restore it into its original container\.",
}
SCENE_PLACEHOLDERS = {"scene"}


@pytest.fixture(scope="module")
def envs():
    made = {t: MidasEnv(t, level) for t, level in SUITE_A.items()}
    yield made
    for e in made.values():
        e.close()


def teleport(env: MidasEnv, obj, xy) -> None:
    """Move an object's centre to `xy` (lifted clear of everything: `check` judges xy only)."""
    pos, yaw = env.world.pose(obj.body_id)
    env.world.set_pose(obj.body_id, (float(xy[0]), float(xy[1]), float(pos[2]) + 0.3), yaw)


def base_xy(env: MidasEnv, base) -> np.ndarray:
    return env.world.xy(base.body_id)


@pytest.mark.parametrize("task", list(SUITE_A))
def test_prompt_matches_template_and_every_placeholder_has_an_asset(envs, task):
    env = envs[task]
    for seed in (0, 1):
        env.reset(seed=seed)
        m = re.fullmatch(PROMPTS[task], env.prompt)
        assert m, (task, env.prompt)
        groups = m.groupdict()
        if "u1" in groups:  # T7/T8: the final sentence uses the nouns the definitions bound
            n1, n2 = groups.get("n1") or groups["n1b"], groups.get("n2") or groups["n2b"]
            assert (groups["u1"], groups["u2"]) == (n1, n2) and n1 != n2
        if task == "scene_understanding":
            assert groups["dt"] == env.task.dragged[0].texture.name and groups["bt"] == env.task.base.texture.name
            assert groups["dt"] != groups["bt"]
        names = set(re.findall(r"\{([^}]+)\}", env.prompt))
        assert names == set(env.prompt_assets)
        for name, asset in env.prompt_assets.items():
            kind = "scene" if name in SCENE_PLACEHOLDERS else "object"
            assert asset["placeholder_type"] == kind
            views = ("top", "front") if kind == "scene" else ("front", "top")
            assert tuple(asset["rgb"]) == views
            for view in views:
                assert asset["rgb"][view].shape == (3, 128, 256) and asset["segm"][view].shape == (128, 256)
            if kind == "object":
                assert (asset["segm"]["top"] == 0).sum() > 50, f"{task}: {name} shows no object"


@pytest.mark.parametrize("task", ["novel_adj", "novel_noun", "novel_adj_and_noun"])
def test_novel_concept_images_are_neutral_grey(envs, task):
    env = envs[task]
    env.reset(seed=2)
    grey = np.asarray(NEUTRAL_GREY)
    for name in [n for n in env.prompt_assets if n in ("dragged_obj", "dragged_obj_1", "base_obj")]:
        asset = env.prompt_assets[name]
        px = asset["rgb"]["top"][:, asset["segm"]["top"] == 0].astype(float)
        colour = px.mean(1)
        assert px.std(1).max() < 3, name
        assert np.allclose(colour / colour.max(), grey / grey.max(), atol=0.02), (name, colour)
    if task != "novel_noun":  # the demos must show the property, so they are not grey
        demo = env.prompt_assets["demo_blicker_obj_1"]
        less = env.prompt_assets["demo_less_blicker_obj_1"]
        assert not np.array_equal(demo["rgb"]["front"], less["rgb"]["front"])


def _cheap_resets(monkeypatch, env: MidasEnv, seeds):
    """Reset without drawing prompt images (they don't affect sampling), so many seeds stay fast."""
    monkeypatch.setattr(Scene, "object_asset", lambda self, draw: {})
    monkeypatch.setattr(Scene, "scene_asset", lambda self, draws: {})
    for seed in seeds:
        env.world.reset()
        scene = Scene(env.world, env.studio, np.random.default_rng(seed))
        try:
            env.task.begin(scene)
        except ValueError:
            continue
        yield env.world.objects.values()


def test_partition_kwargs_use_the_listed_sets():
    no_block = tuple(s for s in S.TRAIN_DRAGGED if s != "block")
    shorter = tuple("shorter block" if s == "block" else s for s in S.TRAIN_DRAGGED)
    for level in ("train", "L1"):
        assert task_kwargs(level, "novel_adj")["dragged_textures"] == X.T6_TRAIN
        assert task_kwargs(level, "novel_adj")["dragged_shapes"] == no_block
        assert task_kwargs(level, "same_shape")["dragged_shapes"] == shorter
        assert task_kwargs(level, "pick_in_order_then_restore")["dragged_shapes"] == no_block
        assert task_kwargs(level, "scene_understanding")["dragged_textures"] == X.COLOR_SET_1
        assert task_kwargs(level, "scene_understanding")["base_textures"] == X.COLOR_SET_2
    assert task_kwargs("L2", "novel_adj")["dragged_textures"] == X.T6_L2
    assert task_kwargs("L2", "novel_adj")["base_textures"] == X.COLOR_SET_1
    assert task_kwargs("L2", "manipulate_old_neighbor")["dragged_textures"] == X.COLOR_SET_2
    assert task_kwargs("L3", "same_shape") == {
        "dragged_shapes": ("shorter block",) + S.L3_DRAGGED,
        "base_shapes": S.L3_BASE,
    }
    assert task_kwargs("L3", "pick_in_order_then_restore") == {
        "dragged_shapes": S.L3_DRAGGED,
        "base_shapes": ("pallet",),
    }
    for task in TRAIN_LEVEL_TASKS:
        assert "dragged_textures" not in task_kwargs("L3", task)  # L3 falls back to the code-default textures
    for task in ("novel_adj_and_noun", "same_texture"):
        assert task_kwargs("L4", task) == {}


@pytest.mark.parametrize("task", TRAIN_LEVEL_TASKS)
def test_train_never_draws_held_out_shapes_or_textures(monkeypatch, task):
    env = MidasEnv(task, "train")
    kw = task_kwargs("train", task)
    try:
        seen = 0
        for objects in _cheap_resets(monkeypatch, env, range(20)):
            seen += 1
            for o in objects:
                if o.role == "base":
                    assert o.shape.name in kw["base_shapes"] and o.texture.name in kw["base_textures"]
                    assert o.shape.name not in S.L3_BASE
                elif o.role in ("dragged", "neighbor"):
                    assert o.shape.name in kw["dragged_shapes"] and o.shape.name not in S.L3_DRAGGED, o.shape.name
                    assert o.texture.name in kw["dragged_textures"], o.texture.name
                    assert o.texture.name not in X.NEVER_IN_TRAIN
                else:  # distractors draw from the union of the sets, like T1
                    assert o.role == "distractor" and o.shape.name not in S.L3_DRAGGED + S.L3_BASE
                    if task != "rearrange_then_restore":  # T5's comes from all 49 textures at every level (§11.5)
                        assert o.texture.name in kw["dragged_textures"] + kw["base_textures"], o.texture.name
                        assert o.texture.name not in X.NEVER_IN_TRAIN
        assert seen >= 15
    finally:
        env.close()


def test_l3_uses_the_new_shapes(monkeypatch):
    env = MidasEnv("same_shape", "L3")
    try:
        for objects in _cheap_resets(monkeypatch, env, range(10)):
            for o in objects:
                allowed = S.L3_BASE if o.role == "base" else ("shorter block",) + S.L3_DRAGGED
                assert o.shape.name in allowed
    finally:
        env.close()


# -- success and failure rules -----------------------------------------------------------------------------------
def test_t2_wrong_base_or_distractor_in_base_fails(envs):
    env = envs["scene_understanding"]
    fixed_seen = rigid_seen = False
    for seed in range(8):
        env.reset(seed=seed)
        t = env.task
        (distractor,) = t.distractors
        if distractor.fixed and not fixed_seen:
            fixed_seen = True
            teleport(env, t.dragged[0], base_xy(env, distractor))
            assert t.check(env.scene) == (False, True)
        elif not distractor.fixed and not rigid_seen:
            rigid_seen = True
            assert distractor.texture == t.dragged[0].texture  # same texture, other shape: the scene disambiguates
            teleport(env, distractor, base_xy(env, t.base))
            assert t.check(env.scene) == (False, True)
    assert fixed_seen and rigid_seen


def test_t5_restoring_before_rearranging_does_not_succeed(envs):
    env = envs["rearrange_then_restore"]
    env.reset(seed=4)
    t = env.task
    assert t.check(env.scene) == (False, False)  # everything is at its start: "restored", but never rearranged
    spots = np.array([(x, y) for x in np.linspace(0.3, 0.7, 5) for y in np.linspace(-0.45, 0.45, 10)])
    far = spots[np.argmax([min(np.linalg.norm(sp - g) for g, _ in t.goals) for sp in spots])]
    for d in t.distractors:  # clear a parked distractor off the goal spots
        teleport(env, d, far)
    for o, (goal, _) in zip(t.dragged, t.goals):
        teleport(env, o, goal)
    assert t.check(env.scene) == (False, False)  # rearranged, not yet restored
    for o, (start, _) in zip(t.dragged, t.starts):
        teleport(env, o, start[:2])
    assert t.check(env.scene) == (True, False)


def test_t6_twin_on_the_base_fails_and_target_succeeds(envs):
    env = envs["novel_adj"]
    for seed in range(4):
        env.reset(seed=seed)
        t = env.task
        (target,), (twin,) = t.dragged, t.distractors
        assert target.shape == twin.shape
        height_differs = not np.isclose(target.size[2], twin.size[2])
        assert height_differs != (target.texture != twin.texture)  # exactly one property differs
        teleport(env, twin, base_xy(env, t.base))
        assert t.check(env.scene) == (False, True)
        env.reset(seed=seed)
        teleport(env, env.task.dragged[0], base_xy(env, env.task.base))
        assert env.task.check(env.scene) == (True, False)


@pytest.mark.parametrize("task", ["same_texture", "same_shape"])
def test_t14_t15_distractor_in_the_base_fails(envs, task):
    env = envs[task]
    env.reset(seed=3)
    t = env.task
    teleport(env, t.distractors[0], base_xy(env, t.base))
    assert t.check(env.scene) == (False, True)
    env.reset(seed=3)
    t = env.task
    teleport(env, t.dragged[0], base_xy(env, t.base))
    assert t.check(env.scene) == (False, False)  # one of two matches is not enough
    teleport(env, t.dragged[1], base_xy(env, t.base))
    assert t.check(env.scene) == (True, False)
    base = t.base
    if task == "same_texture":
        assert all(o.texture == base.texture for o in t.dragged) and t.distractors[0].texture != base.texture
    else:
        assert all(o.shape.profile == base.shape.profile for o in t.dragged)
        assert t.distractors[0].shape.profile != base.shape.profile
    assert t.pos_eps == (0.0875 if base.shape.name == "bowl" else 0.125)


def test_t16_neighbour_first_fails(envs):
    env = envs["manipulate_old_neighbor"]
    env.reset(seed=5)
    t = env.task
    teleport(env, t.neighbour, base_xy(env, t.base))
    assert t.check(env.scene) == (False, True)
    env.reset(seed=5)
    t = env.task
    teleport(env, t.first, base_xy(env, t.base))
    assert t.check(env.scene) == (False, False)
    teleport(env, t.neighbour, base_xy(env, t.base) + 0.01)
    assert t.check(env.scene) == (True, False)


def test_t16_neighbour_is_in_the_named_direction(envs):
    env = envs["manipulate_old_neighbor"]
    steps = {"north": (-0.125, 0.0), "south": (0.125, 0.0), "west": (0.0, -0.25), "east": (0.0, 0.25)}
    for seed in range(4):
        env.reset(seed=seed)
        word = re.search(r"its (\w+) into", env.prompt).group(1)
        delta = env.world.xy(env.task.neighbour.body_id) - env.world.xy(env.task.first.body_id)
        assert np.allclose(delta, steps[word], atol=0.01), (word, delta)


def test_t17_out_of_order_fails_and_in_order_succeeds(envs):
    """More of T17's rules (an unnamed container, an early restore) in test_task_rules.py."""
    env = envs["pick_in_order_then_restore"]
    env.reset(seed=6)
    t = env.task
    first, second, start = (env.world.xy(c.body_id) for c in t.goals)
    assert t.check(env.scene) == (False, False)  # still in the start container: not yet a failure
    teleport(env, t.obj, second)
    assert t.check(env.scene) == (False, True)
    env.reset(seed=6)
    t = env.task
    for xy, expected in ((first, (False, False)), (second, (False, False)), (start, (True, False))):
        teleport(env, t.obj, xy)
        assert t.check(env.scene) == expected
    textures = {c.texture.name for c in t.containers}
    assert len(textures) == 6 and len({c.shape.name for c in t.containers}) == 1


@pytest.mark.parametrize("task", list(SUITE_A))
def test_oracle_succeeds(envs, task):
    env = envs[task]
    for s in range(2):
        result, _ = run_episode(env, EVAL_SEED_BASE + s)
        assert result.success, (task, result)
        assert result.steps <= env.task.oracle_max_steps


@pytest.mark.slow
@pytest.mark.parametrize("task", list(SUITE_A))
def test_oracle_succeeds_over_many_seeds(task):
    levels = ("L4",) if SUITE_A[task] == "L4" else ("L1", "L2", "L3")
    for level in levels:
        env = MidasEnv(task, level)
        try:
            wins = sum(run_episode(env, EVAL_SEED_BASE + s)[0].success for s in range(50))
        finally:
            env.close()
        assert wins >= 49, (task, level, wins)
