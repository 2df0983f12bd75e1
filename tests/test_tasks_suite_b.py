"""T9 twist, T10 follow_motion, T11 follow_order, T13 sweep_without_touching and the paper's T18-T21.

Prompts against the templates, assets for every placeholder, partition sets, and success checks that must reject
the obvious wrong outcome (objects teleported with `world.set_pose`, then `task.check`)."""

import re

import numpy as np
import pytest

from midas.bench.assets import shapes as S
from midas.bench.assets import textures as X
from midas.bench.env import MidasEnv
from midas.bench.partitions import ICL_TRAIN_TASKS, SUITES, TRAIN_TASKS, resolve_partition, resolve_suite, task_kwargs
from midas.bench.runner import run_episode
from midas.bench.tasks import TASKS
from midas.bench.tasks.follow_order import apply_move, move_sequences
from midas.contract import EVAL_SEED_BASE

NEW = ("move_then_rotate", "rotate_then_move", "move_then_stack", "stack_then_move")
TEMPLATES = {
    "twist": r'"Twist" is defined as rotating object a specific angle\. For examples: '
    r"From \{before_twist_1\} to \{after_twist_1\}\. From \{before_twist_2\} to \{after_twist_2\}\. "
    r"From \{before_twist_3\} to \{after_twist_3\}\. Now twist all (?P<texture>.+) objects\.",
    "follow_motion": r"Follow this motion for \{dragged_obj\}: \{frame_0\} \{frame_1\} \{frame_2\}\.",
    "follow_order": r"Stack objects in this order \{frame_0\} \{frame_1\} \{frame_2\}\.",
    "sweep_without_touching": r"Sweep (any|one|two|three|all) \{swept_obj\} into \{bounds\} without touching \{constraint\}\.",
    **{t: r"Follow this motion for \{dragged_obj\}: \{frame_1\}, \{frame_2\}, \{frame_3\}\." for t in NEW},
}
LEVEL = {
    "twist": "L1",
    "follow_order": "L1",
    "follow_motion": "L4",
    "sweep_without_touching": "L4",
    **{t: "L4" for t in NEW},
}


@pytest.fixture(scope="module")
def envs():
    made: dict[str, MidasEnv] = {}

    def get(task: str, level: str | None = None) -> MidasEnv:
        key = f"{task}@{level or LEVEL[task]}"
        if key not in made:
            made[key] = MidasEnv(task, level or LEVEL[task])
        return made[key]

    yield get
    for e in made.values():
        e.close()


def _lift(env: MidasEnv, obj, xy, yaw=None, z=None) -> None:
    pos, cur = env.world.pose(obj.body_id)
    env.world.set_pose(obj.body_id, (xy[0], xy[1], pos[2] if z is None else z), cur if yaw is None else yaw)


@pytest.mark.parametrize("task", list(TEMPLATES))
def test_prompt_matches_template_and_every_placeholder_has_an_asset(envs, task):
    env = envs(task)
    env.reset(seed=EVAL_SEED_BASE + 1)
    assert re.fullmatch(TEMPLATES[task], env.prompt), env.prompt
    names = re.findall(r"\{([^}]+)\}", env.prompt)
    assert sorted(names) == sorted(env.prompt_assets), (names, list(env.prompt_assets))
    ids = set(env.meta_info["obj_id_to_info"])
    for name, asset in env.prompt_assets.items():
        want = "scene" if name.startswith(("frame_", "before_", "after_")) else "object"
        assert asset["placeholder_type"] == want, name
        if want == "scene":
            assert list(asset["rgb"]) == ["top", "front"]
            seg_ids = set(np.unique(asset["segm"]["top"])) | set(np.unique(asset["segm"]["front"]))
            assert {o["obj_id"] for o in asset["segm"]["obj_info"]} <= seg_ids
    if task == "twist":
        texture = re.fullmatch(TEMPLATES[task], env.prompt)["texture"]
        assert {t.texture.name for t in env.task.targets} == {texture}
        assert all(d.texture.name != texture for d in env.task.distractors)
    assert ids  # something to act on


def test_follow_motion_oracle_budget_drops_from_4_to_2_at_reset(envs):
    assert TASKS["follow_motion"].oracle_max_steps == 4
    env = envs("follow_motion")
    env.reset(seed=EVAL_SEED_BASE)
    assert env.max_steps == 2  # the oracle (and the data generator) get 2 steps
    assert env.step_limit == 4 + 2  # agents are capped from the built value, as VIMA's TimeLimitWrapper


