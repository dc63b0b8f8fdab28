"""The policy folder format: file names, and reading and writing a policy without pickle.

A policy folder (what ``graff export`` writes) holds the network as tensors
(``weights.pt``, read with ``torch.load(weights_only=True)``), the observation
normaliser's statistics as arrays (``normalizer.npz``, read with
``np.load(allow_pickle=False)``) and, in ``network.json``, what is needed to rebuild the
network: the observation and action spaces and one of :data:`graff.policy.config.NETWORKS`.
Nothing in it is unpickled when it is read, so a folder from anyone can be loaded.

:mod:`graff.policy.agent` reads these files and :mod:`graff.policy.export` writes them;
this module imports neither.
"""

from __future__ import annotations

import pickle
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy, MultiInputActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd

from graff.io import atomic_write, read_json, write_json
from graff.policy.config import NETWORKS
from graff.policy.network import HIDDEN, policy_kwargs

FORMAT = 1
"""Version of the folder format, ``network.json``'s ``format``."""

POLICY_JSON = "policy.json"
"""Where a policy came from (run, checkpoint, steps, seed, command); marks a policy folder."""
NETWORK_JSON = "network.json"
"""How to rebuild the network: spaces, network name and width, normaliser settings."""
WEIGHTS = "weights.pt"
"""The policy network's ``state_dict`` (tensors only)."""
NORMALIZER = "normalizer.npz"
"""Observation-normaliser statistics: ``KEY.mean``, ``KEY.var``, ``KEY.count`` per stream."""
SHIPPED_OBJECTS = "objects"
"""Folder of an exported policy that holds the objects it was trained on."""
STAGE1_JSON = "stage1.json"
"""The Stage I model a policy's predicted points come from: checkpoint path, the command
that rebuilds it, its test IoU (written by ``graff export --stage1``)."""

LEGACY_FILES = ("model.zip", "normalizer.pkl")
"""The pickled files of the old format (and of training run directories)."""

CLIP_OBS = 10.0
"""VecNormalize's default clipping of normalised observations, used in training."""
EPSILON = 1e-8
"""VecNormalize's default epsilon under the square root of the variance."""

_DTYPE_KINDS = "fiub"  # numeric and boolean spaces only


class UnsafePolicyError(ValueError):
    """A policy folder holds pickled files (which can run code) where tensors are expected."""


def convert_command(folder: str | Path) -> str:
    """The command that converts a trusted legacy policy folder."""
    return f"graff export --convert-legacy {folder}"


def legacy_error(folder: str | Path) -> UnsafePolicyError:
    """The refusal of a folder in the old pickled format."""
    return UnsafePolicyError(
        f"{folder}: a policy in the old pickled format (model.zip, normalizer.pkl: "
        "loading them can run code), not loaded; if you trust its source, convert it with "
        f"`{convert_command(folder)}`"
    )


def absent_stage1(options: Mapping[str, Any]) -> str | None:
    """The Stage I checkpoint env ``options`` read predicted points from, if it is absent
    (None when they need none or it is there)."""
    checkpoint = options.get("affordance_checkpoint")
    if options.get("affordance_source") != "predicted" or not checkpoint:
        return None
    return None if Path(checkpoint).is_file() else str(checkpoint)


def missing_stage1_error(policy: str | Path, checkpoint: str) -> FileNotFoundError:
    """The refusal to evaluate ``policy`` with predicted points when its Stage I
    ``checkpoint`` is absent: it names the rebuild command the folder records, if any."""
    record_path = Path(policy) / STAGE1_JSON
    record = read_json(record_path, "Stage I record") if record_path.is_file() else {}
    command = record.get("command") if isinstance(record, dict) else None
    rebuild = f"rebuild it with `{command}`, " if command else ""
    return FileNotFoundError(
        f"{checkpoint}: Stage I checkpoint of {policy} not found; {rebuild}give "
        "--affordance-checkpoint PATH, or evaluate with --affordance-source ground_truth"
    )


def require_stage1(policy: str | Path, options: Mapping[str, Any]) -> None:
    """Refuse, in one line naming the rebuild command, to run ``policy`` with predicted
    points (env ``options``) whose Stage I checkpoint is absent."""
    checkpoint = absent_stage1(options)
    if checkpoint is not None:
        raise missing_stage1_error(policy, checkpoint)


