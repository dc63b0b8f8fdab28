"""What the FPN's output resolution allows on a Stage I dataset, at several input sizes.

python benchmarks/stage1_resolution.py --objects contactdb --sizes 128 256 \
    --out results/affordance_contactdb_stride_ceiling.json

Renders the objects' views at each input size (the same views: same seed and cameras) and
scores their masks as a perfect model predicting at the FPN's stride 4 would draw them
(:func:`graff.affordance.evaluate.stride_ceiling`), per object, as Stage I IoU is scored.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from graff.affordance.dataset import expand_objects, render_dataset
from graff.affordance.evaluate import score, stride_ceiling
from graff.affordance.model import FPN_STRIDE
from graff.affordance.storage import load_split
from graff.io import command_line, write_json


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", nargs="+", default=["contactdb"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    parser.add_argument("--per-object", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="results JSON")
    args = parser.parse_args()
    objects = expand_objects(args.objects)
    results: dict = {"command": command_line(), "stride": FPN_STRIDE, "sizes": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            folder = Path(tmp) / str(size)
            render_dataset(
                objects, folder, n_per_object=args.per_object, split="test",
                image_size=size, workers=args.workers, progress=False,
            )  # fmt: skip
            data = load_split(folder, "test")
            scores = score(stride_ceiling(data.masks, FPN_STRIDE), data)
            results["sizes"][str(size)] = {
                "mean_iou": scores["mean_iou"],
                "per_object": scores["per_object"],
            }
            print(f"{size} px: IoU {scores['mean_iou']:.3f} at stride {FPN_STRIDE}")
    if args.out:
        write_json(args.out, results)


if __name__ == "__main__":
    main()
