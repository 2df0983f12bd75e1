"""`experiment report`: finished rows side by side, as markdown beside the paper's numbers as labelled references.
The default scale's rows go to report.md (one table per result group: rows of different suites are not
comparable); every other scale with finished rows gets report_<scale>.md in the paper's layouts: Table 1 per
level, the in-context table, and the scale's curves (model and data size) as plots beside it."""

from __future__ import annotations

from pathlib import Path

from midas.errors import ConfigError
from midas.evaluate.results import revision
from midas.experiments.catalog import (
    DEFAULT_SCALE,
    ROOT,
    Curve,
    Scale,
    experiment_names,
    load_experiment,
    load_scale,
    scale_names,
)

# The suites' result groups a Table 1 report shows after the levels, with what each table is.
SUITE_TITLES = {
    "icl": "the in-context suite (T9, T10, T11 with edited prompts; twist and follow_order held out of training)",
    "new": "the four new tasks (T18-T21, with in-context examples in their prompts)",
}


def report(root: Path = ROOT) -> Path:
    """All finished experiments of the default scale side by side: one table per result group (L1, the ICL suite, ...) since rows of
    different suites are not comparable, per task success with 95% intervals, and the paper's number for the
    row (`paper_row`) as a labelled reference column."""
    from midas.evaluate.paper_numbers import PAPER_ROW_MEANS
    from midas.evaluate.results_file import TaskResult, read_results

    groups: dict[str, dict[str, dict[int, TaskResult]]] = {}  # group -> experiment -> task number -> cell
    names: dict[int, str] = {}
    paper_rows: dict[str, str] = {}
    for name in experiment_names(root):
        path = root / "results" / name / "results.json"
        row = load_experiment(name, root)[1] if path.exists() else None
        if row is None or row.scale != DEFAULT_SCALE:
            continue
        paper_rows[name] = row.paper_row or ""
        for c in read_results(path).tasks:
            if c.success_pct is not None:
                groups.setdefault(c.group, {}).setdefault(name, {})[c.task_number] = c
                names[c.task_number] = c.task
    lines = [
        "# Experiments at the CPU scale",
        "",
        "Scale: `experiments/scale.yaml` plus each row's `experiments/configs/NAME.yaml`. Success % with 95% "
        "Wilson intervals; the paper column is the paper's own figure for the row (original VIMA-Bench, 650K "
        "demonstrations, 92M policy), a reference, not a result of this project.",
        "",
    ]
    for group, rows in groups.items():
        numbers = sorted({n for cells in rows.values() for n in cells})
        lines += [
            f"## {group}",
            "",
            "| experiment | "
            + " | ".join(f"T{n} {names[n]}" for n in numbers)
            + " | mean | paper, all tasks of the group (reference) |",
            "|---|" + "---|" * (len(numbers) + 2),
        ]
        for name, cells in rows.items():
            vals = [cells.get(n) for n in numbers]
            text = [
                f"{c.success_pct:.0f} [{c.ci95_pct[0]:.0f}, {c.ci95_pct[1]:.0f}]" if c and c.ci95_pct else "-"
                for c in vals
            ]
            done = [c.success_pct for c in vals if c and c.success_pct is not None]
            paper = PAPER_ROW_MEANS.get(paper_rows[name], {}).get(group)
            lines.append(
                f"| {name} | "
                + " | ".join(text)
                + f" | {sum(done) / len(done):.1f} | "
                + ("-" if paper is None else f"{paper:.1f}")
                + " |"
            )
        lines.append("")
    out = root / "report.md"
    out.write_text("\n".join(lines))
    print(out.read_text())
    return out


