"""The catalogue of experiments: typed scales and rows, where each row's data and run folders are, and the
training config it resolves to.

Every experiment is a *scale* (`experiments/scale.yaml` by default: data, steps, seeds, evaluation) plus the
overrides in `experiments/configs/NAME.yaml`, so rows differ only in what the paper varies; a row picks another
scale with `scale: NAME` (`experiments/full.yaml`: all 13 training tasks, every level). Data is generated once per
distinct data section and shared; a row whose comparison needs other tasks (the in-context suite trains on
Follow Motion, whose prompt format its edited test prompts use) changes the `data:` section in its own config
and gets its own data directory. A scale with a `store:` keeps its data and run folders outside the work tree
(which is laid anew each session, while hours-long runs must survive one).

Nothing here imports torch: `experiment plan` and `list` read the catalogue in a light process."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from midas.config_file import read_mapping
from midas.contract import SCENE_VERSION
from midas.errors import ConfigError
from midas.train.config import build_config

if TYPE_CHECKING:
    from midas.train import TrainConfig

ROOT = Path("experiments")
DEFAULT_SCALE = "scale"
EXPERIMENTS_ENV = "MIDAS_EXPERIMENTS"  # where the experiments folder is, when not ./experiments (outside a checkout)
STORE_ENV = "MIDAS_EXPERIMENT_STORE"  # overrides the `store:` base of every scale that has one


def experiments_root(given: Path | None = None) -> Path:
    """The experiments folder: `--experiments DIR`, else $MIDAS_EXPERIMENTS, else ./experiments (a checkout's).
    One without configs/ is a one-line error naming where it looked: an installed midas run outside a checkout
    would otherwise list nothing and say nothing."""
    root = given or Path(os.environ.get(EXPERIMENTS_ENV) or ROOT)
    if not (root / "configs").is_dir():
        raise ConfigError(
            f"no experiments at {root.resolve()} (looked for configs/*.yaml there); run from a midas checkout, or "
            f"point --experiments DIR or ${EXPERIMENTS_ENV} at a checkout's experiments/ folder"
        )
    return root


@dataclass(frozen=True)
class DataSection:
    """A scale's `data:` section, what `midas data generate` makes; a row's own `data:` may change any key."""

    partition: str
    tasks: list[str]
    episodes_per_task: int
    workers: int


@dataclass(frozen=True)
class EvalSection:
    """A scale's `eval:` section: `tasks` defaults to the tasks the row trained on; the values are checked as
    `midas eval` checks its flags (EvalSettings) when the scale is read."""

    partition: str
    episodes_per_task: int
    workers: int
    videos_per_task: int
    tasks: str | list[str] | None = None

    def __post_init__(self) -> None:
        from midas.evaluate.settings import EvalSettings

        try:
            EvalSettings(**{k: v for k, v in asdict(self).items() if v is not None})
        except ConfigError as err:
            raise ConfigError(f"eval: {err}") from None


@dataclass(frozen=True)
class Curve:
    """A scale's `curves.NAME`: rows that vary one quantity (model size, data size), each at its `x`, drawn by
    `experiment report` as success per level against x (the paper's Fig. 8)."""

    title: str
    x_label: str
    rows: dict[str, float]


@dataclass(frozen=True)
class Scale:
    """`experiments/NAME.yaml`: what every row of the scale shares. `train` is a training config's mapping,
    checked as one when a row's config is built (`build_train_config`, which every verb reaches before work
    starts); `store` moves the data and run folders out of the work tree; `executor`/`ray_address` say where
    generation and evaluation run; `curves` name the rows its report draws as curves."""

    data: DataSection
    train: Any
    eval: EvalSection
    store: str | None = None
    executor: str | None = None
    ray_address: str | None = None
    curves: dict[str, Curve] = field(default_factory=dict)


@dataclass(frozen=True)
class Row:
    """`experiments/configs/NAME.yaml`: one experiment on a scale (`scale` names it). `overrides` are
    `--override` strings on the scale's train section; `data` changes keys of the scale's data section; `suite`
    evaluates on a suite instead of the scale's partition; `paper_row` names the paper's row its reports put
    beside it."""

    description: str = ""
    scale: str = DEFAULT_SCALE
    paper_row: str | None = None
    overrides: list[str] = field(default_factory=list)
    suite: str | None = None
    data: Any = None


@dataclass(frozen=True)
class Experiment:
    """A row on its scale with the folders it works in: all the pipeline (`run.run_stages`) needs. A catalogued
    row gets its folders from its scale's store (`resolve`); the demo gets them from its `--out` folder. The
    training config holds the run folder (`out`) and the data folder (`data.path`)."""

    name: str
    scale: Scale
    row: Row
    config: TrainConfig
    eval_dir: Path

    @property
    def data(self) -> DataSection:
        return data_section(self.scale, self.row)

    def eval_target(self) -> tuple[str, list[str] | str | None]:
        """(partition, tasks) the row is evaluated on: its own suite if it names one, else the scale's evaluation
        partition over the scale's `eval.tasks` (default: the tasks it trained on)."""
        if self.row.suite:
            return self.row.suite, None
        e = self.scale.eval
        return e.partition, e.tasks if e.tasks is not None else self.data.tasks


def experiment_names(root: Path = ROOT) -> list[str]:
    return sorted(p.stem for p in (root / "configs").glob("*.yaml"))


def scale_names(root: Path = ROOT) -> list[str]:
    return sorted(p.stem for p in root.glob("*.yaml"))


def load_scale(name: str, root: Path = ROOT) -> Scale:
    """The scale `root/NAME.yaml`, every key checked (`build_config`): a misspelt key is refused when it is read,
    naming the file and the dotted key, not a KeyError deep in a run."""
    path = root / f"{name}.yaml"
    return _built(Scale, read_mapping(path), path)


def load_experiment(name: str, root: Path = ROOT) -> tuple[Scale, Row]:
    """(the row's scale, the row's own config), both checked."""
    names = experiment_names(root)
    if name not in names:
        raise ValueError(f"unknown experiment {name!r}; valid experiments: {', '.join(names)}")
    path = root / "configs" / f"{name}.yaml"
    row = _built(Row, read_mapping(path), path)
    scales = scale_names(root)
    if row.scale not in scales:
        raise ValueError(f"experiment {name!r} names scale {row.scale!r}; valid scales: {', '.join(scales)}")
    return load_scale(row.scale, root), row


def _built(cls: type, raw: dict, path: Path) -> Any:
    """`cls` from a file's mapping; an error names the file (ConfigError: exit code 2)."""
    try:
        return build_config(cls, raw)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def store_dir(scale_name: str, scale: Scale, root: Path = ROOT) -> Path:
    """Where a scale keeps its data/ and runs/: the work tree (`root`) unless the scale names a `store:` base,
    then `<base>/<scale name>/` with `MIDAS_EXPERIMENT_STORE` (if set) as the base. Rows without a store keep
    the paths their committed results were made with."""
    if scale.store is None:
        return root
    return Path(os.environ.get(STORE_ENV) or scale.store).expanduser() / scale_name


def data_section(scale: Scale, row: Row) -> DataSection:
    """The row's data: the shared scale's, with the keys the row's own `data:` section changes (checked as the
    scale's are)."""
    own = row.data or {}
    if not isinstance(own, dict):
        raise ConfigError(f"data: expected a mapping, got {own!r}")
    return build_config(DataSection, {**asdict(scale.data), **own}, "data.")


def data_dir(data: DataSection, store: Path = ROOT) -> Path:
    """One directory per distinct data section and scene revision, so rows with the same data share one
    generation and data of other scenes is never reused."""
    key = json.dumps({**asdict(data), "scene_version": SCENE_VERSION}, sort_keys=True).encode()
    return store / "data" / hashlib.sha1(key).hexdigest()[:10]


def run_dir(store: Path, name: str) -> Path:
    """The row's run folder in its store: training stages, wall_times.json, and the evaluation in eval/."""
    return store / "runs" / name


def build_train_config(scale: Scale, row: Row, out: Path, data_path: Path) -> TrainConfig:
    """The scale's `train` section with its run folder and data folder filled in, then the row's overrides
    (validated like `midas train` validates them): one builder for the catalogue's rows and the demo."""
    from midas.train import TrainConfig
    from midas.train.config import apply_overrides

    raw = json.loads(json.dumps(scale.train or {}))
    raw["out"] = str(out)
    raw.setdefault("data", {})["path"] = str(data_path)
    return TrainConfig.from_dict(apply_overrides(raw, row.overrides))


def resolve(name: str, root: Path = ROOT) -> Experiment:
    """The catalogued row NAME with its folders in its scale's store: its run folder (`run_dir`, evaluation in
    its eval/) and the data folder its data section names (`data_dir`)."""
    scale, row = load_experiment(name, root)
    store = store_dir(row.scale, scale, root)
    run = run_dir(store, name)
    config = build_train_config(scale, row, run, data_dir(data_section(scale, row), store))
    return Experiment(name, scale, row, config, run / "eval")


def train_config(name: str, root: Path = ROOT) -> TrainConfig:
    """The row's full training config (`resolve`)."""
    return resolve(name, root).config


def executor_of(scale: Scale, executor: str | None = None, ray_address: str | None = None) -> tuple[str, str | None]:
    """Where a scale's generation and evaluation run: the command line's choice, else the scale's `executor:`
    and `ray_address:` keys, else here. Not part of the data's identity (`data_dir`): both executors make the
    same trajectories, so a folder either one filled is shared."""
    from midas.cluster import check_executor

    address = ray_address or scale.ray_address
    return check_executor(executor or scale.executor or "local", address), address
