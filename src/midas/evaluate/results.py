"""Aggregate episode rows into the paper's table shape and write results.json, results.md, results.csv and plots.

Tables put tasks in rows (by T-number) and result groups (levels, suites) in columns, like the paper's appendix, so a
row can be read against the paper's reference column. Every rate has a 95% Wilson interval, and the settings that
make numbers differ between papers (episodes, seeds, step cap, segmentation, backend) are written next to them.

An episode lost to a crashed evaluation worker (outcome CRASHED, after its one rerun crashed too) says nothing
about the policy, so it is counted apart as `lost`, per task, per group and in the run line, and left out of
every rate and interval; `episodes` counts only the episodes that ran to an outcome."""

from __future__ import annotations

import csv
import io
import json
import textwrap
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

from midas.evaluate.paper_numbers import (
    PAPER_LABEL,
    PAPER_ROW_MEANS,
    PAPER_ROW_TASK_RATES,
    PAPER_SOURCES,
    paper_mean,
    paper_rate,
)
from midas.evaluate.stats import wilson_interval
from midas.evaluate.suites import Cell

SCHEMA = "midas-eval-results/1"
CRASHED = "worker crashed"  # the outcome of an episode lost to a crashed worker (see workers.py)
RERUN_HINT = "rerun the same command with the same --out to run them again"
MAX_REASONS = 5  # distinct error reasons kept per cell; the episode rows keep every one


def _pct(x: float) -> float:
    return round(100.0 * x, 2)


def cell_summary(cell: Cell | dict, rows: Sequence[dict]) -> dict:
    """One (group, task) cell: success rate and Wilson interval in percent over the episodes that ran to an
    outcome, the episodes lost to crashed workers (`lost`, outside the rate), outcomes (lost ones included)
    and the paper's number."""
    c = cell if isinstance(cell, dict) else cell.__dict__
    lost = sum(r["outcome"] == CRASHED for r in rows)
    outcomes = dict(sorted(Counter(r["outcome"] for r in rows).items()))
    reasons = Counter(r["reason"] for r in rows if r["outcome"] in ("error", CRASHED))
    rows = [r for r in rows if r["outcome"] != CRASHED]
    n = len(rows)
    wins = sum(bool(r["success"]) for r in rows)
    out = {
        "group": c["group"], "level": c["level"], "task": c["task"], "task_number": c["task_number"],
        "prompt_mode": c["prompt_mode"], "status": c["status"], "reason": c.get("reason", ""),
        "episodes": n, "successes": wins, "success_pct": None, "ci95_pct": None, "mean_steps": None,
        "step_limit": None, "outcomes": {}, "error_reasons": [], "paper_pct": paper_rate(c["group"], c["task_number"]),
        "lost": lost,
    }  # fmt: skip
    if c["status"] == "ok" and lost:
        out.update(
            outcomes=outcomes, error_reasons=[{"reason": k, "episodes": v} for k, v in reasons.most_common(MAX_REASONS)]
        )
    if c["status"] != "ok" or n == 0:
        return out
    lo, hi = wilson_interval(wins, n)
    limits = sorted({r["step_limit"] for r in rows if r.get("step_limit")})
    out.update(
        success_pct=_pct(wins / n),
        ci95_pct=[_pct(lo), _pct(hi)],
        mean_steps=round(sum(r["steps"] for r in rows) / n, 3),
        step_limit=limits[0] if len(limits) == 1 else limits or None,
        outcomes=outcomes,
        error_reasons=[{"reason": k, "episodes": v} for k, v in reasons.most_common(MAX_REASONS)],
    )
    return out