def table1_report(scale_name: str, root: Path = ROOT) -> Path | None:
    """A full-suite scale's finished rows in the paper's Table 1 layout, in `report_<scale>.md` (not report.md,
    whose header states the CPU scale and whose rows would look comparable to these): one table per level with
    every task of the level and the level mean, each row followed by the paper's line for the same method; then
    the suites' tables (in-context, new tasks) and the scale's curves. None when no row of the scale has results."""
    from midas.bench.partitions import LONG_NAMES
    from midas.bench.tasks import TASK_NUMBERS
    from midas.evaluate.paper_numbers import PAPER_ROW_TASK_RATES
    from midas.evaluate.results import level_table, markdown_table
    from midas.evaluate.results_file import read_results
    from midas.evaluate.suites import LEVELS

    scale = load_scale(scale_name, root)
    check_curves(scale_name, scale, root)
    entries = []
    for name in experiment_names(root):
        path = root / "results" / name / "results.json"
        row = load_experiment(name, root)[1] if path.exists() else None
        if row is not None and row.scale == scale_name:
            entries.append((name, read_results(path).document, row.paper_row))
    if not entries:
        return None
    long = {v: k for k, v in LONG_NAMES.items()}
    names = ", ".join(f"T{n} {t}" for t, n in sorted(TASK_NUMBERS.items(), key=lambda kv: kv[1]))
    e = scale.eval
    where = "every task of every level" if e.partition == "all" else f"{e.partition}, on the tasks it trained on"
    intro = (
        f"Scale: `{root / scale_name}.yaml` plus each row's `{root}/configs/NAME.yaml`: one policy per row, "
        f"evaluated on {where}, {e.episodes_per_task} episodes per task-level. "
        "Success % with 95% Wilson intervals; mean = mean over the level's tasks. The `paper (reference)` line "
        "under a row is the paper's figure for the same method (original VIMA-Bench, 650K demonstrations, "
        f"92M policy; per task where the paper prints the row per task ({', '.join(PAPER_ROW_TASK_RATES)}), the "
        "level mean for the others), not a result of this project. Rows on other scene or rules revisions never "
        "share a table or a curve."
    )
    lines = [
        f"# Experiments at the `{scale_name}` scale, in the paper's Table 1 layout",
        "",
        intro,
        "",
        f"Tasks: {names}.",
        "",
    ]
    groups = _by_scene_and_rules(entries)
    for (scene, rules), members in groups.items():
        # Rows measured on other scenes or rules never share a table: their differences would be the revision's.
        head = "##"
        if len(groups) > 1:
            lines += [f"## {_revision_label(scene, rules)}", ""]
            head = "###"
        for level in LEVELS:
            table = level_table(level, members)
            if len(table) > 1:  # a scale evaluated on fewer levels (the sweep: L1) shows only those
                lines += [f"{head} {level} ({long.get(level, level)})", "", *markdown_table(table), ""]
        for group, title in SUITE_TITLES.items():
            table = level_table(group, members)
            if len(table) > 1:
                lines += [f"{head} {group}: {title}", "", *markdown_table(table), ""]
        for curve_name, curve in scale.curves.items():
            png = root / f"report_{scale_name}_{curve_name}_scene{scene or 'x'}_rules{rules or 'x'}.png"
            lines += _curve_lines(curve, members, png, head)
    out = root / f"report_{scale_name}.md"
    out.write_text("\n".join(lines))
    print(out.read_text())
    return out


def check_curves(scale_name: str, scale: Scale, root: Path = ROOT) -> None:
    """Every row a curve names is a row of this scale: a misspelt name would silently drop a point."""
    names = set(experiment_names(root))
    for curve_name, curve in scale.curves.items():
        for row in curve.rows:
            if row not in names:
                raise ConfigError(f"{root / scale_name}.yaml: curves.{curve_name} names {row!r}, not a row of {root}")
            if load_experiment(row, root)[1].scale != scale_name:
                raise ConfigError(
                    f"{root / scale_name}.yaml: curves.{curve_name} names {row!r}, a row of another scale"
                )


