"""Atomic writes and checked reads of the JSON and PNG files Stage I keeps on disk."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from PIL import Image


def write_json(path: str | Path, payload: dict) -> None:
    """Write JSON to a temporary file, then rename it into place."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)


def read_json(path: str | Path) -> dict:
    """A JSON file, with a one-line error naming it when it is not valid JSON."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: invalid JSON ({err.msg}, line {err.lineno})") from err


def write_png(path: str | Path, array: np.ndarray) -> None:
    """Write an array as a PNG (uint8 grey/RGB or uint16 grey) atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    Image.fromarray(array).save(tmp, format="PNG")
    os.replace(tmp, path)


def read_image(path: str | Path, mode: str | None) -> np.ndarray:
    """An image file as an array, converted to PIL ``mode`` (``"RGB"``, ``"L"``; None: as
    stored), with a one-line error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image file not found")
    try:
        with Image.open(path) as image:
            return np.asarray(image if mode is None else image.convert(mode))
    except (OSError, SyntaxError) as err:
        raise ValueError(f"{path}: cannot be read as an image ({err})") from err
