"""Scenes built from an explicit description instead of a seed: the midas half of a twin episode.

A twin episode runs one scene in both simulators (the original VIMA-Bench and midas.bench) and steps both with the
same actions, so that any difference in outcome is a difference of rules or physics, never of sampling
(benchmarks/twins.py, docs/benchmark.md "Twin episodes"). `SceneSpec` is that scene as plain data: every object's
shape and texture (VIMA's names, which midas uses too), nominal size, pose and role, and the task's goal as a list
of stages (which object goes where, in which order) plus the task's own parameters (e.g. T3's angle).
`MidasEnv.reset(options={"scene": spec})` builds it: the objects are spawned exactly as described and the task's
state (what its `check` reads) is set from the stages by the task's entry in `ADOPTERS` instead of being drawn.

The prompt is the description's text; prompt images are not rendered (a twin episode replays actions, it does not
ask a policy). Tasks without an adopter are refused with a one-line error naming the ones that have one."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from midas.bench.assets import get_shape, get_texture
from midas.bench.tasks.base import Scene, Task, wrap_angle
from midas.bench.world import WorldObject
from midas.errors import ConfigError

ROLES = ("dragged", "base", "distractor", "other")


@dataclass
class ObjectSpec:
    """One object: `position` is its centre (x, y, z) in m, z only used when it does not rest on the table
    (`resting` False, e.g. an object that starts inside a container); `yaw` in radians about z."""

    shape: str
    texture: str
    size: list[float]
    position: list[float]
    yaw: float
    role: str
    fixed: bool
    resting: bool = True


@dataclass
class Stage:
    """One goal of the task, in order: `object` (an index into `SceneSpec.objects`) must reach `target` (the index of
    the object it goes into), or the point `xy` when the goal is a place and not an object; `yaw` when the goal
    also fixes the object's rotation."""

    object: int
    target: int | None = None
    xy: list[float] | None = None
    yaw: float | None = None


@dataclass
class SceneSpec:
    task: str
    prompt: str
    objects: list[ObjectSpec]
    stages: list[Stage]
    params: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @staticmethod
    def from_dict(data: dict) -> SceneSpec:
        try:
            objects = [ObjectSpec(**o) for o in data["objects"]]
            stages = [Stage(**s) for s in data["stages"]]
            spec = SceneSpec(data["task"], data["prompt"], objects, stages, dict(data.get("params", {})))
        except (KeyError, TypeError) as err:
            raise ConfigError(f"not a scene description: {err}") from err
        spec.validate()
        return spec

    @staticmethod
    def from_json(text: str) -> SceneSpec:
        return SceneSpec.from_dict(json.loads(text))

    def validate(self) -> None:
        """Names, roles and indices checked up front, so a bad description fails in one line before any spawn."""
        for k, o in enumerate(self.objects):
            try:
                get_shape(o.shape), get_texture(o.texture)
            except KeyError as err:
                raise ConfigError(f"object {k}: {err.args[0]}") from None
            if o.role not in ROLES:
                raise ConfigError(f"object {k}: role {o.role!r} is not one of {', '.join(ROLES)}")
            if len(o.size) != 3 or len(o.position) != 3:
                raise ConfigError(f"object {k}: size and position need 3 numbers each")
        for k, s in enumerate(self.stages):
            for index in (s.object, s.target):
                if index is not None and not 0 <= index < len(self.objects):
                    raise ConfigError(f"stage {k}: object index {index} is not in 0..{len(self.objects) - 1}")
            if s.target is None and s.xy is None:
                raise ConfigError(f"stage {k}: needs a target object or an xy")

    def indices(self, role: str) -> list[int]:
        return [k for k, o in enumerate(self.objects) if o.role == role]


