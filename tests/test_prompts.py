"""Prompt transforms: text descriptions, the inverse-dynamics prompt, pure-text prompts and the ICL edits."""

import subprocess
import sys

import numpy as np
import pytest

from midas.bench.prompts import (
    describe_asset,
    edit_for_icl,
    inverse_dynamics_prompt,
    placeholders,
    to_pure_text,
    to_text_descriptions,
)  # fmt: skip


def _object(shape: str, texture: str) -> dict:
    img = np.zeros((3, 128, 256), np.uint8)
    seg = np.full((128, 256), 255, np.uint8)
    return {
        "rgb": {"front": img, "top": img},
        "segm": {"front": seg, "top": seg, "obj_info": {"obj_id": 0, "obj_name": shape, "obj_color": texture}},
        "placeholder_type": "object",
    }


def _scene() -> dict:
    img = np.zeros((3, 128, 256), np.uint8)
    seg = np.ones((128, 256), np.uint8)
    return {
        "rgb": {"top": img, "front": img},
        "segm": {"top": seg, "front": seg, "obj_info": []},
        "placeholder_type": "scene",
    }


FOLLOW = "Follow this motion for {dragged_obj}: {frame_0} {frame_1} {frame_2}."
FOLLOW_ASSETS = {
    "dragged_obj": _object("letter V", "red and blue stripe"),
    **{f"frame_{i}": _scene() for i in range(3)},
}


def test_describe_asset_uses_texture_then_shape():
    assert describe_asset(_object("letter V", "red and blue stripe")) == "the red and blue stripe letter V"
    with pytest.raises(ValueError, match="scene"):
        describe_asset(_scene())


def test_descriptions_replace_object_placeholders_only():
    text, left = to_text_descriptions(FOLLOW, FOLLOW_ASSETS)
    assert text == "Follow this motion for the red and blue stripe letter V: {frame_0} {frame_1} {frame_2}."
    assert sorted(left) == ["frame_0", "frame_1", "frame_2"] and all(left[k] is FOLLOW_ASSETS[k] for k in left)
    assert "dragged_obj" in FOLLOW_ASSETS  # inputs untouched


def test_descriptions_keep_the_prompts_own_article():
    assets = {"dragged_obj_1": _object("heart", "red"), "base_obj": _object("bowl", "blue swirl")}
    text, left = to_text_descriptions("Put the {dragged_obj_1} into the {base_obj}.", assets)
    assert text == "Put the red heart into the blue swirl bowl." and left == {}


def test_description_probability():
    assert to_text_descriptions(FOLLOW, FOLLOW_ASSETS, p=0.0) == (FOLLOW, FOLLOW_ASSETS)
    rng = np.random.default_rng(0)
    replaced = sum(
        "{dragged_obj}" not in to_text_descriptions(FOLLOW, FOLLOW_ASSETS, rng, p=0.5)[0] for _ in range(200)
    )
    assert 70 < replaced < 130
    with pytest.raises(ValueError, match="rng"):
        to_text_descriptions(FOLLOW, FOLLOW_ASSETS, p=0.5)


def test_pure_text_for_the_four_tasks_only():
    assets = {
        "dragged_obj": _object("letter A", "tiger"),
        "base_obj_1": _object("container", "red"),
        "base_obj_2": _object("container", "blue"),
    }
    text = to_pure_text(
        "pick_in_order_then_restore",
        "Put {dragged_obj} into {base_obj_1} then {base_obj_2}. Finally restore it into its original container.",
        assets,
    )
    assert (
        text
        == "Put the tiger letter A into the red container then the blue container. Finally restore it into its original container."
    )
    assert (
        to_pure_text("rotate", "Rotate the {dragged_obj} 60 degrees.", assets)
        == "Rotate the tiger letter A 60 degrees."
    )
    with pytest.raises(ValueError):
        to_pure_text("follow_motion", FOLLOW, FOLLOW_ASSETS)


