"""What the policy sees in the prompt: the original's prompt images beside midas's for the same objects.

    python benchmarks/prompt_twins.py [CHECKPOINT] [--tasks T11,T16,T17] [--scenes 10] [--level L1] [--save DIR]

For each twin scene (`benchmarks.common.twin_scenes`) every object placeholder of the original's prompt (one object
shown alone) is drawn by midas too: the same shape and texture (the placeholder's `obj_info`), at the size of the
scene's object of that shape and texture (the twin scene's description), through the renderer midas's tasks use
for their prompts (`Scene.object_asset`). Per view, both images are measured as the policy reads them: the object's
pixel area and box, the mean RGB inside the box, the background, and the 32x32 crop the policy's tokens come from
(`midas.data.objects.crop_object`): the mean absolute gap between the two crops (0-255). With the checkpoint's crop
ViT, the cosine between the appearance features of the two crops, beside the median cosine between the original's
crop and the crops of the scene's other objects (how far apart two different objects look to the policy).

With a checkpoint, also *the matching*: for each object placeholder whose object is on the table (one object of its
shape and texture), which table object the policy's matching head finds for it (`Policy._match_loss`'s scores:
cosine of `match_head` projections of crop features, over the objects visible in that view, after reset), with
either simulator's picture against either simulator's table. The four cells separate the two causes: the original's
picture on midas's table (and midas's on the original's) moves only one of prompt and table. Of the scene
placeholders (several objects in one picture) T11's frames are redrawn (the piles after each move), each of their
objects measured as one picture; the objects of the others are counted but not redrawn. `--save DIR` writes
each pair side by side (midas left). Needs `vima_bench` (docs/evaluation.md); without it, one line and exit 0."""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import TwinScene, add_checkpoint, add_level, add_tasks, twin_scenes, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from midas.contract import EVAL_SEED_BASE, TASK_NUMBERS, VIEWS


def midas_asset(twin: TwinScene, info: dict) -> dict | None:
    """midas's picture of the object an original object placeholder shows (`obj_info`), or None when the scene has no
    object of that shape and texture to take the size from."""
    from midas.bench.assets import get_shape, get_texture
    from midas.bench.tasks.base import ObjectDraw

    for o in twin.spec.objects:
        if (o.shape, o.texture) == (info["obj_name"], info["obj_color"]):
            draw = ObjectDraw(get_shape(o.shape), get_texture(o.texture), np.asarray(o.size, np.float64))
            return twin.midas.scene.object_asset(draw)
    return None


def midas_frames(twin: TwinScene) -> dict[str, dict] | None:
    """midas's pictures of T11's frames for the twin scene (the piles after each move, `FollowOrder._draw`, from the
    moves the twin scene adopted), or None for any other task: the one scene placeholder redrawn so far."""
    if twin.spec.task != "follow_order":
        return None
    task, scene = twin.midas.task, twin.midas.scene
    size = task.pieces[0].size
    return {f"frame_{i}": scene.scene_asset(task._draw(state, size)) for i, state in enumerate(task.history)}


def _pictures(twin: TwinScene, frames: dict[str, dict] | None) -> Any:
    """(name, the original's asset, midas's or None, the object's obj_info) per object picture of the prompt: one per
    object placeholder, one per object of each redrawn scene placeholder (the asset cut down to that object)."""
    for name, v_asset in twin.vima.prompt_assets.items():
        if v_asset.get("placeholder_type") == "object":
            info = v_asset["segm"]["obj_info"]
            yield name, v_asset, midas_asset(twin, info), info
            continue
        m_scene = (frames or {}).get(name)
        m_infos = m_scene["segm"]["obj_info"] if m_scene is not None else []
        for info in v_asset["segm"]["obj_info"]:
            key = (info["obj_name"], info["obj_color"])
            m_info = next((o for o in m_infos if (o["obj_name"], o["obj_color"]) == key), None)
            if m_info is None:
                yield name, v_asset, None, info
            else:
                yield name, _one_object(v_asset, info), _one_object(m_scene, m_info), info


def _one_object(asset: dict, info: dict) -> dict:
    """A scene asset as if it showed one object: the same images, `obj_info` naming that object alone."""
    return {"rgb": asset["rgb"], "segm": {**asset["segm"], "obj_info": info}, "placeholder_type": "object"}


@dataclass
class ViewPair:
    """One placeholder in one view, measured in both images (midas first in each pair)."""

    task: str
    placeholder: str
    view: str
    area: tuple[int, int]
    box: tuple[tuple[int, int], tuple[int, int]]  # (rows, cols) of each side's box
    centre: tuple[tuple[float, float], tuple[float, float]]  # (row, col) of each side's box middle
    rgb: tuple[tuple[float, ...], tuple[float, ...]]
    background: tuple[tuple[float, ...], tuple[float, ...]]
    crop_gap: float  # mean |midas crop - original crop|, 0-255
    cosine: float | None = None  # the policy's crop features: midas vs original
    cosine_others: float | None = None  # original vs the scene's other objects (median)


