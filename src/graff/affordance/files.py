"""Atomic writes and checked reads of Stage I's PNG files (JSON: :mod:`graff.io`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from graff.io import atomic_write


def write_png(path: str | Path, array: np.ndarray) -> None:
    """Write an array as a PNG (uint8 grey/RGB or uint16 grey) atomically."""
    image = Image.fromarray(array)
    atomic_write(path, lambda tmp: image.save(tmp, format="PNG"))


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