def group_summary(group: str, cells: Sequence[dict]) -> dict:
    """A level's score is the mean of its tasks' rates (how VIMA results are read); cells without episodes are
    left out and counted, and the paper's mean over the same tasks is given for a like-for-like reference."""
    done = [c for c in cells if c["success_pct"] is not None]
    mean = round(sum(c["success_pct"] for c in done) / len(done), 2) if done else None
    paper_same = [c["paper_pct"] for c in done if c["paper_pct"] is not None]
    return {
        "group": group,
        "level": cells[0]["level"] if cells else group,
        "mean_success_pct": mean,
        "tasks_evaluated": len(done),
        "tasks_planned": len(cells),
        "tasks_not_implemented": [f"T{c['task_number']}" for c in cells if c["status"] != "ok"],
        "episodes": sum(c["episodes"] for c in done),
        "successes": sum(c["successes"] for c in done),
        "lost": sum(c.get("lost", 0) for c in cells),
        "paper_mean_pct": paper_mean(group),
        "paper_mean_same_tasks_pct": round(sum(paper_same) / len(paper_same), 2)
        if paper_same and len(paper_same) == len(done)
        else None,
    }


def paper_mean_text(group: dict) -> str:
    """The paper's mean over the tasks this run's mean covers, labelled with how many, or "" when the paper lacks
    one of them: a mean over 3 tasks beside the paper's 13-task level mean would compare unlike things."""
    same = group["paper_mean_same_tasks_pct"]
    return "" if same is None else f"{same:.1f} (same {group['tasks_evaluated']} tasks)"


def build_results(cells: Iterable[Cell | dict], rows: Sequence[dict], settings: dict, timing: dict) -> dict:
    """The results.json document: settings, per-episode rows (sorted), per-cell and per-group summaries."""
    cells = [c if isinstance(c, dict) else dict(c.__dict__) for c in cells]
    order = {(c["group"], c["task"]): k for k, c in enumerate(cells)}
    episodes = sorted(rows, key=lambda r: (order.get((r["group"], r["task"]), len(order)), r["index"]))
    by_cell: dict[tuple[str, str], list[dict]] = {}
    for r in episodes:
        by_cell.setdefault((r["group"], r["task"]), []).append(r)
    summaries = [cell_summary(c, by_cell.get((c["group"], c["task"]), [])) for c in cells]
    groups: dict[str, list[dict]] = {}
    for s in summaries:
        groups.setdefault(s["group"], []).append(s)
    return {
        "schema": SCHEMA,
        "settings": settings,
        "timing": timing,
        "paper_reference": {
            "label": PAPER_LABEL,
            "sources": {g: PAPER_SOURCES[g] for g in groups if g in PAPER_SOURCES},
        },
        "groups": [group_summary(g, cs) for g, cs in groups.items()],
        "tasks": summaries,
        "episodes": episodes,
    }


def revision(results: dict) -> tuple[int, int]:
    """The (SCENE_VERSION, RULES_VERSION) a results document was measured on (midas.contract); 0 where it predates
    the field. Two documents of different revisions are never one comparison."""
    settings = results.get("settings", {})
    return (settings.get("scene_version") or 0, settings.get("rules_version") or 0)


def load_results(path: str | Path) -> dict:
    """results.json from a run folder (or the file itself), checked for the schema this code reads."""
    p = Path(path)
    if p.is_dir():
        p = p / "results.json"
    if not p.is_file():
        raise FileNotFoundError(f"no results.json at {path}")
    data = json.loads(p.read_text())
    if data.get("schema") != SCHEMA:
        raise ValueError(f"{p} has schema {data.get('schema')!r}; this midas reads {SCHEMA!r}")
    return data


# -- tables ----------------------------------------------------------------------------------------------------------
def _task_rows(results: dict) -> tuple[list[str], list[tuple[int, str]], dict[tuple[str, int], dict]]:
    groups = [g["group"] for g in results["groups"]]
    cells = {(c["group"], c["task_number"]): c for c in results["tasks"]}
    tasks = sorted({(c["task_number"], c["task"]) for c in results["tasks"]})
    return groups, tasks, cells


def _fmt(x: float | None, digits: int = 1) -> str:
    return "" if x is None else f"{x:.{digits}f}"


def _cell_text(c: dict | None, digits: int = 1) -> str:
    if c is None:
        return ""
    if c["status"] != "ok":
        return "not implemented"
    lost = f" ({c['lost']} lost)" if c.get("lost") else ""
    if c["success_pct"] is None:
        return f"no episodes{lost}"
    lo, hi = c["ci95_pct"]
    return f"{c['success_pct']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]{lost}"


