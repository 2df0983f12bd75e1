"""Samples -> one padded `Batch` of tensors, with masks for every kind of padding.

Trajectories differ in steps, objects per step and prompt length. Everything is padded to the batch maximum
and masked; the policy gives padding neither attention nor positions, so a sample's outputs do not depend on
what it was batched with. The prompt is flattened to one row of tokens per sample, each either a word id or
one (object, view) crop, which is exactly the interleaved sequence the prompt encoder reads."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from midas.data.objects import CROP_SIZE, TURN_CLASSES, turn_partner
from midas.data.sample import PromptAssetObjects, Sample
from midas.policy.actions import ActionTokenizer
from midas.policy.prompt_tokenizer import PromptTokenizer


def _to(data: object, device: torch.device | str) -> object:
    """A tensor dataclass with every field moved to `device`."""
    return dataclasses.replace(
        data, **{f.name: getattr(data, f.name).to(device, non_blocking=True) for f in dataclasses.fields(data)}
    )


@dataclass
class PromptInputs:
    """B prompts as flat rows of P tokens, each a word id or one (object, view) crop: what `Policy` embeds."""

    ids: torch.Tensor  # long (B, P): word ids (0 at object positions)
    is_obj: torch.Tensor  # bool (B, P)
    valid: torch.Tensor  # bool (B, P)
    crops: torch.Tensor  # uint8 (B, P, 3, 32, 32), zeros at word positions
    bboxes: torch.Tensor  # float32 (B, P, 4)
    views: torch.Tensor  # long (B, P): which view each object token comes from
    pair: torch.Tensor  # long (B, P): at an after-picture's object token, its before-picture token (`turn_pairs`); -1

    def to(self, device: torch.device | str) -> PromptInputs:
        return _to(self, device)


@dataclass
class ObservationInputs:
    """B episodes' observations of T steps, N object slots, V views (T = 1 when decoding step by step)."""

    crops: torch.Tensor  # uint8 (B, T, N, V, 3, 32, 32)
    bboxes: torch.Tensor  # float32 (B, T, N, V, 4)
    mask: torch.Tensor  # bool (B, T, N, V)
    ee: torch.Tensor  # long (B,): 0 suction, 1 spatula

    def to(self, device: torch.device | str) -> ObservationInputs:
        return _to(self, device)


@dataclass
class Batch:
    """B samples, P prompt tokens, T steps, N object slots, V views, D action dims. Flat fields (what the trainer
    moves and tests replace); `prompt` and `observations` group them the way the model reads them."""

    prompt_ids: torch.Tensor  # long (B, P): word ids (0 at object positions)
    prompt_is_obj: torch.Tensor  # bool (B, P)
    prompt_valid: torch.Tensor  # bool (B, P)
    prompt_crops: torch.Tensor  # uint8 (B, P, 3, 32, 32), zeros at word positions
    prompt_bboxes: torch.Tensor  # float32 (B, P, 4)
    prompt_views: torch.Tensor  # long (B, P): which view each object token comes from
    prompt_match: torch.Tensor  # long (B, P): the observation slot showing the same object, -1 none (the matching loss)
    prompt_pair: torch.Tensor  # long (B, P): an after-picture token's before-picture token, -1 none (`turn_pairs`)
    prompt_turn: torch.Tensor  # bool (B, P, TURN_CLASSES): the classes naming that pair's turn, all False none
    obs_crops: torch.Tensor  # uint8 (B, T, N, V, 3, 32, 32)
    obs_bboxes: torch.Tensor  # float32 (B, T, N, V, 4)
    obs_mask: torch.Tensor  # bool (B, T, N, V)
    ee: torch.Tensor  # long (B,): 0 suction, 1 spatula
    actions: torch.Tensor  # long (B, T, D) bins
    step_valid: torch.Tensor  # bool (B, T)

    def to(self, device: torch.device | str) -> Batch:
        return _to(self, device)

    @property
    def size(self) -> int:
        return int(self.ee.shape[0])

    @property
    def prompt(self) -> PromptInputs:
        return PromptInputs(
            self.prompt_ids,
            self.prompt_is_obj,
            self.prompt_valid,
            self.prompt_crops,
            self.prompt_bboxes,
            self.prompt_views,
            self.prompt_pair,
        )

    @property
    def observations(self) -> ObservationInputs:
        return ObservationInputs(self.obs_crops, self.obs_bboxes, self.obs_mask, self.ee)


