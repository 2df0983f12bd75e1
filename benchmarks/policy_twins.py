"""Where a policy's score is lost between the simulators: the rules, or what it sees? A policy on twin scenes.

    python benchmarks/policy_twins.py [CHECKPOINT] [--tasks T11,T16,T17] [--scenes 10] [--level L1] [--json FILE]

For each task and scene (seed `EVAL_SEED_BASE + i`) the original is reset and its scene built in midas (as
benchmarks/twins.py does). The policy acts on the original's observations and prompt, and every action it takes
is also stepped in the midas twin, so both simulators judge the same actions: an episode's rules agree when every
step's outcome is the same on both sides (until midas ends it). Where the rules agree on the policy's own actions
and the policy still scores far lower on the original than on midas's own scenes, the score is lost to what it
sees there (prompt images, observations), not to how the simulators judge. (A twin scene has no prompt images in
midas, so the policy cannot be run on midas's view of the same scene.) Printed per task: episodes, successes on
the original and on the twin, rules agreement, and how the original's episodes end. Needs `vima_bench`
(docs/evaluation.md); without it, one line and exit 0."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import TwinScene, add_checkpoint, add_json, add_level, add_tasks, twin_scenes, twin_tasks

os.environ.setdefault("OMP_NUM_THREADS", "1")


from midas.contract import EVAL_SEED_BASE, TASK_NUMBERS


def policy_on_original(twin: TwinScene, runner: Any) -> dict:
    """The policy on the original's observations; each action also stepped in the midas twin."""
    from benchmarks.twins import MIDAS_OUTCOME, outcome
    from midas.bench.runner import Rollout

    vima, midas, obs = twin.vima, twin.midas, twin.vima_obs
    runner.reset(vima.prompt, vima.prompt_assets, vima.meta_info)
    rollout = Rollout(midas, int(vima.step_limit))
    v_out, m_out = [], []
    m_done = False
    for _ in range(int(vima.step_limit)):
        action = runner.act(obs)
        obs, _, done, trunc, info = vima.step(action)
        v_out.append(outcome(info, done))
        if not m_done:
            _, ended = rollout.step(action)
            m_out.append(MIDAS_OUTCOME[ended[0]] if ended is not None else "continue")
            m_done = ended is not None
        if done or trunc:
            break
    agree = v_out[: len(m_out)] == m_out and (len(m_out) == len(v_out) or m_out[-1] != "continue")
    return {"outcomes": v_out, "midas_outcomes": m_out, "rules_agree": agree, "success": "success" in v_out,
            "twin_success": "success" in m_out}  # fmt: skip


def run_task(task: str, level: str, scenes: int, checkpoint: str) -> list[dict]:
    from midas.policy import load_policy

    runner, rows = load_policy(checkpoint), []
    for twin in twin_scenes(task, level, scenes):
        row = policy_on_original(twin, runner)
        rows.append({"task": task, "seed": twin.seed, **row})
        print(f"  T{TASK_NUMBERS[task]} scene {twin.index}: original {row['outcomes']}, midas twin "
              f"{row['midas_outcomes']}", file=sys.stderr, flush=True)  # fmt: skip
    return rows


def print_table(rows: list[dict]) -> None:
    print("| task | episodes | success on the original | success on the twin, same actions | rules agree "
          "| original ends: failure / step limit |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for task in dict.fromkeys(r["task"] for r in rows):
        rs = [r for r in rows if r["task"] == task]
        fails = sum(r["outcomes"][-1] == "failure" for r in rs)
        limit = sum(r["outcomes"][-1] == "continue" for r in rs)
        print(
            f"| T{TASK_NUMBERS[task]} {task} | {len(rs)} | {sum(r['success'] for r in rs)} "
            f"| {sum(r['twin_success'] for r in rs)} | {sum(r['rules_agree'] for r in rs)} | {fails} / {limit} |"
        )


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_checkpoint(ap, help="the policy to replay (default: the release)")
    add_tasks(ap, "T11,T16,T17")
    ap.add_argument("--scenes", type=int, default=10, help="twin scenes (seeds) per task")
    add_level(ap)
    add_json(ap, "also write every episode's outcomes here")
    return ap


def main() -> int:
    args = parser().parse_args()
    tasks = twin_tasks("policy_twins", args.tasks)
    if isinstance(tasks, int):
        return tasks
    from benchmarks.fidelity import chatter_to_stderr

    started, rows = time.perf_counter(), []
    with chatter_to_stderr():
        for task in tasks:
            rows += run_task(task, args.level, args.scenes, str(args.checkpoint))
    print(f"{args.checkpoint}: {args.scenes} twin scenes per task at {args.level} (seeds {EVAL_SEED_BASE} + i), "
          f"{(time.perf_counter() - started) / 60:.1f} min.\n")  # fmt: skip
    print_table(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
