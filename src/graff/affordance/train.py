"""Train the Stage I affordance FPN (``graff affordance train``).

One epoch is a pass over the training split in a seeded random order, with random
horizontal flips; after each epoch the model is scored on the validation split (mean IoU at
threshold 0.5, see :mod:`graff.affordance.evaluate`) and the best model so far is kept.

The precision ``auto`` is resolved when a run starts (:func:`resolve_precision`) and kept on
resume; the run folder's files hold the resolved one. A run folder holds::

    config.json        the TrainConfig (precision resolved) and the dataset it trained on
    last.pt            model, optimiser, epoch, RNG states, history (resume point)
    best.pt            the checkpoint with the best validation IoU
    history.json       per-epoch loss, validation IoU and time
    tb/                TensorBoard logs

Checkpoints are written atomically after every epoch; ``resume=True`` continues from
``last.pt`` with the same random streams, so an interrupted run ends where an uninterrupted
one would. Only ``epochs`` and ``threads`` may change on resume; another thread count can
change the weights' last bits (the order of floating-point sums), not the random streams.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from graff import __version__
from graff.affordance.config import TrainConfig
from graff.affordance.evaluate import score
from graff.affordance.model import (
    build_model,
    dice_loss,
    load_checkpoint,
    predict_probabilities,
    save_checkpoint,
    to_input,
)
from graff.affordance.storage import SplitData, load_manifest, load_split
from graff.io import read_json, write_json

logger = logging.getLogger(__name__)


def train(
    data_dir: str | Path,
    out_dir: str | Path,
    config: TrainConfig,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Train on ``data_dir``'s train split, validate on its val split; returns the summary."""
    from torch.utils.tensorboard import SummaryWriter

    out = Path(out_dir)
    last_path = out / "last.pt"
    if last_path.exists() and not resume:
        raise ValueError(f"{last_path}: a run exists here; pass --resume or choose another --out")
    config = replace(config, precision=_run_precision(config.precision, out, resume))
    torch.set_num_threads(config.threads)
    train_data, val_data = load_split(data_dir, "train"), load_split(data_dir, "val")
    render_config = load_manifest(data_dir)["settings"]["render"]
    size = config.model.image_size
    if train_data.images.shape[1] != size:
        raise ValueError(
            f"{data_dir}: images are {train_data.images.shape[1]} px but the model takes "
            f"{size} px (render with --image-size {size})"
        )

    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    model = build_model(config.model).to(memory_format=torch.channels_last)
    if config.precision == "bf16" and not native_bf16():
        logger.warning("this CPU has no native bfloat16 (AVX512-BF16/AMX): bf16 will be slow")
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(config.seed)
    state: dict[str, Any] = {"epoch": 0, "best_iou": -1.0, "elapsed_s": 0.0, "history": []}
    if resume and last_path.exists():
        state = _restore(last_path, config, model, optimiser, generator)
        logger.info("resuming %s at epoch %d", out, state["epoch"])
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", {
        "train": asdict(config), "data": str(Path(data_dir).resolve()),
        "train_images": len(train_data), "val_images": len(val_data),
        "graff_version": __version__,
    })  # fmt: skip

    writer = SummaryWriter(str(out / "tb"))
    step = state["epoch"] * -(-len(train_data) // config.batch_size)
    for epoch in range(state["epoch"], config.epochs):
        started = time.perf_counter()
        for group in optimiser.param_groups:
            group["lr"] = epoch_lr(config, epoch)
        model.train()
        order = torch.randperm(len(train_data), generator=generator)
        batches = order.split(config.batch_size)
        losses = []
        bar = tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not progress)
        for index in bar:
            x, y = _batch(train_data, index, config.flip, generator)
            losses.append(train_step(model, optimiser, x, y, config))
            writer.add_scalar("train/loss", losses[-1], step)
            step += 1
            bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}")
        val = score(predict_probabilities(model, val_data.images) > config.threshold, val_data)
        state["elapsed_s"] += time.perf_counter() - started
        row = {
            "epoch": epoch + 1,
            "train_loss": float(np.mean(losses)),
            "val_mean_iou": val["mean_iou"],
            "val_pooled_iou": val["pooled_iou"],
            "elapsed_s": round(state["elapsed_s"], 1),
        }
        state["history"].append(row)
        writer.add_scalar("val/mean_iou", val["mean_iou"], epoch + 1)
        writer.add_scalar("train/epoch_loss", row["train_loss"], epoch + 1)
        logger.info("epoch %d: loss %.4f, val IoU %.4f", epoch + 1, row["train_loss"],
                    val["mean_iou"])  # fmt: skip
        state["epoch"] = epoch + 1
        improved = val["mean_iou"] > state["best_iou"]
        if improved:
            state["best_iou"] = val["mean_iou"]
        payload = _payload(config, model, optimiser, generator, state, val, render_config)
        if improved:
            save_checkpoint(out / "best.pt", payload)
        save_checkpoint(last_path, payload)
        write_json(out / "history.json", {"history": state["history"]})
    writer.close()
    summary = {
        "best_val_iou": state["best_iou"],
        "epochs": state["epoch"],
        "train_time_s": round(state["elapsed_s"], 1),
        "precision": config.precision,
        "history": state["history"],
    }
    write_json(out / "summary.json", summary)
    return summary


def train_step(
    model: torch.nn.Module,
    optimiser: torch.optim.Optimizer,
    x: torch.Tensor,
    y: torch.Tensor,
    config: TrainConfig,
) -> float:
    """One optimiser step on a batch (channels-last, under ``config.precision``, which must
    be resolved); the loss."""
    if config.precision == "auto":
        raise ValueError("train_step needs a resolved precision (see resolve_precision)")
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=config.precision == "bf16"):
        logits = model(x.contiguous(memory_format=torch.channels_last))
    loss = _loss(config.loss, logits.float(), y)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


