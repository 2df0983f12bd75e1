"""Typed training configuration, kept apart from the model (LeRobot style) and saved with every checkpoint.

Defaults are the paper's recipe (spec/midas.md, Table 3): AdamW, LR 1e-4 -> 1e-7, warm-up then cosine, weight
decay 0, clip 1.0, batch 128; pretrain 103,160 steps with a 7K warm-up, fine-tune 51,580 steps; bf16 where the
hardware runs it fast (`precision: auto`, midas.train.precision). The warm-up is a *fraction* of a stage's steps
(7K / 103,160), so a 200-step laptop run keeps the paper's schedule shape.

Configs load from YAML/JSON and take `--override key.sub=value`; every value is type-checked against the
dataclass annotations and unknown keys are refused with the list of valid ones, because a typo that silently
falls back to a default trains a different model than the one asked for.

The coercion (`build_config`, `_coerce`) is our own rather than draccus' or dacite's, because both were measured
(draccus 0.11.6, dacite 1.9.3; docs/training.md, "Why not a config library") to make errors worse on this file's
configs: an unknown key loses the list of valid keys (both) or its dotted path (dacite), `seed: true` trains
with seed 1 (draccus) or True (dacite), YAML 1.1's `lr: 1e-4` (a string) is refused (dacite), and an int for a
float field stays an int (dacite), which changes train_config.json. The preset-or-mapping `policy` field and the
`--override key=value` syntax would stay ours either way, so a library would save ~60 lines for 1-4 new
dependencies."""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from midas.config_file import read_mapping
from midas.errors import ConfigError
from midas.policy.config import PRESETS, PolicyConfig

OBJECTIVES = ("inverse_dynamics", "masked", "imitation")
PRECISIONS = ("auto", "bf16", "fp32")  # what midas.train.precision resolves
ALLOCATORS = ("system", "jemalloc")  # the process's heap (midas.train.memory); never what is learned
BATCH_GROUPINGS = ("task", "none")  # how midas.train.batching cuts an epoch into micro-batches
PAPER_WARMUP_FRACTION = 7000 / 103160
# Bounds past which a value is a typo, not a setting: an AdamW step moves each weight by about lr, so lr > 10
# throws the weights away at once; torch refuses more threads than it can start (an ImportError from OpenMP).
MAX_LR = 10.0
MAX_THREADS = 1024

# The fields `--resume` lets differ from the checkpoint's config, each with why the resumed run still reproduces
# the uninterrupted one bit for bit: they steer logging, speed or where files go, never the weights, the data
# order or which checkpoint counts as best. Kept out on purpose: `threads` (CPU kernels may round differently with
# another thread count), `device` and `precision` (other numerics), `log.eval_every` and `log.val_batches` (they
# decide which step becomes `best`), `data.path` (the data may differ).
RESUME_MAY_CHANGE = {
    "out": "the run folder may be moved; a resume continues the folder it is given",
    "allocator": "the process's heap: the same values on either (tests/test_train_memory.py)",
    "data.workers": "batches and per-sample seeds do not depend on the loader processes",
    "data.validate_checksums": "a check of the shards before the first step",
    "data.cache_gb": "a cached sample is the very sample the disk gives",
    "log.log_every": "how often metrics.jsonl gets a record, not what is trained",
    "log.checkpoint_every": "which steps are saved; saving reads the RNG states without advancing them",
    "log.keep_last": "how many step checkpoints stay on disk",
    "log.tensorboard": "a logging sink",
    "log.wandb": "a logging sink",
    "log.wandb_project": "a logging sink",
    "log.wandb_mode": "a logging sink",
    "log.progress": "the progress bar",
}


