"""Stage I configurations: the FPN, its training and presets, and the whole experiment.

Plain dataclasses with no torch import, so the command line can offer their fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

LOSSES = ("dice", "dice+bce")
LR_SCHEDULES = ("constant", "cosine")
PRECISIONS = ("auto", "fp32", "bf16")
"""Stage I training precisions; ``auto`` resolves to one of the others on the machine."""
IMAGE_SIZE = 256
"""Side (pixels) of the object-centred crops: both presets' input and rendering's default."""
VIEW_SETS = ("egocentric", "around")
"""Where Stage I's views are rendered from: the grasping task's egocentric camera, jittered
(graff's default: the view the policy's first frame has), or cameras spread around the
object, every azimuth over a range of elevations (as the paper renders its training set)."""
AROUND_ELEVATION_DEG = (20.0, 70.0)
"""Camera elevations (degrees above the table) of the ``around`` view set, uniform."""


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the FPN.

    Attributes:
        encoder: segmentation-models-pytorch encoder name (``resnet50``, ``resnet18``, or a
            timm encoder as ``tu-NAME``).
        encoder_weights: ``"imagenet"`` (downloaded by smp; needs network access) or None.
        image_size: side of the square input (a multiple of 32).
        pyramid_channels: FPN pyramid width.
        segmentation_channels: width of the FPN segmentation head (a multiple of 32).
    """

    encoder: str = "resnet50"
    encoder_weights: str | None = None
    image_size: int = IMAGE_SIZE
    pyramid_channels: int = 256
    segmentation_channels: int = 128

    def __post_init__(self) -> None:
        if self.image_size % 32:
            raise ValueError(f"image_size must be a multiple of 32, got {self.image_size}")
        if self.segmentation_channels % 32:  # the FPN head normalises in groups of 32
            raise ValueError(
                f"segmentation_channels must be a multiple of 32, got {self.segmentation_channels}"
            )


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on.

    Attributes:
        model: the FPN architecture.
        loss: ``"dice"`` (the paper's) or ``"dice+bce"`` (Dice plus binary cross-entropy).
        lr: Adam learning rate.
        lr_schedule: ``"constant"`` or ``"cosine"`` (per epoch, from ``lr`` down to 0 at
            the last epoch).
        batch_size: images per step.
        epochs: passes over the training split.
        flip: random horizontal flips of the training images (and masks).
        seed: seeds the initial weights, the data order and the flips.
        threads: torch CPU threads.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"``: the forward pass under CPU
            autocast to bfloat16 (weights, optimiser and loss stay float32). bf16 is fast
            only on CPUs with AVX512-BF16 or AMX; elsewhere it is emulated and slower.
            ``auto`` is bf16 on such a CPU and fp32 elsewhere, resolved once when a run
            starts (:func:`graff.affordance.train.resolve_precision`); the run records the
            resolved value.
        threshold: probability above which a pixel counts as affordance (validation).
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    loss: str = "dice"
    lr: float = 1e-4
    lr_schedule: str = "constant"
    batch_size: int = 8
    epochs: int = 20
    flip: bool = True
    seed: int = 0
    threads: int = 2
    precision: str = "auto"
    threshold: float = 0.5

    def __post_init__(self) -> None:
        if isinstance(self.model, dict):
            object.__setattr__(self, "model", ModelConfig(**self.model))
        if self.loss not in LOSSES:
            raise ValueError(f"unknown loss {self.loss!r}; allowed: {', '.join(LOSSES)}")
        if self.precision not in PRECISIONS:
            allowed = ", ".join(PRECISIONS)
            raise ValueError(f"unknown precision {self.precision!r}; allowed: {allowed}")
        if self.lr_schedule not in LR_SCHEDULES:
            allowed = ", ".join(LR_SCHEDULES)
            raise ValueError(f"unknown lr_schedule {self.lr_schedule!r}; allowed: {allowed}")
        if self.batch_size < 1 or self.epochs < 1 or self.threads < 1 or self.lr <= 0:
            raise ValueError("batch_size, epochs and threads must be >= 1 and lr > 0")


PRESETS: dict[str, TrainConfig] = {
    # GRAFF's Stage I: FPN-ResNet-50, Dice loss, Adam 1e-4, batch 8, 20 epochs. ImageNet
    # weights need a download: enable them with encoder_weights="imagenet" (--imagenet).
    "paper": TrainConfig(model=ModelConfig(encoder="resnet50"), lr=1e-4, batch_size=8, epochs=20),
    # Trains from scratch on two CPU cores: ResNet-18 encoder, the paper's 256-pixel input
    # (at 128 pixels the FPN's stride-4 output cannot draw thin contact regions: docs/notes.md,
    # "Stage I at the paper's resolution"), bfloat16 autocast where the CPU runs it natively
    # (precision "auto"), the learning rate decayed to 0.
    "cpu": TrainConfig(
        model=ModelConfig(encoder="resnet18", pyramid_channels=128, segmentation_channels=64),
        loss="dice+bce",
        lr=1e-3,
        lr_schedule="cosine",
        batch_size=8,
        epochs=22,
        threads=2,
    ),
}
"""Named configurations (``--preset``)."""


def preset(name: str, **overrides) -> TrainConfig:
    """A preset with some fields replaced (``None`` values are ignored)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
    return replace(PRESETS[name], **{k: v for k, v in overrides.items() if v is not None})


SEEN_SPLITS = ("instance", "sample")
"""Split rules of the seen set (the evaluation sets are all test)."""
TRAIN_SETS = ("builtin", "contactdb")
"""What the model trains on: the built-in seen categories or the ContactDB scans."""
TRAIN_VIEWS = 1200
"""Rendered views of the whole training set by default (split 80:10:10)."""
HELD_OUT_INSTANCES = 3
"""Unseen instances (seeds 1, 2, 3) of each built-in seen category in the instances set."""


@dataclass(frozen=True)
class Experiment:
    """Sizes of the experiment.

    Attributes:
        preset: training preset (``cpu`` or ``paper``).
        train_on: ``"builtin"`` (the seen categories) or ``"contactdb"`` (the real scans,
            split 80:10:10 by view as the paper splits its 16 objects).
        epochs: training epochs (None: the preset's).
        precision: ``auto``, ``fp32`` or ``bf16`` (see :class:`TrainConfig`); None: the
            preset's (``auto``).
        threads: torch CPU threads of training (None: the preset's); fewer leave cores to
            another job on the same machine.
        per_object: training-set samples per object (spread over its instances); None:
            1,200 views in all (``TRAIN_VIEWS``) shared equally by the objects, so a model
            trains as long on the 16 built-in categories as on the 12 ContactDB scans.
        instances: instances (seeds) of each seen category.
        split: split rule of the built-in seen set, ``"instance"`` or ``"sample"``.
        eval_per_object: samples per object of the evaluation sets.
        eval_instances: instances of each novel category.
        workers: render processes.
        seed: seed of the rendered views.
        views: one of :data:`VIEW_SETS`, for every set rendered (training and evaluation);
            checked where the first set's ``RenderConfig`` is made, before any rendering.
        contactdb_root: ContactDB folder (default: found as :mod:`graff.objects.contactdb`
            finds it); without one the ContactDB set is skipped (and ``train_on="contactdb"``
            is an error).
    """

    preset: str = "cpu"
    train_on: str = "builtin"
    epochs: int | None = None
    precision: str | None = None
    threads: int | None = None
    per_object: int | None = None
    instances: int = 1
    split: str = "sample"
    eval_per_object: int = 20
    eval_instances: int = 10
    workers: int = 2
    seed: int = 0
    views: str = "egocentric"
    contactdb_root: str | Path | None = None

    def __post_init__(self) -> None:
        if self.split not in SEEN_SPLITS:
            raise ValueError(f"unknown split {self.split!r}; allowed: {', '.join(SEEN_SPLITS)}")
        if self.train_on not in TRAIN_SETS:
            raise ValueError(
                f"unknown training set {self.train_on!r}; allowed: {', '.join(TRAIN_SETS)}"
            )
