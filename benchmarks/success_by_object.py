"""Success by the shape of the object the prompt asks to move: where a level's mean hides a shape that fails.

Why: the full-suite policy scores higher on L3 (unseen shapes) than on L1 (docs/results.md). A level mean cannot
say whether that is the policy generalising or the benchmark's shape split; this script runs a checkpoint on the
evaluation seeds of each task and level and groups the episodes by the dragged object's shape (from the prompt
assets' `obj_info`, so it is the object the instruction names, not a distractor).

    python benchmarks/success_by_object.py --checkpoint checkpoints/midas-2M-full --tasks T1,T7 --levels L1,L3
"""

from __future__ import annotations

import argparse
import collections
import time

from midas.bench import make_env
from midas.bench.runner import Rollout
from midas.bench.tasks import resolve_task
from midas.contract import EVAL_SEED_BASE
from midas.policy.inference import load_policy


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
    """{shape: [successes, episodes]} over the first `episodes` evaluation seeds (the protocol's seeds); episodes
    end by the benchmark's one rollout rule (`Rollout.step`), as in the evaluator."""
    runner = load_policy(checkpoint)
    env = make_env(task, level)
    stats: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_BASE + i)
        shape = dragged_shapes(env.prompt_assets)
        runner.reset(env.prompt, env.prompt_assets, env.meta_info)
        rollout, ended = Rollout(env, int(env.step_limit)), None
        while ended is None:
            action = runner.act(obs)
            if action is None:
                break
            obs, ended = rollout.step(action)
        stats[shape][0] += ended is not None and ended[0] == "success"
        stats[shape][1] += 1
    env.close()
    return stats


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="checkpoints/midas-2M-full")
    p.add_argument("--tasks", default="T1")
    p.add_argument("--levels", default="L1,L3")
    p.add_argument("--episodes-per-task", type=int, default=100)
    args = p.parse_args()
    for level in args.levels.split(","):
        for task in (resolve_task(t) for t in args.tasks.split(",")):
            t0 = time.perf_counter()
            stats = run(args.checkpoint, task, level, args.episodes_per_task)
            wins, total = sum(s[0] for s in stats.values()), sum(s[1] for s in stats.values())
            print(f"\n{level} {task}: {wins}/{total} ({100 * wins / total:.0f}%), {time.perf_counter() - t0:.0f} s")
            print("| dragged shape | success | episodes | % |\n|---|---|---|---|")
            for shape, (ok, n) in sorted(stats.items(), key=lambda kv: (kv[1][0] / kv[1][1], kv[0])):
                print(f"| {shape} | {ok} | {n} | {100 * ok / n:.0f} |")


if __name__ == "__main__":
    main()
