"""Do midas.bench and the original VIMA-Bench rank policies alike? Trained checkpoints on both simulators.

    python benchmarks/cross_sim.py CHECKPOINT [CHECKPOINT ...] [--tasks T1,T3,T11] [--episodes-per-task 50]
                                   [--workers 2] [--out DIR]

Each checkpoint is evaluated at L1 on the given tasks, with the same seeds, once with `--backend midas` and once
with `--backend vima` (the original, through the evaluator's adapter: one live env per process, its reset
retry). Printed: per checkpoint and task, success on each simulator with Wilson 95% intervals, the difference
and whether it is beyond noise (two-proportion z-test, as `midas compare`); then, per task and on the mean,
whether the two simulators order the checkpoints the same way. Needs `vima_bench` importable (see
docs/evaluation.md); without it the script says so in one line and exits 0."""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import sys
import time
from pathlib import Path

if not __package__:  # run as `python benchmarks/NAME.py`: the checkout's root on the path, for `benchmarks.common`
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from benchmarks.common import add_checkpoints, add_episodes_per_task, add_tasks

BACKENDS = ("midas", "vima")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_checkpoints(ap, "policies evaluated on both simulators", at_least_one=True)
    add_tasks(ap, "T1,T3,T11")
    add_episodes_per_task(ap, 50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="keep each evaluation's results folder here (resumable)")
    return ap


def main() -> int:
    args = parser().parse_args()
    if importlib.util.find_spec("vima_bench") is None:
        print("cross_sim: the original VIMA-Bench (vima_bench) is not importable here; nothing to compare")
        return 0

    from benchmarks.fidelity import chatter_to_stderr  # the original prints from C: keep stdout for the tables
    from midas.evaluate.runner import evaluate
    from midas.evaluate.stats import two_proportion_z, wilson_interval

    found: dict[tuple[str, str, str], tuple[int, int]] = {}  # (checkpoint, backend, task) -> (successes, n)
    names = {}
    for ckpt in args.checkpoints:
        names[ckpt] = Path(ckpt).name if Path(ckpt).name not in ("final", "best") else str(Path(ckpt).parents[1].name)
        for backend in BACKENDS:
            out = Path(args.out) / f"{names[ckpt]}-{backend}" if args.out else None
            t0 = time.perf_counter()
            with chatter_to_stderr():
                res = evaluate(ckpt, partition="L1", tasks=args.tasks, episodes_per_task=args.episodes_per_task,
                               workers=args.workers, backend=backend, out=out, videos_per_task=0,
                               progress=False)  # fmt: skip
            print(f"{names[ckpt]} on {backend}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
            for cell in res["tasks"]:
                found[(ckpt, backend, f"T{cell['task_number']}")] = (cell["successes"], cell["episodes"])
    tasks = sorted({t for _, _, t in found}, key=lambda t: int(t[1:]))

    def pct(s: int, n: int) -> str:
        lo, hi = wilson_interval(s, n)
        return f"{100 * s / n:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]" if n else "n/a"

    print("| checkpoint | task | midas % [95% CI] | original % [95% CI] | midas - original | beyond noise |")
    print("|---|---|---|---|---|---|")
    for ckpt in args.checkpoints:
        for t in tasks:
            (s1, n1), (s2, n2) = found[(ckpt, "midas", t)], found[(ckpt, "vima", t)]
            _, p = two_proportion_z(s1, n1, s2, n2)
            diff = 100 * (s1 / n1 - s2 / n2)
            print(
                f"| {names[ckpt]} | {t} | {pct(s1, n1)} | {pct(s2, n2)} | {diff:+.0f} | {'yes' if p < 0.05 else 'no'} |"
            )

    def rate(ckpt: str, backend: str, task: str | None) -> float:
        cells = [found[(ckpt, backend, t)] for t in ([task] if task else tasks)]
        return sum(s / n for s, n in cells) / len(cells)

    if len(args.checkpoints) > 1:
        print("\n| task | order on midas | order on the original | same order |\n|---|---|---|---|")
        for t in [*tasks, None]:
            order = {b: sorted(args.checkpoints, key=lambda c: -rate(c, b, t)) for b in BACKENDS}
            pairs = list(itertools.combinations(args.checkpoints, 2))
            agree = all((rate(a, "midas", t) - rate(b, "midas", t)) * (rate(a, "vima", t) - rate(b, "vima", t)) >= 0
                        for a, b in pairs)  # fmt: skip
            show = {b: " > ".join(names[c] for c in order[b]) for b in BACKENDS}
            print(f"| {t or 'mean'} | {show['midas']} | {show['vima']} | {'yes' if agree else 'no'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
