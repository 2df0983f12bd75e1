"""The release recipe at a small fraction of its scale: each stage's rate, and the full recipe's projected wall time.

    python benchmarks/pipeline_speed.py [--row full_midas_pretrain_inject] [--episodes-per-task 18]
                                        [--pretrain-steps 20] [--finetune-steps 20] [--eval-episodes 2]
                                        [CHECKPOINT | --eval-trained] [--keep DIR] [--json OUT]
                                        [--save experiments/stage_rates.json]

Runs the row's own pipeline (`experiments/<scale>.yaml` + `experiments/configs/<row>.yaml`, read here without
`midas.experiment`) with the recipe's worker counts, policy, batch and every other setting, only smaller:

* data: `--episodes-per-task` oracle episodes of each of the scale's tasks, `midas.data.generate.generate` with the
  scale's workers. Rate: episodes over the workers' own running time (each worker's envs are built inside it,
  so env construction and cold prompt-image caches are in the rate, which over-counts them a little); start-up
  (spawning, imports) is the rest of the wall time.
* reads: every trajectory read once by `TrajectoryDataset` in this process (training's first pass over the data,
  before its sample cache holds it).
* training: `midas.train.train` with `--pretrain-steps` / `--finetune-steps`; steps/s per stage from the trainer's
  metrics.jsonl (`samples_per_s` over each log interval, the first interval of a stage left out as warm-up);
  start-up is the rest of the training call's wall time (policy build, validation and checkpoint of each stage).
* evaluation: `midas.evaluate.runner.evaluate` on the scale's evaluation partition with `--eval-episodes` per
  task-level and the scale's workers, by default with the released checkpoint (CHECKPOINT, by default
  checkpoints/midas-2M-full: its
  episodes are as long as a trained policy's; an untrained policy runs most episodes to the step limit). Rate:
  workers x episodes / the episodes' summed CPU seconds; start-up is the rest of the wall time.

The projection is `midas.pipeline_rates.project` of the scale's full amounts (episodes, stage steps, evaluation
episodes) at these rates; `--save` writes the rates where `midas experiment plan` can read them (RATES_FILE in
the experiments folder). On a machine where other jobs run every rate is contended: say so with the figures."""

from __future__ import annotations

import argparse
import copy
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import ROOT, add_checkpoint, add_json

os.environ.setdefault("OMP_NUM_THREADS", "1")

from midas.config_file import read_mapping
from midas.pipeline_rates import Recipe, StageRates, project, recipe_for, save_rates


def load_row(experiments: Path, row: str) -> tuple[dict, list[str]]:
    """(the row's scale as a mapping, the row's overrides)."""
    exp = read_mapping(experiments / "configs" / f"{row}.yaml")
    scale = read_mapping(experiments / f"{exp.get('scale', 'scale')}.yaml")
    return scale, list(exp.get("overrides") or [])


def train_config(scale: dict, overrides: list[str], out: Path, data: Path, extra: list[str]):
    from midas.train import TrainConfig
    from midas.train.config import apply_overrides

    raw = copy.deepcopy(scale.get("train") or {})
    raw["out"] = str(out)
    raw.setdefault("data", {})["path"] = str(data)
    return TrainConfig.from_dict(apply_overrides(raw, [*overrides, *extra]))


def measure_data(root: Path, d: dict, episodes: int) -> dict:
    from midas.data.generate import generate

    t0 = time.perf_counter()
    r = generate(str(root), d.get("partition", "train"), d["tasks"], episodes_per_task=episodes, workers=d["workers"])
    wall = time.perf_counter() - t0
    rate = sum(r.per_worker_episodes_per_s)
    return {"episodes": r.generated, "wall_s": wall, "episodes_per_s": rate,
            "wall_episodes_per_s": r.generated / wall, "startup_s": max(0.0, wall - r.generated / rate)}  # fmt: skip


def measure_reads(root: Path) -> dict:
    from midas.data.reader import TrajectoryDataset

    ds = TrajectoryDataset(str(root))
    t0 = time.perf_counter()
    for i in range(len(ds)):
        ds[i]
    return {"trajectories": len(ds), "s_per_trajectory": (time.perf_counter() - t0) / len(ds)}


