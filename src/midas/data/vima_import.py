"""Convert the released VIMA dataset (`<task>/<index>/{rgb_front,rgb_top,obs.pkl,action.pkl,trajectory.pkl}`)
into this project's shards.

The pickles are read with `midas.data.safe_pickle` (no code from the files ever runs). Conversion follows
spec/vima-bench.md §7: positions and action_bounds lose their z, old task names become the current ones,
JPEG frames become (3, 128, 256) arrays and the object crops are computed from the stored masks. A trajectory
that cannot be converted is reported in `ImportReport.skipped` and the import goes on. Rerunning into the
same folder skips trajectories already imported (matched by `<task>/<index>` recorded as their source)."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from PIL import Image

from midas.contract import ACTION_KEYS, IMAGE_SHAPE, VIEWS, VIMA_TASKS
from midas.data.format import Episode, json_safe
from midas.data.parallel import WorkerContext, open_output, run_workers
from midas.data.safe_pickle import Placeholder, UnsafePickleError, load_file, to_plain
from midas.errors import ConfigError

TASK_ALIASES = {
    "same_color": "same_texture",
    "same_profile": "same_shape",
    "sweep": "sweep_without_exceeding",
    "simple_manipulation": "visual_manipulation",
}
_INDEX_RE = re.compile(r"^\d+$")
_TRAJ_KEYS = ("prompt", "prompt_assets", "obj_id_to_info", "steps", "action_bounds", "end_effector_type")


@dataclass
class Skipped:
    source: str  # "<task>/<index>" relative to the import root
    reason: str


@dataclass
class ImportReport:
    out: str
    imported: int = 0
    already_present: int = 0
    skipped: list[Skipped] = field(default_factory=list)
    seconds: float = 0.0

    def __str__(self) -> str:
        lines = [
            f"{self.out}: imported {self.imported}, already present {self.already_present}, "
            f"skipped {len(self.skipped)} ({self.seconds:.1f} s)"
        ]
        lines += [f"skipped {s.source}: {s.reason}" for s in self.skipped]
        return "\n".join(lines)


class TrajectoryImportError(ValueError):
    """One trajectory cannot be converted; the message says why."""


def canonical_task(name: str) -> str:
    task = TASK_ALIASES.get(name, name)
    if task not in VIMA_TASKS:
        raise TrajectoryImportError(f"unknown task {name!r}")
    return task


def discover(src: str) -> tuple[list[str], list[Skipped]]:
    """Trajectory folders `<task>/<index>` under src, sorted, and the folders inside a task folder that are not
    one (a non-digit name): those are reported, not silently dropped (files, e.g. metadata.pkl, are ignored)."""
    if not os.path.isdir(src):
        raise FileNotFoundError(f"{src}: not a directory")
    found, odd = [], []
    for task in sorted(os.listdir(src)):
        tdir = os.path.join(src, task)
        if os.path.isdir(tdir):
            for i in sorted(os.listdir(tdir)):
                if not os.path.isdir(os.path.join(tdir, i)):
                    continue
                if _INDEX_RE.match(i):
                    found.append(f"{task}/{i}")
                else:
                    odd.append(Skipped(f"{task}/{i}", "not a trajectory folder: its name is not an index (digits)"))
    return found, odd


def _load(path: str) -> Any:
    name = os.path.basename(path)
    if not os.path.isfile(path):
        raise TrajectoryImportError(f"{name} missing")
    try:
        return load_file(path)
    except UnsafePickleError as exc:  # its message starts with the path; the report names the folder already
        raise TrajectoryImportError(f"{name} refused: {str(exc).removeprefix(f'{path}: ')}") from exc
    except Exception as exc:
        raise TrajectoryImportError(f"{name} unreadable: {exc}") from exc


def _frames(folder: str, n: int) -> list[np.ndarray]:
    out = []
    for t in range(n):
        path = os.path.join(folder, f"{t}.jpg")
        try:
            with Image.open(path) as im:
                arr = np.asarray(im.convert("RGB"), np.uint8)
        except (OSError, ValueError) as exc:
            raise TrajectoryImportError(f"{os.path.relpath(path, os.path.dirname(folder))}: {exc}") from exc
        if arr.shape != (*IMAGE_SHAPE, 3):
            raise TrajectoryImportError(f"{path}: image of shape {arr.shape}, expected {(*IMAGE_SHAPE, 3)}")
        out.append(arr.transpose(2, 0, 1).copy())
    extra = os.path.join(folder, f"{n}.jpg")
    if os.path.exists(extra):
        raise TrajectoryImportError(f"{folder} has more than the {n} frames steps+1 implies")
    return out


def _generator_config(raw: Mapping) -> dict | None:
    """The released trajectories carry the generator's whole OmegaConf config as the `_parent` of their
    `modalities` ListConfig (task_selection, num_episodes_per_task, seed, ...). Kept as provenance."""
    mod = raw.get("modalities")
    state = mod.state if isinstance(mod, Placeholder) else None
    parent = state.get("_parent") if isinstance(state, dict) else None
    plain = to_plain(parent) if parent is not None else None
    return json_safe(plain) if isinstance(plain, dict) else None


def _xy(a: Any, key: str, n: int) -> np.ndarray:
    arr = np.asarray(a, np.float32)
    dim = 2 if key.endswith("position") else 4
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] not in ((2, 3) if dim == 2 else (4,)):
        raise TrajectoryImportError(
            f"action {key} has shape {arr.shape}, expected ({n}, {dim if dim == 4 else '3 or 2'})"
        )
    return arr[:, :dim].copy()


def convert(src: str, rel: str) -> Episode:
    """One released trajectory folder -> Episode (raises TrajectoryImportError with the reason)."""
    folder = os.path.join(src, rel)
    task = canonical_task(rel.split("/")[0])
    raw = _load(os.path.join(folder, "trajectory.pkl"))
    obs, act = _load(os.path.join(folder, "obs.pkl")), _load(os.path.join(folder, "action.pkl"))
    if not isinstance(raw, dict) or not isinstance(obs, dict) or not isinstance(act, dict):
        raise TrajectoryImportError("a pickle does not hold a dict")
    missing = [k for k in _TRAJ_KEYS if k not in raw]
    if missing:
        raise TrajectoryImportError(f"trajectory.pkl lacks {missing}")
    traj = to_plain(raw)
    n = traj["steps"]
    if not isinstance(n, int) or n < 1:
        raise TrajectoryImportError(f"steps = {n!r}")
    actions, segm, ee = _arrays(obs, act, n)
    rgb = {v: _frames(os.path.join(folder, f"rgb_{v}"), n + 1) for v in VIEWS}
    meta = _meta(traj, raw, rel, task)
    return Episode(
        prompt=str(traj["prompt"]),
        prompt_assets=_assets(traj["prompt_assets"]),
        meta_info=meta,
        observations=[
            {"rgb": {v: rgb[v][t] for v in VIEWS}, "segm": {v: segm[v][t] for v in VIEWS}, "ee": int(ee[t])}
            for t in range(n + 1)
        ],
        actions=[{k: actions[k][t] for k in ACTION_KEYS} for t in range(n)],
        success=bool(traj.get("success", True)),
        task=task,
        partition="train",
        seed=int(traj.get("seed", -1)),
        source=rel,
    )


def _arrays(obs: dict, act: dict, n: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """The actions, segmentation frames and end-effector ids of an `n`-step trajectory, their shapes checked."""
    try:
        actions = {k: _xy(act[k], k, n) for k in ACTION_KEYS}
        segm = {v: np.asarray(obs["segm"][v], np.uint8) for v in VIEWS}
        ee = np.asarray(obs["ee"]).reshape(-1)
    except KeyError as exc:
        raise TrajectoryImportError(f"missing key {exc}") from exc
    for v in VIEWS:
        if segm[v].shape != (n + 1, *IMAGE_SHAPE):
            raise TrajectoryImportError(f"obs segm {v} has shape {segm[v].shape}, expected {(n + 1, *IMAGE_SHAPE)}")
    if ee.shape != (n + 1,):
        raise TrajectoryImportError(f"obs ee has shape {ee.shape}, expected ({n + 1},)")
    return actions, segm, ee


def _meta(traj: dict, raw: dict, rel: str, task: str) -> dict[str, Any]:
    """The trajectory's meta info as midas stores it: the action bounds as float32 x/y, where it came from (and
    its task's released name when that differs from ours), and VIMA's generator config when it has one."""
    bounds = traj["action_bounds"]
    meta = {k: v for k, v in traj.items() if k not in ("prompt", "prompt_assets", "steps", "action_bounds")}
    meta["action_bounds"] = {k: np.asarray(bounds[k], np.float32)[:2] for k in ("low", "high")}
    meta["source_format"] = "vima-data"
    if rel.split("/")[0] != task:
        meta["source_task_name"] = rel.split("/")[0]
    config = _generator_config(raw)
    if config is not None:
        meta["vima_generator_config"] = config
    if not isinstance(meta.get("obj_id_to_info"), dict):
        raise TrajectoryImportError("obj_id_to_info is not a dict")
    return meta


def _assets(prompt_assets: dict) -> dict[str, dict]:
    """The prompt's image crops per view as uint8, with their object info and placeholder type."""
    assets = {}
    for name, asset in prompt_assets.items():
        try:
            assets[name] = {
                "rgb": {v: np.asarray(asset["rgb"][v], np.uint8) for v in VIEWS},
                "segm": {
                    **{v: np.asarray(asset["segm"][v], np.uint8) for v in VIEWS},
                    "obj_info": asset["segm"].get("obj_info"),
                },
                "placeholder_type": asset.get("placeholder_type", "object"),
            }
        except (KeyError, TypeError, AttributeError) as exc:
            raise TrajectoryImportError(f"prompt asset {name!r} malformed: {exc!r}") from exc
    return assets


