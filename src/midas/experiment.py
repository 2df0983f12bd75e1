"""`midas experiment run NAME [NAME ...]` / `list` / `report`: the paper's comparison rows as one-command experiments.

Every experiment is `experiments/scale.yaml` (the shared scale: data, steps, seeds, evaluation) plus the overrides
in `experiments/configs/NAME.yaml`, so rows differ only in what the paper varies. Data is generated once per
distinct data section and shared; a row whose comparison needs other tasks (the in-context suite trains on
Follow Motion, whose prompt format its edited test prompts use) changes the `data:` section in its own config
and gets its own data directory. Runs resume; results land in `experiments/results/NAME/` (results.json/.md,
committed) and `experiments/report.md` puts them side by side with the paper's numbers as a labelled reference column."""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import time
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

if TYPE_CHECKING:
    from midas.train import TrainConfig

ROOT = Path("experiments")


def _load(path: Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    return yaml.safe_load(path.read_text()) or {}


def experiment_names(root: Path = ROOT) -> list[str]:
    return sorted(p.stem for p in (root / "configs").glob("*.yaml"))


def load_experiment(name: str, root: Path = ROOT) -> tuple[dict, dict]:
    names = experiment_names(root)
    if name not in names:
        raise ValueError(f"unknown experiment {name!r}; valid experiments: {', '.join(names)}")
    return _load(root / "scale.yaml"), _load(root / "configs" / f"{name}.yaml")


def data_section(scale: dict, exp: dict) -> dict:
    """The row's data: the shared scale's, with the keys the row's own `data:` section changes."""
    own = exp.get("data") or {}
    unknown = sorted(set(own) - set(scale["data"]))
    if unknown:
        raise ValueError(f"unknown data keys {unknown} in an experiment config; the scale's are {sorted(scale['data'])}")
    return {**scale["data"], **own}


def data_dir(data: dict, root: Path = ROOT) -> Path:
    """One directory per distinct data section, so rows with the same data share one generation."""
    key = json.dumps(data, sort_keys=True).encode()
    return root / "data" / hashlib.sha1(key).hexdigest()[:10]


def train_config(name: str, root: Path = ROOT) -> "TrainConfig":
    """The row's full training config: the scale's `train` section, its data directory and run folder, then the
    row's overrides (validated like `midas train` validates them)."""
    from midas.train import TrainConfig
    from midas.train.config import apply_overrides

    scale, exp = load_experiment(name, root)
    raw = json.loads(json.dumps(scale["train"]))
    raw["out"] = str(root / "runs" / name)
    raw.setdefault("data", {})["path"] = str(data_dir(data_section(scale, exp), root))
    return TrainConfig.from_dict(apply_overrides(raw, exp.get("overrides", [])))


def run_experiment(name: str, root: Path = ROOT) -> Path:
    """Generate (or reuse) the shared data, train with the row's overrides (resuming), evaluate, write results."""
    from midas.data.generate import generate
    from midas.evaluate.runner import evaluate
    from midas.train import train
    from midas.train.loop import plan_stages

    scale, exp = load_experiment(name, root)
    t0 = time.time()
    config = train_config(name, root)
    d = data_section(scale, exp)
    print(f"=== {name}: data ({config.data.path}) ===", flush=True)
    generate(config.data.path, partition=d["partition"], tasks=d["tasks"], episodes_per_task=d["episodes_per_task"], workers=d["workers"])
    run = Path(config.out)
    print(f"=== {name}: train ({run}) ===", flush=True)
    final = run / plan_stages(config)[-1].name / "final"
    if not (final / "model.safetensors").exists():
        final = Path(train(config, resume=run.exists() and any(run.iterdir())))
    e = scale["eval"]
    out = root / "results" / name
    print(f"=== {name}: evaluate ({out}) ===", flush=True)
    evaluate(str(final), partition=exp.get("suite", e["partition"]), tasks=None if exp.get("suite") else d["tasks"],
             episodes_per_task=e["episodes_per_task"], workers=e["workers"], out=out, videos_per_task=e["videos_per_task"])  # fmt: skip
    command = f"midas experiment run {name}"
    (out / "command.txt").write_text(
        f"{command}\n# scale: experiments/scale.yaml, overrides: {shlex.join(exp.get('overrides', []))}\n"
        + (f"# data: {json.dumps(exp['data'])}\n" if exp.get("data") else "")
        + f"# wall time {(time.time() - t0) / 60:.1f} min\n"
    )
    print(f"results: {out}")
    return out


def report(root: Path = ROOT) -> Path:
    """All finished experiments side by side: one table per result group (L1, the ICL suite, ...) since rows of
    different suites are not comparable, per task success with 95% intervals, and the paper's number for the
    row (`paper_row`) as a labelled reference column."""
    from midas.evaluate.paper_numbers import PAPER_ROW_MEANS
    from midas.evaluate.results import load_results

    groups: dict[str, dict[str, dict[int, dict]]] = {}  # group -> experiment -> task number -> cell
    names: dict[int, str] = {}
    paper_rows: dict[str, str] = {}
    for name in experiment_names(root):
        path = root / "results" / name / "results.json"
        if not path.exists():
            continue
        paper_rows[name] = load_experiment(name, root)[1].get("paper_row") or ""
        for c in load_results(path)["tasks"]:
            if c["success_pct"] is not None:
                groups.setdefault(c["group"], {}).setdefault(name, {})[c["task_number"]] = c
                names[c["task_number"]] = c["task"]
    lines = ["# Experiments at the CPU scale", "",
             "Scale: `experiments/scale.yaml` plus each row's `experiments/configs/NAME.yaml`. Success % with 95% "
             "Wilson intervals; the paper column is the paper's own figure for the row (original VIMA-Bench, 650K "
             "demonstrations, 92M policy), a reference, not a result of this project.", ""]
    for group, rows in groups.items():
        numbers = sorted({n for cells in rows.values() for n in cells})
        lines += [f"## {group}", "", "| experiment | " + " | ".join(f"T{n} {names[n]}" for n in numbers)
                  + " | mean | paper, all tasks of the group (reference) |", "|---|" + "---|" * (len(numbers) + 2)]
        for name, cells in rows.items():
            vals = [cells.get(n) for n in numbers]
            text = [f"{c['success_pct']:.0f} [{c['ci95_pct'][0]:.0f}, {c['ci95_pct'][1]:.0f}]" if c else "-"
                    for c in vals]
            done = [c["success_pct"] for c in vals if c]
            paper = PAPER_ROW_MEANS.get(paper_rows[name], {}).get(group)
            lines.append(f"| {name} | " + " | ".join(text) + f" | {sum(done) / len(done):.1f} | "
                         + ("-" if paper is None else f"{paper:.1f}") + " |")
        lines.append("")
    out = root / "report.md"
    out.write_text("\n".join(lines))
    print(out.read_text())
    return out


def run_experiments(names: list[str], root: Path = ROOT) -> list[Path]:
    """Several rows in order, never in parallel (two CPU jobs at once slow each several-fold). Every row's config
    is built first, so a misspelt last name or override fails now rather than an hour into the queue."""
    for name in names:
        train_config(name, root)
    return [run_experiment(name, root) for name in names]


def add_experiment_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="the paper's comparison rows as one-command experiments")
    esub = p.add_subparsers(dest="experiment_cmd", required=True)
    r = esub.add_parser("run", help="data -> train -> evaluate experiments, one after another (resumable)")
    r.add_argument("names", nargs="+", metavar="name", help="experiments to run, in this order")
    r.set_defaults(func=lambda a: (run_experiments(a.names), 0)[1])
    ls = esub.add_parser("list", help="the available experiments")
    ls.set_defaults(func=lambda a: (print("\n".join(f"{n:<24s}{load_experiment(n)[1].get('description', '')}" for n in experiment_names())), 0)[1])
    rep = esub.add_parser("report", help="all finished experiments side by side")
    rep.set_defaults(func=lambda a: (report(), 0)[1])
