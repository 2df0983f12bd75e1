"""Each task rule of RULES_VERSION 2 (docs/benchmark.md "Task rules, side by side") pinned on a scripted episode:
objects are placed with `world.set_pose` and `task.check` is called once per scripted step, as the env does after
every action. Every test states what the rule of RULES_VERSION 1 would have answered, so it fails on the old rule.
RULES_VERSION 3 added the suction's reach, pinned in tests/test_pick_reach.py."""

from __future__ import annotations

import numpy as np
import pytest

from midas.bench.env import MidasEnv
from midas.bench.runner import EVAL_SEED_BASE
from midas.contract import RULES_VERSION


@pytest.fixture(scope="module")
def envs():
    made: dict[str, MidasEnv] = {}

    def get(task: str, level: str = "L1") -> MidasEnv:
        key = f"{task}@{level}"
        if key not in made:
            made[key] = MidasEnv(task, level)
        return made[key]

    yield get
    for e in made.values():
        e.close()


def put(env: MidasEnv, obj, xy, yaw: float | None = None, z: float | None = None) -> None:
    """Place an object's centre at `xy` (lifted by default: the checks judge xy and yaw only)."""
    pos, cur = env.world.pose(obj.body_id)
    env.world.set_pose(
        obj.body_id, (float(xy[0]), float(xy[1]), pos[2] + 0.3 if z is None else z), cur if yaw is None else yaw
    )


def xy_of(env: MidasEnv, obj) -> np.ndarray:
    return env.world.xy(obj.body_id)


def test_the_rules_version_is_recorded_once() -> None:
    from midas.evaluate.backends import MidasBackend, VimaBenchBackend
    from midas.evaluate.compare import SETTINGS_THAT_MATTER

    assert RULES_VERSION == 3 and MidasBackend.rules_version == RULES_VERSION and VimaBenchBackend.rules_version is None
    assert "rules_version" in SETTINGS_THAT_MATTER


# -- T11 / T10: strict per step --------------------------------------------------------------------------------
def test_t11_a_step_that_completes_no_goal_fails(envs):
    """Old rule: a step that moved nothing left the episode running."""
    env = envs("follow_order")
    env.reset(seed=EVAL_SEED_BASE + 4)
    assert env.task.check(env.scene) == (False, True)  # the first step stacked nothing


def test_t11_each_step_must_complete_the_next_move_and_only_its_piece_counts(envs):
    env = envs("follow_order")
    env.reset(seed=EVAL_SEED_BASE + 4)
    task = env.task
    (moved,), (second,) = task.changes
    others = [b for b in task.pieces if b is not moved.obj]
    put(env, others[0], (0.3, -0.4))  # a piece the demonstration never moves is knocked away: the original ignores it
    put(env, moved.obj, moved.xy, z=0.105)
    assert task.check(env.scene) == (False, False)  # old rule: the full state no longer matched -> failure
    put(env, second.obj, second.xy, z=0.16)
    assert task.check(env.scene) == (True, False)


def test_t11_second_move_first_fails(envs):
    env = envs("follow_order")
    env.reset(seed=EVAL_SEED_BASE + 1)
    task = env.task
    _, (second,) = task.changes
    # The seed is chosen so the two moves take different pieces (a scene change that breaks this must fail here).
    assert not any(second.obj is t.obj for t in task.changes[0]), "this seed now moves the same piece twice"
    put(env, second.obj, second.xy, z=0.105)
    assert task.check(env.scene) == (False, True)


def test_t10_a_step_that_misses_the_next_waypoint_fails_even_when_nothing_moved(envs):
    """Old rule: 'nothing moved' was no failure, so the first check here answered (False, False)."""
    env = envs("follow_motion", "L4")
    env.reset(seed=EVAL_SEED_BASE + 2)
    task = env.task
    assert task.check(env.scene) == (False, True)
    assert task.check(env.scene) == (False, True)  # a failed episode stays failed
    env.reset(seed=EVAL_SEED_BASE + 2)
    task = env.task
    for (target,), expected in zip(task.goals, ((False, False), (True, False))):
        put(env, target.obj, target.xy)
        assert task.check(env.scene) == expected
    assert task.check(env.scene) == (True, False)  # a succeeded episode stays succeeded


# -- T16: latched goals, the neighbour-first rule and the distractor rule -----------------------------------------
def test_t16_a_goal_object_within_eps_of_a_distractor_fails(envs):
    """Old rule: only distractors in the base failed; a goal object beside a distractor did not."""
    env = envs("manipulate_old_neighbor")
    env.reset(seed=5)
    task = env.task
    assert task.pos_eps == 0.1
    d = task.distractors[0]
    put(env, task.first, xy_of(env, d) + np.array([0.0, 0.09]))  # 9 cm from a distractor, far from the base
    assert np.linalg.norm(xy_of(env, task.first) - xy_of(env, task.base)) > 0.1
    assert task.check(env.scene) == (False, True)


