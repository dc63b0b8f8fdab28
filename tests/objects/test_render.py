"""Contact-map renderings."""

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from PIL import Image

from graff.objects.builtin import make_builtin
from graff.objects.render import contact_sheet, render_asset


def _red_fraction(path: Path) -> float:
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    red = (pixels[..., 0] > 150) & (pixels[..., 1] < 100) & (pixels[..., 2] < 100)
    return float(red.mean())


def test_render_asset_draws_contact_in_red(tmp_path: Path) -> None:
    mug = make_builtin("mug")
    path = render_asset(mug, tmp_path / "mug.png", title="mug")
    assert path == tmp_path / "mug.png" and path.is_file()
    assert _red_fraction(path) > 0.002, "the handle's contact shows"
    mug.contact = None
    plain = render_asset(mug, tmp_path / "plain.png")
    assert _red_fraction(plain) == 0.0


def test_render_into_axes_and_contact_sheet(tmp_path: Path) -> None:
    assets = [make_builtin("knife"), make_builtin("apple")]
    ax = Figure().add_subplot(projection="3d")
    assert render_asset(assets[0], ax) is ax and ax.collections
    sheet = contact_sheet(assets, tmp_path / "sheet.png", cols=2)
    width, height = Image.open(sheet).size
    assert width > height > 0
