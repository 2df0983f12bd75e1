"""Twin episodes: the scene description, midas building it, the original's scene read back, and the comparison.

CI has no copy of the original VIMA-Bench, so its half is tested on a stand-in: plain pybullet bodies with the
attributes the reader uses (`meta_info`, `task.goals`, `task.distractors`, `client_id`). The real comparison runs
only where `vima_bench` is importable."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pybullet as p
import pytest

import benchmarks.twins as twins
from midas.bench.env import MidasEnv
from midas.bench.tasks.base import pick_place_action
from midas.bench.twin import ObjectSpec, SceneSpec, Stage
from midas.errors import ConfigError
from midas.evaluate.vima_scene import link_origin, nominal_size, read_scene

LETTER = [0.144, 0.144, 0.036]


def put_into_spec(task: str = "visual_manipulation") -> SceneSpec:
    return SceneSpec(
        task=task,
        prompt="Put the {dragged_obj_1} into the {base_obj}.",
        objects=[
            ObjectSpec("container", "red", [0.16, 0.16, 0.05], [0.6, 0.2, 0.025], 0.3, "base", True),
            ObjectSpec("letter A", "blue", LETTER, [0.4, -0.2, 0.02], 1.0, "dragged", False),
            ObjectSpec("bowl", "green", [0.17, 0.17, 0.057], [0.4, 0.25, 0.03], 0.0, "distractor", True),
        ],
        stages=[Stage(object=1, target=0, xy=[0.6, 0.2])],
    )


def t17_spec() -> SceneSpec:
    grid = [(x, y) for x in (0.375, 0.625) for y in (-0.25, 0.0, 0.25)]
    textures = ["red", "blue", "green", "yellow", "purple", "pink"]
    objects = [ObjectSpec("frame", t, [0.225, 0.225, 0.0025], [x, y, 0.001], 0.0, "other", True)
               for (x, y), t in zip(grid, textures)]  # fmt: skip
    objects.append(ObjectSpec("heart", "orange", LETTER, [0.375, -0.25, 0.02], 0.0, "dragged", False))
    # start in frame 0, then frames 4 and 2, then back to 0
    stages = [Stage(6, target=k, xy=list(grid[k])) for k in (4, 2, 0)]
    for k in (4, 2, 0):
        objects[k].role = "base"
    return SceneSpec("pick_in_order_then_restore", "Put {dragged_obj} into ...", objects, stages)


@pytest.fixture
def env_factory():
    envs = []

    def make(task: str) -> MidasEnv:
        envs.append(MidasEnv(task, "L1"))
        return envs[-1]

    yield make
    for env in envs:
        env.close()


def test_description_round_trips_through_json():
    spec = t17_spec()
    again = SceneSpec.from_json(spec.to_json())
    assert again == spec
    assert json.loads(spec.to_json())["stages"][1] == {"object": 6, "target": 2, "xy": [0.375, 0.25], "yaw": None}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["objects"][0].update(shape="teapot"), "object 0: unknown shape 'teapot'"),
        (lambda d: d["objects"][1].update(texture="plaid"), "object 1: unknown texture 'plaid'"),
        (lambda d: d["objects"][2].update(role="boss"), "role 'boss'"),
        (lambda d: d["stages"][0].update(target=9), "stage 0: object index 9"),
        (lambda d: d["stages"][0].update(target=None, xy=None), "stage 0: needs a target object or an xy"),
        (lambda d: d.pop("objects"), "not a scene description"),
    ],
)
def test_bad_description_is_one_clear_error(change, message):
    data = json.loads(put_into_spec().to_json())
    change(data)
    with pytest.raises(ConfigError, match=message):
        SceneSpec.from_dict(data)


def test_midas_builds_the_described_scene(env_factory):
    env = env_factory("visual_manipulation")
    spec = put_into_spec()
    env.reset(seed=3, options={"scene": spec})
    objs = list(env.world.objects.values())
    assert [o.shape.name for o in objs] == ["container", "letter A", "bowl"]
    assert [o.texture.name for o in objs] == ["red", "blue", "green"]
    for o, s in zip(objs, spec.objects):
        pos, yaw = env.world.pose(o.body_id)
        assert np.hypot(*(pos[:2] - s.position[:2])) < 2e-3
        assert abs(np.angle(np.exp(1j * (yaw - s.yaw)))) < 0.02
    assert env.prompt == spec.prompt
    assert env.task.base is objs[0] and env.task.dragged == [objs[1]] and env.task.distractors == [objs[2]]


def test_the_first_observation_shows_objects_at_their_described_height(env_factory):
    """The original's first observation is taken before any physics step (its kitting shapes stand above the
    table); a twin scene draws each object at the height its description gives, and rests it for the physics."""
    env = env_factory("visual_manipulation")
    spec = put_into_spec()
    spec.objects[1].position[2] = 0.0344  # the letter's centre as the original shows it after reset
    env.reset(seed=3, options={"scene": spec})
    letter = list(env.world.objects)[1]
    drawn = env.world.objects[letter].shape.drawn_size(np.asarray(LETTER))[2]
    assert env.world.pose(letter)[0][2] == pytest.approx(drawn / 2, abs=2e-3)  # at rest
    assert env._first_view_lifts()[letter] == pytest.approx(0.0344 - drawn / 2, abs=2e-3)


def test_described_goal_is_the_one_judged(env_factory):
    """The built task succeeds by the description's stages: the dragged letter into the described base."""
    env = env_factory("visual_manipulation")
    env.reset(seed=0, options={"scene": put_into_spec()})
    base, letter, _ = env.world.objects
    action = pick_place_action(env.world, letter, env.world.xy(base))
    _, _, done, _, info = env.step(action)
    assert done and info["success"]