def lost_text(results: dict) -> str:
    """The sentence about episodes lost to crashed workers ("" when none): how many, that no rate counts them,
    and how to run them; the printed summary and results.md both say it."""
    lost = results["timing"].get("episodes_lost", 0)
    if not lost:
        return ""
    where = ", ".join(f"{c['group']} T{c['task_number']} {c['lost']}" for c in results["tasks"] if c.get("lost"))
    return (
        f"{lost} episode(s) lost to crashed evaluation workers ({where}) are not counted in any success rate; "
        f"{RERUN_HINT}"
    )


def level_table(level: str, entries: Sequence[tuple[str, dict, str | None]]) -> list[list[str]]:
    """One level of the paper's Table 1 (or one suite's group: icl, new), widened to every task: a header row
    ("policy", "T1", ..., "mean"), then per (label, results, paper row name) entry with any cell in this group its
    row, followed by the paper's line for that method as a labelled reference (per task where the paper prints the
    row per task, `PAPER_ROW_TASK_RATES`; the group mean alone otherwise).
    Columns are the level's tasks that any entry measured, so a task one run lacks and another has shows as "-"
    rather than vanishing, and a scale trained on a few tasks (the sweep's four) gets no columns of "-" only; a mean
    over fewer tasks than the level has says how many."""
    from midas.bench.partitions import LEVEL_TASKS

    measured = [{c["task_number"]: c for c in results["tasks"] if c["group"] == level} for _, results, _ in entries]
    numbers = sorted(set().union(*measured))
    table = [["policy", *(f"T{n}" for n in numbers), "mean"]]
    for (label, results, paper_row), cells in zip(entries, measured):
        if not cells:
            continue
        summary = next(g for g in results["groups"] if g["group"] == level)
        mean = _fmt(summary["mean_success_pct"])
        total = len(LEVEL_TASKS[level]) if level in LEVEL_TASKS else summary["tasks_planned"]  # a suite: its own
        if summary["tasks_evaluated"] < total:
            mean += f" ({summary['tasks_evaluated']}/{total} tasks)"
        table.append([label, *(_cell_text(cells[n], 0) if n in cells else "-" for n in numbers), mean])
        if paper_row is not None:
            rates = PAPER_ROW_TASK_RATES.get(paper_row, {}).get(level, {})
            table.append(
                [
                    f"paper (reference): {paper_row}",
                    *(_fmt(rates.get(n)) or "-" for n in numbers),
                    _fmt(PAPER_ROW_MEANS.get(paper_row, {}).get(level)) or "-",
                ]
            )
    return table


def markdown_table(rows: list[list[str]]) -> list[str]:
    """Markdown lines of a table whose first row is the header."""
    return [
        "| " + " | ".join(rows[0]) + " |",
        "|---|" + "---|" * (len(rows[0]) - 1),
        *("| " + " | ".join(r) + " |" for r in rows[1:]),
    ]


def markdown(results: dict) -> str:
    """results.md: the task x group table with the paper column beside each group, then settings and failures."""
    lines = _markdown_table(results) + _markdown_settings(results) + _markdown_outcomes(results)
    return "\n".join(lines) + "\n"


def _markdown_table(results: dict) -> list[str]:
    groups, tasks, cells = _task_rows(results)
    s = results["settings"]
    lines = [f"# Evaluation: {s['policy']} on {s['partition']} ({s['backend']} backend)", ""]
    lines.append(f"Success % with 95% Wilson interval, {s['episodes_per_task']} episodes per task. "
                 f"Reference columns: {PAPER_LABEL}; they are not results of this run. A paper mean is over the "
                 "same tasks as the mean beside it (blank where the paper lacks one of them).")  # fmt: skip
    lines.append("")
    header = ["Task"] + [h for g in groups for h in (g, f"{g} paper")]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for num, name in tasks:
        row = [f"T{num} {name}"]
        for g in groups:
            c = cells.get((g, num))
            row += [_cell_text(c), _fmt(c["paper_pct"]) if c else ""]
        lines.append("| " + " | ".join(row) + " |")
    mean_row = ["**mean over tasks**"]
    for g in results["groups"]:
        m = _fmt(g["mean_success_pct"])
        if g["tasks_evaluated"] < g["tasks_planned"]:
            m += f" ({g['tasks_evaluated']}/{g['tasks_planned']} tasks)"
        mean_row += [m, paper_mean_text(g)]
    return lines + ["| " + " | ".join(mean_row) + " |", ""]


