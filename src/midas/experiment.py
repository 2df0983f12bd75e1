"""`midas experiment run NAME` / `list` / `report`: the paper's comparison rows as one-command experiments.

Every experiment is `experiments/scale.yaml` (the shared scale: data, steps, seeds, evaluation) plus the overrides
in `experiments/configs/NAME.yaml`, so rows differ only in what the paper varies. Data is generated once per
scale and shared; runs resume; results land in `experiments/results/NAME/` (results.json/.md, committed) and
`experiments/report.md` puts them side by side with the paper's numbers as a labelled reference column."""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import time
from pathlib import Path

import yaml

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


def _data_dir(scale: dict, root: Path) -> Path:
    key = json.dumps(scale["data"], sort_keys=True).encode()
    return root / "data" / hashlib.sha1(key).hexdigest()[:10]


def run_experiment(name: str, root: Path = ROOT) -> Path:
    """Generate (or reuse) the shared data, train with the row's overrides (resuming), evaluate, write results."""
    from midas.data.generate import generate
    from midas.evaluate.runner import evaluate
    from midas.train import TrainConfig, train
    from midas.train.config import apply_overrides

    scale, exp = load_experiment(name, root)
    t0 = time.time()
    data = _data_dir(scale, root)
    d = scale["data"]
    print(f"=== {name}: data ({data}) ===", flush=True)
    generate(str(data), partition=d["partition"], tasks=d["tasks"], episodes_per_task=d["episodes_per_task"], workers=d["workers"])
    run = root / "runs" / name
    raw = json.loads(json.dumps(scale["train"]))
    raw["out"] = str(run)
    raw.setdefault("data", {})["path"] = str(data)
    config = TrainConfig.from_dict(apply_overrides(raw, exp.get("overrides", [])))
    print(f"=== {name}: train ({run}) ===", flush=True)
    last = "finetune" if config.finetune.enabled else ("pretrain2" if config.pretrain.two_step else "pretrain")
    final = run / last / "final"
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
        f"# wall time {(time.time() - t0) / 60:.1f} min\n"
    )
    print(f"results: {out}")
    return out


def report(root: Path = ROOT) -> Path:
    """All finished experiments side by side: per task success with 95% intervals, and the paper's rows."""
    from midas.evaluate.results import load_results

    rows, tasks = {}, []
    for name in experiment_names(root):
        path = root / "results" / name / "results.json"
        if path.exists():
            res = load_results(path)
            rows[name] = {c["task"]: c for c in res["tasks"] if c["success_pct"] is not None}
            tasks += [t for t in rows[name] if t not in tasks]
    lines = ["# Experiments at the CPU scale", "", "Scale: `experiments/scale.yaml`. Success % on the evaluation level with 95% Wilson intervals.", ""]
    lines.append("| experiment | " + " | ".join(tasks) + " | mean |")
    lines.append("|---|" + "---|" * (len(tasks) + 1))
    for name, cells in rows.items():
        vals = [cells.get(t) for t in tasks]
        text = [f"{c['success_pct']:.0f} [{c['ci95_pct'][0]:.0f}, {c['ci95_pct'][1]:.0f}]" if c else "-" for c in vals]
        done = [c["success_pct"] for c in vals if c]
        mean = f"{sum(done) / len(done):.1f}" if done else "-"
        lines.append(f"| {name} | " + " | ".join(text) + f" | {mean} |")
    lines += ["", "Paper reference (original VIMA-Bench, 650K demonstrations, 92M): see spec/midas.md; the per-task",
              "reference column of each results.md lists MIDAS w/ Pretrain's per-task numbers."]  # fmt: skip
    out = root / "report.md"
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())
    return out


def add_experiment_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="the paper's comparison rows as one-command experiments")
    esub = p.add_subparsers(dest="experiment_cmd", required=True)
    r = esub.add_parser("run", help="data -> train -> evaluate one experiment (resumable)")
    r.add_argument("name")
    r.set_defaults(func=lambda a: (run_experiment(a.name), 0)[1])
    ls = esub.add_parser("list", help="the available experiments")
    ls.set_defaults(func=lambda a: (print("\n".join(f"{n:<24s}{load_experiment(n)[1].get('description', '')}" for n in experiment_names())), 0)[1])
    rep = esub.add_parser("report", help="all finished experiments side by side")
    rep.set_defaults(func=lambda a: (report(), 0)[1])