def spawn(scene: Scene, spec: SceneSpec) -> list[WorldObject]:
    """Every described object, in order (body ids follow the description's order from 2, as in a sampled scene)."""
    out = []
    for o in spec.objects:
        obj = scene.world.spawn(
            get_shape(o.shape), get_texture(o.texture), np.asarray(o.size, np.float64), (o.position[0], o.position[1]),
            o.yaw, fixed=o.fixed, role=o.role, z=None if o.resting else float(o.position[2]),
        )  # fmt: skip
        # the original's first observation shows it at the described height (its AABB's centre), resting or not
        obj.shown_bottom = float(o.position[2] - obj.shape.drawn_size(obj.size)[2] / 2)
        scene.reserve(o.position[:2], obj.size)
        out.append(obj)
    return out


def target_xy(objs: list[WorldObject], scene: Scene, stage: Stage) -> tuple[float, float]:
    if stage.target is not None:
        x, y = scene.world.xy(objs[stage.target].body_id)
        return float(x), float(y)
    assert stage.xy is not None  # validate() refuses a stage with neither
    return float(stage.xy[0]), float(stage.xy[1])


# -- adopters: a task's state from the description's stages ---------------------------------------------------
Adopter = Callable[[Any, Scene, SceneSpec, list[WorldObject]], None]


