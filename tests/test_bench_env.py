"""The Gymnasium env: structures, determinism, bad actions, oracle success, robustness to random actions."""

import re

import gymnasium
import numpy as np
import pytest

import midas.bench  # noqa: F401  (registers the gymnasium ids)
from midas.bench.env import MidasEnv
from midas.bench.runner import random_action, run_episode
from midas.contract import EVAL_SEED_BASE

FOUNDATION_TASKS = ["visual_manipulation", "rotate", "rearrange", "sweep_without_exceeding"]


@pytest.fixture(scope="module", params=FOUNDATION_TASKS)
def env(request):
    e = MidasEnv(request.param, "L1")
    yield e
    e.close()


def test_observation_prompt_and_meta_structure(env):
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for view in ("front", "top"):
        assert obs["rgb"][view].shape == (3, 128, 256) and obs["rgb"][view].dtype == np.uint8
        assert obs["segm"][view].shape == (128, 256) and obs["segm"][view].dtype == np.uint8
    meta = env.meta_info
    assert meta["end_effector_type"] in ("suction", "spatula")
    assert obs["ee"] == (0 if meta["end_effector_type"] == "suction" else 1)
    ids = list(meta["obj_id_to_info"])
    assert ids == sorted(ids) and min(ids) >= 2 and meta["n_objects"] == len(ids)
    for oid in ids:  # every object is visible in the top view with its own id
        assert (obs["segm"]["top"] == oid).sum() > 0, meta["obj_id_to_info"][oid]["obj_name"]
    assert set(np.unique(obs["segm"]["top"])) <= {0, 1, *ids}
    assert (obs["segm"]["top"] == 1).mean() > 0.5  # the workspace plate fills most of the top view
    # every placeholder has an asset and vice versa
    names = set(re.findall(r"\{([^}]+)\}", env.prompt))
    assert names == set(env.prompt_assets)
    for name, asset in env.prompt_assets.items():
        kind = asset["placeholder_type"]
        for view in ("front", "top"):
            assert asset["rgb"][view].shape == (3, 128, 256)
            seg = asset["segm"][view]
            if kind == "object":
                assert set(np.unique(seg)) <= {0, 255} and (seg == 0).any(), name
            else:
                assert {o["obj_id"] for o in asset["segm"]["obj_info"]} <= set(np.unique(seg))
    assert info == {"prompt": env.prompt, "success": False, "failure": False}


def test_same_seed_gives_identical_observations(env):
    a, _ = env.reset(seed=11)
    prompt_a = env.prompt
    env.reset(seed=12)
    b, _ = env.reset(seed=11)
    assert env.prompt == prompt_a
    for view in ("front", "top"):
        assert np.array_equal(a["rgb"][view], b["rgb"][view]) and np.array_equal(a["segm"][view], b["segm"][view])


def test_oracle_solves_a_few_seeds(env):
    wins = [run_episode(env, EVAL_SEED_BASE + s)[0].success for s in range(5)]
    assert sum(wins) >= 4, wins