def measure_train(config) -> dict:
    from midas.train import train

    t0 = time.perf_counter()
    train(config)
    wall = time.perf_counter() - t0
    records = [json.loads(line) for line in (Path(config.out) / "metrics.jsonl").read_text().splitlines()]
    batch = config.optim.batch_size
    rates: dict[str, float] = {}
    for stage in dict.fromkeys(r["stage"] for r in records if "samples_per_s" in r):
        vals = [r["samples_per_s"] for r in records if r.get("stage") == stage and "samples_per_s" in r]
        rates[stage] = statistics.median(vals[1:] if len(vals) > 1 else vals) / batch
    return {"wall_s": wall, "steps_per_s": rates}


def measure_eval(checkpoint: str, e: dict, episodes: int, out: Path) -> dict:
    from midas.evaluate.runner import evaluate

    t0 = time.perf_counter()
    res = evaluate(checkpoint, partition=e.get("partition", "all"), tasks=e.get("tasks", "all"),
                   episodes_per_task=episodes, workers=e.get("workers", 2), out=out, videos_per_task=0,
                   progress=False)  # fmt: skip
    wall = time.perf_counter() - t0
    eps = res["episodes"]
    cpu = sum(float(r.get("cpu_seconds", 0.0)) for r in eps)
    workers = max(1, int(e.get("workers", 2)))
    rate = workers * len(eps) / cpu if cpu else len(eps) / wall
    return {"episodes": len(eps), "wall_s": wall, "episodes_per_s": rate, "wall_episodes_per_s": len(eps) / wall,
            "startup_s": max(0.0, wall - len(eps) / rate)}  # fmt: skip


def full_recipe(scale: dict, overrides: list[str], tmp: Path) -> Recipe:
    from midas.evaluate.suites import plan

    d, e = scale["data"], scale.get("eval") or {}
    config = train_config(scale, overrides, tmp / "full-run", tmp / "full-data", [])
    _, items = plan(e.get("partition", "all"), e.get("tasks", "all"), e.get("episodes_per_task", 100), 0, 0)
    return recipe_for(
        config,
        episodes=d["episodes_per_task"] * len(d["tasks"]),
        gen_workers=d["workers"],
        eval_episodes=len(items),
        eval_workers=e.get("workers", 2),
        policy=str(scale["train"].get("policy", "2M")),
    )


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "?"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", type=Path, default=ROOT / "experiments")
    ap.add_argument("--row", default="full_midas_pretrain_inject")
    ap.add_argument("--episodes-per-task", type=int, default=18, help="per task; >= 17: task-grouped batches of 16")
    ap.add_argument("--pretrain-steps", type=int, default=20)
    ap.add_argument("--finetune-steps", type=int, default=20)
    ap.add_argument("--eval-episodes", type=int, default=2, help="per task-level")
    add_checkpoint(ap, help="the checkpoint the evaluation stage runs")
    ap.add_argument("--eval-trained", action="store_true", help="evaluate the checkpoint trained here instead")
    ap.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    ap.add_argument("--note", default="", help="what the machine was doing (saved with the rates)")
    add_json(ap)
    ap.add_argument("--save", default=None, help="write the rates here (e.g. experiments/stage_rates.json)")
    return ap