def test_t17_order_comes_from_the_stages(env_factory):
    env = env_factory("pick_in_order_then_restore")
    env.reset(seed=0, options={"scene": t17_spec()})
    bodies = list(env.world.objects)
    heart = bodies[6]
    assert [g.body_id for g in env.task.goals] == [bodies[4], bodies[2], bodies[0]]
    assert {c.body_id for c in env.task.empty} == {bodies[1], bodies[3], bodies[5]}
    # the second goal first is out of order: a failure
    _, _, done, _, info = env.step(pick_place_action(env.world, heart, env.world.xy(bodies[2])))
    assert done and info["failure"]


def one_object_spec(task: str, stages: list[Stage]) -> SceneSpec:
    objects = [ObjectSpec("heart", "red", LETTER, [0.4, -0.2, 0.02], 0.0, "dragged", False),
               ObjectSpec("cross", "blue", [0.128, 0.128, 0.032], [0.6, 0.3, 0.02], 0.0, "distractor", False)]  # fmt: skip
    return SceneSpec(task, "", objects, stages)


@pytest.mark.parametrize("task", ["rearrange", "follow_motion"])
def test_point_goals_are_judged_in_order(env_factory, task):
    """T4's goal place, and T10's path of places: the last stage's point reached in order is a success."""
    stages = [Stage(0, xy=[0.55, -0.1]), Stage(0, xy=[0.55, 0.15])][: 1 if task == "rearrange" else 2]
    env = env_factory(task)
    env.reset(seed=0, options={"scene": one_object_spec(task, stages)})
    heart = list(env.world.objects)[0]
    for k, stage in enumerate(stages):
        _, _, done, _, info = env.step(pick_place_action(env.world, heart, stage.xy))
        assert done == (k == len(stages) - 1) and info["success"] == done and not info["failure"]


def test_an_object_off_the_table_is_spawned_at_its_height():
    """`resting` False (the original's T17 object starts in its container) keeps the described centre height; a
    resting object is put on the table whatever z says."""
    from midas.bench.tasks import make_task
    from midas.bench.tasks.base import Scene
    from midas.bench.twin import build
    from midas.bench.world import World

    spec = t17_spec()
    spec.objects[6].resting = False
    spec.objects[6].position[2] = 0.03
    spec.objects[0].position[2] = 0.2
    world, studio = World(), World(physics=False)
    try:
        build(make_task("pick_in_order_then_restore"), Scene(world, studio, np.random.default_rng(0)), spec)
        bodies = list(world.objects)
        assert world.pose(bodies[6])[0][2] == pytest.approx(0.03)
        assert world.pose(bodies[0])[0][2] < 0.01
    finally:
        world.close()
        studio.close()


