"""Ray's overhead: the same generation and evaluation work run by the local executor and by Ray, alternating, in
one process, on this machine.

    python benchmarks/executor_speed.py [--workers 2] [--gen-episodes 40] [--eval-episodes 10] [--rounds 2]

Generation: oracle demonstrations of T1 and T3 (`--gen-episodes` per task, units of 10, real simulator) into a
fresh folder per run. Evaluation: the oracle on T1 and T3 at L1 (`--eval-episodes` per task). Ray runs on one
local instance of `--workers` CPUs started once; its start-up is timed apart, because a cluster is started once
for many jobs. Printed per job: episodes/s of each executor (median over rounds) and local / ray; the same
trajectories / episode rows are checked, so the figures compare equal work."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_json
from midas.cluster import import_ray, local_runtime_env
from midas.data.generate import generate
from midas.data.manifest import read_manifest
from midas.evaluate.runner import evaluate

TASKS = ["visual_manipulation", "rotate"]


def _gen(root: Path, executor: str, workers: int, episodes: int) -> tuple[float, list]:
    t0 = time.perf_counter()
    report = generate(str(root), tasks=TASKS, episodes_per_task=episodes, workers=workers, chunk_episodes=10,
                      executor=executor)  # fmt: skip
    seconds = time.perf_counter() - t0
    seeds = sorted((t.task, t.seed) for s in read_manifest(str(root)).shards for t in s.trajectories)
    return report.generated / seconds, seeds


def _eval(executor: str, workers: int, episodes: int) -> tuple[float, list]:
    t0 = time.perf_counter()
    res = evaluate("oracle", partition="L1", tasks="T1,T3", episodes_per_task=episodes, workers=workers,
                   executor=executor, progress=False)  # fmt: skip
    seconds = time.perf_counter() - t0
    rows = [{k: v for k, v in r.items() if "seconds" not in k} for r in res["episodes"]]
    return len(rows) / seconds, rows


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--gen-episodes", type=int, default=40)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    add_json(ap)
    return ap


def main() -> None:
    args = parser().parse_args()

    ray = import_ray()
    t0 = time.perf_counter()
    ray.init(num_cpus=args.workers, runtime_env=local_runtime_env(), include_dashboard=False, log_to_driver=False)
    ray.get(ray.remote(lambda: None).remote())  # a first task: the instance is ready for work
    start_s = time.perf_counter() - t0
    rates: dict[str, dict[str, list[float]]] = {
        "generate": {"local": [], "ray": []},
        "evaluate": {"local": [], "ray": []},
    }
    same = {"generate": True, "evaluate": True}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            outputs = {}
            for executor in ("local", "ray") if r % 2 == 0 else ("ray", "local"):
                rate, seeds = _gen(Path(tmp) / f"{executor}-{r}", executor, args.workers, args.gen_episodes)
                rates["generate"][executor].append(rate)
                outputs[("generate", executor)] = seeds
                rate, rows = _eval(executor, args.workers, args.eval_episodes)
                rates["evaluate"][executor].append(rate)
                outputs[("evaluate", executor)] = rows
            for job in same:
                same[job] &= outputs[(job, "local")] == outputs[(job, "ray")]
    ray.shutdown()

    figures = {"workers": args.workers, "ray_start_seconds": round(start_s, 1), "jobs": {}}
    print(f"Ray local instance start: {start_s:.1f} s (once per cluster, not per job)")
    print("| job | work | local ep/s | ray ep/s | local / ray | same output |\n|---|---|---|---|---|---|")
    work = {"generate": f"{2 * args.gen_episodes} oracle demos (T1, T3)",
            "evaluate": f"{2 * args.eval_episodes} oracle episodes (L1 T1, T3)"}  # fmt: skip
    for job, by in rates.items():
        local, on_ray = statistics.median(by["local"]), statistics.median(by["ray"])
        figures["jobs"][job] = {"local_eps": round(local, 2), "ray_eps": round(on_ray, 2),
                                "ratio": round(local / on_ray, 2), "same": same[job]}  # fmt: skip
        print(f"| {job} | {work[job]} | {local:.2f} | {on_ray:.2f} | {local / on_ray:.2f} | {same[job]} |")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