TWIST = (
    '"Twist" is defined as rotating object a specific angle. For examples: From {before_twist_1} to {after_twist_1}. '
    "From {before_twist_2} to {after_twist_2}. From {before_twist_3} to {after_twist_3}. Now twist all red and yellow stripe objects."
)


def test_icl_edits_produce_the_papers_templates():
    assets = {f"{w}_twist_{k}": _scene() for w in ("before", "after") for k in (1, 2, 3)}
    text, kept = edit_for_icl("twist", TWIST, assets)
    assert text == "Follow this motion: {before_twist_1} to {after_twist_1} for all red and yellow stripe objects."
    assert set(kept) == {"before_twist_1", "after_twist_1"} and kept["after_twist_1"] is assets["after_twist_1"]
    frames = {f"frame_{i}": _scene() for i in range(3)}
    text, renamed = edit_for_icl("follow_order", "Stack objects in this order {frame_0} {frame_1} {frame_2}.", frames)
    assert text == "Follow this motion: {frame_1}, {frame_2}, {frame_3}."
    assert [renamed[f"frame_{i + 1}"] is frames[f"frame_{i}"] for i in range(3)] == [True] * 3
    assert edit_for_icl("follow_motion", FOLLOW, FOLLOW_ASSETS) == (FOLLOW, FOLLOW_ASSETS)
    with pytest.raises(ValueError):
        edit_for_icl("visual_manipulation", "Put the {dragged_obj_1} into the {base_obj}.", {})


@pytest.fixture(scope="module")
def trajectory():
    from midas.bench.env import MidasEnv
    from midas.bench.runner import run_episode
    from midas.contract import EVAL_SEED_BASE

    env = MidasEnv("rearrange", "L1")
    try:
        result, frames = run_episode(env, EVAL_SEED_BASE + 2, record=True)
        meta = env.meta_info
    finally:
        env.close()
    return frames, meta


def test_inverse_dynamics_prompt_has_one_scene_per_observation(trajectory):
    frames, meta = trajectory
    prompt, assets = inverse_dynamics_prompt(frames, meta["obj_id_to_info"])
    T = len(frames) - 1
    assert T >= 1
    assert prompt == "Follow this motion: " + " ".join(f"{{frame_{t}}}" for t in range(T + 1)) + "."
    assert placeholders(prompt) == [f"frame_{t}" for t in range(T + 1)] and set(assets) == set(placeholders(prompt))
    for t, name in enumerate(placeholders(prompt)):
        asset = assets[name]
        assert asset["placeholder_type"] == "scene" and list(asset["rgb"]) == ["top", "front"]
        seen = set(np.unique(asset["segm"]["top"])) | set(np.unique(asset["segm"]["front"]))
        info = asset["segm"]["obj_info"]
        assert info and {o["obj_id"] for o in info} <= seen
        for o in info:
            assert o["obj_name"] == meta["obj_id_to_info"][o["obj_id"]]["obj_name"]
        assert np.array_equal(asset["rgb"]["top"], frames[t]["rgb"]["top"])
    # text descriptions never touch the scene frames
    assert to_text_descriptions(prompt, assets) == (prompt, assets)
    # the stacked form (one (T+1, ...) array per view) gives the same prompt and images
    stacked = {k: {v: np.stack([f[k][v] for f in frames]) for v in ("front", "top")} for k in ("rgb", "segm")}
    prompt2, assets2 = inverse_dynamics_prompt(stacked, meta["obj_id_to_info"])
    assert prompt2 == prompt and np.array_equal(
        assets2[f"frame_{T}"]["segm"]["front"], assets[f"frame_{T}"]["segm"]["front"]
    )


def test_prompts_module_imports_neither_torch_nor_pybullet():
    code = "import sys, midas.bench.prompts; assert 'torch' not in sys.modules and 'pybullet' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_placeholders_regex_matches_env_names():
    assert placeholders("a {x_1} b {frame_10} {x_1}.") == ["x_1", "frame_10", "x_1"]