@dataclass
class DataConfig:
    """Which trajectories to read. `exclude_tasks` holds tasks out of *both* stages (the ICL suite holds out
    twist and follow_order); the validation split is per trajectory, deterministic (midas.data.reader.is_val)."""

    path: str = "data/train"
    tasks: list[str] | None = None
    exclude_tasks: list[str] = field(default_factory=list)
    val_fraction: float = 0.05
    workers: int = 2
    max_trajectories: int | None = None  # data-size sweeps (10/50/100%): keep the first N train trajectories
    batch_grouping: str = "task"  # "task": one task per batch (no cross-task padding, 2-3x faster); "none": mixed
    # sha256 every shard against the manifest before the first step: the only check that sees a flipped byte in
    # an HDF5 attribute (a prompt, which has no fletcher32 of its own). Measured: about 1 s per GB of shards when
    # they are in the page cache (sha256 at ~1.1 GB/s on one core), bounded by the disk otherwise (~5 s per GB at
    # 200 MB/s); about a minute for a ~70 GB full VIMA-size dataset, against hours of training. The schema check
    # (every trajectory's groups and shapes, ~3.5 ms each in h5py calls) runs in full on a folder's first check
    # only: shards that pass are recorded in the folder (midas.data.validate.SCHEMA_RECORD) and a start that has
    # verified their sha256 skips it (the 39K-trajectory long row's folder: 137.5 s first, 4.8 s after). Off
    # skips the sha256, so the record cannot be trusted and the schema check runs in full at every start.
    validate_checksums: bool = True
    # Keep decoded training samples in memory, up to this many GiB (0 = off): every epoch after the first skips
    # the HDF5 read and decompression. The cache lives in the training process, so it needs `workers: 0` (loader
    # workers are started anew each epoch). Sizing: a full-suite trajectory decodes to ~0.2 MB (docs/training.md).
    cache_gb: float = 0.0


@dataclass
class OptimConfig:
    """AdamW with linear warm-up then cosine decay to `min_lr`. `batch_size` is the *global* batch (all ranks,
    all accumulation micro-steps together), so changing the GPU count does not change the recipe."""

    lr: float = 1e-4
    min_lr: float = 1e-7
    warmup_fraction: float = PAPER_WARMUP_FRACTION
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip: float = 1.0
    batch_size: int = 128
    grad_accum: int = 1


@dataclass
class PretrainConfig:
    """Stage 1. objective: "inverse_dynamics" (the paper), "masked" (BERT-style ablation, same targets) or
    "imitation" (pretrain on the original prompts: an extra-steps baseline). `augment` turns on the ICL tricks:
    colour jitter / grayscale on prompt crops and one bounding-box shift per trajectory. `two_step`: after
    `steps`, keep only the object encoder, re-initialise the rest and pretrain `two_step_steps` more."""

    enabled: bool = True
    objective: str = "inverse_dynamics"
    steps: int = 103160
    two_step: bool = False
    two_step_steps: int = 25790  # 5 epochs of 5158 iterations
    augment: bool = False
    color_jitter: float = 0.3  # max relative change of brightness / contrast / saturation
    grayscale_prob: float = 0.2
    bbox_shift_px: float = 8.0  # max |shift| of all boxes of a trajectory, pixels
    modified_ft_prob: float = 0.0  # the paper also applies Modified FT to pretraining-style prompts (ICL)


@dataclass
class FinetuneConfig:
    """Stage 2: multi-task imitation on the original prompts. `modified_ft_prob`: chance that each *object*
    placeholder is replaced by its text description (scene placeholders never are). `inverse_dynamics_prob`:
    chance that a sample is trained on its pretraining rewrite (`Follow this motion:` and its own frames) instead,
    a lever beyond the paper (issue 35: the fine-tuned release no longer reads the place from the frames). `init`:
    a checkpoint to start from when pretraining is skipped in this run (`midas finetune --init`)."""

    enabled: bool = True
    steps: int = 51580
    inverse_dynamics_prob: float = 0.0
    modified_ft_prob: float = 0.0
    init: str | None = None


@dataclass
class TurnStageConfig:
    """The turn stage (ours; 0 steps, the default, builds none): between pretraining and fine-tuning, the turn's own
    crop ViT and head (`policy.turn_features="own"`) trained alone on the twist trajectories' before/after pictures
    with the turn loss, every other weight frozen, at its own batch and constant LR. Why a stage: the turn is learnt
    only after a plateau of ~600 steps at batch 32 and LR 1e-3 that no fine-tuning gives it (docs/policy.md, "A turn
    stage first"). It saves only its final checkpoint: interrupted, it starts again (~13 min at 2000 steps on 2
    cores)."""

    steps: int = 0
    batch_size: int = 32
    lr: float = 1e-3


