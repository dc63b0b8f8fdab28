"""Shared fixtures: headless rendering and small constructed objects."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import numpy as np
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


@pytest.fixture(scope="session")
def two_blocks() -> list[ObjectAsset]:
    """Two blocks named ``left`` and ``right``: an env with more than one object."""
    return [make_block("left"), make_block("right")]


@pytest.fixture(scope="session")
def make_start_bank():
    """:func:`random_start_bank`, for tests that need a start-state bank."""
    return random_start_bank


def random_start_bank(path: Path, steps: int = 12, yaw: float = 40.0, **options) -> Path:
    """A start-state bank at ``path`` of every third state of one random-action episode in
    ``gym.make("graff/Grasp-v0", **options)``."""
    import gymnasium as gym

    from graff.sim.start_states import StartStateBank, capture_state, task_signature

    env = gym.make("graff/Grasp-v0", **options)
    base = env.unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0, options={"yaw": yaw})
    rows = []
    for step in range(1, steps + 1):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        if step % 3 == 0:
            rows.append((step, capture_state(base.model, base.data), base.data.ctrl.copy()))
    env.close()
    bank = StartStateBank(
        objects=np.array([base.asset.name] * len(rows)),
        yaws=np.full(len(rows), yaw),
        steps=np.array([r[0] for r in rows]),
        states=np.stack([r[1] for r in rows]),
        targets=np.stack([r[2] for r in rows]),
        task=task_signature(base.config),
    )
    return bank.save(path)