def test_follow_motion_frames_show_their_own_centre_distractor(envs):
    env = envs("follow_motion")
    differs = 0
    for s in range(3):
        env.reset(seed=EVAL_SEED_BASE + s)
        d = env.task.distractor
        assert np.allclose(env.world.xy(d.body_id), (0.5, 0.0), atol=0.01)
        frame = env.prompt_assets["frame_0"]["segm"]["obj_info"]
        assert len(frame) == 2 and frame[0]["obj_name"] == env.task.mover.shape.name
        differs += (frame[1]["obj_name"], frame[1]["obj_color"]) != (d.shape.name, d.texture.name)
    assert differs >= 2  # drawn separately, so almost never the same pair


def test_follow_order_draws_from_all_24_sequences_of_the_original():
    """The original's moves: any (from, to) with a piece to move, onto a pile or an empty spot (SCENE_VERSION 8;
    before, only the 12 onto non-empty piles)."""
    seqs = move_sequences(((0,), (1,), (2,)), 2)
    assert len(seqs) == 24 and len({tuple(s) for s in seqs}) == 24
    assert all(i != j for s in seqs for i, j in s)
    assert [(0, 1), (1, 2)] in seqs  # the piece just stacked moves on
    assert [(0, 2), (1, 0)] in seqs  # a piece onto the spot the first move emptied


def test_follow_order_layout(envs):
    env = envs("follow_order")
    env.reset(seed=EVAL_SEED_BASE + 2)
    pieces = env.task.pieces
    name = pieces[0].shape.name
    assert {p.shape.name for p in pieces} == {name} and len({p.texture.name for p in pieces}) == 3
    ys = sorted(float(env.world.xy(p.body_id)[1]) for p in pieces)
    assert np.allclose(ys, [-0.25, 0.0, 0.25], atol=0.005)
    assert all(abs(env.world.xy(p.body_id)[0] - 0.5) < 0.005 for p in pieces)
    assert env.task.distractor.shape.name != name
    for frame in ("frame_0", "frame_1", "frame_2"):  # the frames show the three pieces only
        assert [o["obj_name"] for o in env.prompt_assets[frame]["segm"]["obj_info"]] == [name] * 3


def test_follow_order_pieces_stand_unturned_and_frames_stack_by_the_nominal_height(envs):
    """As in the original (SCENE_VERSION 9): every piece at yaw 0, and the frames put the bottom piece where the
    original spawns it (`spawn_lift` above the table) and each level one nominal height above the one below."""
    env = envs("follow_order")
    for k in range(4):
        env.reset(seed=EVAL_SEED_BASE + k)
        assert all(abs(env.world.pose(p.body_id)[1]) < 0.01 for p in env.task.pieces)
    task = env.task
    size, shape = task.pieces[0].size, task.pieces[0].shape
    stacked = ((0, 1, 2), (), ())
    draws = task._draw(stacked, size)
    bottom = shape.drawn_size(size)[2] / 2 + shape.spawn_lift(size)
    assert [d.z for d in draws] == pytest.approx([bottom, bottom + size[2], bottom + 2 * size[2]])
    assert all(d.yaw == 0.0 for d in draws)


@pytest.mark.parametrize("level", ["L1", "L3"])
def test_follow_order_stacks_the_partitions_shapes_as_vima_does(envs, level):
    """VIMA-Bench stacks three copies of one of the partition's dragged shapes (its L1 data stacks letters,
    flowers, crosses...), not always blocks: over a few seeds several shapes, mostly not the block, appear."""
    env = envs("follow_order", level)
    allowed = set(S.TRAIN_DRAGGED if level == "L1" else S.L3_DRAGGED)
    seen = set()
    for k in range(12):
        env.reset(seed=EVAL_SEED_BASE + k)
        seen.add(env.task.pieces[0].shape.name)
    assert seen <= allowed and len(seen) >= 4 and seen - {"block"}, seen


@pytest.mark.parametrize("shape", ["letter V", "ring", "flower"])
def test_follow_order_oracle_stacks_hollow_and_flat_shapes(envs, shape):
    """Letters, rings and flowers stack: the oracle succeeds and its towers stand at their levels, untilted."""
    env = envs("follow_order")
    seed = next(EVAL_SEED_BASE + k for k in range(500) if _t11_shape(env, EVAL_SEED_BASE + k) == shape)
    result, _ = run_episode(env, seed)
    assert result.success, result
    task = env.task
    piles = tuple((k,) for k in range(3))
    for m in task.moves:
        piles = apply_move(piles, m)
    height = task.pieces[0].size[2]
    for pile in piles:
        for level, k in enumerate(pile):
            pos, _ = env.world.pose(task.pieces[k].body_id)
            assert abs(pos[2] - height * (level + 0.5)) < 0.25 * height, (shape, level, pos)
            assert abs(env.world.quat(task.pieces[k].body_id)[:2]).max() < 0.05  # not tilted