def prompt_arrays(
    prompt: str, assets: Mapping[str, PromptAssetObjects], tokenizer: PromptTokenizer, max_tokens: int
) -> dict[str, np.ndarray]:
    """One prompt as flat token rows. A placeholder expands to its valid (object, view) pairs, all front
    tokens before all top tokens (VIMA's order); a scene expands to all of its objects."""
    where: dict[tuple[str, int, int], int] = {}  # (placeholder, object, view) -> its token
    ids: list[int] = []
    crops: list[np.ndarray] = []
    bboxes: list[np.ndarray] = []
    views: list[int] = []
    is_obj: list[bool] = []
    match: list[int] = []

    def add(token_id: int, crop: np.ndarray, bbox: np.ndarray, view: int, obj: bool, slot: int = -1) -> None:
        ids.append(token_id)
        crops.append(crop)
        bboxes.append(bbox)
        views.append(view)
        is_obj.append(obj)
        match.append(slot)

    blank_crop = np.zeros((3, CROP_SIZE, CROP_SIZE), np.uint8)
    blank_box = np.zeros(4, np.float32)
    for seg in tokenizer.segments(prompt):
        if isinstance(seg, int):
            add(seg, blank_crop, blank_box, 0, False)
            continue
        if seg not in assets:
            raise KeyError(f"prompt placeholder {{{seg}}} has no prompt asset (have {sorted(assets)})")
        objects, slots = assets[seg].objects, assets[seg].scene_slots
        for v in range(objects.mask.shape[1]):
            for i in np.flatnonzero(objects.mask[:, v]):
                where[seg, int(i), v] = len(ids)
                add(0, objects.crops[i, v], objects.bboxes[i, v], v, True, -1 if slots is None else int(slots[i]))
    if len(ids) > max_tokens:
        raise ValueError(f"prompt has {len(ids)} tokens, more than max_prompt_tokens={max_tokens}: {prompt!r}")
    return {
        "ids": np.array(ids, np.int64),
        "is_obj": np.array(is_obj, bool),
        "crops": np.stack(crops),
        "bboxes": np.stack(bboxes).astype(np.float32),
        "views": np.array(views, np.int64),
        "match": np.array(match, np.int64),
        **turn_pairs(where, assets, len(ids)),
    }


def turn_pairs(
    where: Mapping[tuple[str, int, int], int], assets: Mapping[str, PromptAssetObjects], n_tokens: int
) -> dict[str, np.ndarray]:
    """The turn head's pairs of one prompt: "pair" long (n_tokens,), at each token of an after-picture's object
    (`midas.data.objects.turn_partner`) the token of the same object in the same view of its before-picture, -1
    elsewhere or where that view does not show it; "turn" bool (n_tokens, TURN_CLASSES), that pair's target
    (`PromptAssetObjects.turn`), all False where unknown."""
    pair = np.full(n_tokens, -1, np.int64)
    turn = np.zeros((n_tokens, TURN_CLASSES), bool)
    for (name, i, v), token in where.items():
        before = where.get((turn_partner(name) or "", i, v))
        if before is None:
            continue
        pair[token] = before
        if assets[name].turn is not None:
            turn[token] = assets[name].turn[i]
    return {"pair": pair, "turn": turn}