def _put_into(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T1, T2, T6-T8 (PutIntoTask): every stage's object into the first stage's target; the distractors as
    described."""
    base = objs[spec.stages[0].target] if spec.stages[0].target is not None else None
    if base is None:
        raise ConfigError(f"{spec.task}: the first stage needs a target object (the base)")
    task.setup_put(scene, base, [objs[s.object] for s in spec.stages], [objs[k] for k in spec.indices("distractor")])


def _put_all_matching(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T14, T15: as T1, with the task's ε for the base (smaller for a bowl)."""
    from midas.bench.tasks.same_texture import BOWL_EPS

    _put_into(task, scene, spec, objs)
    task.pos_eps = BOWL_EPS if task.base.shape.name == "bowl" else type(task).pos_eps


def _rearrange(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T4, T5: the first stage of each object is its goal pose; T5 then restores every one to where it starts."""
    firsts: dict[int, Stage] = {}
    for s in spec.stages:
        firsts.setdefault(s.object, s)
    task.dragged = [objs[k] for k in firsts]
    task.goals = [(np.asarray(target_xy(objs, scene, s)), float(s.yaw or 0.0)) for s in firsts.values()]
    task.distractors = [objs[k] for k in spec.indices("distractor")]
    task.conflict = False
    if task.name == "rearrange_then_restore":
        task.starts = [scene.world.pose(o.body_id) for o in task.dragged]
        task.restore_order = list(range(len(task.dragged)))


def _old_neighbor(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T16: stage 0 is the first object, stage 1 its old neighbour, both into the same base."""
    _put_into(task, scene, spec, objs)
    task.first, task.neighbour = objs[spec.stages[0].object], objs[spec.stages[1].object]


def _in_order_then_restore(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T17: one object visits the stages' containers in order (the last is where it started); every other
    container of the scene is one it must never enter."""
    task.obj = objs[spec.stages[0].object]
    task.containers = [o for o in objs if o.fixed]
    task.goals = [objs[s.target] for s in spec.stages]  # type: ignore[index]
    task.empty = [c for c in task.containers if all(c is not g for g in task.goals)]
    task.stage = 0


def _rotate(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T3: the goal is a pose, the object's own place turned by the description's target yaw."""
    stage = spec.stages[0]
    task.target = objs[stage.object]
    others = spec.indices("distractor")
    task.distractor = objs[others[0]] if others else None
    task.angle = int(spec.params.get("angle", 0))
    task.goal_xy = np.asarray(target_xy(objs, scene, stage))
    task.goal_yaw = wrap_angle(float(stage.yaw if stage.yaw is not None else 0.0))


def _twist(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T9: each stage is one target's pose, its own place turned by the angle."""
    task.targets = [objs[s.object] for s in spec.stages]
    task.distractors = [objs[k] for k in spec.indices("distractor")]
    task.angle = int(spec.params.get("angle", 0))
    task.goals = [(np.asarray(target_xy(objs, scene, s)), wrap_angle(float(s.yaw or 0.0))) for s in spec.stages]


def _follow_motion(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T10: the mover visits the stages' points in order."""
    from midas.bench.tasks.imitation import Target

    task.max_steps = len(spec.stages)
    task.mover = objs[spec.stages[0].object]
    others = spec.indices("distractor")
    task.distractor = objs[others[0]] if others else None
    start = (Target(task.mover, tuple(float(v) for v in scene.world.xy(task.mover.body_id))),)
    task.set_sequence(start, [(Target(task.mover, target_xy(objs, scene, s)),) for s in spec.stages])


def _follow_order(task: Any, scene: Scene, spec: SceneSpec, objs: list[WorldObject]) -> None:
    """T11: each stage stacks one piece onto the pile at its xy; the task's goal states follow from the moves.

    The pieces are every loose object of the moved pieces' shape (T11's pieces share one shape, its distractor has
    another), not only the "dragged" ones: a piece that never moves is a piece of a pile, in the goal states and in
    the frames, and the original's description names only the moved ones as goal objects."""
    from midas.bench.tasks.follow_order import SLOTS, apply_move

    shape = spec.objects[spec.stages[0].object].shape
    task.pieces = [objs[k] for k, o in enumerate(spec.objects) if not o.fixed and o.shape == shape]
    others = [k for k, o in enumerate(spec.objects) if not o.fixed and o.shape != shape]
    task.distractor = objs[others[0]] if others else None
    slot_of = {id(p): int(np.argmin([np.hypot(*(scene.world.xy(p.body_id) - s)) for s in SLOTS])) for p in task.pieces}
    piles = tuple(tuple(k for k, p in enumerate(task.pieces) if slot_of[id(p)] == s) for s in range(len(SLOTS)))
    moves, history = [], [piles]
    for stage in spec.stages:
        piece = next(k for k, p in enumerate(task.pieces) if p is objs[stage.object])
        src = next(s for s, pile in enumerate(history[-1]) if piece in pile)
        dst = int(np.argmin([np.hypot(*(np.asarray(target_xy(objs, scene, stage)) - s)) for s in SLOTS]))
        moves.append((src, dst))
        history.append(apply_move(history[-1], (src, dst)))
    task.moves, task.history = moves, history
    states = [task._state(p) for p in history]
    task.set_sequence(states[0], states[1:])


ADOPTERS: dict[str, Adopter] = {
    "visual_manipulation": _put_into,
    "scene_understanding": _put_into,
    "novel_adj": _put_into,
    "novel_noun": _put_into,
    "novel_adj_and_noun": _put_into,
    "same_texture": _put_all_matching,
    "same_shape": _put_all_matching,
    "rearrange": _rearrange,
    "rearrange_then_restore": _rearrange,
    "rotate": _rotate,
    "twist": _twist,
    "follow_motion": _follow_motion,
    "follow_order": _follow_order,
    "manipulate_old_neighbor": _old_neighbor,
    "pick_in_order_then_restore": _in_order_then_restore,
}


def build(task: Task, scene: Scene, spec: SceneSpec | dict) -> None:
    """Build `spec` in `scene` and set `task`'s state from it: what `MidasEnv.reset(options={"scene": ...})` does in
    place of `task.begin`, which would sample."""
    if isinstance(spec, dict):
        spec = SceneSpec.from_dict(spec)
    spec.validate()
    adopter = ADOPTERS.get(task.name)
    if adopter is None:
        raise ConfigError(f"no twin scene builder for task {task.name!r}; there is one for: {', '.join(ADOPTERS)}")
    if spec.task != task.name:
        raise ConfigError(f"the scene description is for {spec.task!r}, the env runs {task.name!r}")
    task.scene = scene
    task.max_steps = task.oracle_max_steps
    objs = spawn(scene, spec)
    adopter(task, scene, spec, objs)
    task.start_progress()  # as `begin` does after `reset`: the rules' per-episode state (Task.start_progress)
    task.prompt, task.prompt_assets = spec.prompt, {}
