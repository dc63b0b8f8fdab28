"""Stage I model: loss and metric on hand-made cases, training, resuming, checkpoints."""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

from graff.affordance.config import PRESETS
from graff.affordance.dataset import SplitData
from graff.affordance.evaluate import score, stride_ceiling
from graff.affordance.model import (
    build_model,
    dice_loss,
    iou,
    load_checkpoint,
    load_model,
    save_checkpoint,
)
from graff.affordance.train import train

from .conftest import TINY_MODEL, TINY_TRAIN


def square(size=8, r0=0, r1=4, c0=0, c1=4):
    mask = np.zeros((size, size), dtype=bool)
    mask[r0:r1, c0:c1] = True
    return mask


def test_iou_of_hand_made_masks():
    a, b = square(c0=0, c1=4), square(c0=2, c1=6)  # 16 px each, overlap 8
    assert iou(a, a) == 1.0
    assert iou(a, b) == pytest.approx(8 / 24)
    assert iou(a, square(r0=4, r1=8)) == 0.0
    assert np.isnan(iou(np.zeros_like(a), np.zeros_like(a)))


def test_dice_loss_of_hand_made_masks():
    target = torch.from_numpy(square())[None, None].float()
    confident = (target * 2 - 1) * 50  # logits: +50 inside, -50 outside
    assert dice_loss(confident, target).item() == pytest.approx(0.0, abs=1e-6)
    assert dice_loss(-confident, target).item() == pytest.approx(1.0 - 1 / 65, abs=1e-4)
    # Half the pixels at probability 0.5: 2 * 8 / (32 + 16) with eps = 1.
    half = torch.zeros_like(target)
    assert dice_loss(half, target).item() == pytest.approx(1 - 17 / 49, abs=1e-5)
    # An empty target costs the predicted area.
    empty = torch.zeros_like(target)
    assert dice_loss(confident, empty).item() == pytest.approx(1 - 1 / 17, abs=1e-4)


def test_score_averages_images_then_objects_and_skips_empty_pairs():
    masks = np.stack([square(), square(), np.zeros((8, 8), bool), square()])
    preds = np.stack([square(), square(c0=2, c1=6), np.zeros((8, 8), bool), np.zeros((8, 8), bool)])
    records = [{"object": o, "object_split": s} for o, s in
               (("a", "seen"), ("a", "seen"), ("a", "seen"), ("b", "novel"))]  # fmt: skip
    result = score(preds, SplitData(np.zeros((4, 8, 8, 3), np.uint8), masks, records))
    assert result["per_object"] == {"a": pytest.approx((1 + 1 / 3) / 2), "b": 0.0}
    assert result["mean_iou"] == pytest.approx((2 / 3 + 0) / 2)
    assert result["by_object_split"] == {"novel": 0.0, "seen": pytest.approx(2 / 3)}
    assert result["per_object_pooled"]["a"] == pytest.approx(24 / 40)


def test_stride_ceiling_keeps_blocks_and_loses_thin_strips():
    block = square(size=16, r0=4, r1=12, c0=4, c1=12)  # aligned with the 4-px cells
    strip = square(size=16, r0=0, r1=16, c0=5, c1=6)  # 1 px wide: under half of every cell
    ceiling = stride_ceiling(np.stack([block, strip]), stride=4)
    assert iou(ceiling[0], block) > 0.7  # the bilinear edge rounds the corners only
    assert not ceiling[1].any()
    assert (stride_ceiling(block[None], stride=1)[0] == block).all()
    with pytest.raises(ValueError, match="must divide"):
        stride_ceiling(block[None], stride=3)


def test_presets_are_the_paper_and_a_cpu_configuration():
    paper, cpu = PRESETS["paper"], PRESETS["cpu"]
    assert (paper.model.encoder, paper.loss, paper.lr, paper.batch_size, paper.epochs) == (
        "resnet50", "dice", 1e-4, 8, 20,
    )  # fmt: skip
    assert paper.model.encoder_weights is None  # ImageNet weights only on request
    assert cpu.model.encoder_weights is None and cpu.model.image_size == 256


