"""`midas demo` / `make demo`: the main job, end to end, on a laptop CPU, as an experiment.

The packaged scale `demo.yaml` (the recipe, and why it is that small, are there) runs through the catalogue's
pipeline (`run.run_stages`: data -> inverse-dynamics pretraining -> fine-tuning -> evaluation) with its folders
under `--out` instead of a store. This module holds only what the demo adds: the random floor and the oracle
ceiling evaluated beside the trained policy, the released full-suite checkpoint (when the checkout has one) on
every task-level, and the HTML report, reports/demo/index.html.

Every stage reuses what an earlier run left in the output folder (generation and training resume, evaluations
resume from their episode logs), so a second run is quick. Each stage prints a heading; long ones show a
progress bar."""

from __future__ import annotations

import html
import json
import time
from pathlib import Path

from midas.experiments.catalog import Experiment, Row, build_train_config, executor_of, load_scale
from midas.experiments.release import RELEASE_DIR
from midas.experiments.run import WALL_TIMES, StageClock, run_stages

DEMO_SCALE = Path(__file__).with_name("demo.yaml")
# The policy `midas experiment release full_midas_pretrain_inject` publishes, measured on all 42 task-levels with few
# episodes each so the demo stays near 15 minutes on 2 cores: 42 x 10 episodes took 25 s of an 8.7-minute
# `make demo` (2026-12-18, 2 workers).
RELEASED = RELEASE_DIR  # run from the checkout's root, as `make demo` is
RELEASED_PAPER_ROW = "MIDAS w/ Pretrain"
RELEASED_EPISODES = 10
TRAINED = "midas"  # the trained policy's label: its folder out/eval/midas and its column in the report
FLOORS = ("random", "oracle")  # evaluated beside the trained policy: what no learning and perfect play score
PARTS = 5  # the demo's headings, [1/5] to [5/5]: the pipeline's three stages, the release, the report
HEADINGS = {
    "data": (1, "generate oracle demonstrations"),
    "train": (2, "pretrain (inverse dynamics) and fine-tune the policy"),
    "evaluate": (3, "evaluate: trained policy, random floor, oracle ceiling"),
}


def _heading(k: int, text: str) -> None:
    print(f"\n=== [{k}/{PARTS}] {text} ===", flush=True)


def demo_experiment(out: Path) -> Experiment:
    """The demo's scale as an experiment whose data, run and evaluation folders are out/data, out/run and
    out/eval/midas (the trained policy's evaluation beside the floors' out/eval/random and out/eval/oracle)."""
    scale = load_scale(DEMO_SCALE.stem, DEMO_SCALE.parent)
    row = Row(description="midas demo", scale=DEMO_SCALE.stem)
    config = build_train_config(scale, row, out / "run", out / "data")
    return Experiment("demo", scale, row, config, out / "eval" / TRAINED)


def evaluate_floors(exp: Experiment) -> dict[str, dict]:
    """The random policy and the oracle on the trained policy's evaluation plan, without videos, each in a folder
    beside the trained policy's (resumed from its episode log on a rerun)."""
    from midas.evaluate.runner import evaluate

    e = exp.scale.eval
    partition, tasks = exp.eval_target()
    results = {}
    for label in FLOORS:
        print(f"  {label}:")
        results[label] = evaluate(
            label, partition=partition, tasks=tasks, episodes_per_task=e.episodes_per_task, workers=e.workers,
            out=exp.eval_dir.parent / label, videos_per_task=0,
        )  # fmt: skip
    return results


def evaluate_released(out: Path) -> dict | None:
    """The released checkpoint on every task-level, or None (and one line) when this checkout has none. Its folder
    is named by the checkpoint's content, so a new release is measured afresh and an interrupted run resumes."""
    from midas.evaluate.episode_log import policy_fingerprint
    from midas.evaluate.policies import parse_policy_spec
    from midas.evaluate.runner import evaluate

    if not (RELEASED / "model.safetensors").is_file():
        print(f"  no released checkpoint at {RELEASED}; skipping its L1-L4 table")
        return None
    tag = policy_fingerprint(parse_policy_spec(str(RELEASED))).split(":")[-1][:10]
    return evaluate(
        str(RELEASED),
        partition="all",
        episodes_per_task=RELEASED_EPISODES,
        workers=2,
        out=out / "eval" / f"released-{tag}",
        videos_per_task=0,
    )