def _t11_shape(env: MidasEnv, seed: int) -> str:
    env.reset(seed=seed)
    return env.task.pieces[0].shape.name


# -- partitions -----------------------------------------------------------------------------------------------
def _names(env: MidasEnv) -> tuple[set, set]:
    shapes, textures = set(), set()
    for info in env.meta_info["obj_id_to_info"].values():
        shapes.add(info["obj_name"])
        textures.add(info["texture_name"])
    for asset in env.prompt_assets.values():
        infos = asset["segm"]["obj_info"]
        for o in infos if isinstance(infos, list) else [infos]:
            shapes.add(o["obj_name"])
            textures.add(o["obj_color"])
    return shapes, textures


@pytest.mark.parametrize("task", ["twist", "follow_order"])
def test_training_sets_never_show_held_out_shapes_or_textures(envs, task):
    env = envs(task, "train")
    held_out_shapes = set(S.L3_DRAGGED) | set(S.L3_BASE)
    for s in range(3):
        env.reset(seed=s)
        shapes, textures = _names(env)
        assert not shapes & held_out_shapes, shapes
        assert textures <= set(X.COLOR_SET_1), textures - set(X.COLOR_SET_1)
        if task == "twist":
            assert shapes <= set(S.TRAIN_ASYMMETRIC)


def test_l2_swaps_texture_sets_and_l3_uses_unseen_shapes(envs):
    env = envs("twist", "L2")
    env.reset(seed=EVAL_SEED_BASE)
    assert _names(env)[1] <= set(X.COLOR_SET_2)
    env = envs("twist", "L3")
    env.reset(seed=EVAL_SEED_BASE)
    assert _names(env)[0] == {"letter R"}
    env = envs("follow_order", "L3")
    env.reset(seed=EVAL_SEED_BASE)
    assert env.task.distractor.shape.name in S.L3_DRAGGED


def test_suites_and_partition_names():
    assert resolve_suite("new") == ("L4", NEW) and SUITES["icl"] == ("twist", "follow_motion", "follow_order")
    assert resolve_suite("L2")[0] == "L2" and "twist" in resolve_suite("L2")[1]
    assert set(TRAIN_TASKS) - set(ICL_TRAIN_TASKS) == {"twist", "follow_order"}
    with pytest.raises(ValueError):
        resolve_partition("new")
    assert task_kwargs("L4", "move_then_stack") == {} and task_kwargs("L3", "twist") == {
        "dragged_shapes": ("letter R",)
    }
    assert all(t in TASKS for t in (*SUITES["new"], *SUITES["icl"], "sweep_without_touching"))


# -- success checks reject the wrong outcome ------------------------------------------------------------------
def test_twist_rejects_the_wrong_angle(envs):
    env = envs("twist")
    env.reset(seed=EVAL_SEED_BASE + 3)
    task = env.task
    for t, (xy, goal_yaw) in zip(task.targets, task.goals):
        _lift(env, t, xy, goal_yaw + np.deg2rad(30))  # 30° off: outside the 15° tolerance
    assert task.check(env.scene) == (False, False)
    for t, (xy, goal_yaw) in zip(task.targets, task.goals):
        _lift(env, t, xy, goal_yaw + np.deg2rad(10))
    assert task.check(env.scene) == (True, False)
    env.reset(seed=EVAL_SEED_BASE + 3)
    task = env.task
    xy, goal_yaw = task.goals[0]
    _lift(env, task.targets[0], (xy[0] + 0.08, xy[1]), goal_yaw)  # rotated right but moved 8 cm (eps 0.05)
    assert task.check(env.scene)[0] is False


def test_follow_motion_fails_out_of_order_and_succeeds_in_order(envs):
    env = envs("follow_motion")
    for s in range(10):
        env.reset(seed=EVAL_SEED_BASE + s)
        task = env.task
        start, g1, g2 = task.start[0].xy, task.goals[0][0].xy, task.goals[1][0].xy
        if np.hypot(g2[0] - start[0], g2[1] - start[1]) > 0.2:
            break
    _lift(env, task.mover, g2)  # the second frame's waypoint first
    assert task.check(env.scene) == (False, True)
    env.reset(seed=EVAL_SEED_BASE + s)
    task = env.task
    _lift(env, task.mover, g1)
    assert task.check(env.scene) == (False, False)  # one step, one waypoint (test_task_rules.py: strict per step)
    _lift(env, task.mover, g2)
    assert task.check(env.scene) == (True, False)