def test_training_lowers_the_loss_and_keeps_the_best_checkpoint(tiny_run):
    history = json.loads((tiny_run / "history.json").read_text())["history"]
    assert len(history) == TINY_TRAIN.epochs
    assert history[-1]["train_loss"] < history[0]["train_loss"]
    best = load_checkpoint(tiny_run / "best.pt")
    assert best["best_iou"] == max(row["val_mean_iou"] for row in history)
    assert json.loads((tiny_run / "config.json").read_text())["train"] == json.loads(
        json.dumps(asdict(TINY_TRAIN))
    )
    assert list((tiny_run / "tb").iterdir())  # TensorBoard event file
    model, config = load_model(tiny_run / "best.pt")
    assert config == TINY_MODEL and not model.training


def test_bf16_training_follows_the_fp32_run_closely(tiny_data, tiny_run, tmp_path):
    bf16 = replace(TINY_TRAIN, precision="bf16")
    train(tiny_data, tmp_path / "bf16", bf16, progress=False)
    ours = json.loads((tmp_path / "bf16" / "history.json").read_text())["history"]
    theirs = json.loads((tiny_run / "history.json").read_text())["history"]
    first, reference = ours[0]["train_loss"], theirs[0]["train_loss"]
    assert first == pytest.approx(reference, rel=0.05)  # same weights, data and order
    assert first != reference  # the forward pass really ran in bfloat16
    assert ours[-1]["train_loss"] < first
    with pytest.raises(ValueError, match="unknown precision 'fp16'"):
        replace(TINY_TRAIN, precision="fp16")


def test_same_seed_and_threads_train_bit_identical_weights(tiny_data, tiny_run, tmp_path):
    train(tiny_data, tmp_path / "again", TINY_TRAIN, progress=False)
    again = load_checkpoint(tmp_path / "again" / "last.pt")["model"]
    first = load_checkpoint(tiny_run / "last.pt")["model"]
    assert again.keys() == first.keys()
    assert all(torch.equal(again[key], value) for key, value in first.items())


def test_resumed_training_matches_an_uninterrupted_run(tiny_data, tiny_run, tmp_path):
    short = replace(TINY_TRAIN, epochs=2)
    train(tiny_data, tmp_path / "run", short, progress=False)
    with pytest.raises(ValueError, match="pass --resume"):
        train(tiny_data, tmp_path / "run", short, progress=False)
    train(tiny_data, tmp_path / "run", TINY_TRAIN, resume=True, progress=False)
    resumed = load_checkpoint(tmp_path / "run" / "last.pt")
    straight = load_checkpoint(tiny_run / "last.pt")
    assert resumed["epoch"] == straight["epoch"] == TINY_TRAIN.epochs
    for key, value in straight["model"].items():
        assert torch.equal(resumed["model"][key], value), key


def test_resume_with_another_configuration_is_refused(tiny_data, tiny_run, tmp_path, caplog):
    other = replace(TINY_TRAIN, lr=0.5)
    with pytest.raises(ValueError, match="another configuration"):
        train(tiny_data, tiny_run, other, resume=True, progress=False)
    # More epochs and another thread count (a speed setting) may change on resume; the
    # thread count changes the order of sums, so that is said.
    shutil.copytree(tiny_run, tmp_path / "run")
    longer = replace(TINY_TRAIN, epochs=TINY_TRAIN.epochs + 1, threads=2)
    with caplog.at_level("WARNING", logger="graff.affordance.train"):
        train(tiny_data, tmp_path / "run", longer, resume=True, progress=False)
    assert load_checkpoint(tmp_path / "run" / "last.pt")["epoch"] == longer.epochs
    assert "resuming with 2 threads, started with 1" in caplog.text


def test_checkpoint_of_another_architecture_is_a_clear_error(tmp_path):
    other = replace(TINY_MODEL, pyramid_channels=32)
    path = tmp_path / "other.pt"
    save_checkpoint(path, {"model_config": asdict(TINY_MODEL),
                           "model": build_model(other).state_dict()})  # fmt: skip
    with pytest.raises(ValueError, match=r"other.pt: weights do not fit the resnet18 FPN"):
        load_model(path)


def test_foreign_or_corrupt_checkpoints_are_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing\.pt: checkpoint not found"):
        load_model(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"junk\.pt: cannot be read as a checkpoint"):
        load_model(tmp_path / "junk.pt")
    torch.save({"state_dict": {}}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match=r"foreign\.pt: not a graff affordance checkpoint"):
        load_model(tmp_path / "foreign.pt")
