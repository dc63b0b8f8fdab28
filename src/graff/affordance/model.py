"""Stage I model: a Feature Pyramid Network predicting the visible affordance mask.

GRAFF (Sec. III-A) trains an FPN (ResNet-50, ImageNet weights) with a Dice loss to map an
RGB image of the object to a binary mask of its affordance region. Here the FPN comes from
segmentation-models-pytorch; :class:`ModelConfig` fixes the architecture (stored in every
checkpoint so a checkpoint rebuilds its own network), and :func:`dice_loss` and
:func:`iou` are the training loss and the evaluation metric.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

# segmentation-models-pytorch imports torchvision, which loads triton and its LLVM. Loaded
# after a MuJoCo EGL context (Mesa's llvmpipe has its own LLVM) it crashes the process, so it
# is imported here, eagerly: import this module before rendering in a process that does both.
import segmentation_models_pytorch as smp
import torch
from torch import nn

from graff.affordance.config import ModelConfig
from graff.io import atomic_write

CHECKPOINT_FORMAT = "graff-affordance-checkpoint"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def build_model(config: ModelConfig) -> nn.Module:
    """The FPN for ``config`` (one output channel: affordance logits)."""
    return smp.FPN(
        encoder_name=config.encoder,
        encoder_weights=config.encoder_weights,
        decoder_pyramid_channels=config.pyramid_channels,
        decoder_segmentation_channels=config.segmentation_channels,
        classes=1,
    )


FPN_STRIDE = 4
"""The FPN merges its pyramid at 1/4 of the input resolution (P2) and upsamples from there."""


def to_input(images: np.ndarray) -> torch.Tensor:
    """uint8 images (N, H, W, 3) to normalised float tensors (N, 3, H, W)."""
    x = torch.from_numpy(np.array(images, dtype=np.uint8)).permute(0, 3, 1, 2).float() / 255.0
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (x - mean) / std


def dice_loss(logits: torch.Tensor, target: torch.Tensor, eps: float = 1.0) -> torch.Tensor:
    """Soft Dice loss, ``1 - (2|P∩T| + eps) / (|P| + |T| + eps)``, per image, averaged.

    ``eps`` (in pixels) makes an image with an empty target cost the predicted area, not
    nothing or a division by zero.
    """
    prob = torch.sigmoid(logits).flatten(1)
    target = target.float().flatten(1)
    overlap = (prob * target).sum(dim=1)
    total = prob.sum(dim=1) + target.sum(dim=1)
    return (1.0 - (2.0 * overlap + eps) / (total + eps)).mean()


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two bool masks; NaN when both are empty."""
    union = np.logical_or(pred, truth).sum()
    if union == 0:
        return float("nan")
    return float(np.logical_and(pred, truth).sum() / union)


# ---------------------------------------------------------------- checkpoints
def save_checkpoint(path: str | Path, payload: dict) -> None:
    """``torch.save`` to a temporary file, then rename: never a half-written checkpoint."""
    atomic_write(path, lambda tmp: torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp))


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint written by :func:`save_checkpoint`, with one-line errors."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises many types for corrupt files
        raise ValueError(f"{path}: cannot be read as a checkpoint ({err})") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a graff affordance checkpoint")
    return payload


def load_model(path: str | Path) -> tuple[nn.Module, ModelConfig]:
    """The network of a checkpoint (eval mode) and its architecture."""
    return model_from_checkpoint(load_checkpoint(path), path)


def model_from_checkpoint(payload: dict, path: str | Path) -> tuple[nn.Module, ModelConfig]:
    """The network (eval mode) and architecture of a loaded checkpoint ``payload`` read
    from ``path`` (named in errors)."""
    config = ModelConfig(**payload["model_config"])
    # Weights come from the checkpoint: never download pretrained ones here.
    model = build_model(ModelConfig(**{**asdict(config), "encoder_weights": None}))
    try:
        model.load_state_dict(payload["model"])
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0]
        raise ValueError(
            f"{path}: weights do not fit the {config.encoder} FPN the checkpoint describes "
            f"({first})"
        ) from err
    model.eval()
    return model, config


@torch.no_grad()
def predict_probabilities(model: nn.Module, images: np.ndarray, batch_size: int = 32) -> np.ndarray:
    """Per-pixel affordance probability (N, S, S) of uint8 images (N, S, S, 3), eval mode."""
    model.eval()
    out = [
        torch.sigmoid(model(to_input(images[k : k + batch_size])))[:, 0].numpy()
        for k in range(0, len(images), batch_size)
    ]
    return np.concatenate(out)


class Predictor:
    """Affordance masks from RGB crops, with a trained checkpoint."""

    def __init__(self, checkpoint: str | Path, threshold: float = 0.5) -> None:
        payload = load_checkpoint(checkpoint)
        self.model, self.config = model_from_checkpoint(payload, checkpoint)
        self.render_config: dict = payload.get("render_config", {})
        """How the training images were rendered (``render_size``, ``crop_margin``)."""
        self.threshold = threshold

    def predict(self, images: np.ndarray) -> np.ndarray:
        """Bool masks (N, S, S) of uint8 images (N, S, S, 3): probability above threshold."""
        size = self.config.image_size
        if images.ndim != 4 or images.shape[1:] != (size, size, 3):
            raise ValueError(
                f"expected images of shape (N, {size}, {size}, 3), got {tuple(images.shape)}"
            )
        return predict_probabilities(self.model, images) > self.threshold
