"""The object-centric view the policy consumes: one 32x32 crop and one bounding box per object per view.

VIMA's policy never sees full frames; it sees each object cropped from its segmentation mask (spec/vima-bench.md
§9). Computing this once, at data-generation time, is what lets training skip image decoding entirely. The same
function runs at inference on live observations, so train and test crops are produced by identical code."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image

from midas.contract import VIEWS

CROP_SIZE = 32
MIN_PIXELS = 2  # VIMA: a slot with fewer pixels in a view is zero-filled and masked out


@dataclass
class ObjectView:
    """Objects of one image set (an observation or a prompt asset), across views.

    crops:  uint8 (n_obj, n_views, 3, 32, 32)
    bboxes: float32 (n_obj, n_views, 4) as VIMA's [x_centre, y_centre, h, w] in pixels
    mask:   bool (n_obj, n_views), True where the object has >= 2 pixels in that view
    """

    crops: np.ndarray
    bboxes: np.ndarray
    mask: np.ndarray

    @property
    def n_objects(self) -> int:
        return int(self.crops.shape[0])

    @staticmethod
    def empty(n_views: int = len(VIEWS)) -> ObjectView:
        return ObjectView(
            np.zeros((0, n_views, 3, CROP_SIZE, CROP_SIZE), np.uint8),
            np.zeros((0, n_views, 4), np.float32),
            np.zeros((0, n_views), bool),
        )


def crop_object(rgb: np.ndarray, obj_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Crop one object: tight box from its mask, zero-pad the short side to a square, area-resize to 32x32.

    `rgb` is (3, H, W) uint8. Returns (crop (3,32,32) uint8, bbox [xc, yc, h, w] float32) or None when the
    mask has fewer than MIN_PIXELS pixels. Pixels outside the object are kept (as VIMA does: the crop is a box
    of the image, not a masked cut-out)."""
    if np.count_nonzero(obj_mask) < MIN_PIXELS:
        return None
    # Row/column projections give the same box as np.nonzero's coordinates at a fraction of the cost (no index
    # arrays); this runs for every object in every view at every policy step.
    rows, cols = np.flatnonzero(obj_mask.any(axis=1)), np.flatnonzero(obj_mask.any(axis=0))
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])
    h, w = y1 - y0, x1 - x0
    bbox = np.array([(x0 + x1) // 2, (y0 + y1) // 2, h, w], dtype=np.float32)
    patch = rgb[:, y0 : y1 + 1, x0 : x1 + 1].transpose(1, 2, 0)
    ph, pw = patch.shape[:2]
    side = max(ph, pw)
    square = np.zeros((side, side, 3), np.uint8)
    oy, ox = (side - ph) // 2, (side - pw) // 2
    square[oy : oy + ph, ox : ox + pw] = patch
    resized = Image.fromarray(square).resize((CROP_SIZE, CROP_SIZE), Image.Resampling.BOX)
    return np.asarray(resized, dtype=np.uint8).transpose(2, 0, 1).copy(), bbox


def extract_objects(
    rgb: Mapping[str, np.ndarray],
    segm: Mapping[str, np.ndarray],
    obj_ids: Sequence[int],
    views: Sequence[str] = VIEWS,
) -> ObjectView:
    """Object slots in the given id order (VIMA: the order of `obj_id_to_info`), views in `views` order."""
    n, v = len(obj_ids), len(views)
    crops = np.zeros((n, v, 3, CROP_SIZE, CROP_SIZE), np.uint8)
    bboxes = np.zeros((n, v, 4), np.float32)
    mask = np.zeros((n, v), bool)
    for j, view in enumerate(views):
        image, seg = np.asarray(rgb[view]), np.asarray(segm[view])
        for i, oid in enumerate(obj_ids):
            out = crop_object(image, seg == oid)
            if out is not None:
                crops[i, j], bboxes[i, j] = out
                mask[i, j] = True
    return ObjectView(crops, bboxes, mask)


def extract_prompt_asset(asset: Mapping, views: Sequence[str] = VIEWS) -> ObjectView:
    """Object tokens of one prompt placeholder.

    Object assets (placeholder_type "object") show one object whose mask value is 0 on a 255 background: one
    slot. Scene assets list their objects in `segm["obj_info"]`: one slot per listed object, in list order."""
    kind = asset.get("placeholder_type", "object")
    info = asset["segm"].get("obj_info")
    if kind == "object":
        ids = [int(info["obj_id"]) if isinstance(info, Mapping) else 0]
    else:
        ids = [int(o["obj_id"]) for o in (info or [])]
    return extract_objects(asset["rgb"], asset["segm"], ids, views)


def scene_slots(obj_info: Mapping | Sequence[Mapping] | None, obj_id_to_info: Mapping) -> np.ndarray:
    """For each object a prompt asset lists (its `obj_info`: one mapping for an object asset, a list for a scene),
    the observation slot showing the same object: the one slot of `obj_id_to_info` (the episode's objects, in slot
    order) with the same shape and texture names; -1 where none or several do.

    Why names, not ids: a scene asset's ids need not be the table's (twist's before/after pictures reuse id 2 for
    objects that are not on the table), while shape + texture is what the picture shows. These pairs are the
    targets of the policy's prompt-to-scene matching loss (`PolicyConfig.match_weight`)."""
    listed = [obj_info] if isinstance(obj_info, Mapping) else list(obj_info or [])
    table = [(o.get("obj_name"), o.get("texture_name")) for o in obj_id_to_info.values()]
    out = np.full(len(listed), -1, np.int64)
    for i, o in enumerate(listed):
        hits = [k for k, look in enumerate(table) if look == (o.get("obj_name"), o.get("obj_color"))]
        if len(hits) == 1:
            out[i] = hits[0]
    return out


# -- the turn between a prompt's before/after pictures ---------------------------------------------------------
TURN_STEP_DEG = 30  # one turn class: T9 twist turns by a multiple of 30 degrees (spec/vima-bench.md §2)
TURN_CLASSES = 360 // TURN_STEP_DEG  # 0, 30, ..., 330 degrees of yaw, counter-clockwise seen from above
BEFORE_PREFIX, AFTER_PREFIX = "before_", "after_"


def turn_partner(name: str) -> str | None:
    """The before-picture placeholder an after-picture pairs with (`after_twist_1` -> `before_twist_1`), else None.

    Why names: they are what a prompt shows at inference too, so the policy pairs the pictures the same way in
    training and in the env. T9 twist is the benchmark's one task with such pairs."""
    return BEFORE_PREFIX + name[len(AFTER_PREFIX) :] if name.startswith(AFTER_PREFIX) else None


def turn_classes(turn: float, symmetry: float | None) -> np.ndarray:
    """bool (TURN_CLASSES,): the classes whose yaw shows the same picture as a turn of `turn` radians for a shape
    that maps onto itself every `symmetry` radians (2π: none; a square shape turned by 90° looks unturned). All
    False where the turn is not a class (more than a quarter class from every one) or rotation is never visible
    (symmetry 0 or None): then there is no target."""
    if not symmetry or symmetry <= 0:
        return np.zeros(TURN_CLASSES, bool)
    step = np.deg2rad(TURN_STEP_DEG)
    delta = (np.arange(TURN_CLASSES) * step - turn) % symmetry
    error = np.minimum(delta, symmetry - delta)
    hits = error < step / 4
    return hits if hits.any() else np.zeros(TURN_CLASSES, bool)
