"""A Stage I training step in float32 and under bfloat16 autocast (``TrainConfig.precision``).

python benchmarks/bench_stage1_precision.py --out results/bench_stage1_precision.json

Times forward, loss, backward and Adam step of the ``cpu`` preset's FPN on a batch of
random images, in float32 (contiguous and channels-last) and in bfloat16 (channels-last, as
training runs it), and prints milliseconds per image and the ratio.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from graff.affordance.config import PRESETS
from graff.affordance.model import build_model, dice_loss
from graff.affordance.train import native_bf16
from graff.io import command_line, write_json


def step_ms(channels_last: bool, bf16: bool, repeats: int, threads: int) -> float:
    """Milliseconds per image of one training step of the cpu preset's FPN."""
    config = PRESETS["cpu"]
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    size, batch = config.model.image_size, config.batch_size
    model = build_model(config.model)
    x = torch.randn(batch, 3, size, size)
    y = torch.rand(batch, 1, size, size) > 0.5
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
        x = x.contiguous(memory_format=torch.channels_last)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    for k in range(repeats + 2):  # two warm-up steps
        if k == 2:
            start = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits = model(x)
        loss = dice_loss(logits.float(), y)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return (time.perf_counter() - start) / repeats / batch * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="results JSON")
    args = parser.parse_args()
    threads = PRESETS["cpu"].threads
    rows = {
        "fp32": step_ms(False, False, args.repeats, threads),
        "fp32_channels_last": step_ms(True, False, args.repeats, threads),
        "bf16_channels_last": step_ms(True, True, args.repeats, threads),
    }
    for name, ms in rows.items():
        print(f"{name:20s} {ms:6.1f} ms/image  ({rows['fp32'] / ms:.2f}x float32)")
    if args.out:
        write_json(args.out, {
            "command": command_line(), "threads": threads, "native_bf16": native_bf16(),
            "ms_per_image": rows, "speedup_bf16": rows["fp32"] / rows["bf16_channels_last"],
        })  # fmt: skip


if __name__ == "__main__":
    main()
