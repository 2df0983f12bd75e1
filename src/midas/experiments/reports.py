"""`experiment report`: finished rows side by side, as markdown beside the paper's numbers as labelled references.
The default scale's rows go to report.md (one table per result group: rows of different suites are not
comparable); every other scale with finished rows gets report_<scale>.md in the paper's Table 1 layout."""

from __future__ import annotations

from pathlib import Path

from midas.experiments.catalog import DEFAULT_SCALE, ROOT, experiment_names, load_experiment, load_scale, scale_names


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
    every task of the level and the level mean, each row followed by the paper's line for the same method.
    None when no row of the scale has results."""
    from midas.bench.partitions import LONG_NAMES
    from midas.bench.tasks import TASK_NUMBERS
    from midas.evaluate.results import (
        PER_TASK_PAPER_ROW,
        level_table,
        markdown_table,
    )
    from midas.evaluate.results_file import read_results
    from midas.evaluate.suites import LEVELS

    entries = []
    for name in experiment_names(root):
        path = root / "results" / name / "results.json"
        row = load_experiment(name, root)[1] if path.exists() else None
        if row is not None and row.scale == scale_name:
            entries.append((name, read_results(path).document, row.paper_row))
    if not entries:
        return None
    scale = load_scale(scale_name, root)
    long = {v: k for k, v in LONG_NAMES.items()}
    names = ", ".join(f"T{n} {t}" for t, n in sorted(TASK_NUMBERS.items(), key=lambda kv: kv[1]))
    e = scale.eval
    where = "every task of every level" if e.partition == "all" else f"{e.partition}, on the tasks it trained on"
    intro = (
        f"Scale: `{root / scale_name}.yaml` plus each row's `{root}/configs/NAME.yaml`: one policy per row, "
        f"evaluated on {where}, {e.episodes_per_task} episodes per task-level. "
        "Success % with 95% Wilson intervals; mean = mean over the level's tasks. The `paper (reference)` line "
        "under a row is the paper's figure for the same method (original VIMA-Bench, 650K demonstrations, "
        f"92M policy; per task for {PER_TASK_PAPER_ROW} only, the level mean for the others), not a result "
        "of this project."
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
    for version, members in groups.items():
        # Rows measured on other scenes or rules never share a table: their differences would be the revision's.
        head = "##"
        if len(groups) > 1:
            lines += [f"## {version}", ""]
            head = "###"
        for level in LEVELS:
            table = level_table(level, members)
            if len(table) > 1:  # a scale evaluated on fewer levels (the sweep: L1) shows only those
                lines += [f"{head} {level} ({long.get(level, level)})", "", *markdown_table(table), ""]
    out = root / f"report_{scale_name}.md"
    out.write_text("\n".join(lines))
    print(out.read_text())
    return out


def _by_scene_and_rules(entries: list[tuple]) -> dict[str, list[tuple]]:
    """Rows grouped by the scene and rules revisions their results name (midas.contract), newest first."""

    def key(entry: tuple) -> tuple[int, int]:
        settings = entry[1].get("settings", {})
        return (settings.get("scene_version") or 0, settings.get("rules_version") or 0)

    groups: dict[str, list[tuple]] = {}
    for entry in sorted(entries, key=key, reverse=True):
        scene, rules = key(entry)
        label = (f"SCENE_VERSION {scene}" if scene else "scene version not recorded") + (
            f", RULES_VERSION {rules}" if rules else ", rules version not recorded"
        )
        groups.setdefault(label, []).append(entry)
    return groups


def reports(root: Path = ROOT) -> list[Path]:
    """report.md for the default scale, and a Table 1 report for every other scale with finished rows."""
    paths = [report(root)] + [table1_report(s, root) for s in scale_names(root) if s != DEFAULT_SCALE]
    return [p for p in paths if p is not None]
