"""The Gymnasium environment: VIMA-Bench's observation, prompt and action structures on the Gymnasium API.

`reset(seed=...) -> (obs, info)` and `step(action) -> (obs, reward, terminated, truncated, info)`, with VIMA's
`info["success"]` / `info["failure"]`, `env.prompt`, `env.prompt_assets` and `env.meta_info`. The reward is 1.0 on
the step that succeeds and 0.0 otherwise (VIMA's tasks are judged by success alone). Episodes are truncated by the
env itself at the oracle's max steps + 2, VIMA's evaluation limit (../shared/spec/vima-bench.md §8): the limit is
a property of the task class, which `import midas.bench` must not load (it would pull in pybullet to register the
ids), so the registered specs leave `max_episode_steps` unset and `env.unwrapped.step_limit` gives it.
`render_mode="rgb_array"` makes `render()` return the front and top views side by side, (H, 2W, 3) uint8."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from midas.bench import primitives
from midas.bench.constants import END_EFFECTORS, IMAGE_HEIGHT, IMAGE_WIDTH
from midas.bench.partitions import resolve_partition, task_kwargs
from midas.bench.tasks import Scene, make_task, resolve_task
from midas.bench.tasks.base import SamplingError
from midas.bench.world import World
from midas.contract import ACTION_HIGH, ACTION_KEYS, ACTION_LOW, BONUS_STEPS, MIN_QUATERNION_NORM, VIEWS, is_rotation

RESET_TRIES = 10
ON_TABLE = 2e-3  # m: an object whose bottom is this low after reset stands on the table, not on or in another
MIN_LIFT = 1e-3  # m: a first-view lift below this is a rounding of the two simulators' rest heights, not drawn


def _image_space(channels: int | None) -> spaces.Box:
    shape = (IMAGE_HEIGHT, IMAGE_WIDTH) if channels is None else (channels, IMAGE_HEIGHT, IMAGE_WIDTH)
    return spaces.Box(0, 255, shape, np.uint8)


class MidasEnv(gym.Env):
    """One task at one partition. `clip_actions=True` clips out-of-bounds actions instead of raising."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}  # one frame per action: a pick-and-place is ~0.5 s

    def __init__(
        self,
        task: str,
        partition: str = "L1",
        *,
        clip_actions: bool = False,
        task_kwargs_override: dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; valid: {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.task_name = resolve_task(task)
        self.partition = resolve_partition(partition)
        kwargs = task_kwargs(self.partition, self.task_name)
        kwargs.update(task_kwargs_override or {})
        self.task = make_task(self.task_name, **kwargs)
        self.clip_actions = clip_actions
        self.world = World()
        self.studio = World(physics=False)
        self.scene: Scene | None = None
        self._first_view = False  # True between reset and the first step (`_first_view_lifts`)
        self.elapsed_steps = 0
        self.seed_used: int | None = None
        self._meta: dict[str, Any] = {}
        self.observation_space = spaces.Dict(
            {
                "rgb": spaces.Dict({v: _image_space(3) for v in VIEWS}),
                "segm": spaces.Dict({v: _image_space(None) for v in VIEWS}),
                "ee": spaces.Discrete(2),
            }
        )
        self.action_space = spaces.Dict(
            {
                "pose0_position": spaces.Box(ACTION_LOW, ACTION_HIGH, (2,), np.float32),
                "pose0_rotation": spaces.Box(-1.0, 1.0, (4,), np.float32),
                "pose1_position": spaces.Box(ACTION_LOW, ACTION_HIGH, (2,), np.float32),
                "pose1_rotation": spaces.Box(-1.0, 1.0, (4,), np.float32),
            }
        )

    # -- VIMA structures -----------------------------------------------------------------------------------------
    @property
    def prompt(self) -> str:
        return self.task.prompt

    @property
    def prompt_assets(self) -> dict:
        return self.task.prompt_assets

    @property
    def meta_info(self) -> dict:
        return self._meta

    @property
    def max_steps(self) -> int:
        """The oracle's step budget for this episode (read after reset, as VIMA does)."""
        return self.task.max_steps

    @property
    def step_limit(self) -> int:
        """VIMA's evaluation cap: max steps + 2, with max steps read when the task is *built* (so T10, whose
        oracle budget drops from 4 to 2 at reset, is capped at 6, as in VIMA's TimeLimitWrapper; §8)."""
        return type(self.task).oracle_max_steps + BONUS_STEPS

    # -- Gymnasium API -------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Sample the episode's scene from `seed`, or build `options["scene"]` (a `midas.bench.twin.SceneSpec` or
        its dict) as described: the midas half of a twin episode."""
        super().reset(seed=seed)
        base_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        described = (options or {}).get("scene")
        if described is not None:  # a twin episode: the scene as described, nothing sampled (midas.bench.twin)
            from midas.bench import twin

            self.world.reset()
            self.scene = Scene(self.world, self.studio, np.random.default_rng(base_seed))
            twin.build(self.task, self.scene, described)
        else:
            self._sample(base_seed)
        self.world.settle()
        self._first_view = True
        self.elapsed_steps = 0
        self.seed_used = base_seed
        self._meta = {
            "end_effector_type": self.task.end_effector,
            "n_objects": len(self.world.objects),
            "difficulty": "easy",
            "views": list(VIEWS),
            "modalities": ["rgb", "segm"],
            "seed": base_seed,
            "action_bounds": {"low": ACTION_LOW.copy(), "high": ACTION_HIGH.copy()},
            "robot_components": [],
            "obj_id_to_info": {bid: o.info() for bid, o in self.world.objects.items()},
            "task": self.task_name,
            "partition": self.partition,
        }
        return self._observe(), {"prompt": self.prompt, "success": False, "failure": False}

    def _sample(self, base_seed: int) -> None:
        last_error: Exception | None = None
        for attempt in range(RESET_TRIES):
            rng = np.random.default_rng(base_seed if attempt == 0 else [base_seed, attempt])
            self.world.reset()
            self.scene = Scene(self.world, self.studio, rng)
            try:
                self.task.begin(self.scene)
                return
            except SamplingError as err:  # VIMA retries a failed reset; we keep the seed and derive a new stream
                last_error = err
        raise RuntimeError(f"{self.task_name}: could not sample a scene for seed {base_seed}: {last_error}")

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]:
        if self.scene is None:
            raise RuntimeError("call reset() before step()")
        action = self._validate(action)
        if self.task.end_effector == "suction":
            result = primitives.pick_place(
                self.world, action["pose0_position"], action["pose0_rotation"],
                action["pose1_position"], action["pose1_rotation"],
            )  # fmt: skip
        else:
            scene = self.scene
            result = primitives.push(
                self.world,
                action["pose0_position"],
                action["pose1_position"],
                step_hook=lambda: self.task.on_sim_step(scene),
            )
        self.elapsed_steps += 1
        self._first_view = False
        success, failure = self.task.check(self.scene)
        truncated = not (success or failure) and self.elapsed_steps >= self.step_limit
        info = {"prompt": self.prompt, "success": success, "failure": failure, "sim_steps": result.sim_steps}
        return self._observe(), float(success), bool(success or failure), bool(truncated), info

    def oracle_action(self) -> dict | None:
        """The task oracle's next action for the current state (None when it has nothing left to do)."""
        if self.scene is None:
            raise RuntimeError("call reset() before oracle_action()")
        return self.task.oracle(self.scene)

    def render(self) -> np.ndarray | None:
        """The front | top views of the current state for render_mode "rgb_array"; None without a render mode,
        as Gymnasium specifies."""
        if self.render_mode is None:
            return None
        obs = self._observe()
        return np.concatenate([obs["rgb"]["front"], obs["rgb"]["top"]], axis=2).transpose(1, 2, 0)

    def close(self) -> None:
        self.world.close()
        self.studio.close()

    # -- internals -----------------------------------------------------------------------------------------------
    def _observe(self) -> dict:
        rgb, segm = {}, {}
        with self.world.raised(self._first_view_lifts() if self._first_view else {}):
            for view in VIEWS:
                rgb[view], segm[view] = self.world.render(view)
        return {"rgb": rgb, "segm": segm, "ee": END_EFFECTORS[self.task.end_effector]}

    def _first_view_lifts(self) -> dict[int, float]:
        """How far each object is drawn above where it rests in the observation after reset: the original renders
        that one before any physics step, with every object where it spawned it, so its kitting shapes on the table
        stand `ShapeSpec.spawn_lift` (half their nominal height) above it, and the first action drops them (as in
        VIMA-Data's first frames). Only the picture moves: the physics, the oracle and the rules see the scene at
        rest (SCENE_VERSION 9)."""
        lifts = {}
        for body, obj in self.world.objects.items():
            bottom = float(self.world.pose(body)[0][2] - obj.shape.drawn_size(obj.size)[2] / 2)
            if obj.shown_bottom is not None:
                lift = obj.shown_bottom - bottom
            elif bottom < ON_TABLE:
                lift = obj.shape.spawn_lift(obj.size)
            else:
                continue
            if lift > MIN_LIFT:
                lifts[body] = lift
        return lifts

    def _validate(self, action: dict) -> dict[str, np.ndarray]:
        """Shape, finiteness and bounds of every key; a clear ValueError (or clipping when asked).

        Rotations are not normalised here but taken as q / |q|, as VIMA-Bench takes them (it hands them to
        pybullet unchanged, and VIMA's decoded w = 1 is 0.96); so a valid action reaches the simulator exactly
        as given. A quaternion too short to have a direction (`is_rotation`: norm below MIN_QUATERNION_NORM,
        e.g. all zeros) would put NaN into pybullet, and is refused."""
        if not isinstance(action, dict):
            raise ValueError(f"action must be a dict with keys {ACTION_KEYS}, got {type(action).__name__}")
        missing = [k for k in ACTION_KEYS if k not in action]
        if missing:
            raise ValueError(f"action is missing {missing}; expected keys {ACTION_KEYS}")
        out = {}
        for key in ACTION_KEYS:
            space = self.action_space[key]
            value = np.asarray(action[key], dtype=np.float32)
            if value.shape != space.shape:
                raise ValueError(f"action[{key!r}] has shape {value.shape}, expected {space.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"action[{key!r}] = {value.tolist()} is not finite")
            low, high = space.low, space.high
            if np.any(value < low - 1e-6) or np.any(value > high + 1e-6):
                if not self.clip_actions:
                    raise ValueError(
                        f"action[{key!r}] = {np.round(value, 4).tolist()} is outside the bounds "
                        f"low={low.tolist()} high={high.tolist()} (pass clip_actions=True to clip)"
                    )
                value = np.clip(value, low, high)
            if key.endswith("rotation") and not is_rotation(value):
                raise ValueError(
                    f"action[{key!r}] = {np.round(value, 4).tolist()} is not a rotation: a quaternion (x, y, z, w) "
                    f"needs a norm of at least {MIN_QUATERNION_NORM} (identity is [0, 0, 0, 1])"
                )
            out[key] = value
        return out


def make_env(task: str, partition: str = "L1", **kwargs: Any) -> MidasEnv:
    return MidasEnv(task, partition, **kwargs)