def import_worker(payload: dict, ctx: WorkerContext) -> int:
    """Worker body: convert and store each assigned trajectory; failures are reported, never raised."""
    done = 0
    for rel in payload["items"]:
        if ctx.orphaned():
            raise SystemExit("parent gone")
        try:
            ep = convert(payload["src"], rel)
        except TrajectoryImportError as exc:
            reason = str(exc)
        except Exception as exc:  # anything else a malformed file provokes in the conversion
            reason = f"{type(exc).__name__}: {exc}"
        else:
            try:
                ctx.sink.add(ep)  # validation errors skip the trajectory; I/O errors (OSError) stop the import
            except ValueError as exc:
                reason = f"invalid episode: {exc}"
            else:
                done += 1
                ctx.progress(ok=1)
                continue
        ctx.send(("skip", rel, reason))
        ctx.progress(failed=1)
    return done


def _compatible(old: dict, new: dict) -> str | None:
    if old.get("kind") != new["kind"]:
        return f"folder holds {old.get('kind')!r} data, not {new['kind']!r}"
    if old.get("src") != new["src"]:
        return f"folder was imported from {old.get('src')!r}, not {new['src']!r}"
    return None


def import_vima(src: str, out: str, workers: int = 1, shard_size: int = 256) -> ImportReport:
    """Import every trajectory under `src` into the dataset folder `out` (resumable; see module docstring)."""
    if workers < 1 or shard_size < 1:
        raise ConfigError(f"workers and shard_size must be >= 1, got {workers} and {shard_size}")
    src = os.path.abspath(src)
    items, odd = discover(src)
    known = [rel for rel in items if TASK_ALIASES.get(rel.split("/")[0], rel.split("/")[0]) in VIMA_TASKS]
    if not known:  # a wrong or empty folder must not "succeed" with an empty dataset
        found = f"only {', '.join(sorted({rel.split('/')[0] for rel in items}))}" if items else "nothing"
        raise FileNotFoundError(
            f"{src}: no VIMA trajectory folders <task>/<index> with a known task name "
            f"(found {found}); point at the folder that holds visual_manipulation/, rotate/, ..."
        )
    output = open_output(out, {"kind": "import-vima", "src": src}, _compatible)
    try:
        present = {t.source for s in output.manifest.shards for t in s.trajectories}
        todo = [rel for rel in items if rel not in present]
        report = ImportReport(out, already_present=len(items) - len(todo), skipped=odd)
        if not todo:
            return report
        n = min(workers, len(todo))
        t0 = time.monotonic()
        res = run_workers(
            output,
            "midas.data.vima_import:import_worker",
            [{"src": src, "items": todo[w::n]} for w in range(n)],
            len(todo),
            "import-vima",
            shard_size,
        )
        report.seconds = time.monotonic() - t0
        report.imported = sum(res.results.values())
        report.skipped = sorted(
            [*odd, *(Skipped(m[1], m[2]) for m in res.messages if m[0] == "skip")], key=lambda s: s.source
        )
        return report
    finally:
        output.close()
