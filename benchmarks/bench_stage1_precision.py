"""A Stage I training step in float32 and under bfloat16 autocast (``TrainConfig.precision``).

python benchmarks/bench_stage1_precision.py --out results/bench_stage1_precision.json

Times :func:`graff.affordance.train.train_step` (forward, loss, backward, Adam step, with
channels-last tensors as training runs it) of the ``cpu`` preset's FPN on a batch of random
images, with ``precision="fp32"`` and ``"bf16"``, and prints milliseconds per image and the
ratio.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from graff.affordance.config import PRESETS
from graff.affordance.train import native_bf16, resolve_precision, time_steps
from graff.io import command_line, write_json


def step_ms(precision: str, repeats: int) -> float:
    """Milliseconds per image of one training step of the cpu preset at ``precision``."""
    config = replace(PRESETS["cpu"], precision=precision)
    return time_steps(config, steps=repeats, warmup=2)["train"] * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="results JSON")
    args = parser.parse_args()
    rows = {precision: step_ms(precision, args.repeats) for precision in ("fp32", "bf16")}
    for name, ms in rows.items():
        print(f"{name:5s} {ms:6.1f} ms/image  ({rows['fp32'] / ms:.2f}x float32)")
    if args.out:
        write_json(args.out, {
            "command": command_line(), "threads": PRESETS["cpu"].threads,
            "native_bf16": native_bf16(), "auto": resolve_precision("auto"), "ms_per_image": rows,
            "speedup_bf16": rows["fp32"] / rows["bf16"],
        })  # fmt: skip


if __name__ == "__main__":
    main()