def _markdown_settings(results: dict) -> list[str]:
    s = results["settings"]
    lines = ["## Settings that change numbers between papers", ""]
    for key in ("episodes_per_task", "seeds", "step_cap", "segmentation", "backend", "policy", "pure_text"):
        lines.append(f"- **{key}**: {s[key]}")
    if s["backend"] == "midas":
        version = s.get("scene_version")
        lines.append(
            f"- **scene_version**: {version} (midas.contract.SCENE_VERSION, docs/data.md)"
            if version is not None
            else "- **scene_version**: not recorded (measured before results named it; see the commit)"
        )
        rules = s.get("rules_version")
        lines.append(
            f"- **rules_version**: {rules} (midas.contract.RULES_VERSION, docs/benchmark.md)"
            if rules is not None
            else "- **rules_version**: not recorded (measured before results named it: rules 1 or older)"
        )
    limits = {f"T{c['task_number']}": c["step_limit"] for c in results["tasks"] if c["step_limit"] is not None}
    if limits:
        lines.append(
            "- **step limit per task**: "
            + ", ".join(f"{k} {v}" for k, v in sorted(limits.items(), key=lambda kv: int(kv[0][1:])))
        )
    t = results["timing"]
    lines.append(f"- **run**: {t['episodes']} episodes in {t['wall_seconds']} s with {s['workers']} worker(s) × "
                 f"{s['envs_per_worker']} envs; worker crashes: {t['worker_crashes']} "
                 f"({t.get('episodes_rerun_after_crash', 0)} episodes rerun, {t.get('episodes_lost', 0)} lost); "
                 f"commit {s.get('git_commit')}")  # fmt: skip
    if lost_text(results):
        lines.append(f"- **lost episodes**: {lost_text(results)}")
    lines += ["", "## Paper reference sources", ""]
    return lines + [f"- {g}: {src}" for g, src in results["paper_reference"]["sources"].items()]


def _markdown_outcomes(results: dict) -> list[str]:
    lines = [
        "",
        "## Outcomes per task",
        "",
        "| Group | Task | Outcomes | Mean steps | Errors (first reasons) |",
        "|---|---|---|---|---|",
    ]
    for c in results["tasks"]:
        if c["status"] != "ok":
            lines.append(f"| {c['group']} | T{c['task_number']} {c['task']} | not implemented: {c['reason']} | | |")
            continue
        outcomes = ", ".join(f"{k} {v}" for k, v in c["outcomes"].items())
        errors = "; ".join(f"{e['episodes']}× {e['reason']}" for e in c["error_reasons"]).replace("|", "/")
        lines.append(
            f"| {c['group']} | T{c['task_number']} {c['task']} | {outcomes} | {_fmt(c['mean_steps'], 2)} | {errors} |"
        )
    return lines


def csv_text(results: dict) -> str:
    """results.csv: one row per task, per group its rate, interval, episodes and the paper's number; a mean row."""
    groups, tasks, cells = _task_rows(results)
    buf = io.StringIO()
    w = csv.writer(buf)
    # The lost columns come last, so the columns files written before them had keep their places.
    w.writerow(
        ["task_number", "task"]
        + [
            f"{g}_{k}"
            for g in groups
            for k in ("success_pct", "ci95_low", "ci95_high", "episodes", "status", "paper_pct")
        ]
        + [f"{g}_lost" for g in groups]
    )
    for num, name in tasks:
        row: list = [num, name]
        for g in groups:
            c = cells.get((g, num))
            if c is None:
                row += ["", "", "", "", "", ""]
                continue
            lo, hi = c["ci95_pct"] or ("", "")
            row += [
                _fmt(c["success_pct"], 2),
                _fmt(lo, 2) if lo != "" else "",
                _fmt(hi, 2) if hi != "" else "",
                c["episodes"],
                c["status"],
                _fmt(c["paper_pct"]),
            ]
        w.writerow(row + [cells[(g, num)].get("lost", 0) if (g, num) in cells else "" for g in groups])
    row = ["", "mean"]
    for g in results["groups"]:
        row += [
            _fmt(g["mean_success_pct"], 2),
            "",
            "",
            g["episodes"],
            f"{g['tasks_evaluated']}/{g['tasks_planned']} tasks",
            _fmt(g["paper_mean_same_tasks_pct"]),
        ]
    w.writerow(row + [g.get("lost", 0) for g in results["groups"]])
    return buf.getvalue()


