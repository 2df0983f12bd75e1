"""What a row's run would do and what is already on disk, without running or importing torch: `experiment plan`
(data, every training stage, the evaluation, an estimate from measured rows) and `experiment list` (each row
done / partial / not run)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from midas.contract import RULES_VERSION, SCENE_VERSION
from midas.evaluate.results import revision
from midas.experiments.borrow import borrow_plan
from midas.experiments.catalog import (
    DEFAULT_SCALE,
    ROOT,
    experiment_names,
    load_experiment,
    resolve,
    run_dir,
    store_dir,
    train_config,
)
from midas.pipeline_rates import RATES_FILE, load_rates, project, recipe_for
from midas.train.stages import stage_done


def _timed_minutes(name: str, root: Path) -> float | None:
    """A finished row's total wall time from its committed command.txt, or None."""
    path = root / "results" / name / "command.txt"
    found = re.search(r"# wall time ([\d.]+) min", path.read_text()) if path.is_file() else None
    return float(found.group(1)) if found else None


def estimate_minutes(name: str, root: Path = ROOT) -> tuple[float, int] | None:
    """(minutes, rows it is based on): the median over finished rows of the same scale of their measured wall
    time scaled by training steps (this row's / theirs), or None when no row of the scale has been timed. Rough:
    evaluation and data time do not scale with steps, and a larger policy steps slower."""
    from midas.train.stages import plan_stages

    scale = load_experiment(name, root)[1].scale
    steps = sum(st.steps for st in plan_stages(train_config(name, root)))
    scaled = []
    for other in experiment_names(root):
        minutes = _timed_minutes(other, root)
        if minutes is not None and load_experiment(other, root)[1].scale == scale:
            theirs = sum(st.steps for st in plan_stages(train_config(other, root)))
            scaled.append(minutes * steps / max(theirs, 1))
    if not scaled:
        return None
    scaled.sort()
    return scaled[len(scaled) // 2], len(scaled)


def plan_texts(names: list[str], root: Path = ROOT) -> list[str]:
    """`experiment plan`: each row's plan, every name checked first (as a queue is), so a typo costs no output."""
    for name in names:
        load_experiment(name, root)
    return [plan_text(name, root) for name in names]


def plan_text(name: str, root: Path = ROOT) -> str:
    """What `experiment run NAME` will do, printed before it starts: data, every training stage with its steps
    and whether it is already finished, the evaluation episodes, and an estimate from measured rows."""
    from midas.data.manifest import read_manifest
    from midas.evaluate.suites import plan
    from midas.train.stages import plan_stages

    exp = resolve(name, root)
    config, d, e = exp.config, exp.data, exp.scale.eval
    run = Path(config.out)
    need = d.episodes_per_task * len(d.tasks)
    have = read_manifest(config.data.path).total if (Path(config.data.path) / "manifest.json").is_file() else 0
    lines = [
        f"plan for {name} ({root / exp.row.scale}.yaml):",
        (
            f"  data      {need} oracle episodes ({d.episodes_per_task} x {len(d.tasks)} tasks, partition "
            f"{d.partition}); {min(have, need)} already in {config.data.path}"
        ),
    ]
    lent = borrow_plan(run, config)
    lent_stages = lent.stages if lent is not None else ()
    for st in plan_stages(config):
        done = " (finished)" if stage_done(run, st.name) else ""
        done = f" (to borrow from {lent.donor.name})" if lent is not None and st.name in lent_stages else done
        batch = config.turn.batch_size if st.name == "turn" else config.optim.batch_size
        lines.append(f"  {st.name:<9s} {st.steps} steps at batch {batch}{done}")
    partition, tasks = exp.eval_target()
    cells, items = plan(partition, tasks, e.episodes_per_task, 0, 0)
    lines.append(f"  evaluate  {len(items)} episodes ({e.episodes_per_task} x {len(cells)} task-levels, {partition})")
    est = estimate_minutes(name, root)
    lines.append(
        f"  estimate  ~{est[0]:.0f} min from scratch (median of {est[1]} timed rows of this scale, scaled by "
        "training steps)"
        if est
        else "  estimate  none yet: no row of this scale has a measured wall time"
    )
    rates = load_rates(root / RATES_FILE)
    if rates is not None:
        done = {st.name for st in plan_stages(config) if stage_done(run, st.name)} | set(lent_stages)
        recipe = recipe_for(
            config, episodes=max(0, need - have), dataset_episodes=need, gen_workers=d.workers,
            eval_episodes=len(items), eval_workers=e.workers, policy=str(exp.scale.train.get("policy", "2M")),
            done_stages=done,
        )  # fmt: skip
        lines.append(f"  rates     {project(recipe, rates).summary()} left, from stage rates measured {rates.measured}")
    return "\n".join(lines)


def row_status(name: str, root: Path = ROOT) -> str:
    """ "done" (published results of today's scenes and rules), "stale" (published on an older SCENE_VERSION or
    RULES_VERSION: a table of today's rows cannot hold it, and `experiment run` measures it again), "partial" (a run
    folder with something in it, e.g. an interrupted run that `experiment run` resumes) or "not run"."""
    path = root / "results" / name / "results.json"
    if path.is_file():
        results = json.loads(path.read_text())
        return "done" if "settings" not in results or revision(results) == (SCENE_VERSION, RULES_VERSION) else "stale"
    scale, row = load_experiment(name, root)
    run = run_dir(store_dir(row.scale, scale, root), name)
    return "partial" if run.is_dir() and any(run.iterdir()) else "not run"


def list_lines(names: list[str], root: Path = ROOT) -> list[str]:
    """`experiment list`: name, status, scale and description per row, the names padded to the longest one."""
    width = max((len(n) for n in names), default=0) + 2
    lines = []
    for name in names:
        row = load_experiment(name, root)[1]
        scale = "" if row.scale == DEFAULT_SCALE else f"[{row.scale}] "
        lines.append(f"{name:<{width}s}{row_status(name, root):<9s}{scale}{row.description}")
    return lines