def time_steps(config: TrainConfig, steps: int = 1, warmup: int = 1) -> dict[str, float]:
    """Seconds per image of ``config``'s FPN (random weights, a batch of random images):
    ``train``, a :func:`train_step` at ``config.precision`` (resolved), and ``predict``, a
    forward pass in evaluation; each timed over ``steps`` batches after ``warmup`` more."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    size, batch = config.model.image_size, config.batch_size
    model = build_model(config.model).to(memory_format=torch.channels_last)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    x = torch.randn(batch, 3, size, size)
    y = torch.rand(batch, 1, size, size) > 0.5
    images = np.random.default_rng(config.seed).integers(0, 256, (batch, size, size, 3), np.uint8)
    timed = {
        "train": lambda: train_step(model, optimiser, x, y, config),
        "predict": lambda: predict_probabilities(model, images, batch_size=batch),
    }
    seconds = {}
    for name, run in timed.items():
        for _ in range(warmup):
            run()
        start = time.perf_counter()
        for _ in range(steps):
            run()
        seconds[name] = (time.perf_counter() - start) / steps / batch
    return seconds


def native_bf16() -> bool:
    """Whether oneDNN runs bfloat16 natively on this CPU (AVX512-BF16 or AMX)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_precision(precision: str) -> str:
    """``precision`` with ``"auto"`` resolved: ``"bf16"`` where this CPU runs bfloat16
    natively (:func:`native_bf16`), ``"fp32"`` elsewhere; ``fp32`` and ``bf16`` unchanged."""
    if precision != "auto":
        return precision
    return "bf16" if native_bf16() else "fp32"


def describe_precision(requested: str, resolved: str) -> str:
    """One line saying which precision Stage I trains in, and why when it was ``auto``."""
    if requested != "auto":
        return f"Stage I precision: {resolved}"
    native = "runs bfloat16 natively" if resolved == "bf16" else "has no native bfloat16"
    why = f"this CPU {native} (AVX512-BF16 or AMX)"
    return f"Stage I precision: {resolved} (auto: {why})"


def _run_precision(precision: str, out: Path, resume: bool) -> str:
    """The run's precision: ``auto`` resolved on this machine, or as the resumed run chose it."""
    saved = out / "config.json"
    if precision == "auto" and resume and (out / "last.pt").exists() and saved.is_file():
        chosen = str(read_json(saved)["train"]["precision"])
        logger.info("Stage I precision: %s (auto, as the run being resumed chose)", chosen)
        return chosen
    resolved = resolve_precision(precision)
    if precision == "auto":
        logger.info(describe_precision(precision, resolved))
    return resolved


def epoch_lr(config: TrainConfig, epoch: int) -> float:
    """The learning rate of ``epoch`` (0-based) under ``config.lr_schedule``."""
    if config.lr_schedule == "cosine":
        return config.lr * 0.5 * (1.0 + float(np.cos(np.pi * epoch / config.epochs)))
    return config.lr


def _batch(
    data: SplitData, index: torch.Tensor, flip: bool, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    x = to_input(data.images[index.numpy()])
    y = torch.from_numpy(data.masks[index.numpy()]).unsqueeze(1)
    if flip:
        flipped = torch.rand(len(index), generator=generator) < 0.5
        x[flipped] = x[flipped].flip(-1)
        y[flipped] = y[flipped].flip(-1)
    return x, y


def _loss(kind: str, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    loss = dice_loss(logits, target)
    if kind == "dice+bce":
        loss = loss + torch.nn.functional.binary_cross_entropy_with_logits(logits, target.float())
    return loss


def _payload(
    config: TrainConfig,
    model: torch.nn.Module,
    optimiser: torch.optim.Optimizer,
    generator: torch.Generator,
    state: dict,
    val: dict,
    render_config: dict,
) -> dict:
    """Everything a checkpoint holds: weights, resume state, and how its data was made."""
    return {
        "render_config": render_config,
        "model_config": asdict(config.model),
        "train_config": asdict(config),
        "model": model.state_dict(),
        "optimiser": optimiser.state_dict(),
        "generator": generator.get_state(),
        "torch_rng": torch.get_rng_state(),
        "numpy_rng": np.random.get_state(),
        "epoch": state["epoch"],
        "best_iou": state["best_iou"],
        "elapsed_s": state["elapsed_s"],
        "history": state["history"],
        "val": {"mean_iou": val["mean_iou"], "per_object": val["per_object"]},
        "graff_version": __version__,
    }


def _restore(
    path: Path,
    config: TrainConfig,
    model: torch.nn.Module,
    optimiser: torch.optim.Optimizer,
    generator: torch.Generator,
) -> dict:
    """Load a resume point into the model, optimiser and RNGs; returns the run state."""
    payload = load_checkpoint(path)
    saved = TrainConfig(**payload["train_config"])
    if replace(saved, epochs=config.epochs, threads=config.threads) != config:
        raise ValueError(
            f"{path}: the run was started with another configuration; only --epochs and "
            "--threads may change on --resume"
        )
    if saved.threads != config.threads:
        logger.warning(
            "resuming with %d threads, started with %d: the weights (and IoU) will differ "
            "slightly from an uninterrupted run, whose sums are ordered by its thread count",
            config.threads, saved.threads,
        )  # fmt: skip
    model.load_state_dict(payload["model"])
    optimiser.load_state_dict(payload["optimiser"])
    generator.set_state(payload["generator"])
    torch.set_rng_state(payload["torch_rng"])
    np.random.set_state(payload["numpy_rng"])
    return {k: payload[k] for k in ("epoch", "best_iou", "elapsed_s", "history")}
