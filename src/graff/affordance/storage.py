"""The Stage I dataset format on disk: manifest, PNG images, masks and depth; loading splits.

On disk (``DIR``)::

    manifest.json      settings, objects, split rule, and one record per sample
    images/ID.png      RGB crop, uint8
    masks/ID.png       visible affordance mask, uint8 0/255
    depth/ID.png       metric depth of the crop, uint16 in units of DEPTH_UNIT_M (0: none)
    meta/ID.json       the sample's record (written last: its presence marks the sample done)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graff.affordance.files import read_image
from graff.io import read_json

FORMAT = "graff-affordance-dataset"
FORMAT_VERSION = 1
DEPTH_UNIT_M = 1e-4
"""Depth PNGs store metres / DEPTH_UNIT_M as uint16 (0.1 mm steps, up to 6.5 m)."""
SPLITS = ("train", "val", "test")
SAMPLE_FILES = (("images", ".png"), ("masks", ".png"), ("depth", ".png"), ("meta", ".json"))
"""The files of one sample (folder, extension); meta is written last."""


def encode_depth(depth: np.ndarray) -> np.ndarray:
    """Metric depth to uint16 steps of :data:`DEPTH_UNIT_M` (0 where out of range)."""
    steps = np.round(np.asarray(depth, dtype=np.float64) / DEPTH_UNIT_M)
    return np.where((steps > 0) & (steps < 2**16), steps, 0).astype(np.uint16)


def decode_depth(encoded: np.ndarray) -> np.ndarray:
    """uint16 depth steps back to metres (float32; 0 means no depth)."""
    return (encoded.astype(np.float64) * DEPTH_UNIT_M).astype(np.float32)


# ------------------------------------------------------------------- loading
@dataclass
class SplitData:
    """The samples of one split, loaded into memory."""

    images: np.ndarray
    """(N, S, S, 3) uint8."""
    masks: np.ndarray
    """(N, S, S) bool."""
    records: list[dict]
    """Manifest records, in the same order."""

    def __len__(self) -> int:
        return len(self.records)


def load_manifest(data_dir: str | Path) -> dict:
    """The manifest of a finished dataset, with one-line errors for anything wrong."""
    folder = Path(data_dir)
    path = folder / "manifest.json"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such dataset folder")
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: missing (not a dataset folder; make one with 'graff affordance render')"
        )
    manifest = read_json(path)
    if manifest.get("format") != FORMAT or not isinstance(manifest.get("samples"), list):
        if manifest.get("format") == FORMAT and manifest.get("complete") is False:
            raise ValueError(
                f"{path}: rendering did not finish; rerun the same render command to resume"
            )
        raise ValueError(f"{path}: not a {FORMAT} manifest (no 'format' or 'samples')")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: format_version {manifest.get('format_version')} is not supported "
            f"(expected {FORMAT_VERSION})"
        )
    return manifest


def load_split(data_dir: str | Path, split: str) -> SplitData:
    """Load the images and masks of one split (``train``, ``val``, ``test`` or ``all``)."""
    if split not in (*SPLITS, "all"):
        raise ValueError(f"unknown split {split!r}; allowed: {', '.join(SPLITS)}, all")
    folder = Path(data_dir)
    manifest = load_manifest(folder)
    records = [r for r in manifest["samples"] if split == "all" or r["split"] == split]
    if not records:
        counts = ", ".join(f"{k} {v}" for k, v in manifest.get("counts", {}).items())
        raise ValueError(f"{folder / 'manifest.json'}: no {split} samples ({counts})")
    size = int(manifest["image_size"])
    images = np.empty((len(records), size, size, 3), dtype=np.uint8)
    masks = np.empty((len(records), size, size), dtype=bool)
    for k, record in enumerate(records):
        image_path, mask_path = folder / record["image"], folder / record["mask"]
        image = read_image(image_path, mode="RGB")
        mask = read_image(mask_path, mode="L")
        if image.shape[:2] != (size, size):
            raise ValueError(
                f"{image_path}: image is {image.shape[1]}x{image.shape[0]}, "
                f"the manifest says {size}x{size}"
            )
        if mask.shape != image.shape[:2]:
            raise ValueError(
                f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]} but its image "
                f"{image_path.name} is {image.shape[1]}x{image.shape[0]}"
            )
        images[k], masks[k] = image, mask > 127
    return SplitData(images, masks, records)


def load_depth(data_dir: str | Path, record: dict) -> np.ndarray:
    """Metric depth (S, S) float32 of one sample."""
    return decode_depth(read_image(Path(data_dir) / record["depth"], mode=None))
