"""Prompt transforms for training and evaluation: pure functions over VIMA's (prompt, prompt_assets) pairs.

- `to_text_descriptions`: the paper's Modified FT (midas-paper.tex Appendix C) - object images become words.
- `inverse_dynamics_prompt`: the pretraining task - any trajectory becomes "Follow this motion: {frame_0} ...".
- `to_pure_text`: Appendix E.1's pure-language prompts for T1, T3, T16, T17.
- `edit_for_icl`: Appendix C's test-time edits that bring T9 and T11 close to the pretraining prompt.

A prompt is a string with `{name}` placeholders; assets map each name to {"rgb", "segm", "placeholder_type"}
(spec/vima-bench.md §5). Inputs are never modified. Nothing here imports torch or pybullet, so data loaders can
use it anywhere."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

Assets = dict[str, dict]

PLACEHOLDER_RE = re.compile(r"\{([^{}]+)\}")
# An article right before a placeholder ("Put the {dragged_obj}"): the description then drops its own "the".
_WITH_ARTICLE = r"(?:(?<![\w])(the|The|a|A|an|An) )?\{%s\}"
SCENE_VIEWS = ("top", "front")  # VIMA's insertion order for scene assets (§11.2)
PURE_TEXT_TASKS = ("visual_manipulation", "rotate", "manipulate_old_neighbor", "pick_in_order_then_restore")
_ALIASES = {"simple_manipulation": "visual_manipulation"}
# Tasks whose prompts are already in the pretraining form, which `edit_for_icl` returns unchanged. T10 is kept
# as it is in the paper; T18-T21 were designed in that form.
ICL_UNCHANGED = ("follow_motion", "move_then_rotate", "rotate_then_move", "move_then_stack", "stack_then_move")


def placeholders(prompt: str) -> list[str]:
    """Placeholder names in order of appearance (with repeats)."""
    return PLACEHOLDER_RE.findall(prompt)


def describe_asset(asset: Mapping[str, Any]) -> str:
    """ "the red and blue stripe letter V": an object asset's texture and shape names from its `obj_info`."""
    if asset.get("placeholder_type") != "object":
        raise ValueError("only object placeholders have a text description; scene images are never described")
    info = asset["segm"]["obj_info"]
    return f"the {info['obj_color']} {info['obj_name']}"


def _replace(prompt: str, name: str, description: str) -> str:
    """Put `description` where `{name}` stands, keeping an article already in the text instead of its own."""

    def sub(m: re.Match) -> str:
        article = m.group(1)
        return f"{article} {description.removeprefix('the ')}" if article else description

    return re.sub(_WITH_ARTICLE % re.escape(name), sub, prompt)


def to_text_descriptions(
    prompt: str, assets: Mapping[str, dict], rng: np.random.Generator | None = None, p: float = 1.0
) -> tuple[str, Assets]:
    """Replace each *object* placeholder by its description with probability `p`; scene placeholders stay.

    Returns the new prompt and the assets still referenced by it. `rng` is needed only when 0 < p < 1."""
    out, remaining = prompt, dict(assets)
    for name in dict.fromkeys(placeholders(prompt)):
        asset = assets.get(name)
        if asset is None or asset.get("placeholder_type") != "object":
            continue
        if p >= 1.0 or (p > 0.0 and _require(rng).random() < p):
            out = _replace(out, name, describe_asset(asset))
            remaining.pop(name)
    return out, remaining


def _require(rng: np.random.Generator | None) -> np.random.Generator:
    if rng is None:
        raise ValueError("to_text_descriptions needs an rng when 0 < p < 1")
    return rng


def _frames(observations: Sequence[Mapping] | Mapping) -> list[dict]:
    """Per-step {"rgb": {view}, "segm": {view}} from a list of observations or from view-stacked arrays."""
    if isinstance(observations, Mapping):
        n = len(next(iter(observations["segm"].values())))
        return [
            {key: {v: np.asarray(observations[key][v])[t] for v in SCENE_VIEWS} for key in ("rgb", "segm")}
            for t in range(n)
        ]
    return list(observations)