def _curve_lines(curve: Curve, members: list[tuple], png: Path, head: str) -> list[str]:
    """A curve's section: its points' level means with 95% intervals as a table and, with two points or more,
    the plot `png` beside it; nothing when none of its rows is among `members`, the rows of one scene and rules
    revision, so points of two revisions never share a curve."""
    from midas.evaluate.results import markdown_table
    from midas.evaluate.stats import wilson_interval
    from midas.evaluate.suites import LEVELS

    docs = {name: doc for name, doc, _ in members}
    points = sorted((x, row) for row, x in curve.rows.items() if row in docs)
    missing = [row for row in curve.rows if row not in docs]
    if not points:
        return []  # a revision none of its rows was measured on gets no section
    lines = [f"{head} {curve.title}", ""]
    levels = [g["group"] for g in docs[points[0][1]]["groups"] if g["group"] in LEVELS]
    means: dict[str, list[tuple[float, float, float] | None]] = {level: [] for level in levels}
    table = [[curve.x_label, "row", *levels]]
    for x, row in points:
        groups = {g["group"]: g for g in docs[row]["groups"]}
        cells = []
        for level in levels:
            g = groups.get(level)
            if g is None or not g["episodes"]:
                means[level].append(None)
                cells.append("-")
                continue
            lo, hi = wilson_interval(g["successes"], g["episodes"])
            means[level].append((g["mean_success_pct"], 100 * lo, 100 * hi))
            cells.append(f"{g['mean_success_pct']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]")
        table.append([f"{x:g}", row, *cells])
    lines += markdown_table(table)
    if missing:
        lines += ["", f"Not measured yet: {', '.join(missing)}."]
    if len(points) >= 2:
        _draw_curve(curve, [x for x, _ in points], means, png)
        lines += ["", f"![{curve.title}]({png.name})"]
    return lines + [""]


def _draw_curve(curve: Curve, xs: list[float], means: dict[str, list], png: Path) -> None:
    """Level means against x with their 95% intervals, one line per level (log x when x spans 4x or more, as
    the paper's 2M-92M sizes do)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    log = max(xs) >= 4 * min(xs) > 0
    for i, (level, values) in enumerate(means.items()):
        pts = [(x, v) for x, v in zip(xs, values) if v is not None]
        if not pts:
            continue
        # Each level a little aside (2% of the axis per level), so equal means and their intervals stay visible.
        shift = 0.02 * (i - (len(means) - 1) / 2)
        px = [x * (1 + shift) if log else x + shift * (max(xs) - min(xs)) for x, _ in pts]
        ys, los, his = zip(*(v for _, v in pts))
        err = [[y - lo for y, lo in zip(ys, los)], [hi - y for y, hi in zip(ys, his)]]
        ax.errorbar(px, ys, yerr=err, marker="o", capsize=3, label=level)
    if log:
        ax.set_xscale("log")
    ax.set_xticks(xs, [f"{x:g}" for x in xs])
    ax.minorticks_off()
    ax.set_ylim(0, 102)
    ax.set_xlabel(curve.x_label)
    ax.set_ylabel("mean success over the level's tasks (%)")
    ax.set_title(f"{curve.title}\n95% Wilson intervals over each level's episodes", fontsize=10, loc="left")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.savefig(png, dpi=110, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def _by_scene_and_rules(entries: list[tuple]) -> dict[tuple[int, int], list[tuple]]:
    """Rows grouped by the (scene, rules) revisions their results name (midas.contract; 0: not recorded), newest
    first."""

    def key(entry: tuple) -> tuple[int, int]:
        return revision(entry[1])

    groups: dict[tuple[int, int], list[tuple]] = {}
    for entry in sorted(entries, key=key, reverse=True):
        groups.setdefault(key(entry), []).append(entry)
    return groups


def _revision_label(scene: int, rules: int) -> str:
    """A section heading: 'SCENE_VERSION 10, RULES_VERSION 3', or which of the two the results do not record."""
    return (f"SCENE_VERSION {scene}" if scene else "scene version not recorded") + (
        f", RULES_VERSION {rules}" if rules else ", rules version not recorded"
    )


def reports(root: Path = ROOT) -> list[Path]:
    """report.md for the default scale, and a Table 1 report for every other scale with finished rows."""
    paths = [report(root)] + [table1_report(s, root) for s in scale_names(root) if s != DEFAULT_SCALE]
    return [p for p in paths if p is not None]