def test_task_without_a_builder_or_another_task_is_refused(env_factory):
    env = env_factory("sweep_without_exceeding")
    with pytest.raises(ConfigError, match="no twin scene builder for task 'sweep_without_exceeding'"):
        env.reset(seed=0, options={"scene": put_into_spec()})
    env = env_factory("rotate")
    with pytest.raises(ConfigError, match="is for 'visual_manipulation', the env runs 'rotate'"):
        env.reset(seed=0, options={"scene": put_into_spec()})


def test_sampled_reset_is_unchanged_without_a_description(env_factory):
    a, b = env_factory("visual_manipulation"), env_factory("visual_manipulation")
    a.reset(seed=11)
    b.reset(seed=11, options={})
    assert a.prompt == b.prompt
    assert [a.world.xy(k).tolist() for k in a.world.objects] == [b.world.xy(k).tolist() for k in b.world.objects]


# -- the original's half, on a stand-in ------------------------------------------------------------------------
class StandIn:
    """pybullet bodies with the attributes `read_scene` reads from the original env."""

    def __init__(self) -> None:
        self.client_id = p.connect(p.DIRECT)
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.08, 0.08, 0.025], physicsClientId=self.client_id)
        small = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.04, 0.04, 0.015], physicsClientId=self.client_id)
        # the base's centre of mass 0.01 m off its frame, as the original's bowl and frame URDFs have it
        self.base = p.createMultiBody(0, box, -1, [0.6, 0.2, 0.025], [0, 0, 0, 1],
                                      baseInertialFramePosition=[-0.01, 0, 0], physicsClientId=self.client_id)  # fmt: skip
        self.obj = p.createMultiBody(0.1, small, -1, [0.4, -0.2, 0.016], p.getQuaternionFromEuler([0, 0, 0.5]),
                                     physicsClientId=self.client_id)  # fmt: skip
        self.other = p.createMultiBody(0.1, small, -1, [0.4, 0.3, 0.016], physicsClientId=self.client_id)
        self.meta_info = {"obj_id_to_info": {
            self.base: {"obj_name": "container", "texture_name": "red"},
            self.obj: {"obj_name": "letter A", "texture_name": "blue"},
            self.other: {"obj_name": "heart", "texture_name": "green"},
        }}  # fmt: skip
        goal = ([(self.obj, (0, None))], np.ones((1, 1)), [((0.6, 0.2, 0.02), (0, 0, 0, 1))], False, True, "pose",
                None, 1)  # fmt: skip
        self.task = SimpleNamespace(goals=[goal], distractors=[(self.other, (0, None))])
        self.prompt = "Put the {dragged_obj_1} into the {base_obj}."

    def close(self) -> None:
        p.disconnect(self.client_id)


@pytest.fixture
def stand_in():
    raw = StandIn()
    yield raw
    raw.close()


def test_reader_finds_roles_goal_and_poses(stand_in):
    spec = read_scene(stand_in, "visual_manipulation")
    assert [o.role for o in spec.objects] == ["base", "dragged", "distractor"]
    assert [o.fixed for o in spec.objects] == [True, False, False]
    assert spec.stages == [Stage(object=1, target=0, xy=[0.6, 0.2], yaw=0.0)]
    assert spec.objects[0].position[:2] == pytest.approx([0.6, 0.2], abs=1e-6)  # the frame, not the mass centre
    assert spec.objects[1].yaw == pytest.approx(0.5, abs=1e-6)
    assert spec.objects[0].size == pytest.approx([0.16, 0.16, 0.05], abs=1e-3)  # the container's side from its box


