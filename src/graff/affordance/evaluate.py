"""Stage I evaluation: IoU per object and overall, and a figure of predictions vs. truth.

IoU is computed per image at the mask threshold (0.5) and averaged over an object's images;
images where neither the truth nor the prediction has a pixel (the affordance region is
hidden and correctly predicted absent) are left out rather than counted as 1. ``mean_iou``
is the unweighted mean over objects. ``pooled_iou`` (intersection over union summed over
all images of the object) is reported beside it.

:func:`stride_ceiling` estimates what the FPN's output resolution alone allows: the FPN
predicts at a quarter of its input resolution (:data:`~graff.affordance.model.FPN_STRIDE`)
and upsamples bilinearly, so regions a few pixels wide (a phone's edge, a cup's fingertip
spots) cannot be drawn exactly even by a perfect model.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from graff.affordance.model import FPN_STRIDE, Predictor, iou
from graff.affordance.storage import SplitData, load_split
from graff.io import save_png


def score(preds: np.ndarray, data: SplitData) -> dict:
    """Per-object and mean IoU of bool predictions (N, S, S) against a split's masks."""
    groups: dict[str, list[int]] = defaultdict(list)
    for k, record in enumerate(data.records):
        groups[record["object"]].append(k)
    per_object, pooled, object_split = {}, {}, {}
    for name, index in sorted(groups.items()):
        p, t = preds[index], data.masks[index]
        values = [iou(pk, tk) for pk, tk in zip(p, t, strict=True)]
        per_object[name] = float(np.nanmean(values)) if not np.all(np.isnan(values)) else 1.0
        pooled[name] = iou(p, t) if (p | t).any() else 1.0
        object_split[name] = data.records[index[0]]["object_split"]
    by_split = {
        split: float(np.mean([v for n, v in per_object.items() if object_split[n] == split]))
        for split in sorted(set(object_split.values()))
    }
    return {
        "mean_iou": float(np.mean(list(per_object.values()))),
        "pooled_iou": float(np.mean(list(pooled.values()))),
        "by_object_split": by_split,
        "per_object": per_object,
        "per_object_pooled": pooled,
        "images": len(data),
    }


def stride_ceiling(masks: np.ndarray, stride: int = FPN_STRIDE) -> np.ndarray:
    """The true masks (N, S, S) as a perfect predictor at ``stride`` would draw them.

    Each mask is averaged over ``stride`` x ``stride`` cells (the perfect low-resolution
    probability), upsampled bilinearly to full size as the FPN's output is, and thresholded
    at 0.5. :func:`score` of the result estimates what that resolution allows; it is not a
    strict bound, since a model's logits can be sharper than averaged probabilities.
    """
    if stride < 1 or masks.shape[-1] % stride or masks.shape[-2] % stride:
        raise ValueError(f"stride {stride} must divide the mask size {masks.shape[-2:]}")
    truth = torch.from_numpy(np.asarray(masks, dtype=np.float32)).unsqueeze(1)
    low = F.avg_pool2d(truth, stride)
    high = F.interpolate(low, scale_factor=stride, mode="bilinear", align_corners=False)
    return (high[:, 0] > 0.5).numpy()


def evaluate(
    checkpoint: str | Path, data_dir: str | Path, split: str = "test"
) -> tuple[dict, SplitData, np.ndarray]:
    """Score a checkpoint on one split; returns the scores, the data and the predictions."""
    predictor = Predictor(checkpoint)
    data = load_split(data_dir, split)
    size = predictor.config.image_size
    if data.images.shape[1] != size:
        raise ValueError(
            f"{data_dir}: images are {data.images.shape[1]} px but the model takes {size} px "
            "(render the data with --image-size to match)"
        )
    preds = predictor.predict(data.images)
    return score(preds, data), data, preds


def pick_examples(data: SplitData, preds: np.ndarray, per_object: int = 1) -> list[int]:
    """Sample indices for a figure: the first ``per_object`` samples of each object whose
    affordance region is visible."""
    chosen: dict[str, list[int]] = defaultdict(list)
    for k, record in enumerate(data.records):
        picked = chosen[record["object"]]
        if len(picked) < per_object and data.masks[k].any():
            picked.append(k)
    return [k for name in sorted(chosen) for k in chosen[name]]


def save_figure(
    path: str | Path, panels: list[tuple[SplitData, np.ndarray, list[int]]], columns: int = 4
) -> Path:
    """A PNG of examples: each shows the image, the true mask and the predicted mask.

    ``panels`` holds (data, predictions, indices) triples, e.g. seen then novel objects.
    Overlays: truth green, prediction magenta, on a dimmed copy of the image.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = [(data, preds, k) for data, preds, index in panels for k in index]
    if not items:
        raise ValueError("save_figure: no examples to draw")
    rows = -(-len(items) // columns)
    fig, axes = plt.subplots(rows, 3 * columns, figsize=(2.0 * 3 * columns, 2.2 * rows))
    axes = np.atleast_2d(axes)
    for ax in axes.ravel():
        ax.axis("off")
    for n, (data, preds, k) in enumerate(items):
        record = data.records[k]
        image = data.images[k]
        row, col = divmod(n, columns)
        truth = _overlay(image, data.masks[k], (0, 200, 0))
        pred = _overlay(image, preds[k], (220, 0, 220))
        value = iou(preds[k], data.masks[k])
        titles = (
            f"{record['instance']} ({record['object_split']})",
            "truth",
            "prediction" if np.isnan(value) else f"pred. IoU {value:.2f}",
        )
        for j, (picture, title) in enumerate(zip((image, truth, pred), titles, strict=True)):
            ax = axes[row, 3 * col + j]
            ax.imshow(picture)
            ax.set_title(title, fontsize=7)
    fig.tight_layout()
    return save_png(fig, path, dpi=110)


def _overlay(image: np.ndarray, mask: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    out = (0.6 * image).astype(np.uint8)
    out[mask] = (0.4 * image[mask] + 0.6 * np.asarray(colour)).astype(np.uint8)
    return out