def released_section(own: dict, own_episodes: int, released: dict | None) -> tuple[str, str]:
    """(HTML, markdown) of the released checkpoint's part of the report: its L1-L4 tables with the paper's row,
    and the demo's own policy where it was measured (L1, its tasks); one line when there is no release."""
    from midas.evaluate.results import level_table, markdown_table
    from midas.evaluate.stats import wilson_interval
    from midas.evaluate.suites import LEVELS

    if released is None:
        return f"<p>No released checkpoint at {RELEASED}.</p>", f"No released checkpoint at {RELEASED}."
    half = RELEASED_EPISODES // 2
    lo, hi = (100 * x for x in wilson_interval(half, RELEASED_EPISODES))
    note = (
        f"{RELEASED}: one policy trained on all 13 training tasks, here {RELEASED_EPISODES} episodes per "
        f"task-level, so the 95% intervals are wide ({half} of {RELEASED_EPISODES} is [{lo:.0f}, {hi:.0f}]); its "
        "model card gives the 100-episode figures. The paper's row is a reference (original VIMA-Bench, 650K "
        "demonstrations, 92M). This demo's own policy is shown where it was measured."
    )
    entries = [
        (f"released {RELEASED.name} ({RELEASED_EPISODES} episodes per task)", released, RELEASED_PAPER_ROW),
        (f"this demo's policy ({own_episodes} episodes per task)", own, None),
    ]
    page, md = [f"<p>{html.escape(note)}</p>"], [note, ""]
    for level in LEVELS:
        rows = level_table(level, entries)
        head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
        body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
        page.append(f"<h3>{level}</h3><table><tr>{head}</tr>{body}</table>")
        md += [f"## {level}", "", *markdown_table(rows), ""]
    return "".join(page), "\n".join(md)


def curves_png(run: Path, out: Path, policy: str) -> Path | None:
    """Training curves from metrics.jsonl (train and validation loss per stage); None when it holds no loss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    path = run / "metrics.jsonl"
    if not path.exists():
        return None
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    plotted = 0
    for stage, colour in (("pretrain", "#4C72B0"), ("finetune", "#DD8452")):  # one colour per stage, train | val
        for key, style, name in (("loss", "-", "train"), ("val_loss", "o--", "validation")):
            pts = [(r["step"], r[key]) for r in rows if r.get("stage") == stage and key in r]
            if pts:
                xs, ys = zip(*pts)
                ax.plot(xs, ys, style, color=colour, label=f"{stage} {name}")
                plotted += 1
    if not plotted:
        plt.close(fig)
        return None
    ax.set_title(
        f"Training curves of the demo's {policy} policy: inverse-dynamics pretraining, then fine-tuning",
        fontsize=10,
        loc="left",
    )
    ax.set_xlabel("optimizer step")
    ax.set_ylabel("loss (log scale)")
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))  # 0.2 0.5 1 2, not 2 x 10^-1
    ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside: never over a curve
    ax.grid(alpha=0.3)
    png = out / "training_curves.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return png


def _rate(results: dict, task: str) -> tuple[float, float, float] | None:
    """(success %, CI low %, CI high %) of a task in a results document, None if it was not evaluated."""
    for cell in results.get("tasks", []):
        if cell.get("task") == task and cell.get("success_pct") is not None:
            return cell["success_pct"], *cell["ci95_pct"]
    return None


def write_report(
    out: Path, exp: Experiment, results: dict[str, dict], minutes: float, released: dict | None = None
) -> Path:
    """index.html is the results explorer of `midas view` over the demo's evaluations (out/eval/<label>/; the
    trained policy is the baseline of the differences), with the demo's own sections around it: the summary, the
    evaluator's bar charts, the released checkpoint's tables and the training curves. index.md has the tables.
    The summary's numbers are read from the demo's experiment, the one place they are set."""
    from midas.evaluate.view import build_view

    c, d, e = exp.config, exp.data, exp.scale.eval
    policy = exp.scale.train.get("policy")
    labels = list(results)
    head = "".join(f"<th>{html.escape(label)}</th>" for label in labels)
    rows, md = [], ["| task | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for task in d.tasks:
        cells, mcells = [], []
        for label in labels:
            r = _rate(results[label], task)
            text = "-" if r is None else f"{r[0]:.0f}% [{r[1]:.0f}, {r[2]:.0f}]"
            cells.append(f"<td>{text}</td>")
            mcells.append(text)
        rows.append(f"<tr><td>{html.escape(task)}</td>{''.join(cells)}</tr>")
        md.append(f"| {task} | " + " | ".join(mcells) + " |")
    charts = sorted(exp.eval_dir.rglob("*.png"))  # the evaluator's per-level bar charts
    curves = curves_png(Path(c.out), out, policy)
    full_html, full_md = released_section(results[TRAINED], e.episodes_per_task, released)
    intro = f"""<p>{len(d.tasks)} tasks, {d.episodes_per_task} oracle demonstrations each; {policy} policy, {c.pretrain.steps}