def test_reader_refuses_zone_goals_and_unknown_objects(stand_in):
    stand_in.task.goals = [(*stand_in.task.goals[0][:5], "zone", None, 1)]
    with pytest.raises(ConfigError, match="judges it by 'zone'"):
        read_scene(stand_in, "sweep_without_exceeding")
    stand_in.meta_info["obj_id_to_info"][stand_in.other]["obj_name"] = "black fedora"
    with pytest.raises(ConfigError, match="has no midas twin: unknown shape 'black fedora'"):
        read_scene(stand_in, "visual_manipulation")


def test_link_origin_undoes_the_mass_offset_at_any_yaw(stand_in):
    p.resetBasePositionAndOrientation(stand_in.base, [0.5, 0.0, 0.025], p.getQuaternionFromEuler([0, 0, np.pi / 2]),
                                      physicsClientId=stand_in.client_id)  # fmt: skip
    pos = p.getBasePositionAndOrientation(stand_in.base, physicsClientId=stand_in.client_id)[0]
    assert link_origin(p, stand_in.client_id, stand_in.base) == pytest.approx([pos[0], pos[1] + 0.01], abs=1e-6)


def test_nominal_size_draws_what_the_original_draws():
    assert nominal_size("letter A", (0.3, 0.3), 0.0) == pytest.approx(LETTER)  # fixed size: its own
    assert nominal_size("hexagon", (0.5, 0.5), 0.0) == pytest.approx([0.136, 0.136, 0.034])  # drawn fixed: middle
    side = 0.16 * (np.cos(0.4) + np.sin(0.4))
    assert nominal_size("container", (side, side), 0.4) == pytest.approx([0.16, 0.16, 0.05])


# -- the comparison script -------------------------------------------------------------------------------------
def test_perturbed_sequences_change_what_they_say():
    spec = put_into_spec()
    spec.objects.append(ObjectSpec("heart", "red", LETTER, [0.3, 0.4, 0.02], 0.0, "distractor", False))
    a = {"pose0_position": np.array([0.4, -0.22]), "pose0_rotation": np.array([0, 0, 0, 1.0]),
         "pose1_position": np.array([0.6, 0.2]), "pose1_rotation": np.array([0, 0, 0, 1.0])}  # fmt: skip
    b = {k: v + 0.01 for k, v in a.items()}
    out = twins.variants(spec, [a, b])
    assert set(out) == {"wrong object", "wrong container", "skipped step", "out of workspace"}
    assert out["wrong container"][0]["pose1_position"] == pytest.approx([0.4, 0.25])  # the distractor bowl
    assert out["skipped step"] == [b]
    # picked 0.02 m short of its centre in y: placed on the y = 0.5 edge, the letter's centre ends 0.02 m outside
    assert out["out of workspace"][0]["pose1_position"] == pytest.approx([0.6, 0.5])
    a["pose0_position"] = np.array([0.4, -0.2])  # picked at its centre: no place lands it outside
    assert "out of workspace" not in twins.variants(spec, [a, b])
    assert out["wrong object"][0]["pose0_position"] == pytest.approx([0.3, 0.4])  # the loose distractor
    assert twins.outcome({"success": False, "failure": False}, True) == "ended"
    assert twins.outcome({"success": False, "failure": True}, True) == "failure"


@pytest.mark.slow
def test_twin_oracle_agrees_on_the_original():
    """The real thing, where the original is installed: T16's oracle gives the same outcome on both sides."""
    pytest.importorskip("vima_bench")
    result = twins.run_task("manipulate_old_neighbor", "L1", 1, lambda s: None)
    assert not result.skipped
    oracle = [e for e in result.episodes if e.sequence == "oracle"]
    assert oracle and oracle[0].vima[-1] == "success" and oracle[0].agrees


def test_saved_results_print_the_same_table(tmp_path, capsys):
    result = twins.TaskResult("rotate", [twins.Episode("oracle", ["success"], ["success"], 0.001),
                                         twins.Episode("wrong object", ["failure"], ["continue"], 0.002)])  # fmt: skip
    path = str(tmp_path / "twins.json")
    twins.save([result], path)
    assert twins.load(path) == [result]
    twins.print_table(twins.load(path), 1, "L1", float("nan"))
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| T3"))
    assert row.startswith("| T3 rotate | 2 | 50 | 1/1 | 0/1 |")