def _look(asset: dict, view: str) -> tuple[np.ndarray, dict] | None:
    from midas.data.objects import crop_object

    rgb, segm = np.asarray(asset["rgb"][view]), np.asarray(asset["segm"][view])
    info = asset["segm"]["obj_info"]
    mask = segm == int(info["obj_id"])
    out = crop_object(rgb, mask)
    if out is None:
        return None
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    img = np.moveaxis(rgb, 0, -1)
    return out[0], {
        "area": int(mask.sum()),
        "box": (int(rows[-1] - rows[0] + 1), int(cols[-1] - cols[0] + 1)),
        "centre": ((rows[0] + rows[-1]) / 2, (cols[0] + cols[-1]) / 2),
        "rgb": tuple(float(v) for v in img[mask].mean(0)),
        # The most common segmentation value is the background: white behind an object alone, the table in a scene.
        "background": tuple(float(v) for v in np.median(img[segm == np.bincount(segm.ravel()).argmax()], 0)),
    }


def _features(policy: Any, crops: list[np.ndarray]) -> np.ndarray:
    """The policy's crop-ViT appearance features of each crop, unit length."""
    import torch

    with torch.no_grad():
        x = policy.object_encoder.vit(torch.as_tensor(np.stack(crops)))
    x = torch.nn.functional.normalize(x.float(), dim=-1)
    return x.numpy()


CELLS = ("original picture, original table", "midas picture, midas table", "original picture, midas table",
         "midas picture, original table")  # fmt: skip


def _match_keys(policy: Any, crops: np.ndarray) -> np.ndarray:
    """Unit matching keys (the policy's `match_head` of its crop features) of crops (M, 3, 32, 32)."""
    import torch

    with torch.no_grad():
        keys = policy.match_head(policy.object_encoder.vit(torch.as_tensor(crops)))
    return torch.nn.functional.normalize(keys.float(), dim=-1).numpy()


def matched_slot(policy: Any, crop: np.ndarray, table: Any, view: int) -> int:
    """The table slot (of those visible in `view`) whose matching key is nearest the picture's, as the policy's
    matched context weighs them (`Policy._matched_context`: a softmax over the same cosines)."""
    visible = np.flatnonzero(table.mask[:, view])
    keys = _match_keys(policy, np.concatenate([crop[None], table.crops[visible, view]]))
    return int(visible[int(np.argmax(keys[1:] @ keys[0]))])


@dataclass
class Match:
    task: str
    placeholder: str
    view: str
    hits: dict[str, bool]  # per CELLS entry: did the policy find the placeholder's object


def measure(twin: TwinScene, task: str, policy: Any, save: Path | None) -> tuple[list[ViewPair], list[Match], int]:
    """Every object picture of the scene's prompt (`_pictures`); also how many scene objects were left out."""
    from midas.data.objects import extract_objects, scene_slots

    pairs, matches, scenes_left = [], [], 0
    raw = twin.vima.original
    obs_ids = list(raw.meta_info["obj_id_to_info"])
    tables = {
        "original": extract_objects(twin.vima_obs["rgb"], twin.vima_obs["segm"], obs_ids),
        "midas": extract_objects(twin.midas_obs["rgb"], twin.midas_obs["segm"], list(twin.midas.world.objects)),
    }
    for name, v_asset, m_asset, info in _pictures(twin, midas_frames(twin)):
        if m_asset is None:
            scenes_left += v_asset.get("placeholder_type") == "scene"
            continue
        for j, view in enumerate(VIEWS):
            m, v = _look(m_asset, view), _look(v_asset, view)
            if m is None or v is None:
                continue
            pair = ViewPair(task, name, view, (m[1]["area"], v[1]["area"]), (m[1]["box"], v[1]["box"]),
                            (m[1]["centre"], v[1]["centre"]), (m[1]["rgb"], v[1]["rgb"]),
                            (m[1]["background"], v[1]["background"]),
                            float(np.abs(m[0].astype(np.int16) - v[0].astype(np.int16)).mean()))  # fmt: skip
            if policy is not None:
                # The scene's other objects as the original's first observation shows them: the policy's yardstick
                # of "a different object".
                others = tables["original"]
                keep = [
                    k
                    for k, o in enumerate(raw.meta_info["obj_id_to_info"].values())
                    if others.mask[k, j]
                    and (o.get("obj_name"), o.get("texture_name")) != (info["obj_name"], info["obj_color"])
                ]
                feats = _features(policy, [m[0], v[0]] + [others.crops[k, j] for k in keep])
                pair.cosine = float(feats[0] @ feats[1])
                if keep:
                    pair.cosine_others = float(np.median(feats[2:] @ feats[1]))
            pairs.append(pair)
            target = int(scene_slots(info, raw.meta_info["obj_id_to_info"])[0])
            if policy is not None and target >= 0 and all(t.mask[target, j] for t in tables.values()):
                crops = {"original": v[0], "midas": m[0]}
                hits = {}
                for cell in CELLS:
                    picture, table = (word.split()[0] for word in cell.split(", "))
                    hits[cell] = matched_slot(policy, crops[picture], tables[table], j) == target
                matches.append(Match(task, name, view, hits))
            if save is not None:
                from PIL import Image

                save.mkdir(parents=True, exist_ok=True)
                both = np.concatenate([np.moveaxis(np.asarray(m_asset["rgb"][view]), 0, -1),
                                       np.moveaxis(np.asarray(v_asset["rgb"][view]), 0, -1)], axis=1)  # fmt: skip
                Image.fromarray(both).save(save / f"T{TASK_NUMBERS[task]}-{twin.index}-{name}-{view}.png")
    return pairs, matches, scenes_left