def test_bad_actions_raise_clear_errors(env):
    env.reset(seed=0)
    good = random_action(np.random.default_rng(0))
    bad = dict(good, pose0_position=np.array([0.9, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"pose0_position.*outside the bounds.*0\.25"):
        env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(dict(good, pose1_rotation=np.zeros(3, np.float32)))
    with pytest.raises(ValueError, match="not finite"):
        env.step(dict(good, pose1_position=np.array([np.nan, 0.0], np.float32)))
    with pytest.raises(ValueError, match="missing"):
        env.step({"pose0_position": good["pose0_position"]})
    with pytest.raises(ValueError, match=r"pose1_rotation.*\[0\.0, 0\.0, 0\.0, 0\.0\] is not a rotation"):
        env.step(dict(good, pose1_rotation=np.zeros(4, np.float32)))
    with pytest.raises(ValueError, match=r"pose0_rotation.*is not a rotation"):
        env.step(dict(good, pose0_rotation=np.array([0.0, 0.0, 0.0, 0.05], np.float32)))


def test_a_non_unit_rotation_is_taken_as_its_direction(env):
    """VIMA's decoded quaternions are not unit (w = 1 decodes to 0.96): they must run, and give finite poses."""
    env.reset(seed=0)
    action = dict(random_action(np.random.default_rng(1)), pose1_rotation=np.array([0, 0, 0.16, 0.96], np.float32))
    obs, *_ = env.step(action)
    assert env.observation_space.contains(obs)


def test_clip_actions_clips_to_the_bounds_where_the_default_refuses():
    action = None
    for clip in (False, True):
        env = MidasEnv("visual_manipulation", "L1", clip_actions=clip)
        try:
            env.reset(seed=0)
            action = random_action(np.random.default_rng(0))
            action["pose1_position"] = np.array([5.0, -5.0], np.float32)
            if not clip:
                with pytest.raises(ValueError, match="outside the bounds"):
                    env.step(action)
                continue
            low, high = env.action_space["pose1_position"].low, env.action_space["pose1_position"].high
            assert env._validate(action)["pose1_position"].tolist() == [high[0], low[1]]
            obs, _, _, _, info = env.step(action)  # executes the clipped place
            assert env.observation_space.contains(obs) and info["sim_steps"] > 0
        finally:
            env.close()


def test_random_actions_never_crash_or_hang(env):
    rng = np.random.default_rng(1)
    env.reset(seed=1)
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(random_action(rng))
        assert info["sim_steps"] < 5000  # the simulated-step cap holds
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            env.reset(seed=int(rng.integers(1000)))


def test_truncation_at_max_steps_plus_two():
    env = MidasEnv("rotate", "L1")
    try:
        env.reset(seed=5)
        noop = {
            "pose0_position": np.array([0.26, -0.49], np.float32),
            "pose0_rotation": np.array([0, 0, 0, 1], np.float32),
            "pose1_position": np.array([0.26, -0.49], np.float32),
            "pose1_rotation": np.array([0, 0, 0, 1], np.float32),
        }
        flags = [env.step(noop)[3] for _ in range(env.max_steps + 2)]
        assert flags[-1] and not any(flags[:-1])
    finally:
        env.close()


def test_gymnasium_registration():
    env = gymnasium.make("midas/rotate-v0", partition="L1")
    obs, info = env.reset(seed=0)
    assert "rgb" in obs and "success" in info
    assert env.spec is not None and not env.spec.disable_env_checker
    env.close()


REGISTERED = sorted(i for i in gymnasium.registry if i.startswith("midas/"))


@pytest.mark.parametrize("env_id", REGISTERED)
def test_check_env_passes_for_every_registered_id(env_id):
    """Gymnasium's own checker (reset determinism, spaces, step and render contracts); the only warning allowed
    is its advice to normalise Box bounds, which VIMA's metre-valued action bounds deliberately ignore."""
    import warnings

    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(env_id, render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
            check_env(env.unwrapped)
    finally:
        env.close()


def test_render_mode_reward_and_fps():
    assert len(REGISTERED) == 21
    env = gymnasium.make("midas/visual_manipulation-v0", render_mode="rgb_array")
    try:
        env.reset(seed=EVAL_SEED_BASE)
        frame = env.render()
        obs = env.unwrapped._observe()
        assert frame.shape == (obs["rgb"]["front"].shape[1], 2 * obs["rgb"]["front"].shape[2], 3)
        assert (frame[:, frame.shape[1] // 2 :] == obs["rgb"]["top"].transpose(1, 2, 0)).all()
        assert env.metadata["render_fps"] > 0
        rewards, success = [], False
        while not success:
            _, reward, terminated, truncated, info = env.step(env.unwrapped.oracle_action())
            rewards.append(reward)
            success = info["success"]
            assert success or not (terminated or truncated)
        assert rewards[-1] == 1.0 and all(r == 0.0 for r in rewards[:-1])
    finally:
        env.close()
    assert MidasEnv("rotate").render() is None  # no render mode: nothing rendered, as Gymnasium specifies
    with pytest.raises(ValueError, match="render_mode 'human' is not supported"):
        MidasEnv("rotate", render_mode="human")


def test_unknown_names_list_valid_ones():
    with pytest.raises(ValueError, match="valid tasks: .*visual_manipulation"):
        MidasEnv("no_such_task")
    with pytest.raises(ValueError, match="valid partitions: .*placement_generalization"):
        MidasEnv("rotate", "L9")


def _front_row(obs: dict, body: int) -> float:
    rows = np.nonzero(obs["segm"]["front"] == body)[0]
    return float(rows.min() + rows.max()) / 2


def test_the_first_observation_shows_kit_shapes_where_the_original_spawns_them():
    """The original renders its first observation before any physics step, so its kitting shapes stand half their
    nominal height above the table and drop at the first action (VIMA-Data's unmoved letters are 2.5-3 px lower
    in the front view of its second frame). midas draws that picture and keeps the physics at rest: the unmoved
    distractor is higher at reset than after the first step, observing moves nothing, and a container is not
    lifted."""
    env = MidasEnv("visual_manipulation", "L1")
    try:
        obs, _ = env.reset(seed=EVAL_SEED_BASE + 1)
        world = env.world
        distractor = next(b for b, o in world.objects.items() if o.role == "distractor")
        kit = world.objects[distractor]
        assert kit.shape.origin_at_bottom
        lifts = env._first_view_lifts()
        assert lifts[distractor] == pytest.approx(kit.size[2] / 2)
        assert all(world.objects[b].shape.origin_at_bottom for b in lifts)  # no container, bowl or block
        poses = {b: world.pose(b)[0].copy() for b in world.objects}
        again = env._observe()
        assert np.array_equal(again["rgb"]["front"], obs["rgb"]["front"])  # still the first view
        assert all(np.array_equal(world.pose(b)[0], poses[b]) for b in world.objects)  # and nothing moved
        after, *_ = env.step(env.oracle_action())
        assert _front_row(after, distractor) - _front_row(obs, distractor) >= 2.0
    finally:
        env.close()


def test_scene_pictures_draw_kit_shapes_at_the_original_spawn_height():
    """The original renders a scene placeholder (rearrange's goal, twist's frames) without simulating it, so its
    kitting shapes stand half their nominal height above the table there too; a block's origin is its centre, so it
    rests as before."""
    from midas.bench.assets import get_shape, get_texture
    from midas.bench.tasks.base import ObjectDraw

    env = MidasEnv("rearrange", "L1")
    try:
        env.reset(seed=EVAL_SEED_BASE)
        scene = env.scene
        for name, lifted in (("letter T", True), ("block", False)):
            shape, tex = get_shape(name), get_texture("red")
            size = np.asarray(shape.size_low, np.float64)
            rest = float(shape.drawn_size(size)[2] / 2 + 1e-4)
            rows = []
            for z in (None, rest):
                asset = scene.scene_asset([ObjectDraw(shape, tex, size, (0.5, 0.0), z=z)])
                body = asset["segm"]["obj_info"][0]["obj_id"]
                rows.append(_front_row({"segm": {"front": np.asarray(asset["segm"]["front"])}}, body))
            assert (rows[1] - rows[0] >= 2.0) if lifted else rows[0] == rows[1], (name, rows)
    finally:
        env.close()
