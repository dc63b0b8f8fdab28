"""What the rest of graff calls a policy: anything with ``reset()`` and ``act(obs)``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np


class Policy(Protocol):
    """Anything that maps an observation to an action, reset at each episode start."""

    def reset(self) -> None: ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


class FunctionPolicy:
    """A stateless policy from a function ``obs -> action``."""

    def __init__(self, fn: Callable[[dict[str, np.ndarray]], np.ndarray]) -> None:
        self.fn = fn

    def reset(self) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.fn(obs)
