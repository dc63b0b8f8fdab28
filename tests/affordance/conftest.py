"""Tiny Stage I fixtures: a rendered dataset and a trained checkpoint, made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from graff.affordance.config import ModelConfig
from graff.affordance.dataset import RenderConfig, render_dataset
from graff.affordance.train import TrainConfig, train

TINY_RENDER = RenderConfig(image_size=64, render_size=192)
TINY_MODEL = ModelConfig(
    encoder="resnet18", image_size=64, pyramid_channels=16, segmentation_channels=32
)
TINY_TRAIN = TrainConfig(model=TINY_MODEL, loss="dice+bce", lr=1e-3, batch_size=4, epochs=4,
                         threads=1, precision="fp32")  # fmt: skip


def render_tiny(out: Path, objects: list[str], workers: int = 1) -> dict:
    """Four 64-pixel views of each object, split by sample: two train, one val, one test."""
    return render_dataset(
        objects, out, n_per_object=4, seed=3, workers=workers, instances=1, split="sample",
        render=TINY_RENDER, progress=False,
    )  # fmt: skip


@pytest.fixture(scope="session")
def block_folder(block, tmp_path_factory) -> Path:
    return block.save(tmp_path_factory.mktemp("assets") / "block")


@pytest.fixture(scope="session")
def tiny_objects(block_folder) -> list[str]:
    return ["mug", str(block_folder)]


@pytest.fixture(scope="session")
def tiny_data(tiny_objects, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("data") / "tiny"
    render_tiny(out, tiny_objects)
    return out


@pytest.fixture(scope="session")
def tiny_run(tiny_data, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "tiny"
    train(tiny_data, out, TINY_TRAIN, progress=False)
    return out