def test_t16_the_first_goal_stays_met_and_neighbour_first_fails(envs):
    env = envs("manipulate_old_neighbor")
    env.reset(seed=5)
    task = env.task
    base = xy_of(env, task.base)
    put(env, task.first, base)
    assert task.check(env.scene) == (False, False)
    put(env, task.first, (base[0], base[1] + 0.2))  # pushed out of the base again: its goal stays met
    put(env, task.neighbour, base)
    assert task.check(env.scene) == (True, False)  # old rule: both had to be in the base at once
    env.reset(seed=5)
    task = env.task
    put(env, task.neighbour, xy_of(env, task.base))
    assert task.check(env.scene) == (False, True)


# -- T17: only out-of-order goals and leaving the workspace fail --------------------------------------------------
def test_t17_an_unnamed_container_does_not_end_the_episode(envs):
    """Old rule: the object in an empty, unnamed container failed at once."""
    env = envs("pick_in_order_then_restore")
    env.reset(seed=6)
    task = env.task
    first, second, start = (xy_of(env, c) for c in task.goals)
    put(env, task.obj, xy_of(env, task.empty[0]))
    assert task.check(env.scene) == (False, False)
    for xy, expected in ((first, (False, False)), (second, (False, False)), (start, (True, False))):
        put(env, task.obj, xy)
        assert task.check(env.scene) == expected


def test_t17_back_to_the_start_early_goes_on_and_the_second_target_first_fails(envs):
    """Old rule: restoring after the first target only was a failure."""
    env = envs("pick_in_order_then_restore")
    env.reset(seed=6)
    task = env.task
    first, second, start = (xy_of(env, c) for c in task.goals)
    put(env, task.obj, first)
    assert task.check(env.scene) == (False, False)
    put(env, task.obj, start)
    assert task.check(env.scene) == (False, False)
    put(env, task.obj, second)
    assert task.check(env.scene) == (False, False)
    env.reset(seed=6)
    task = env.task
    put(env, task.obj, xy_of(env, task.goals[1]))
    assert task.check(env.scene) == (False, True)
    env.reset(seed=6)
    task = env.task
    put(env, task.obj, (0.2, 0.0))
    assert task.check(env.scene) == (False, True)


# -- the distractor rule and latched goals of the other original tasks --------------------------------------------
def test_t1_the_dragged_object_beside_a_distractor_fails(envs):
    """Old rule: T1 failed only a (rigid) distractor in the base."""
    env = envs("visual_manipulation")
    env.reset(seed=3)
    task = env.task
    (d,) = task.distractors
    put(env, task.dragged[0], xy_of(env, d) + np.array([0.05, 0.0]))
    assert np.linalg.norm(xy_of(env, task.dragged[0]) - xy_of(env, task.base)) > task.pos_eps
    assert task.check(env.scene) == (False, True)


def test_t15_matches_stay_met_once_met(envs):
    """Old rule: both matches had to be in the base at the same time."""
    env = envs("same_shape")
    env.reset(seed=3)
    task = env.task
    base = xy_of(env, task.base)
    far = [d for d in task.distractors]
    put(env, task.dragged[0], base)
    assert task.check(env.scene) == (False, False)
    put(env, task.dragged[0], (0.3, -0.45))
    put(env, task.dragged[1], base)
    # The parking spot is chosen clear of this seed's distractors, so no distractor rule can decide the verdict.
    assert all(np.linalg.norm(xy_of(env, task.dragged[0]) - xy_of(env, d)) > task.pos_eps for d in far)
    assert task.check(env.scene) == (True, False)


def test_t3_the_distractor_on_the_goal_fails(envs):
    """Old rule: T3 had no distractor rule."""
    env = envs("rotate")
    env.reset(seed=2)
    task = env.task
    put(env, task.distractor, task.goal_xy)
    assert task.check(env.scene) == (False, True)


def test_t4_all_goals_met_with_a_distractor_on_a_goal_fails(envs):
    """Old rule: a distractor on a goal spot kept the episode running (no success, no failure)."""
    env = envs("rearrange")
    for seed in range(40):
        env.reset(seed=seed)
        if env.task.conflict:
            break
    task = env.task
    (obj,), ((goal, _),) = task.dragged, task.goals
    put(env, obj, goal)  # the parked distractor is still on the goal spot
    assert task.check(env.scene) == (False, True)


def test_t12_a_block_swept_in_stays_counted(envs):
    """Old rule: only the blocks in the zone now counted, so one block in and one pushed out again was one."""
    env = envs("sweep_without_exceeding")
    for seed in range(60):
        env.reset(seed=EVAL_SEED_BASE + seed)
        if env.task.target_count == 2:
            break
    task = env.task
    assert task.target_count == 2
    x0, x1, y0, y1 = task.zone
    inside = ((x0 + x1) / 2, (y0 + y1) / 2)
    a, b = task.blocks[:2]
    start_a = xy_of(env, a)
    put(env, a, inside, z=0.02)
    assert task.check(env.scene) == (False, False)
    put(env, a, start_a, z=0.02)  # swept out again
    put(env, b, inside, z=0.02)
    assert task.check(env.scene) == (True, False)


