"""`midas view RUN [RUN ...] --out DIR`: a static results explorer, one index.html that opens from disk.

A results folder holds the numbers (results.json) and a few GIFs; a researcher also wants to see *which* episodes
failed, why, and what the prompt asked. The page has the task x level table of the reports (rates with Wilson
intervals, the paper's reference column; with several runs each run's difference from the first, marked where
`midas compare` calls it beyond noise), and a task-level opens into its episodes as cards (prompt with its images,
outcome and reason, steps, seed, the GIF where one was recorded) with filters whose counts update.

Episode rows record the seed, task and level, not the prompt, so the prompt is rebuilt here from the benchmark (a
reset with that seed, then the run's prompt transform). A reset costs about 0.1 s, so only `prompts_per_task`
episodes per task-level get their prompt and images (those with a GIF first, then failed ones, then by index); the
page says which cards have none. Cards are drawn a page at a time for one task-level, so a 4,200-episode run
does not freeze the browser. docs/evaluation.md ("Looking at results") has the timings."""

from __future__ import annotations

import html
import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from midas.evaluate.compare import TESTS, compare
from midas.evaluate.results import PAPER_LABEL, _cell_text, _fmt, load_results, paper_mean_text

DEFAULT_PROMPTS = 10  # episodes per task-level whose prompt images are rebuilt (about 0.1 s each)
PAGE_SIZE = 24  # cards drawn at a time; the page's "more" button draws the next ones


@dataclass
class Run:
    """One results folder on the page: its label (as `midas compare` names it), folder and results document."""

    label: str
    path: Path
    results: dict
    episodes: dict[str, list[dict]] = field(default_factory=dict)  # cell key -> episode rows, by index


def cell_key(group: str, task_number: int) -> str:
    """The id of a task-level on the page (and in its URL: index.html#cell=L1/T9)."""
    return f"{group}/T{task_number}"


def load_runs(paths: Sequence[str | Path]) -> list[Run]:
    """The runs, labelled as `midas compare` labels them (folder names, numbered when two are alike)."""
    from midas.evaluate.compare import _labels

    runs = []
    for label, p in zip(_labels(paths), paths):
        results = load_results(p)
        run = Run(label, Path(p), results)
        for e in results["episodes"]:
            run.episodes.setdefault(cell_key(e["group"], e["task_number"]), []).append(e)
        runs.append(run)
    return runs


# -- the table --------------------------------------------------------------------------------------------------------
def table_rows(runs: Sequence[Run], test: str) -> tuple[list[dict], list[str]]:
    """Rows of the page's table: one per task-level any run has, then a mean row per group. Cell texts come from
    the reports (`results._cell_text`, `paper_mean_text`) and, with two or more runs, the differences and their
    noise verdicts from `midas compare`, so the page says what the reports say; then compare's warnings (settings
    that differ between the runs)."""
    cells = [{cell_key(c["group"], c["task_number"]): c for c in r.results["tasks"]} for r in runs]
    groups = {g["group"]: g for g in runs[0].results["groups"]}  # a single run's means
    warnings: list[str] = []
    if len(runs) > 1:
        cmp = compare([r.path for r in runs], test=test)
        cmp_rows, warnings = cmp["rows"], cmp["warnings"]
    else:
        order = list(dict.fromkeys(c["group"] for c in runs[0].results["tasks"]))
        tasks = sorted(runs[0].results["tasks"], key=lambda c: (order.index(c["group"]), c["task_number"]))
        cmp_rows = [{"group": c["group"], "task_number": c["task_number"], "task": c["task"], "kind": "task",
                     "diffs": []} for c in tasks]  # fmt: skip
        cmp_rows += [{"group": g, "task_number": None, "task": "mean over tasks", "kind": "mean", "diffs": []}
                     for g in order]  # fmt: skip
    rows = []
    for row in cmp_rows:
        if row["kind"] == "task":
            key = cell_key(row["group"], row["task_number"])
            mine = [cs.get(key) for cs in cells]
            some = next(c for c in mine if c is not None)
            rows.append({"key": key, "kind": "task", "group": row["group"], "task": f"T{row['task_number']} {row['task']}",
                         "runs": [_cell_text(c) or "-" for c in mine], "paper": _fmt(some["paper_pct"]),
                         "diffs": row["diffs"]})  # fmt: skip
        else:
            if "runs" in row:  # compare's mean over the tasks every run has, the one its differences are of
                texts = ["-" if m is None else _fmt(m["success_pct"]) for m in row["runs"]]
                paper = ""
            else:
                g = groups[row["group"]]
                texts = [_fmt(g["mean_success_pct"]) or "-"]
                if g["tasks_evaluated"] < g["tasks_planned"]:
                    texts[0] += f" ({g['tasks_evaluated']}/{g['tasks_planned']} tasks)"
                paper = paper_mean_text(g)
            rows.append({"key": "", "kind": "mean", "group": row["group"], "task": row["task"], "runs": texts,
                         "paper": paper, "diffs": row["diffs"]})  # fmt: skip
    return rows, warnings