@dataclass
class LogConfig:
    log_every: int = 10
    eval_every: int = 1000  # validation loss on held-out trajectories
    val_batches: int = 8
    checkpoint_every: int = 5000
    keep_last: int = 2
    tensorboard: bool = True
    wandb: bool = False
    wandb_project: str = "midas"
    wandb_mode: str = "offline"
    progress: bool = True


@dataclass
class TrainConfig:
    """Everything a run needs. `policy` is a PolicyConfig; in files it may be a preset name ("20M") or a
    mapping with an optional `preset` key plus field overrides (`{preset: 20M, variant: vima}`)."""

    out: str = "runs/midas"
    seed: int = 0
    precision: str = "auto"  # "auto": bf16 where bf16 matmuls are fast (GPU, AMX CPUs), else fp32 (precision.py)
    device: str = "auto"  # "auto" | "cpu" | "cuda"
    threads: int = 2  # torch intra-op threads on CPU
    # "jemalloc": the `midas train` / `midas experiment run` process restarts itself on jemalloc where the library
    # is installed (midas.train.memory: the glibc heap slows a long CPU run; values are the same bit for bit)
    allocator: str = "system"
    data: DataConfig = field(default_factory=DataConfig)
    policy: PolicyConfig = field(default_factory=lambda: dataclasses.replace(PRESETS["2M"]))
    optim: OptimConfig = field(default_factory=OptimConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    turn: TurnStageConfig = field(default_factory=TurnStageConfig)
    log: LogConfig = field(default_factory=LogConfig)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse values that would train nothing, crash later inside torch, or quietly train something else,
        naming the dotted key, so a bad config fails before the dataset is read. Runs on construction and again
        when a run starts (the dataclasses are mutable). Three groups, in this order: the choices and which stages
        run, the counts, then the optimiser's values and the probabilities."""
        self._validate_stages()
        self._validate_counts()
        self._validate_rates()

    def _validate_stages(self) -> None:
        _choice("precision", self.precision, PRECISIONS)
        _choice("allocator", self.allocator, ALLOCATORS)
        _choice("device", self.device, ("auto", "cpu", "cuda"))
        _choice("pretrain.objective", self.pretrain.objective, OBJECTIVES)
        _choice("data.batch_grouping", self.data.batch_grouping, BATCH_GROUPINGS)
        d, p, f = self.data, self.pretrain, self.finetune
        if not (p.enabled or f.enabled):
            raise ConfigError("pretrain.enabled and finetune.enabled are both false: nothing to train")
        if self.turn.steps > 0 and (self.policy.turn_features != "own" or not f.enabled):
            raise ConfigError(
                "turn.steps > 0 trains the turn's own crop ViT before fine-tuning: it needs "
                "policy.turn_features=own (and a turn loss or turn_inject) and finetune.enabled=true"
            )
        if p.enabled and f.enabled and f.init is not None:
            raise ConfigError(
                "finetune.init is used only when pretraining is off (pretrain.enabled=false, as in "
                "`midas finetune --init`); with it on, fine-tuning starts from the pretrained policy"
            )
        if d.tasks is not None and not d.tasks:
            raise ConfigError("data.tasks is an empty list; leave it out (null) to train on every task")

    def _validate_counts(self) -> None:
        d, o, p, f, log = self.data, self.optim, self.pretrain, self.finetune, self.log
        at_least_one = [
            ("threads", self.threads),
            ("optim.batch_size", o.batch_size),
            ("optim.grad_accum", o.grad_accum),
            ("log.log_every", log.log_every),
            ("log.eval_every", log.eval_every),
            ("log.val_batches", log.val_batches),
            ("log.checkpoint_every", log.checkpoint_every),
            ("log.keep_last", log.keep_last),
        ]
        at_least_one += [("pretrain.steps", p.steps)] if p.enabled else []
        at_least_one += [("pretrain.two_step_steps", p.two_step_steps)] if p.enabled and p.two_step else []
        at_least_one += [("finetune.steps", f.steps)] if f.enabled else []
        at_least_one += [("turn.batch_size", self.turn.batch_size)] if self.turn.steps > 0 else []
        at_least_one += [("data.max_trajectories", d.max_trajectories)] if d.max_trajectories is not None else []
        for key, value in at_least_one:
            _check(key, value, value >= 1, ">= 1")
        _check("threads", self.threads, self.threads <= MAX_THREADS, f"<= {MAX_THREADS}")
        _check("data.workers", d.workers, d.workers >= 0, ">= 0")
        _check("data.cache_gb", d.cache_gb, d.cache_gb >= 0, ">= 0")
        if d.cache_gb > 0 and d.workers > 0:
            raise ConfigError(
                f"data.cache_gb={d.cache_gb:g} needs data.workers=0 (got {d.workers}): loader workers are started "
                "anew each epoch, so their caches would be thrown away"
            )

    def _validate_rates(self) -> None:
        d, o, p, f = self.data, self.optim, self.pretrain, self.finetune
        _check("optim.lr", o.lr, 0 < o.lr <= MAX_LR, f"> 0 and <= {MAX_LR:g}")
        _check("turn.lr", self.turn.lr, 0 < self.turn.lr <= MAX_LR, f"> 0 and <= {MAX_LR:g}")
        _check("turn.steps", self.turn.steps, self.turn.steps >= 0, ">= 0")
        _check("optim.min_lr", o.min_lr, 0 <= o.min_lr <= o.lr, f"in [0, optim.lr={o.lr:g}]")
        _check("optim.weight_decay", o.weight_decay, o.weight_decay >= 0, ">= 0")
        _check("optim.grad_clip", o.grad_clip, o.grad_clip > 0, "> 0 (a very large value turns clipping off)")
        for i, beta in enumerate(o.betas):
            _check(f"optim.betas[{i}]", beta, 0 <= beta < 1, "in [0, 1)")
        # Fractions of a whole: 1 would leave no training data / no decay after the warm-up.
        for key, value in (("data.val_fraction", d.val_fraction), ("optim.warmup_fraction", o.warmup_fraction)):
            _check(key, value, 0 <= value < 1, "in [0, 1)")
        for key, value in (
            ("pretrain.modified_ft_prob", p.modified_ft_prob),
            ("finetune.modified_ft_prob", f.modified_ft_prob),
            ("finetune.inverse_dynamics_prob", f.inverse_dynamics_prob),
            ("pretrain.grayscale_prob", p.grayscale_prob),
            ("pretrain.color_jitter", p.color_jitter),
        ):  # > 1 would invert colours
            _check(key, value, 0 <= value <= 1, "in [0, 1]")
        _check("pretrain.bbox_shift_px", p.bbox_shift_px, p.bbox_shift_px >= 0, ">= 0")
        if o.batch_size % o.grad_accum:
            raise ConfigError(f"optim.batch_size={o.batch_size} must divide by optim.grad_accum={o.grad_accum}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        return build_config(cls, data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path, overrides: Sequence[str] = ()) -> TrainConfig:
        """A YAML or JSON file (by content: JSON is YAML), then `key.sub=value` overrides."""
        data = read_mapping(path)
        return cls.from_dict(apply_overrides(data, overrides))


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply `a.b=value` strings to a raw config mapping; values parse as YAML scalars (`true`, `3`, `[a, b]`).
    Type checking happens when the mapping is built into dataclasses."""
    data = json.loads(json.dumps(data))  # deep copy of plain data
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r} is not of the form key.sub=value")
        value = yaml.safe_load(raw) if raw else ""
        node = data
        parts = key.split(".")
        for p in parts[:-1]:
            child = node.get(p)
            if isinstance(child, str) and p == "policy":  # a preset name becomes a mapping to extend
                child = {"preset": child}
            if child is None:
                child = {}
            if not isinstance(child, dict):
                raise ConfigError(f"override {item!r}: {p} is not a section")
            node[p] = child
            node = child
        node[parts[-1]] = value
    return data


def _choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {choices}, got {value!r}")


def _check(key: str, value: float, ok: bool, rule: str) -> None:
    """Refuse `value` unless `ok`; a non-finite number (`.inf`, `.nan` in YAML) is refused whatever the rule,
    since no setting means infinity and NaN would only show up later as NaN weights."""
    if not ok or not math.isfinite(value):
        raise ConfigError(f"{key} must be {rule}, got {value if isinstance(value, int) else format(value, 'g')}")


def _policy(value: Any, where: str) -> PolicyConfig:
    if isinstance(value, PolicyConfig):
        return value
    if isinstance(value, str):
        value = {"preset": value}
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a preset name or a mapping, got {value!r}")
    value = dict(value)
    name = value.pop("preset", None)
    base = PolicyConfig().to_dict()
    if name is not None:
        if name not in PRESETS:
            raise ConfigError(f"{where}.preset: unknown preset {name!r}; choose from {list(PRESETS)}")
        base = PRESETS[name].to_dict()
        # Derived fields of the preset must re-derive if the variant changes (e.g. RC off for vima).
        for derived in ("residual_connection", "autoregressive_actions"):
            base[derived] = None
    known = set(base)
    unknown = sorted(set(value) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {where}; valid keys: {sorted(known | {'preset'})}")
    hints = typing.get_type_hints(PolicyConfig)
    for k, v in value.items():
        base[k] = _coerce(v, hints[k], f"{where}.{k}")
    return PolicyConfig(**base)


def build_config(cls: type, data: Any, where: str = "") -> Any:
    """The dataclass `cls` (nested dataclasses too) from a raw mapping, every value checked against its annotation:
    the one builder of every config a user writes (training here; an experiment's scale and row in
    midas.experiments.catalog). Unknown keys are refused with the valid ones, a missing required key is named, and every
    error names its dotted key (`where` is the prefix, e.g. "eval.")."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"{where.rstrip('.') or 'config'}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    of = f" of {where.rstrip('.')}" if where else ""
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"unknown key(s) {[f'{where}{k}' for k in unknown]}; valid keys{of}: {names}")
    required = dataclasses.MISSING
    missing = [f"{where}{f.name}" for f in fields if f.default is required and f.default_factory is required]
    missing = [k for k in missing if k[len(where) :] not in data]
    if missing:
        raise ConfigError(f"missing key(s) {missing}; valid keys{of}: {names}")
    kwargs = {}
    for name, value in data.items():
        tp, key = hints[name], f"{where}{name}"
        if tp is PolicyConfig:
            kwargs[name] = _policy(value, key)
        elif dataclasses.is_dataclass(tp):
            kwargs[name] = build_config(tp, value, key + ".")
        else:
            kwargs[name] = _coerce(value, tp, key)
    return cls(**kwargs)


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check `value` against annotation `tp`; ints are accepted for floats, and strings that spell a number
    for numbers (YAML 1.1 reads `1e-4` as a string)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key)
            except ValueError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{key}: {value!r} does not fit {tp} ({'; '.join(errors)})")
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{key}: expected {len(args)} items, got {value!r}")
            return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        items = [_coerce(v, inner, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {value!r}")
        k_tp, v_tp = args or (Any, Any)
        return {_coerce(k, k_tp, f"{key} (a key)"): _coerce(v, v_tp, f"{key}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        return build_config(tp, value, key + ".")
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true/false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{key}: expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    raise ConfigError(f"{key}: unsupported type {tp}")


def config_diff(a: dict[str, Any], b: dict[str, Any], prefix: str = "", ignore: Collection[str] = ()) -> list[str]:
    """The fields whose values differ between two `to_dict()` results, as `dotted.name: checkpoint A vs
    requested B`, leaving out the dotted names in `ignore`."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb, key = a.get(k), b.get(k), f"{prefix}{k}"
        if key in ignore:
            continue
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_diff(va, vb, key + ".", ignore)
        elif json.dumps(va) != json.dumps(vb):
            out.append(f"{key}: checkpoint {va!r} vs requested {vb!r}")
    return out


def saved_config_diff(saved: dict[str, Any], config: TrainConfig, ignore: Collection[str] = ()) -> list[str]:
    """`config_diff` of a checkpoint's saved train_config.json against `config`, leaving out RESUME_MAY_CHANGE and
    `ignore`. A field the saved config lacks (added to TrainConfig since) counts as its default, which is what the
    code that wrote it did: every new switch defaults to the behaviour before it."""
    try:
        saved = TrainConfig.from_dict(saved).to_dict()
    except ConfigError:
        pass  # a field since removed or renamed: compared as saved, so the diff names it
    return config_diff(saved, config.to_dict(), ignore={*RESUME_MAY_CHANGE, *ignore})
