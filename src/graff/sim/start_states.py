"""Banks of start states: full physics states taken from recorded episodes (the scripted
expert's, in :mod:`graff.baselines.start_states`) that training episodes may start from.

A bank is an ``.npz`` file (no pickle) with one row per state: the object, the episode's
start yaw, the step it was taken at, MuJoCo's full integration state
(``mjSTATE_INTEGRATION``: time, qpos, qvel, warm start, controls, applied forces) and the
actuators' position targets; plus the task options it was recorded under, which must match
the env that restores it. Restoring is exact: the same state steps to the same next state.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from graff.io import atomic_write
from graff.sim.config import ConfigError, EnvConfig

STATE_KIND = mujoco.mjtState.mjSTATE_INTEGRATION
TASK_OPTIONS = ("physics", "action_mode", "action_delta", "timestep", "frame_skip", "mass", "scale")
"""The env options a bank's states depend on: a bank restores only under the same ones."""


class StartStateError(ConfigError):
    """A start-state bank does not fit the env or the request."""


def task_signature(config: EnvConfig) -> dict[str, Any]:
    """The options of ``config`` that a recorded state depends on (:data:`TASK_OPTIONS`)."""
    return {name: getattr(config, name) for name in TASK_OPTIONS}


@dataclass(frozen=True)
class StartStateBank:
    """Recorded physics states, one row each."""

    objects: np.ndarray
    """(n,) object names."""
    yaws: np.ndarray
    """(n,) start yaw (degrees) of the episode each state comes from."""
    steps: np.ndarray
    """(n,) env step of the episode each state was taken at."""
    states: np.ndarray
    """(n, size) ``mj_getState(..., mjSTATE_INTEGRATION)`` vectors."""
    targets: np.ndarray
    """(n, nu) actuator position targets."""
    task: dict[str, Any]
    """:func:`task_signature` of the env the states were recorded in."""

    def __post_init__(self) -> None:
        n = len(self.objects)
        sizes = {len(self.yaws), len(self.steps), len(self.states), len(self.targets)}
        if sizes != {n}:
            raise StartStateError(f"start-state bank rows disagree: {n} objects, sizes {sizes}")

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def object_names(self) -> list[str]:
        return sorted(set(self.objects.tolist()))

    @property
    def digest(self) -> str:
        """A content hash: the same states under the same task give the same digest."""
        h = hashlib.sha256(json.dumps(self.task, sort_keys=True).encode())
        for array in (self.objects.astype("U"), self.yaws, self.steps, self.states, self.targets):
            h.update(np.ascontiguousarray(array).tobytes())
        return h.hexdigest()[:16]

    def rows_of(self, name: str) -> np.ndarray:
        """Indices of the states of object ``name``."""
        return np.flatnonzero(self.objects == name)

    def check_fits(self, config: EnvConfig, object_names: Sequence[str], state_size: int) -> None:
        """Raise :class:`StartStateError` unless every object has states recorded under the
        same task options and state layout."""
        missing = sorted(set(object_names) - set(self.object_names))
        if missing:
            raise StartStateError(
                f"start-state bank has no states of {', '.join(missing)} "
                f"(it holds {', '.join(self.object_names) or 'nothing'})"
            )
        mine = task_signature(config)
        if _plain(mine) != _plain(self.task):
            differ = sorted(
                k for k in TASK_OPTIONS if _plain(mine.get(k)) != _plain(self.task.get(k))
            )
            raise StartStateError(
                "start-state bank was recorded under other task options: "
                + ", ".join(f"{k}={self.task.get(k)!r} (env: {mine.get(k)!r})" for k in differ)
            )
        if self.states.shape[1] != state_size:
            raise StartStateError(
                f"start-state bank states have {self.states.shape[1]} values, the env's "
                f"{state_size}: recorded with another model"
            )

    def save(self, path: str | Path) -> Path:
        """Write the bank as ``.npz`` (atomically)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)

        def write(tmp: Path) -> None:
            with tmp.open("wb") as f:
                np.savez_compressed(
                    f,
                    objects=self.objects.astype("U"),
                    yaws=self.yaws,
                    steps=self.steps,
                    states=self.states,
                    targets=self.targets,
                    task=np.array(json.dumps(_plain(self.task))),
                )

        atomic_write(path, write)
        return path

    @classmethod
    def load(cls, path: str | Path) -> StartStateBank:
        """Read a bank written by :meth:`save` (no pickle)."""
        path = Path(path)
        if not path.is_file():
            raise StartStateError(f"{path}: no such start-state bank")
        try:
            with np.load(path, allow_pickle=False) as f:
                return cls(
                    objects=f["objects"],
                    yaws=f["yaws"],
                    steps=f["steps"],
                    states=f["states"],
                    targets=f["targets"],
                    task=json.loads(str(f["task"])),
                )
        except (KeyError, ValueError, OSError) as err:
            raise StartStateError(f"{path}: not a start-state bank ({err})") from err

    @classmethod
    def concatenate(cls, banks: Sequence[StartStateBank]) -> StartStateBank:
        """One bank of several recorded under the same task options."""
        if not banks:
            raise StartStateError("no start-state banks to join")
        if any(_plain(b.task) != _plain(banks[0].task) for b in banks):
            raise StartStateError("start-state banks recorded under other task options")
        return cls(
            objects=np.concatenate([b.objects.astype("U") for b in banks]),
            yaws=np.concatenate([b.yaws for b in banks]),
            steps=np.concatenate([b.steps for b in banks]),
            states=np.concatenate([b.states for b in banks]),
            targets=np.concatenate([b.targets for b in banks]),
            task=banks[0].task,
        )


def capture_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The full integration state of ``data``."""
    state = np.empty(mujoco.mj_stateSize(model, STATE_KIND))
    mujoco.mj_getState(model, data, state, STATE_KIND)
    return state


def restore_state(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray) -> None:
    """Set ``data`` to a :func:`capture_state` vector and recompute derived quantities."""
    mujoco.mj_setState(model, data, state, STATE_KIND)
    mujoco.mj_forward(model, data)


def _plain(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples as lists), for comparisons."""
    return json.loads(json.dumps(value))