def _task_label(number: int, task: str) -> str:
    """'T12' over the task's name wrapped to short lines: a number alone makes the reader look the task up."""
    return f"T{number}\n" + "\n".join(textwrap.wrap(task.replace("_", " "), 14))


def plot_groups(results: dict, out_dir: Path) -> list[Path]:
    """One bar chart per group: our rates with Wilson error bars, the paper's number as a marker. The title says
    what was run (level and its long name, policy, episodes per task, mean); the legend sits outside the axes so
    it never hides a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from midas.contract import LEVEL_LONG_NAMES

    settings = results["settings"]
    paths = []
    for g in results["groups"]:
        cells = sorted((c for c in results["tasks"] if c["group"] == g["group"]), key=lambda c: c["task_number"])
        xs = list(range(len(cells)))
        rates = [c["success_pct"] or 0.0 for c in cells]
        err_lo = [c["success_pct"] - c["ci95_pct"][0] if c["ci95_pct"] else 0.0 for c in cells]
        err_hi = [c["ci95_pct"][1] - c["success_pct"] if c["ci95_pct"] else 0.0 for c in cells]
        fig, ax = plt.subplots(figsize=(max(6.0, 0.75 * len(cells) + 3.5), 4.6))
        ax.bar(xs, rates, color="#4C72B0", label="this run")
        ax.errorbar(
            xs, rates, yerr=[err_lo, err_hi], fmt="none", capsize=3, ecolor="#444444", label="95% Wilson\ninterval"
        )
        px = [x for x, c in zip(xs, cells) if c["paper_pct"] is not None]
        py = [c["paper_pct"] for c in cells if c["paper_pct"] is not None]
        if px:
            ax.scatter(px, py, marker="_", s=300, color="black", linewidths=2, label="paper\n(reference)", zorder=3)
        for x, c in zip(xs, cells):
            if c["status"] != "ok":
                ax.text(x, 2, "not run", ha="center", va="bottom", fontsize=8, rotation=90)
        ax.set_xticks(xs, [_task_label(c["task_number"], c["task"]) for c in cells], fontsize=7)
        ax.set_xlim(-0.6, len(cells) - 0.4)
        ax.set_ylim(0, 105)
        ax.set_ylabel("success rate (%)")
        ax.set_xlabel("task")
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
        level = g.get("level", g["group"])
        name = LEVEL_LONG_NAMES.get(level, "").replace("_", " ")
        head = f"{g['group']}" + (f" ({level})" if level != g["group"] else "") + (f": {name}" if name else "")
        paper = g.get("paper_mean_same_tasks_pct")
        detail = (
            f"policy {settings['policy']}, {settings['episodes_per_task']} episodes per task; mean "
            f"{_fmt(g['mean_success_pct'])}% over {g['tasks_evaluated']}/{g['tasks_planned']} tasks"
            + (f" (paper {_fmt(paper)}% on the same tasks)" if paper is not None else "")
        )
        ax.set_title(f"{head}\n{detail}", fontsize=10, loc="left")
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        path = out_dir / "plots" / f"{g['group']}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def write_outputs(results: dict, out_dir: str | Path) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "results.json", out / "results.md", out / "results.csv"]
    written[0].write_text(json.dumps(results, indent=1))
    written[1].write_text(markdown(results))
    written[2].write_text(csv_text(results))
    return written + plot_groups(results, out)