@pytest.mark.parametrize("seed", range(EVAL_SEED_BASE, EVAL_SEED_BASE + 5))
def test_objects_are_spawned_in_the_original_order(seed: int) -> None:
    """The policy's object slots follow `obj_id_to_info`, which follows spawn order; a policy trained on one order
    picks a wrong slot's object in the other (T17 on the original, docs/benchmark.md "Object order"). The original's
    orders: T10 the mover, then the distractor; T16 the grid row by row, then the base; T17 the object, its start
    container, the two targets in order, then the other containers."""
    from midas.bench.tasks.manipulate_old_neighbor import COLS_Y, ROWS_X

    seen = {}
    for task in ("follow_motion", "manipulate_old_neighbor", "pick_in_order_then_restore"):
        env = MidasEnv(task, "L1")
        env.reset(seed=seed)
        objs = list(env.world.objects.values())
        assert list(env.meta_info["obj_id_to_info"]) == [o.body_id for o in objs]
        seen[task] = (objs, env.task, [tuple(env.world.xy(o.body_id)) for o in objs])
        env.close()
    objs, t10, _ = seen["follow_motion"]
    assert [o.role for o in objs] == ["dragged", "distractor"] and objs[0] is t10.mover
    objs, t16, xys = seen["manipulate_old_neighbor"]
    assert objs[-1] is t16.base and not any(o.fixed for o in objs[:-1])
    cells = [
        (int(np.argmin(np.abs(np.subtract(ROWS_X, x)))), int(np.argmin(np.abs(np.subtract(COLS_Y, y)))))
        for x, y in xys[:-1]
    ]
    assert cells == sorted(cells) and len(set(cells)) == len(cells)  # row by row, each cell once
    objs, t17, _ = seen["pick_in_order_then_restore"]
    first, second, start = t17.goals
    assert objs[0] is t17.obj and objs[1:4] == [start, first, second] and objs[4:] == t17.empty


def test_t17_first_view_shows_the_object_where_the_original_spawns_it(envs) -> None:
    """The original spawns T17's object with its origin at half its nominal height in a container or frame and at
    twice it over a bowl or pallet, and its first observation shows it there (SCENE_VERSION 9); midas rests it in
    its container for the physics and draws it at that height."""
    env = envs("pick_in_order_then_restore")
    seen = set()
    for seed in range(EVAL_SEED_BASE, EVAL_SEED_BASE + 12):
        env.reset(seed=seed)
        obj, base = env.task.obj, env.task.containers[0].shape.name
        origin = obj.size[2] * (2.0 if base in ("bowl", "pallet") else 0.5)
        assert obj.shown_bottom == pytest.approx(origin - obj.size[2] / 2 + obj.shape.spawn_lift(obj.size))
        rest = env.world.pose(obj.body_id)[0][2] - obj.shape.drawn_size(obj.size)[2] / 2
        assert env._first_view_lifts().get(obj.body_id, 0.0) == pytest.approx(max(obj.shown_bottom - rest, 0), abs=1e-3)
        seen.add(base in ("bowl", "pallet"))
    assert seen == {True, False}


def test_t9_frames_and_t10_objects_stand_at_the_originals_heights(envs, monkeypatch) -> None:
    """Two tasks place their objects at other heights than half the nominal height (SCENE_VERSION 10): T9's
    demonstration frames put the object's origin at z = 0 (a kitting shape rests on the table), T10 spawns its
    mover and distractor, and draws its frames, with the origin at the full nominal height."""
    from midas.bench.tasks.base import Scene

    drawn = []
    real = Scene.scene_asset
    monkeypatch.setattr(Scene, "scene_asset", lambda self, draws: drawn.append(list(draws)) or real(self, draws))
    env = envs("twist")
    env.reset(seed=EVAL_SEED_BASE)
    assert len(drawn) == 6
    for (d,) in drawn:
        assert d.z == pytest.approx(d.shape.placed_centre(d.size, 0.0))
        assert d.z == pytest.approx(d.shape.drawn_size(d.size)[2] / 2 if d.shape.origin_at_bottom else 0.0)
    drawn.clear()
    env = envs("follow_motion", "L4")
    env.reset(seed=EVAL_SEED_BASE)
    mover, distractor = env.task.mover, env.task.distractor
    assert len(drawn) == 3
    for frame in drawn:
        assert frame[0].z == pytest.approx(mover.shape.placed_centre(mover.size, mover.size[2]))
        assert frame[1].z == pytest.approx(frame[1].shape.placed_centre(frame[1].size, distractor.size[2]))
    for obj in (mover, distractor):
        expected = obj.size[2] if obj.shape.origin_at_bottom else obj.size[2] - obj.shape.drawn_size(obj.size)[2] / 2
        assert obj.shown_bottom == pytest.approx(expected)
        rest = env.world.pose(obj.body_id)[0][2] - obj.shape.drawn_size(obj.size)[2] / 2
        assert env._first_view_lifts()[obj.body_id] == pytest.approx(expected - rest, abs=1e-3)