def test_follow_order_rejects_stacking_in_the_wrong_order(envs):
    env = envs("follow_order")
    env.reset(seed=EVAL_SEED_BASE + 4)
    task = env.task
    (i, j), _ = task.moves
    mover = [b for b in task.pieces if np.allclose(env.world.xy(b.body_id), (0.5, (i - 1) * 0.25), atol=0.01)][0]
    under = [b for b in task.pieces if np.allclose(env.world.xy(b.body_id), (0.5, (j - 1) * 0.25), atol=0.01)][0]
    _lift(env, under, env.world.xy(mover.body_id), z=0.105)  # the right pair, stacked the other way round
    assert task.check(env.scene) == (False, True)
    env.reset(seed=EVAL_SEED_BASE + 4)
    task = env.task
    for goal in task.goals:  # each demonstrated state in turn
        for t in goal:
            if not t.met(env.world, 0.01):
                _lift(env, t.obj, t.xy, z=0.105)
        ok = task.check(env.scene)
    assert ok == (True, False)


def test_sweep_without_touching_rejects_touching_the_line(envs):
    env = envs("sweep_without_touching")
    env.reset(seed=EVAL_SEED_BASE + 5)
    task = env.task
    x0, x1, y0, y1 = task.line_box
    assert x1 - x0 == pytest.approx(0.04) and y1 - y0 == pytest.approx(0.1875)
    assert task.zone == pytest.approx((0.24, 0.54, -0.086, 0.086))  # the whole rectangle
    assert y1 > task.zone[3]  # the line is longer than the opening is wide
    assert task.check(env.scene) == (False, False)
    for k, b in enumerate(task.blocks[: task.target_count]):
        _lift(env, b, (0.44 - 0.08 * k, 0.0))
    assert task.check(env.scene) == (True, False)
    _lift(env, task.blocks[0], ((x0 + x1) / 2, 0.0), z=0.02)
    assert task.check(env.scene) == (False, True)


def _place(env: MidasEnv, goal) -> None:
    """Put the target where `goal` wants it; on the centre distractor when the goal is the stack."""
    task = env.task
    z = None
    if goal.xy == (0.5, 0.0):
        z = env.world.aabb(task.distractor.body_id)[1][2] + task.target.size[2] / 2 + 0.005
    _lift(env, task.target, goal.xy, goal.yaw, z=z)
    env.world.settle()


@pytest.mark.parametrize("task_name", NEW)
def test_new_tasks_fail_when_the_motions_are_skipped_or_swapped(envs, task_name):
    env = envs(task_name)
    env.reset(seed=EVAL_SEED_BASE + 6)
    task = env.task
    first, second = task.goals[0][0], task.goals[1][0]
    _place(env, second)
    assert task.check(env.scene) == (False, True), "jumping to the demonstration's end state must fail"
    env.reset(seed=EVAL_SEED_BASE + 6)
    task = env.task
    for goal in (first, second):
        _place(env, goal)
        result = task.check(env.scene)
    assert result == (True, False)


# -- oracles --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", list(TEMPLATES))
def test_oracle_solves_an_episode(envs, task):
    env = envs(task)
    results = [run_episode(env, EVAL_SEED_BASE + 7)[0]]
    assert all(r.success for r in results), [(r.seed, r.reason) for r in results]
    assert all(r.steps <= env.max_steps for r in results)


@pytest.mark.slow
@pytest.mark.parametrize(
    "task,level",
    [(t, lv) for t in ("twist", "follow_order") for lv in ("L1", "L2", "L3")]
    + [(t, "L4") for t in ("follow_motion", "sweep_without_touching", *NEW)],
)
def test_oracle_at_least_99_percent(task, level):
    env = MidasEnv(task, level)
    try:
        wins = sum(run_episode(env, EVAL_SEED_BASE + s)[0].success for s in range(100))
    finally:
        env.close()
    assert wins >= 99


def test_gallery_page_embeds_prompt_images_and_frames(tmp_path):
    from midas.bench.gallery import build_gallery, gallery_runs

    runs = gallery_runs()
    assert ("twist", "L3", "L3") in runs and ("move_then_stack", "L4", "new") in runs
    assert not any(t == "sweep_without_exceeding" and lv == "L3" for t, lv, _ in runs)
    page = build_gallery(tmp_path / "g", tasks=["follow_motion"])
    text = page.read_text()
    assert "Follow this motion for" in text and "success" in text
    assert text.count("data:image/png;base64,") == 4 + 4  # 4 prompt images + first/last front/top