def main() -> None:
    args = parser().parse_args()
    scale, overrides = load_row(args.experiments, args.row)
    with tempfile.TemporaryDirectory() as t:
        tmp = args.keep or Path(t)
        tmp.mkdir(parents=True, exist_ok=True)
        data, run = tmp / "data", tmp / "run"
        extra = [f"pretrain.steps={args.pretrain_steps}", f"finetune.steps={args.finetune_steps}", "log.log_every=5",
                 "log.progress=false"]  # fmt: skip
        config = train_config(scale, overrides, run, data, extra)
        res: dict = {"row": args.row, "commit": _commit(), "machine": f"{platform.node()} {os.cpu_count()} cores"}
        print(f"data: {args.episodes_per_task} episodes x {len(scale['data']['tasks'])} tasks ...", file=sys.stderr)
        res["data"] = measure_data(data, scale["data"], args.episodes_per_task)
        res["reads"] = measure_reads(data)
        print("train ...", file=sys.stderr)
        res["train"] = measure_train(config)
        from midas.train.stages import plan_stages

        small = {s.name: s.steps for s in plan_stages(config)}
        busy = sum(n / res["train"]["steps_per_s"][k] for k, n in small.items() if k in res["train"]["steps_per_s"])
        reads = res["reads"]["trajectories"] * res["reads"]["s_per_trajectory"]
        res["train"]["startup_s"] = max(0.0, res["train"]["wall_s"] - busy - reads)
        ckpt = str(run / list(small)[-1] / "final") if args.eval_trained else args.checkpoint
        print(f"evaluate {ckpt} ...", file=sys.stderr)
        res["eval"] = measure_eval(ckpt, scale.get("eval") or {}, args.eval_episodes, tmp / "eval")
        recipe = full_recipe(scale, overrides, tmp)
    rates = StageRates(
        gen_workers=scale["data"]["workers"],
        gen_episodes_per_s=res["data"]["episodes_per_s"],
        gen_startup_s=res["data"]["startup_s"],
        policy=recipe.policy,
        batch_size=recipe.batch_size,
        steps_per_s=res["train"]["steps_per_s"],
        read_s_per_trajectory=res["reads"]["s_per_trajectory"],
        train_startup_s=res["train"]["startup_s"],
        eval_workers=(scale.get("eval") or {}).get("workers", 2),
        eval_episodes_per_s=res["eval"]["episodes_per_s"],
        eval_startup_s=res["eval"]["startup_s"],
        eval_policy=ckpt,
        measured=datetime.date.today().isoformat(),
        note=f"benchmarks/pipeline_speed.py at {res['commit']} on {res['machine']}. {args.note}".strip(),
    )
    proj = project(recipe, rates)
    res["rates"], res["recipe"] = rates.to_json(), recipe.__dict__
    res["projection_s"] = proj.seconds
    res["assumptions"] = proj.assumptions
    print(_table(res, recipe, proj))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    if args.save:
        save_rates(args.save, rates)


def _table(res: dict, recipe: Recipe, proj) -> str:
    d, tr, ev = res["data"], res["train"], res["eval"]
    lines = [
        f"pipeline speed of {res['row']} at {res['commit']} ({res['machine']})",
        "| stage | measured here | rate | full recipe | projected min |",
        "|---|---|---|---|---|",
        f"| data | {d['episodes']} episodes in {d['wall_s']:.0f} s | {d['episodes_per_s']:.1f} episodes/s "
        f"({d['wall_episodes_per_s']:.1f} with start-up {d['startup_s']:.0f} s) | {recipe.episodes} episodes on "
        f"{recipe.gen_workers} workers | {proj.seconds['data'] / 60:.1f} |",
    ]
    for k, n in recipe.stage_steps.items():
        rate = tr["steps_per_s"].get(k, float("nan"))
        extra = (f"; + start-up {tr['startup_s']:.0f} s and a first read of {recipe.trajectories} trajectories at "
                 f"{1000 * res['reads']['s_per_trajectory']:.1f} ms") if k == next(iter(recipe.stage_steps)) else ""  # fmt: skip
        lines.append(f"| {k} | (short run, {tr['wall_s']:.0f} s in all) | {rate:.2f} steps/s at batch "
                     f"{recipe.batch_size}{extra} | {n} steps | {proj.seconds.get(k, 0) / 60:.1f} |")  # fmt: skip
    lines.append(
        f"| evaluate | {ev['episodes']} episodes in {ev['wall_s']:.0f} s | {ev['episodes_per_s']:.2f} episodes/s "
        f"(CPU-based; {ev['wall_episodes_per_s']:.2f} wall, start-up {ev['startup_s']:.0f} s) | "
        f"{recipe.eval_episodes} episodes | {proj.seconds['evaluate'] / 60:.1f} |"
    )
    lines.append(f"| **total** | | | | **{proj.total / 60:.0f}** |")
    lines += [f"assumption: {a}" for a in proj.assumptions]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
