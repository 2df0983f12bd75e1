"""Shared fixtures for the data tests: synthetic episodes and a fake env with the simulator's interface.

Named test_data_* so it lives in the data package's test files; it holds no tests itself. The fake env is
importable by spawned generation workers as `test_data_helpers:make_fake_env` (pytest puts tests/ on sys.path
and multiprocessing passes sys.path to spawned children)."""

from __future__ import annotations

import os
import time

import numpy as np

from midas.data.format import Episode

H, W = 128, 256


def _scene(rng: np.random.Generator, ids: list[int], background: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rgb = rng.integers(0, 60, size=(3, H, W), dtype=np.uint8)
    segm = np.zeros((H, W), np.uint8)
    segm[20:120, :] = background
    for k, oid in enumerate(ids):
        y, x = int(rng.integers(5, H - 30)), int(rng.integers(5 + k * 60, 40 + k * 60))
        h, w = int(rng.integers(3, 25)), int(rng.integers(3, 25))
        segm[y : y + h, x : x + w] = oid
        rgb[:, y : y + h, x : x + w] = rng.integers(0, 255, size=(3, 1, 1), dtype=np.uint8)
    return rgb, segm


def _asset(rng: np.random.Generator, kind: str) -> dict:
    if kind == "object":
        rgb = np.full((3, H, W), 255, np.uint8)
        views = {}
        for v in ("front", "top"):
            seg = np.full((H, W), 255, np.uint8)
            seg[50:70, 100:140] = 0
            views[v] = seg
            rgb[:, 50:70, 100:140] = rng.integers(0, 255, size=(3, 1, 1), dtype=np.uint8)
        return {
            "rgb": {"front": rgb, "top": rgb.copy()},
            "segm": {**views, "obj_info": {"obj_id": 0, "obj_name": "letter V", "obj_color": "red and blue stripe"}},
            "placeholder_type": "object",
        }
    r1, s1 = _scene(rng, [2, 3])
    r2, s2 = _scene(rng, [2, 3])
    return {
        "rgb": {"top": r1, "front": r2},
        "segm": {
            "top": s1,
            "front": s2,
            "obj_info": [
                {"obj_id": 2, "obj_name": "bowl", "obj_color": "red"},
                {"obj_id": 3, "obj_name": "heart", "obj_color": "tiger"},
            ],
        },
        "placeholder_type": "scene",
    }


def synthetic_episode(seed: int, task: str = "rearrange", n_steps: int | None = None) -> Episode:
    """A random but format-valid episode; objects 5, 6, 7 (7 is sometimes hidden, to exercise masks)."""
    rng = np.random.default_rng(seed)
    t = int(rng.integers(1, 4)) if n_steps is None else n_steps
    ids = [5, 6, 7]
    obs = []
    for _ in range(t + 1):
        rf, sf = _scene(rng, ids[: 2 + int(rng.integers(0, 2))])
        rt, st = _scene(rng, ids)
        obs.append({"rgb": {"front": rf, "top": rt}, "segm": {"front": sf, "top": st}, "ee": 0})
    actions = [
        {
            "pose0_position": rng.uniform([0.25, -0.5], [0.75, 0.5]).astype(np.float32),
            "pose0_rotation": np.array([0, 0, 0, 1], np.float32),
            "pose1_position": rng.uniform([0.25, -0.5], [0.75, 0.5]).astype(np.float32),
            "pose1_rotation": rng.normal(size=4).astype(np.float32),
        }
        for _ in range(t)
    ]
    meta = {
        "end_effector_type": "suction",
        "n_objects": 3,
        "difficulty": "easy",
        "views": ["front", "top"],
        "seed": seed,
        "action_bounds": {"low": np.array([0.25, -0.5]), "high": np.array([0.75, 0.5])},
        "obj_id_to_info": {i: {"obj_name": "heart", "texture_name": "red", "obj_replace_fn": len} for i in ids},
    }
    return Episode(
        prompt="Rearrange the {dragged_obj} to this {scene}.",
        prompt_assets={"dragged_obj": _asset(rng, "object"), "scene": _asset(rng, "scene")},
        meta_info=meta,
        observations=obs,
        actions=actions,
        success=True,
        task=task,
        partition="train",
        seed=seed,
    )


class FakeEnv:
    """Deterministic stand-in for midas.bench.env: seeds with seed % 7 == 3 make the oracle fail, seeds with
    seed % 11 == 5 make reset raise (as a failed pose sample does). FAKE_ENV_DELAY slows steps down so a test
    can kill a run mid-way."""

    def __init__(self, task: str, partition: str = "train") -> None:
        self.task, self.partition = task, partition
        self.delay = float(os.environ.get("FAKE_ENV_DELAY", "0"))
        self._ep: Episode | None = None
        self._t = 0

    def reset(self, seed: int) -> tuple[dict, dict]:
        if seed % 11 == 5:
            raise ValueError("pose sampling failed")
        self._seed = seed
        self._ep = synthetic_episode(seed, self.task)
        self._t = 0
        self.prompt, self.prompt_assets, self.meta_info = self._ep.prompt, self._ep.prompt_assets, self._ep.meta_info
        self.max_steps = len(self._ep.actions) + 1
        return self._ep.observations[0], {}

    def oracle_action(self) -> dict | None:
        assert self._ep is not None
        if self._seed % 7 == 3 and self._t == 1:
            return None
        return self._ep.actions[self._t] if self._t < len(self._ep.actions) else None

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]:
        assert self._ep is not None
        time.sleep(self.delay)
        self._t += 1
        done = self._t == len(self._ep.actions)
        success = done and self._seed % 7 != 3
        return self._ep.observations[self._t], 0.0, done, False, {"success": success, "failure": False}

    def close(self) -> None:
        self._ep = None


def make_fake_env(task: str, partition: str = "train") -> FakeEnv:
    return FakeEnv(task, partition)
