"""Shared fixtures: headless rendering and small constructed objects."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from graff.objects.asset import ObjectAsset
from graff.objects.parts import Part, assemble, box, place


def make_block(name: str = "block") -> ObjectAsset:
    """A 6 x 6 x 10 cm block with a small cap; the block's body is the affordance region."""
    parts = [
        Part("body", box([0.06, 0.06, 0.10]), functional=True),
        Part("cap", place(box([0.04, 0.04, 0.02]), [0.0, 0.0, 0.06])),
    ]
    return assemble(name, "block", "seen", parts, contact=lambda v, f: f.astype(float))


@pytest.fixture(scope="session")
def block() -> ObjectAsset:
    return make_block()
