"""Put several result folders side by side, task by task, and say which differences exceed sampling noise.

With 100 episodes per task a 5-point gap can be noise, so each difference against the first run (the baseline) is
judged either by a two-proportion z-test at 95% (default; the usual test for two success rates) or, more
conservatively, by whether the two 95% Wilson intervals fail to overlap. The table names the test it used."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from midas.evaluate.results_file import TaskResult, read_results
from midas.evaluate.stats import intervals_overlap, two_proportion_z, wilson_interval

TESTS = {
    "ztest": "two-proportion z-test (pooled), two-sided, 95%",
    "overlap": "non-overlapping 95% Wilson intervals",
}
SETTINGS_THAT_MATTER = (
    "backend",
    "scene_version",
    "rules_version",
    "episodes_per_task",
    "seed_base",
    "pure_text",
    "step_cap",
    "segmentation",
)


def beyond_noise(s1: int, n1: int, s2: int, n2: int, test: str = "ztest") -> bool:
    """Whether s2/n2 differs from s1/n1 beyond 95% sampling noise under `test`."""
    if n1 == 0 or n2 == 0:
        return False
    if test == "ztest":
        return two_proportion_z(s1, n1, s2, n2)[1] < 0.05
    if test == "overlap":
        return not intervals_overlap(wilson_interval(s1, n1), wilson_interval(s2, n2))
    raise ValueError(f"unknown test {test!r}; valid tests: {', '.join(TESTS)}")


def _labels(paths: Sequence[str | Path]) -> list[str]:
    names = [Path(p).name or str(p) for p in paths]
    return [n if names.count(n) == 1 else f"{n}#{k + 1}" for k, n in enumerate(names)]


def compare(paths: Sequence[str | Path], test: str = "ztest") -> dict:
    """Rows for every (group, task) any run has, plus one mean row per group, each run's counts, and for every run
    after the first its difference from the first in points and whether it is beyond noise."""
    if len(paths) < 2:
        raise ValueError("compare needs at least two result folders")
    if test not in TESTS:
        raise ValueError(f"unknown test {test!r}; valid tests: {', '.join(TESTS)}")
    runs = [read_results(p) for p in paths]
    labels = _labels(paths)
    cells = [{(c.group, c.task_number): c for c in r.tasks} for r in runs]
    keys = list(dict.fromkeys((c.group, c.task_number) for r in runs for c in r.tasks))
    group_order = list(dict.fromkeys(g for g, _ in keys))
    keys.sort(key=lambda k: (group_order.index(k[0]), k[1]))
    rows = []
    for group, num in keys:
        some = next(cs[(group, num)] for cs in cells if (group, num) in cs)
        rows.append({"group": group, "task_number": num, "task": some.task, "kind": "task",
                     "runs": [_entry(cs.get((group, num))) for cs in cells]})  # fmt: skip
    rows += [_mean_row(group, [num for g, num in keys if g == group], cells) for group in group_order]
    for row in rows:
        base = row["runs"][0]
        row["diffs"] = [_diff(base, other, test) for other in row["runs"][1:]]
    warnings = []
    for key in SETTINGS_THAT_MATTER:
        values = [getattr(r.settings, key) for r in runs]
        if len({repr(v) for v in values}) > 1:
            warnings.append(f"setting {key!r} differs: " + ", ".join(f"{lab}={v!r}" for lab, v in zip(labels, values)))
    return {"labels": labels, "paths": [str(p) for p in paths], "test": test, "test_description": TESTS[test],
            "policies": [r.settings.policy for r in runs], "warnings": warnings, "rows": rows}  # fmt: skip


def _entry(c: TaskResult | None) -> dict | None:
    """A run's counts in one cell, or None where it has no measured episodes there."""
    if c is None or c.status != "ok" or not c.episodes:
        return None
    return {"successes": c.successes, "episodes": c.episodes, "success_pct": c.success_pct, "ci95_pct": c.ci95_pct}


def _mean_row(group: str, numbers: list[int], cells: list[dict[tuple[str, int], TaskResult]]) -> dict:
    """The mean over the tasks every run evaluated, with pooled counts for the test."""
    common = [num for num in numbers if all(_entry(cs.get((group, num))) for cs in cells)]
    per_run = []
    for cs in cells:
        es = [_entry(cs[(group, n)]) for n in common]
        if not es:
            per_run.append(None)
            continue
        s, n = sum(e["successes"] for e in es), sum(e["episodes"] for e in es)
        lo, hi = wilson_interval(s, n)
        per_run.append({"successes": s, "episodes": n, "success_pct": round(sum(e["success_pct"] for e in es) / len(es), 2),
                        "ci95_pct": [round(100 * lo, 2), round(100 * hi, 2)]})  # fmt: skip
    return {
        "group": group,
        "task_number": None,
        "task": f"mean over {len(common)} common tasks",
        "kind": "mean",
        "runs": per_run,
    }


def _diff(base: dict | None, other: dict | None, test: str) -> dict | None:
    if base is None or other is None:
        return None
    return {
        "points": round(other["success_pct"] - base["success_pct"], 2),
        "beyond_noise": beyond_noise(base["successes"], base["episodes"], other["successes"], other["episodes"], test),
    }


def compare_markdown(cmp: dict) -> str:
    labels = cmp["labels"]
    base = labels[0]
    lines = [f"# Comparison against {base}", "",
             f"Cells: success % [95% Wilson]. Δ = points versus {base}; **bold** = beyond noise by {cmp['test_description']}.", ""]  # fmt: skip
    for lab, pol, path in zip(labels, cmp["policies"], cmp["paths"]):
        lines.append(f"- {lab}: policy {pol} ({path})")
    lines += [f"- warning: {w}" for w in cmp["warnings"]]
    header = ["Group", "Task"] + labels + [f"Δ {lab}" for lab in labels[1:]]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in cmp["rows"]:
        task = f"T{row['task_number']} {row['task']}" if row["kind"] == "task" else f"*{row['task']}*"
        cells = [row["group"], task]
        for e in row["runs"]:
            cells.append(
                "—" if e is None else f"{e['success_pct']:.1f} [{e['ci95_pct'][0]:.1f}, {e['ci95_pct'][1]:.1f}]"
            )
        for d in row["diffs"]:
            if d is None:
                cells.append("—")
            else:
                text = f"{d['points']:+.1f}"
                cells.append(f"**{text}**" if d["beyond_noise"] else text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
