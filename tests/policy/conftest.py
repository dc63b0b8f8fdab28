"""Shared by the policy tests: a guard that no policy-folder load unpickles anything."""

from __future__ import annotations

import pickle
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any

import cloudpickle
import pytest
import stable_baselines3.common.save_util as save_util
from stable_baselines3 import PPO


@pytest.fixture
def no_unpickling() -> Callable[[], AbstractContextManager[None]]:
    """A context in which every way of unpickling (other than torch's tensors-only loader)
    fails loudly."""

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("unpickled while loading a policy folder")

    @contextmanager
    def forbid() -> Iterator[None]:
        with pytest.MonkeyPatch.context() as patch:
            for module in (pickle, cloudpickle):
                patch.setattr(module, "load", refuse)
                patch.setattr(module, "loads", refuse)
            patch.setattr(pickle, "Unpickler", refuse)
            patch.setattr(PPO, "load", refuse)
            patch.setattr(save_util, "load_from_zip_file", refuse)
            yield

    return forbid
