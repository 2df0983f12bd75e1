"""Success by the shape of the object the prompt asks to move: where a level's mean hides a shape that fails.

Why: the full-suite policy scores higher on L3 (unseen shapes) than on L1 (docs/results.md). A level mean cannot
say whether that is the policy generalising or the benchmark's shape split; this script runs a checkpoint on the
evaluation seeds of each task and level and groups the episodes by the dragged object's shape (from the prompt
assets' `obj_info`, so it is the object the instruction names, not a distractor).

    python benchmarks/success_by_object.py checkpoints/midas-2M-full --tasks T1,T7 --levels L1,L3
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_checkpoint, add_episodes_per_task, add_levels, add_tasks, policy_episodes, task_names


def dragged_shapes(prompt_assets: dict) -> str:
    """The shape names of the prompt's dragged objects (`dragged_obj`, `dragged_obj_1`, ...), joined; tasks whose
    prompt names no dragged object (e.g. a goal scene) are grouped as '-'."""
    names = sorted(
        {
            a["segm"]["obj_info"]["obj_name"]
            for key, a in prompt_assets.items()
            if key.startswith("dragged") and isinstance(a["segm"].get("obj_info"), dict)
        }
    )
    return " + ".join(names) or "-"


def run(checkpoint: str, task: str, level: str, episodes: int) -> dict[str, list[int]]:
    """{shape: [successes, episodes]} over the first `episodes` evaluation seeds (the protocol's seeds), played as
    the evaluator plays them (`benchmarks.common.PolicyEpisode.steps`)."""
    stats: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    for episode in policy_episodes(checkpoint, task, level, episodes):
        shape = dragged_shapes(episode.env.prompt_assets)
        stats[shape][0] += episode.play()[0] == "success"
        stats[shape][1] += 1
    return stats


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_checkpoint(p)
    add_tasks(p, "T1")
    add_levels(p, "L1,L3")
    add_episodes_per_task(p, 100)
    return p


def main() -> None:
    args = parser().parse_args()
    for level in args.levels:
        for task in task_names(args.tasks):
            t0 = time.perf_counter()
            stats = run(args.checkpoint, task, level, args.episodes_per_task)
            wins, total = sum(s[0] for s in stats.values()), sum(s[1] for s in stats.values())
            print(f"\n{level} {task}: {wins}/{total} ({100 * wins / total:.0f}%), {time.perf_counter() - t0:.0f} s")
            print("| dragged shape | success | episodes | % |\n|---|---|---|---|")
            for shape, (ok, n) in sorted(stats.items(), key=lambda kv: (kv[1][0] / kv[1][1], kv[0])):
                print(f"| {shape} | {ok} | {n} | {100 * ok / n:.0f} |")


if __name__ == "__main__":
    main()