def is_policy_folder(folder: Path) -> bool:
    """Whether ``folder`` is a policy folder in this format (it has ``network.json``)."""
    return (folder / NETWORK_JSON).is_file()


# ---------------------------------------------------------------------- spaces
def _bound_to_json(values: np.ndarray) -> Any:
    """A Box bound as JSON: one number when all are equal, else nested lists; +-inf as text."""

    def number(x: float) -> float | str:
        if np.isnan(x):
            raise ValueError("a space bound is NaN")
        return str(x) if np.isinf(x) else x

    flat = values.astype(np.float64).ravel()
    if flat.size and np.all(flat == flat[0]):
        return number(float(flat[0]))
    return np.vectorize(number, otypes=[object])(values.astype(np.float64)).tolist()


def _bound_from_json(value: Any, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    def number(x: Any) -> float:
        if isinstance(x, str) and x in ("inf", "-inf"):
            return float(x)
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            return float(x)
        raise ValueError(f"bad space bound {x!r}")

    if isinstance(value, list):
        array = np.vectorize(number, otypes=[np.float64])(np.array(value, dtype=object))
        if array.shape != shape:
            raise ValueError(f"space bounds of shape {array.shape}, expected {shape}")
    else:
        array = np.full(shape, number(value))
    return array.astype(dtype)


def box_to_json(space: spaces.Space) -> dict[str, Any]:
    """A Box as JSON: shape, dtype, low, high."""
    if not isinstance(space, spaces.Box):
        raise ValueError(f"only Box spaces can be written, got {space}")
    return {
        "shape": list(space.shape),
        "dtype": str(space.dtype),
        "low": _bound_to_json(space.low),
        "high": _bound_to_json(space.high),
    }


def box_from_json(value: Mapping[str, Any]) -> spaces.Box:
    """The Box :func:`box_to_json` describes (numeric dtypes only)."""
    shape = tuple(int(n) for n in value["shape"])
    dtype = np.dtype(str(value["dtype"]))
    if dtype.kind not in _DTYPE_KINDS:
        raise ValueError(f"unsupported space dtype {dtype}")
    low = _bound_from_json(value["low"], shape, dtype)
    high = _bound_from_json(value["high"], shape, dtype)
    return spaces.Box(low=low, high=high, shape=shape, dtype=cast(Any, dtype.type))


# --------------------------------------------------------------------- network
def describe_network(policy: ActorCriticPolicy, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``network.json``'s network part for an SB3 policy built with ``policy_kwargs``
    ``kwargs`` (as PPO records them).

    Raises ``ValueError`` unless the policy is one of :data:`NETWORKS`, the only networks a
    folder can be rebuilt into."""
    if type(policy) is not MultiInputActorCriticPolicy:
        raise ValueError(f"a {type(policy).__name__} is not one of graff's policies")
    if policy.squash_output:
        raise ValueError("policies with squashed outputs are not graff's")
    given = dict(kwargs)
    log_std_init = float(given.pop("log_std_init", 0.0))
    given.pop("use_sde", None)  # PPO passes use_sde to the policy too
    arch = given.get("net_arch")
    width = int(arch["pi"][0]) if isinstance(arch, dict) and arch.get("pi") else HIDDEN
    network = next((n for n in NETWORKS if given == policy_kwargs(n, width)), None)
    if network is None:
        raise ValueError(f"policy network {given} is not one of graff's networks")
    observation_space = cast(spaces.Dict, policy.observation_space)
    return {
        "format": FORMAT,
        "policy": "MultiInputActorCriticPolicy",
        "network": network,
        "net_width": width,
        "log_std_init": log_std_init,
        "use_sde": bool(policy.use_sde),
        "observation_space": {
            key: box_to_json(space) for key, space in observation_space.spaces.items()
        },
        "action_space": box_to_json(policy.action_space),
    }


def build_policy(description: Mapping[str, Any], device: str = "cpu") -> ActorCriticPolicy:
    """A fresh (untrained) policy network as ``network.json`` describes it."""
    if description.get("format") != FORMAT:
        raise ValueError(f"unknown policy format {description.get('format')!r}, expected {FORMAT}")
    if description.get("policy") != "MultiInputActorCriticPolicy":
        raise ValueError(f"unknown policy class {description.get('policy')!r}")
    network = description.get("network")
    if network not in NETWORKS:
        raise ValueError(f"unknown network {network!r}; allowed: {', '.join(NETWORKS)}")
    observation_space = spaces.Dict(
        {str(k): box_from_json(v) for k, v in dict(description["observation_space"]).items()}
    )
    action_space = box_from_json(description["action_space"])
    kwargs = {
        **policy_kwargs(network, int(description["net_width"])),
        "log_std_init": float(description["log_std_init"]),
        "use_sde": bool(description.get("use_sde", False)),
    }
    policy = MultiInputActorCriticPolicy(observation_space, action_space, lambda _: 0.0, **kwargs)
    return policy.to(device)


# ------------------------------------------------------------------ read/write
def write_policy_files(
    folder: Path,
    description: dict[str, Any],
    policy: ActorCriticPolicy,
    obs_rms: Mapping[str, RunningMeanStd] | None,
) -> None:
    """Write ``weights.pt``, ``normalizer.npz`` (when there are statistics) and
    ``network.json`` into ``folder``, each atomically; ``network.json`` last, as it marks
    the folder as complete."""
    folder.mkdir(parents=True, exist_ok=True)
    state = OrderedDict((k, v.detach().cpu().clone()) for k, v in policy.state_dict().items())
    atomic_write(folder / WEIGHTS, lambda tmp: torch.save(state, tmp))
    normalizer = None
    if obs_rms is not None:
        arrays: dict[str, np.ndarray] = {}
        for key, rms in obs_rms.items():
            arrays[f"{key}.mean"] = np.asarray(rms.mean, dtype=np.float64)
            arrays[f"{key}.var"] = np.asarray(rms.var, dtype=np.float64)
            arrays[f"{key}.count"] = np.asarray(rms.count, dtype=np.float64)

        def save(tmp: Path) -> None:
            with tmp.open("wb") as f:
                np.savez(f, allow_pickle=False, **arrays)

        atomic_write(folder / NORMALIZER, save)
        normalizer = {"keys": list(obs_rms), "clip_obs": CLIP_OBS, "epsilon": EPSILON}
    write_json(folder / NETWORK_JSON, {**description, "normalizer": normalizer})


def read_description(folder: Path) -> dict[str, Any]:
    """``network.json`` of a policy folder."""
    description = read_json(folder / NETWORK_JSON, "policy network description")
    if not isinstance(description, dict):
        raise ValueError(f"{folder / NETWORK_JSON}: not a policy network description")
    return description


def read_weights(path: Path, device: str = "cpu") -> dict[str, torch.Tensor]:
    """A ``state_dict`` saved by :func:`write_policy_files`, loaded as tensors only: a file
    that would need unpickling of anything else is refused, not run."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: policy weights not found")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UnsafePolicyError(
            f"{path}: not a file of tensors, not loaded (only tensors are read from a "
            f"policy folder): {first}"
        ) from None
    if not (
        isinstance(state, Mapping)
        and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items())
    ):
        raise UnsafePolicyError(f"{path}: not a state_dict of tensors, not loaded")
    return dict(state)


def read_normalizer(path: Path, keys: list[str]) -> dict[str, RunningMeanStd]:
    """The observation statistics of ``keys`` from ``normalizer.npz`` (arrays only)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: observation-normaliser statistics not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {
                key: tuple(data[f"{key}.{part}"] for part in ("mean", "var", "count"))
                for key in keys
            }
    except KeyError as err:
        raise ValueError(f"{path}: no statistics {err.args[0]!r}") from None
    except (ValueError, OSError) as err:
        raise UnsafePolicyError(f"{path}: not plain arrays, not loaded ({err})") from None
    stats = {}
    for key, (mean, var, count) in arrays.items():
        if mean.shape != var.shape or count.shape != ():
            raise ValueError(f"{path}: statistics of {key!r} have mismatched shapes")
        rms = RunningMeanStd(shape=mean.shape)
        rms.mean, rms.var = mean.astype(np.float64), var.astype(np.float64)
        rms.count = float(count)
        stats[key] = rms
    return stats