inverse-dynamics pretraining + {c.finetune.steps} fine-tuning steps (batch {c.optim.batch_size}); evaluation on {e.partition} with
{e.episodes_per_task} episodes per task (95% Wilson intervals). Total {minutes:.1f} min.</p>
<h2>Success rate ({e.partition})</h2><table><tr><th>task</th>{head}</tr>{"".join(rows)}</table>
<h2>Every evaluation, episode by episode</h2>"""
    extra = f"""{"".join(f"<p><img src='{c.relative_to(out)}' width='600'></p>" for c in charts)}
<h2>The released full-suite checkpoint on every level</h2>{full_html}
<h2>Training curves</h2>{f"<img src='{curves.name}' width='700'>" if curves else "<p>no metrics</p>"}"""
    folders = [exp.eval_dir.parent / label for label in labels]
    page = build_view(folders, out, title="midas demo", intro_html=intro, extra_html=extra, progress=lambda _: None)
    (out / "index.md").write_text(
        "# midas demo\n\n" + "\n".join(md) + "\n\n# The released checkpoint, every level\n\n" + full_md + "\n"
    )
    return page


def needs_torch() -> None:
    """The demo trains a policy, and torch is an extra (`midas-robot[torch]`): without it, say so before any stage
    starts rather than with an import traceback after data generation."""
    import importlib.util

    from midas.errors import EnvironmentFault

    if importlib.util.find_spec("torch") is None:
        raise EnvironmentFault(
            "midas demo trains a policy and needs torch, which is not installed: pip install 'midas-robot[torch]' "
            "(or torch itself; the Makefile pins torch==2.13.0, the CPU build)"
        )


def run_demo(out: Path) -> int:
    """The demo's experiment through the pipeline (headings 1-3), its floors, the released checkpoint (4) and the
    report (5); 0 when it finished."""
    needs_torch()
    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    exp = demo_experiment(out)
    print(f"midas demo: tasks {', '.join(exp.data.tasks)}; output in {out.resolve()}")
    clock = StageClock(Path(exp.config.out) / WALL_TIMES)
    results = {TRAINED: run_stages(exp, executor_of(exp.scale), clock, lambda stage, _: _heading(*HEADINGS[stage]))}
    results |= evaluate_floors(exp)
    _heading(4, f"evaluate the released checkpoint on every task-level ({RELEASED_EPISODES} episodes each)")
    released = evaluate_released(out)
    _heading(5, "report")
    report = write_report(out, exp, results, (time.time() - t0) / 60, released)
    print((out / "index.md").read_text())
    print(f"report: {report.resolve()}  ({(time.time() - t0) / 60:.1f} min)")
    return 0
