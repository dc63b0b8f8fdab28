"""Small I/O helpers shared by every stage: atomic writes and run metadata."""

from __future__ import annotations

import json
import os
import platform
import tempfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

TRACKED_PACKAGES = (
    "graff",
    "mujoco",
    "gymnasium",
    "gymnasium-robotics",
    "torch",
    "stable-baselines3",
    "segmentation-models-pytorch",
    "numpy",
    "trimesh",
)


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp_path)`` then move the file into place, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def save_png(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically (parent folders made), then close it."""
    path = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    """Write JSON atomically (indented, numpy scalars converted)."""
    text = json.dumps(obj, indent=2, default=_to_builtin)
    return atomic_write(path, lambda tmp: tmp.write_text(text + "\n"))


def command_line() -> str:
    """The command this process runs, as a user would type it (recorded beside results)."""
    import shlex
    import sys

    name = Path(sys.argv[0]).name
    return shlex.join(["graff" if name == "graff" else name, *sys.argv[1:]])


def read_json(path: str | Path, what: str = "file") -> Any:
    """Read JSON with a one-line error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} not found")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: invalid JSON ({err})") from err


def versions() -> dict[str, str]:
    """Versions of Python and the packages that determine results."""
    found = {"python": platform.python_version()}
    for name in TRACKED_PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def _to_builtin(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
