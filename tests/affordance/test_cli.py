"""``graff affordance``: help texts, eval --json and predict, through the argparse wiring."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from PIL import Image

from graff.affordance.dataset import load_manifest
from graff.cli.affordance import register


def parser() -> argparse.ArgumentParser:
    root = argparse.ArgumentParser(prog="graff")
    register(root.add_subparsers(dest="command", required=True))
    return root


def run(*argv: str) -> int:
    args = parser().parse_args(list(argv))
    return args.func(args)


@pytest.mark.parametrize("action", ["render", "train", "eval", "predict", "reproduce"])
def test_every_action_has_help(action, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parser().parse_args(["affordance", action, "--help"])
    assert exit_info.value.code == 0
    assert "usage: graff affordance " + action in capsys.readouterr().out


def test_eval_prints_json_and_writes_a_figure(tiny_run, tiny_data, tmp_path, capsys):
    figure = tmp_path / "figure.png"
    checkpoint = str(tiny_run / "best.pt")
    assert run("affordance", "eval", checkpoint, "--data", str(tiny_data), "--json",
               "--figure", str(figure)) == 0  # fmt: skip
    scores = json.loads(capsys.readouterr().out)
    objects = {r["object"] for r in load_manifest(tiny_data)["samples"] if r["split"] == "test"}
    assert set(scores) == {"mean_iou", "per_object"} and set(scores["per_object"]) == objects
    assert 0.0 <= scores["mean_iou"] <= 1.0
    assert Image.open(figure).size[0] > 100


def test_predict_writes_one_mask_per_image_at_its_size(tiny_run, tmp_path, capsys):
    image = tmp_path / "photo.jpg"
    Image.fromarray(np.full((50, 70, 3), 128, dtype=np.uint8)).save(image)
    assert run("affordance", "predict", str(tiny_run / "best.pt"), str(image),
               "--out", str(tmp_path / "masks")) == 0  # fmt: skip
    mask = Image.open(tmp_path / "masks" / "photo.png")
    assert mask.size == (70, 50) and mask.mode == "L"
    assert str(tmp_path / "masks" / "photo.png") in capsys.readouterr().out


def test_predict_checks_every_image_before_writing_a_mask(tiny_run, tmp_path):
    image = tmp_path / "photo.jpg"
    Image.fromarray(np.full((50, 70, 3), 128, dtype=np.uint8)).save(image)
    with pytest.raises(FileNotFoundError, match=r"gone\.png: image file not found"):
        run("affordance", "predict", str(tiny_run / "best.pt"), str(image),
            str(tmp_path / "gone.png"), "--out", str(tmp_path / "masks"))  # fmt: skip
    assert not (tmp_path / "masks").exists()
