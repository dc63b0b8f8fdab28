"""Export a trained policy as a small self-contained folder (for ``policies/`` in the repo).

The folder holds no pickle: :class:`graff.policy.agent.TrainedPolicy` (and so ``graff
evaluate``) rebuilds the network from JSON and loads tensors and arrays only, so a folder
from anyone is safe to load (format: :mod:`graff.policy.folder`)::

    network.json      how to rebuild the network: format version, observation and action
                      spaces, network (graff or mlp), width, initial log std, and the
                      normaliser's streams, clip and epsilon
    weights.pt        the policy network's state_dict (torch.save of tensors; read with
                      torch.load(weights_only=True))
    normalizer.npz    observation-normaliser statistics: KEY.mean, KEY.var, KEY.count per
                      normalised stream (read with np.load(allow_pickle=False))
    config.json       the training config, env options, seed and command
    training.json     env steps and wall-clock seconds of training (when the run has it)
    policy.json       where it came from: run, checkpoint, steps, seconds, seed, command
    evaluation.json   the evaluation it was shipped with (``--evaluation``), if given
    stage1.json       for a policy that observes predicted points: its Stage I checkpoint's
                      path, the command that rebuilds it and its IoU (``--stage1``)
    objects/NAME      the built-in objects it was trained on

Folders of the old format (``model.zip`` and ``normalizer.pkl``, both pickles) are refused
by the loader; :func:`convert_legacy_policy` (``graff export --convert-legacy FOLDER``)
rewrites a trusted one in place.
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd

from graff.io import read_json, write_json
from graff.policy.agent import (
    TrainedPolicy,
    is_training_run,
    load_pickled_policy,
    normalize_observation,
)
from graff.policy.folder import (
    LEGACY_FILES,
    NETWORK_JSON,
    NORMALIZER,
    POLICY_JSON,
    SHIPPED_OBJECTS,
    STAGE1_JSON,
    WEIGHTS,
    describe_network,
    is_policy_folder,
    write_policy_files,
)

CHECK_OBSERVATIONS = 16
"""Sampled observations on which a written folder must act exactly as its source."""


def export_policy(
    run: str | Path,
    out: str | Path,
    checkpoint: str | Path | None = None,
    evaluation: str | Path | None = None,
    stage1: str | Path | None = None,
) -> Path:
    """Write a run's final policy (or ``checkpoint``, a ``checkpoints/step_N.zip``) to the
    policy folder ``out``, checked to act exactly as the run's. Any ``model.zip`` or
    ``normalizer.pkl`` of an older export in ``out`` is removed. ``stage1``: the results
    file of the ``graff affordance reproduce`` that made the run's Stage I checkpoint
    (recorded as ``stage1.json``, so evaluation can say how to rebuild it)."""
    run, out = Path(run), Path(out)
    if out.resolve() == run.resolve():
        raise ValueError(f"{out}: export to a folder other than the run's")
    config = read_json(run / "config.json", "run config (is this a graff run directory?)")
    record = None if stage1 is None else stage1_record(config.get("env_options", {}), stage1)
    source = run if checkpoint is None else Path(checkpoint)
    policy = TrainedPolicy(source)  # a run's files, as evaluation resolves them
    if is_policy_folder(source):
        model_path = read_json(source / POLICY_JSON, "policy record").get("checkpoint")
    else:
        model_path = str(source / "model.zip" if checkpoint is None else source)
    _write_checked(out, policy.network_description(), policy.policy, policy.obs_rms)
    for name in LEGACY_FILES:
        (out / name).unlink(missing_ok=True)
    write_json(out / "config.json", config)
    training: dict[str, Any] = {}
    if (run / "training.json").is_file():
        shutil.copyfile(run / "training.json", out / "training.json")
        training = read_json(run / "training.json")
    if evaluation is not None:
        write_json(out / "evaluation.json", read_json(evaluation, "evaluation results"))
    if record is not None:
        write_json(out / STAGE1_JSON, record)
    _ship_objects(config.get("env_options", {}), out / SHIPPED_OBJECTS)
    write_json(
        out / POLICY_JSON,
        {
            "run": str(run),
            "checkpoint": model_path,
            "steps": policy.steps,
            "training_seconds": training.get("seconds"),
            "seed": config.get("seed"),
            "command": config.get("command"),
            "env_options": config.get("env_options"),
        },
    )
    return out


def stage1_record(env_options: dict[str, Any], results: str | Path) -> dict[str, Any]:
    """``stage1.json`` for a policy trained with ``env_options``, from the results file of
    the ``graff affordance reproduce`` run that wrote its Stage I checkpoint."""
    checkpoint = env_options.get("affordance_checkpoint")
    if env_options.get("affordance_source") != "predicted" or not checkpoint:
        raise ValueError("--stage1 is for a policy trained on predicted points; this one is not")
    found = read_json(results, "Stage I results")
    made = found.get("checkpoint") if isinstance(found, dict) else None
    if made is None or Path(made) != Path(checkpoint):
        raise ValueError(
            f"{results}: made Stage I checkpoint {made}, but the policy was trained with "
            f"{checkpoint}"
        )
    return {
        "checkpoint": str(checkpoint),
        "command": found.get("command"),
        "test_mean_iou": found.get("test", {}).get("mean_iou"),
        "results": str(results),
    }


def convert_legacy_policy(folder: str | Path) -> Path:
    """Rewrite a policy folder of the old format (``model.zip``, ``normalizer.pkl``) in the
    safe format, in place, and remove the two pickled files.

    This UNPICKLES the folder's ``model.zip`` and ``normalizer.pkl``, which runs any code
    they carry: use it only on folders whose source you trust. The written files are
    checked to give exactly the old policy's deterministic actions before the old ones are
    removed; everything else in the folder (``policy.json``'s notes, ``objects/``, a
    ``resume/`` checkpoint) stays as it is."""
    folder = Path(folder)
    model_path, stats_path = (folder / name for name in LEGACY_FILES)
    if is_training_run(folder):
        raise ValueError(f"{folder}: a training run; export it with graff export RUN --out DIR")
    if not model_path.is_file():
        done = " (already converted)" if is_policy_folder(folder) else ""
        raise FileNotFoundError(f"{model_path}: no legacy policy to convert{done}")
    policy, obs_rms, kwargs, steps = load_pickled_policy(model_path, stats_path)
    try:
        _write_checked(folder, describe_network(policy, kwargs), policy, obs_rms)
    except ValueError:
        for name in (NETWORK_JSON, WEIGHTS, NORMALIZER):
            (folder / name).unlink(missing_ok=True)
        raise
    record = read_json(folder / POLICY_JSON) if (folder / POLICY_JSON).is_file() else {}
    if "steps" not in record:
        write_json(folder / POLICY_JSON, {**record, "steps": steps})
    for path in (model_path, stats_path):
        path.unlink(missing_ok=True)
    return folder


def _write_checked(
    out: Path,
    description: dict[str, Any],
    policy: ActorCriticPolicy,
    obs_rms: dict[str, RunningMeanStd] | None,
) -> None:
    """Write the policy files to ``out`` and check that the folder loads to the same
    weights and statistics and acts exactly as ``policy`` on sampled observations."""
    write_policy_files(out, description, policy, obs_rms)
    loaded = TrainedPolicy(out)
    mine, theirs = policy.state_dict(), loaded.policy.state_dict()
    same = mine.keys() == theirs.keys() and all(torch.equal(mine[k].cpu(), theirs[k]) for k in mine)
    if obs_rms is not None:
        assert loaded.obs_rms is not None
        same = same and all(
            np.array_equal(rms.mean, loaded.obs_rms[k].mean)
            and np.array_equal(rms.var, loaded.obs_rms[k].var)
            and rms.count == loaded.obs_rms[k].count
            for k, rms in obs_rms.items()
        )
    space = copy.deepcopy(loaded.observation_space)
    space.seed(0)
    for _ in range(CHECK_OBSERVATIONS):
        obs = {k: np.asarray(v) for k, v in space.sample().items()}
        expected, _ = policy.predict(normalize_observation(obs, obs_rms), deterministic=True)
        same = same and np.array_equal(expected, loaded.act(obs))
    if not same:
        raise ValueError(f"{out}: the written policy does not act as its source; not exported")


def _ship_objects(env_options: dict[str, Any], folder: Path) -> None:
    """Save the built-in objects the policy was trained on beside it (``objects/NAME``), so
    it meets the same objects when the library's generators change."""
    from graff.objects.registry import resolve_object

    names = env_options.get("object", [])
    for name in [names] if isinstance(names, str) else names:
        asset = resolve_object(name) if isinstance(name, str) else None
        if asset is not None and asset.source == "builtin":
            asset.save(folder / name)