def inverse_dynamics_prompt(
    observations: Sequence[Mapping] | Mapping, obj_id_to_info: Mapping[int, Mapping]
) -> tuple[str, Assets]:
    """The pretraining prompt for a trajectory's T+1 observations: "Follow this motion: {frame_0} ... {frame_T}."

    (midas.md: `Follow this motion: {o_0} … {o_T}`.) Each frame becomes a scene asset like VIMA's: the
    observation's images in (top, front) order, and `obj_info` listing the objects visible in either view, with
    `obj_color` from the meta info's texture name. `observations` is a list of per-step observation dicts, or
    one dict of (T+1, ...) arrays per view."""
    frames = _frames(observations)
    if not frames:
        raise ValueError("a trajectory has at least one observation")
    assets: Assets = {}
    for t, obs in enumerate(frames):
        rgb = {v: np.asarray(obs["rgb"][v]) for v in SCENE_VIEWS}
        segm: dict[str, Any] = {v: np.asarray(obs["segm"][v]) for v in SCENE_VIEWS}
        visible = set().union(*(np.unique(segm[v]).tolist() for v in SCENE_VIEWS))
        segm["obj_info"] = [
            {"obj_id": int(oid), "obj_name": info["obj_name"], "obj_color": info["texture_name"]}
            for oid, info in obj_id_to_info.items()
            if int(oid) in visible
        ]
        assets[f"frame_{t}"] = {"rgb": rgb, "segm": segm, "placeholder_type": "scene"}
    prompt = "Follow this motion: " + " ".join(f"{{frame_{t}}}" for t in range(len(frames))) + "."
    return prompt, assets


def _canonical(task: str) -> str:
    key = task.strip().split("/")[-1]
    return _ALIASES.get(key, key)


def to_pure_text(task: str, prompt: str, assets: Mapping[str, dict]) -> str:
    """Appendix E.1: the prompt of T1, T3, T16 or T17 with every object image replaced by "the {colour} {name}".

    These four tasks have object placeholders only, so the result is plain text; other tasks raise."""
    if _canonical(task) not in PURE_TEXT_TASKS:
        raise ValueError(f"pure-text prompts exist for {', '.join(PURE_TEXT_TASKS)}, not {task!r}")
    text, _ = to_text_descriptions(prompt, assets)
    left = placeholders(text)
    if left:
        raise ValueError(f"{task}: placeholders {left} are not object images and cannot become text")
    return text


_TWIST = re.compile(r"From \{(before_twist_1)\} to \{(after_twist_1)\}\..*Now twist all (.+) objects\.$", re.S)
_FOLLOW_ORDER = re.compile(r"^Stack objects in this order \{(frame_0)\} \{(frame_1)\} \{(frame_2)\}\.$")


def edit_for_icl(task: str, prompt: str, assets: Mapping[str, dict]) -> tuple[str, Assets]:
    """Appendix C's edited test prompts, close to the pretraining prompt without adding task information.

    - twist: "Follow this motion: {before_twist_1} to {after_twist_1} for all <TEXTURE NAME> objects." (the
      first demonstration only; the texture name is the original's [TEXT OBJ DESCRIPTION]).
    - follow_order: "Follow this motion: {frame_1}, {frame_2}, {frame_3}." with the paper's 1-based names: the
      env's frame_0, frame_1, frame_2 become frame_1, frame_2, frame_3.
    - follow_motion (kept as it is in the paper) and T18-T21 (already in this form): returned unchanged.
    Other tasks raise: the paper defines no edit for them."""
    key = _canonical(task)
    if key in ICL_UNCHANGED:
        return prompt, dict(assets)
    if key == "twist":
        m = _TWIST.search(prompt)
        if not m:
            raise ValueError(f"not a twist prompt: {prompt!r}")
        before, after, texture = m.groups()
        edited = f"Follow this motion: {{{before}}} to {{{after}}} for all {texture} objects."
        return edited, {before: assets[before], after: assets[after]}
    if key == "follow_order":
        m = _FOLLOW_ORDER.match(prompt)
        if not m:
            raise ValueError(f"not a follow_order prompt: {prompt!r}")
        renamed = {f"frame_{i + 1}": assets[name] for i, name in enumerate(m.groups())}
        return "Follow this motion: {frame_1}, {frame_2}, {frame_3}.", renamed
    raise ValueError(f"no in-context edit for {task!r}; edits exist for twist and follow_order")


__all__ = [
    "ICL_UNCHANGED", "PURE_TEXT_TASKS", "describe_asset", "edit_for_icl", "inverse_dynamics_prompt",
    "placeholders", "to_pure_text", "to_text_descriptions",
]  # fmt: skip