def table_html(runs: Sequence[Run], rows: Sequence[dict], warnings: Sequence[str], test: str) -> str:
    """The table as HTML: readable without JavaScript; the script makes each task row open its episodes."""
    e = html.escape
    head = ["group", "task", *(f"{r.label}" for r in runs), "paper (reference)"]
    head += [f"Δ {r.label}" for r in runs[1:]]
    out = ["<table id='results'><thead><tr>", *(f"<th>{e(h)}</th>" for h in head), "</tr></thead><tbody>"]
    for row in rows:
        attrs = (
            f" class='task-row' data-key='{e(row['key'])}' tabindex='0'"
            if row["kind"] == "task"
            else " class='mean-row'"
        )
        cells = [row["group"], row["task"], *row["runs"], row["paper"]]
        out.append(f"<tr{attrs}>" + "".join(f"<td>{e(c)}</td>" for c in cells))
        for d in row["diffs"]:
            if d is None:
                out.append("<td>-</td>")
            else:
                mark = " class='beyond-noise' title='beyond noise'" if d["beyond_noise"] else ""
                out.append(f"<td{mark}>{d['points']:+.1f}{' ●' if d['beyond_noise'] else ''}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    note = f"Success % [95% Wilson interval]. Reference column: {PAPER_LABEL}; it is not a result of these runs."
    if len(runs) > 1:
        note += f" Δ = points versus {runs[0].label}; ● = beyond noise by {TESTS[test]} (as `midas compare`)."
    warned = "".join(f"<p class='warning'>warning: {e(w)}</p>" for w in warnings)
    return f"<p class='note'>{e(note)}</p>{warned}" + "".join(out)


# -- episodes and prompts ----------------------------------------------------------------------------------------------
def _prompt_picks(runs: Sequence[Run], key: str, n: int) -> list[int]:
    """The episode indices of a task-level whose prompts are rebuilt: those with a GIF in any run, then failed
    ones, then the rest by index, `n` at most."""
    by_index: dict[int, list[dict]] = {}
    for r in runs:
        for ep in r.episodes.get(key, []):
            by_index.setdefault(ep["index"], []).append(ep)
    ranked = sorted(
        by_index,
        key=lambda i: (not any(ep.get("video") for ep in by_index[i]), all(ep["success"] for ep in by_index[i]), i),
    )
    return sorted(ranked[:n])


def _dragged(env) -> list[str]:
    """The objects the task asks to move (role "dragged"), as "texture shape", for the page's filter."""
    names = {f"{o.texture.name} {o.shape.name}" for o in env.world.objects.values() if o.role == "dragged"}
    return sorted(names)


def rebuild_prompts(runs: Sequence[Run], out: Path, per_task: int, progress: Callable[[str], None] = print) -> dict:
    """{cell key: {episode index: {"text", "images": {placeholder: relative png path}, "dragged"} or {"error"}}}
    for `per_task` episodes per task-level, their images written under out/prompts/. An episode of one seed has
    the same prompt in every run of the same prompt mode, so it is rebuilt once."""
    from midas.bench.env import MidasEnv
    from midas.bench.video import thumbnail
    from midas.contract import SCENE_VERSION
    from midas.evaluate.suites import prompt_transform

    prompts: dict[str, dict[int, dict]] = {}
    if per_task <= 0:
        return prompts
    keys = list(dict.fromkeys(k for r in runs for k in r.episodes))
    folder = out / "prompts"
    folder.mkdir(parents=True, exist_ok=True)
    for k, key in enumerate(keys):
        picks = _prompt_picks(runs, key, per_task)
        first = next(r.episodes[key][0] for r in runs if key in r.episodes)
        backend = next(r.results["settings"].get("backend", "midas") for r in runs if key in r.episodes)
        entry = prompts.setdefault(key, {})
        versions = {r.results["settings"].get("scene_version") for r in runs if key in r.episodes}
        if backend != "midas" or versions != {SCENE_VERSION}:
            why = (f"backend {backend}" if backend != "midas"
                   else f"scene revision {', '.join(map(str, versions))}, not this midas's {SCENE_VERSION}")  # fmt: skip
            for i in picks:
                entry[i] = {"error": f"prompt not rebuilt: this run's scenes ({why}) are not the benchmark's here"}
            continue
        progress(f"  prompts {k + 1}/{len(keys)}: {key} {first['task']} ({len(picks)} episodes)")
        transform = prompt_transform(first["prompt_mode"])
        seeds = {ep["index"]: ep["seed"] for r in runs for ep in r.episodes.get(key, [])}
        env = MidasEnv(first["task"], first["level"])
        try:
            for i in picks:
                try:
                    env.reset(seed=seeds[i])
                    text, assets = transform(first["task"], env.prompt, env.prompt_assets)
                except Exception as err:  # one scene that cannot be rebuilt leaves its card without a prompt
                    entry[i] = {"error": f"could not rebuild the prompt: {type(err).__name__}: {err}"}
                    continue
                images = {}
                for name, asset in assets.items():
                    rel = f"prompts/{key.replace('/', '_')}_{seeds[i]}_{name}.png"
                    thumbnail(asset).save(out / rel, optimize=True)
                    images[name] = rel
                entry[i] = {"text": text, "images": images, "dragged": _dragged(env)}
        finally:
            env.close()
    return prompts


def copy_gifs(runs: Sequence[Run], out: Path) -> dict[tuple[int, str], str]:
    """Copy each recorded GIF into out/gifs/<run number>/, so the site stands alone; {(run, video field): path}."""
    copied = {}
    for k, r in enumerate(runs):
        for eps in r.episodes.values():
            for ep in eps:
                src = r.path / ep["video"] if ep.get("video") else None
                if src is not None and src.is_file():
                    rel = f"gifs/{k}/{src.name}"
                    (out / rel).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(src, out / rel)
                    copied[(k, ep["video"])] = rel
    return copied


def page_data(runs: Sequence[Run], prompts: dict, gifs: dict, per_task: int) -> dict:
    """The JSON the page's script reads: per task-level its runs' episodes (compact), and the rebuilt prompts."""
    cells = {}
    for k, r in enumerate(runs):
        for c in r.results["tasks"]:
            key = cell_key(c["group"], c["task_number"])
            cell = cells.setdefault(
                key, {"title": f"{c['group']} T{c['task_number']} {c['task']}", "runs": [None] * len(runs)}
            )
            eps = [
                {"i": ep["index"], "seed": ep["seed"], "ok": bool(ep["success"]), "outcome": ep["outcome"],
                 "reason": ep["reason"], "steps": ep["steps"], "limit": ep.get("step_limit"),
                 "gif": gifs.get((k, ep.get("video", "")), ""), "gif_missing": bool(ep.get("video")) and (k, ep["video"]) not in gifs}
                for ep in r.episodes.get(key, [])
            ]  # fmt: skip
            cell["runs"][k] = {"text": _cell_text(c) or "-", "outcomes": c["outcomes"], "episodes": eps,
                               "status": c["status"], "reason": c.get("reason", "")}  # fmt: skip
    return {
        "runs": [
            {
                "label": r.label,
                "policy": r.results["settings"].get("policy", "?"),
                "videos_per_task": r.results["settings"].get("videos_per_task"),
            }
            for r in runs
        ],  # fmt: skip
        "cells": cells,
        "prompts": {key: {str(i): p for i, p in eps.items()} for key, eps in prompts.items()},
        "prompts_per_task": per_task,
        "page_size": PAGE_SIZE,
    }


def _asset(name: str) -> str:
    return resources.files("midas.evaluate").joinpath(name).read_text(encoding="utf-8")


def render_page(
    runs: Sequence[Run],
    table: tuple[list[dict], list[str]],
    data: dict,
    test: str,
    title: str,
    intro_html: str,
    extra_html: str,
) -> str:
    """index.html: styles, the table, an empty episode panel, the data as JSON and the script, all inline;
    `intro_html` goes above the table and `extra_html` below the episodes (the demo's own sections)."""
    e = html.escape
    runs_list = "".join(
        f"<li><b>{e(r.label)}</b>: {e(str(r.results['settings'].get('policy')))}, "
        f"{e(str(r.results['settings'].get('partition')))}, {r.results['settings'].get('episodes_per_task')} episodes "
        f"per task-level, {r.results['timing'].get('episodes', len(r.results['episodes']))} episodes ({e(str(r.path))})</li>"
        for r in runs
    )
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")  # never closes the script element early
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_asset("view.css")}</style></head>
<body><h1>{e(title)}</h1>
{intro_html}
<ul class="runs">{runs_list}</ul>
<p class="note">Click a task-level to see its episodes.</p>
{table_html(runs, *table, test)}
<section id="episodes" hidden></section>
{extra_html}
<script id="midas-data" type="application/json">{blob}</script>
<script>{_asset("view.js")}</script>
</body></html>
"""


def build_view(
    paths: Sequence[str | Path],
    out: str | Path,
    prompts_per_task: int = DEFAULT_PROMPTS,
    test: str = "ztest",
    title: str = "midas results",
    intro_html: str = "",
    extra_html: str = "",
    progress: Callable[[str], None] = print,
) -> Path:
    """Write out/index.html (with out/prompts/ and out/gifs/) for the results folders `paths`; the first is the
    baseline of the differences. Returns the page's path. `midas demo` adds its sections through `intro_html` and
    `extra_html` (trusted HTML, placed as it is)."""
    if not paths:
        raise ValueError("midas view needs at least one results folder")
    if test not in TESTS:
        raise ValueError(f"unknown test {test!r}; valid tests: {', '.join(TESTS)}")
    if prompts_per_task < 0:
        raise ValueError(f"prompts per task-level must be >= 0, got {prompts_per_task}")
    runs = load_runs(paths)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = table_rows(runs, test)
    prompts = rebuild_prompts(runs, out, prompts_per_task, progress)
    data = page_data(runs, prompts, copy_gifs(runs, out), prompts_per_task)
    page = out / "index.html"
    page.write_text(render_page(runs, table, data, test, title, intro_html, extra_html), encoding="utf-8")
    return page


def serve(folder: Path, port: int) -> None:
    """Serve `folder` on http://127.0.0.1:PORT until interrupted (the page also opens from disk without it)."""
    import functools
    import http.server

    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(folder))
    with http.server.ThreadingHTTPServer(("127.0.0.1", port), handler) as httpd:
        print(f"serving {folder} on http://127.0.0.1:{httpd.server_address[1]}/ (Ctrl-C stops)", flush=True)
        httpd.serve_forever()