def pad_prompts(rows: Sequence[dict[str, np.ndarray]]) -> PromptInputs:
    """Stack `prompt_arrays` outputs into (B, P, ...) tensors, padding masked out."""
    b, p = len(rows), max(len(r["ids"]) for r in rows)
    out = PromptInputs(
        ids=torch.zeros(b, p, dtype=torch.long),
        is_obj=torch.zeros(b, p, dtype=torch.bool),
        valid=torch.zeros(b, p, dtype=torch.bool),
        crops=torch.zeros(b, p, 3, CROP_SIZE, CROP_SIZE, dtype=torch.uint8),
        bboxes=torch.zeros(b, p, 4),
        views=torch.zeros(b, p, dtype=torch.long),
        pair=torch.full((b, p), -1, dtype=torch.long),
    )
    for j, r in enumerate(rows):
        n = len(r["ids"])
        out.ids[j, :n] = torch.from_numpy(r["ids"])
        out.is_obj[j, :n] = torch.from_numpy(r["is_obj"])
        out.valid[j, :n] = True
        out.crops[j, :n] = torch.from_numpy(r["crops"])
        out.bboxes[j, :n] = torch.from_numpy(r["bboxes"])
        out.views[j, :n] = torch.from_numpy(r["views"])
        out.pair[j, :n] = torch.from_numpy(r["pair"])
    return out


def pad_objects(
    crops: Sequence[np.ndarray], bboxes: Sequence[np.ndarray], masks: Sequence[np.ndarray]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-sample (T_i, N_i, V, ...) object arrays -> (B, T, N, V, ...) tensors, padding masked out."""
    b = len(crops)
    t, n = max(c.shape[0] for c in crops), max(c.shape[1] for c in crops)
    v = crops[0].shape[2]
    out_c = torch.zeros(b, t, n, v, 3, CROP_SIZE, CROP_SIZE, dtype=torch.uint8)
    out_b = torch.zeros(b, t, n, v, 4)
    out_m = torch.zeros(b, t, n, v, dtype=torch.bool)
    for j, (c, bb, m) in enumerate(zip(crops, bboxes, masks)):
        ti, ni = c.shape[:2]
        out_c[j, :ti, :ni] = torch.from_numpy(np.ascontiguousarray(c))
        out_b[j, :ti, :ni] = torch.from_numpy(np.ascontiguousarray(bb, dtype=np.float32))
        out_m[j, :ti, :ni] = torch.from_numpy(np.ascontiguousarray(m, dtype=bool))
    return out_c, out_b, out_m


def collate(
    samples: Sequence[Sample],
    action_tokenizer: ActionTokenizer,
    prompt_tokenizer: PromptTokenizer,
    max_prompt_tokens: int = 256,
) -> Batch:
    """The policy sees observations 0..T-1 (the final one follows the last action and has nothing to predict)
    and the T actions as bins. Action bounds are the tokenizer's (VIMA-Bench has one workspace)."""
    rows = [prompt_arrays(s.prompt, s.prompt_assets, prompt_tokenizer, max_prompt_tokens) for s in samples]
    prompt = pad_prompts(rows)
    steps = [s.n_steps for s in samples]
    obs_c, obs_b, obs_m = pad_objects(
        [s.obs_crops[:t] for s, t in zip(samples, steps)],
        [s.obs_bboxes[:t] for s, t in zip(samples, steps)],
        [s.obs_mask[:t] for s, t in zip(samples, steps)],
    )
    match = torch.full(prompt.ids.shape, -1, dtype=torch.long)
    turn = torch.zeros(*prompt.ids.shape, TURN_CLASSES, dtype=torch.bool)
    for j, r in enumerate(rows):
        match[j, : len(r["match"])] = torch.from_numpy(r["match"])
        turn[j, : len(r["turn"])] = torch.from_numpy(r["turn"])
    actions = torch.zeros(len(samples), max(steps), action_tokenizer.n_dims, dtype=torch.long)
    step_valid = torch.zeros(len(samples), max(steps), dtype=torch.bool)
    for j, (s, t) in enumerate(zip(samples, steps)):
        actions[j, :t] = action_tokenizer.encode(s.actions)
        step_valid[j, :t] = True
    return Batch(
        prompt_ids=prompt.ids,
        prompt_is_obj=prompt.is_obj,
        prompt_valid=prompt.valid,
        prompt_crops=prompt.crops,
        prompt_bboxes=prompt.bboxes,
        prompt_views=prompt.views,
        prompt_match=match,
        prompt_pair=prompt.pair,
        prompt_turn=turn,
        obs_crops=obs_c,
        obs_bboxes=obs_b,
        obs_mask=obs_m,
        ee=torch.tensor([int(s.ee) for s in samples], dtype=torch.long),
        actions=actions,
        step_valid=step_valid,
    )