def med(values: list[float]) -> float:
    values = [v for v in values if v is not None and not np.isnan(v)]
    return statistics.median(values) if values else float("nan")


def print_table(pairs: list[ViewPair], left_out: dict[str, int]) -> None:
    print("| task | view | pictures | area px (midas / original) | box rows x cols | centre gap (row, col) "
          "| mean RGB | background | crop gap | policy cosine, same object / others |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for task in dict.fromkeys(p.task for p in pairs):
        for view in VIEWS:
            ps = [p for p in pairs if p.task == task and p.view == view]
            if not ps:
                continue
            area = [med([p.area[s] for p in ps]) for s in (0, 1)]
            box = [[med([p.box[s][a] for p in ps]) for a in (0, 1)] for s in (0, 1)]
            gap = [med([p.centre[0][a] - p.centre[1][a] for p in ps]) for a in (0, 1)]
            rgb = [[round(med([p.rgb[s][c] for p in ps])) for c in range(3)] for s in (0, 1)]
            bg = [[round(med([p.background[s][c] for p in ps])) for c in range(3)] for s in (0, 1)]
            cos = med([p.cosine for p in ps]), med([p.cosine_others for p in ps])
            said = "-" if np.isnan(cos[0]) else f"{cos[0]:.2f} / {cos[1]:.2f}"
            print(f"| T{TASK_NUMBERS[task]} | {view} | {len(ps)} | {area[0]:.0f} / {area[1]:.0f} "
                  f"| {box[0][0]:.0f}x{box[0][1]:.0f} / {box[1][0]:.0f}x{box[1][1]:.0f} | {gap[0]:+.1f}, {gap[1]:+.1f} "
                  f"| {rgb[0]} / {rgb[1]} | {bg[0]} / {bg[1]} | {med([p.crop_gap for p in ps]):.1f} | {said} |")  # fmt: skip
    for task, n in left_out.items():
        if n:
            print(f"\nT{TASK_NUMBERS[task]}: {n} objects of scene placeholders not redrawn.")


def print_matches(matches: list[Match]) -> None:
    """How often the policy's matching finds each placeholder's object, per task and placeholder (both views)."""
    if not matches:
        return
    print("\nThe policy's matching: % of pictures (both views) whose object it finds on the table, after reset\n")
    print("| task | placeholder | pictures | " + " | ".join(CELLS) + " |")
    print("|---|---|---|" + "---|" * len(CELLS))
    for task in dict.fromkeys(m.task for m in matches):
        names = dict.fromkeys(m.placeholder.rstrip("_0123456789") for m in matches if m.task == task)
        for name in [*names, "all"]:
            ms = [m for m in matches if m.task == task and name in ("all", m.placeholder.rstrip("_0123456789"))]
            rates = [100 * sum(m.hits[c] for m in ms) / len(ms) for c in CELLS]
            print(f"| T{TASK_NUMBERS[task]} | {name} | {len(ms)} | " + " | ".join(f"{r:.0f}" for r in rates) + " |")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_checkpoint(ap, default=None, help="policy whose crop features are compared (none: pixels only)")
    add_tasks(ap, "T11,T16,T17")
    ap.add_argument("--scenes", type=int, default=10, help="twin scenes (seeds) per task")
    add_level(ap)
    ap.add_argument("--save", type=Path, default=None, metavar="DIR", help="write each pair of pictures here")
    return ap


def main() -> int:
    args = parser().parse_args()
    tasks = twin_tasks("prompt_twins", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    policy = None
    if args.checkpoint:
        from midas.policy import Policy

        policy = Policy.from_pretrained(args.checkpoint).eval()
    started, pairs, matches, left_out = time.perf_counter(), [], [], {}
    with chatter_to_stderr():
        for task in tasks:
            for twin in twin_scenes(task, args.level, args.scenes):
                found, matched, left = measure(twin, task, policy, args.save)
                pairs += found
                matches += matched
                left_out[task] = left_out.get(task, 0) + left
                print(f"  T{TASK_NUMBERS[task]} scene {twin.index}: {len(found)} pictures", file=sys.stderr, flush=True)
    print(f"{args.scenes} twin scenes per task at {args.level} (seeds {EVAL_SEED_BASE} + i), "
          f"{(time.perf_counter() - started) / 60:.1f} min. Medians over placeholders; midas / original.\n")  # fmt: skip
    print_table(pairs, left_out)
    print_matches(matches)
    return 0


if __name__ == "__main__":
    sys.exit(main())
