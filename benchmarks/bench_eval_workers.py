"""The evaluation protocol in one process against several (``graff evaluate --workers``).

python benchmarks/bench_eval_workers.py --out results/bench_eval_workers.json

Runs the scripted expert's protocol episodes on the given objects with 1 and with N worker
processes, checks that both give the same results and prints episodes/s and their ratio.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import graff  # noqa: F401
from graff.baselines.expert import ScriptedExpert
from graff.evaluation.protocol import EvalConfig, evaluate
from graff.io import command_line, write_json


def timed(objects: list[str], episodes: int, workers: int) -> tuple[float, dict]:
    start = time.perf_counter()
    result = evaluate(
        ScriptedExpert, objects, config=EvalConfig(episodes=episodes), progress=False,
        workers=workers,
    )  # fmt: skip
    return time.perf_counter() - start, result.to_json()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", nargs="+", default=["mug", "hammer"])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per object")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", help="write the figures as JSON")
    args = parser.parse_args(argv)
    one_s, one = timed(args.objects, args.episodes, 1)
    many_s, many = timed(args.objects, args.episodes, args.workers)
    if one != many:
        print("results differ between 1 and", args.workers, "workers", file=sys.stderr)
        return 1
    n = len(args.objects) * args.episodes
    figures = {
        "command": command_line(),
        "episodes": n,
        "workers": args.workers,
        "cpu_count": os.cpu_count(),
        "episodes_per_s_1_worker": n / one_s,
        f"episodes_per_s_{args.workers}_workers": n / many_s,
        "speedup": one_s / many_s,
    }
    print(f"1 worker: {n / one_s:.2f} episodes/s; {args.workers} workers: {n / many_s:.2f} "
          f"episodes/s; speed-up {one_s / many_s:.2f}x (same results)")  # fmt: skip
    if args.out:
        write_json(args.out, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
