"""`midas demo` / `make demo`: the main job, end to end, on a laptop CPU.

Stages run in order and each reuses what an earlier run left in the output folder, so a second run is quick.
Every stage prints a heading, long stages show a progress bar, and the last line says where the report is."""

from __future__ import annotations

import html
import json
import time
from pathlib import Path

DEMO_TASKS = ("visual_manipulation", "rotate", "rearrange", "sweep_without_exceeding")


def _heading(text: str) -> None:
    print(f"\n=== {text} ===", flush=True)


def oracle_rollouts(out: Path, episodes: int = 3) -> list[dict]:
    """Oracle episodes of every demo task with a GIF each: the benchmark's ceiling and a first look at it."""
    from midas.bench.runner import EVAL_SEED_BASE, run_many
    from midas.bench.tasks import TASKS

    rows = []
    for task in DEMO_TASKS:
        if task not in TASKS:
            continue
        results = run_many(task, "L1", range(EVAL_SEED_BASE, EVAL_SEED_BASE + episodes), "oracle", out / "videos", videos=1)
        gif = f"videos/{task}_L1_{EVAL_SEED_BASE}.gif"
        rate = sum(r.success for r in results) / len(results)
        ms = 1000 * sum(r.seconds for r in results) / len(results)
        print(f"  {task:<28s} oracle success {100 * rate:5.1f}%  {ms:6.1f} ms/episode")
        rows.append({"task": task, "success_rate": rate, "ms_per_episode": ms, "gif": gif})
    return rows


def write_report(out: Path, rows: list[dict]) -> Path:
    cells = "\n".join(
        f"<tr><td>{html.escape(r['task'])}</td><td>{100 * r['success_rate']:.1f}%</td><td>{r['ms_per_episode']:.1f}</td>"
        f"<td><img src='{r['gif']}' width='600'></td></tr>"
        for r in rows
    )
    page = f"""<!doctype html><html><head><meta charset='utf-8'><title>midas demo</title>
<style>body{{font-family:sans-serif;margin:2em}} td,th{{padding:4px 10px;border-bottom:1px solid #ddd}}</style></head>
<body><h1>midas demo</h1><p>Generated {time.strftime('%Y-%m-%d %H:%M')}.</p>
<h2>Oracle rollouts (L1)</h2><table><tr><th>task</th><th>oracle success</th><th>ms / episode</th><th>rollout</th></tr>
{cells}</table></body></html>"""
    out.mkdir(parents=True, exist_ok=True)
    (out / "index.html").write_text(page)
    (out / "oracle.json").write_text(json.dumps(rows, indent=1))
    md = ["| task | oracle success | ms / episode |", "|---|---|---|"] + [
        f"| {r['task']} | {100 * r['success_rate']:.1f}% | {r['ms_per_episode']:.1f} |" for r in rows
    ]
    (out / "index.md").write_text("# midas demo\n\n" + "\n".join(md) + "\n")
    return out / "index.html"


def run_demo(out: Path) -> int:
    t0 = time.time()
    _heading("1/1 benchmark: oracle rollouts")
    rows = oracle_rollouts(out)
    report = write_report(out, rows)
    print(f"\nreport: {report.resolve()}  ({time.time() - t0:.0f} s)")
    return 0
