"""Export a trained policy as a small self-contained folder (for ``policies/`` in the repo).

The folder is a run directory that :class:`graff.policy.agent.TrainedPolicy` (and so
``graff evaluate``) loads as it is::

    model.zip         the SB3 policy (with an empty optimiser: the policy alone)
    normalizer.pkl    observation-normaliser statistics
    config.json       the training config, env options, seed and command
    training.json     env steps and wall-clock seconds of training (when the run has it)
    policy.json       where it came from: run, checkpoint, steps, seconds, seed, command
    evaluation.json   the evaluation it was shipped with (``--evaluation``), if given
"""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path
from typing import Any

from graff.io import atomic_write, read_json, write_json

SHIPPED_OBJECTS = "objects"
"""Folder of an exported policy that holds the objects it was trained on."""


def export_policy(
    run: str | Path,
    out: str | Path,
    checkpoint: str | Path | None = None,
    evaluation: str | Path | None = None,
) -> Path:
    """Copy a run's final policy (or ``checkpoint``, a ``checkpoints/step_N.zip``) to ``out``."""
    from graff.policy.agent import TrainedPolicy

    run, out = Path(run), Path(out)
    config = read_json(run / "config.json", "run config (is this a graff run directory?)")
    source = run if checkpoint is None else Path(checkpoint)
    policy = TrainedPolicy(source)  # resolves the model and normaliser files, as evaluation does
    model, obs_rms = policy.model, policy.obs_rms
    model_path = source / "model.zip" if checkpoint is None else source
    optimizer = model.policy.optimizer  # shipped without its state: a policy, not a run
    model.policy.optimizer = type(optimizer)(model.policy.parameters(), **optimizer.defaults)
    out.mkdir(parents=True, exist_ok=True)

    def save(tmp: Path) -> None:
        with tmp.open("wb") as f:
            model.save(f)

    atomic_write(out / "model.zip", save)
    payload = pickle.dumps({"obs_rms": obs_rms})
    atomic_write(out / "normalizer.pkl", lambda tmp: tmp.write_bytes(payload))
    write_json(out / "config.json", config)
    training: dict[str, Any] = {}
    if (run / "training.json").is_file():
        shutil.copyfile(run / "training.json", out / "training.json")
        training = read_json(run / "training.json")
    if evaluation is not None:
        write_json(out / "evaluation.json", read_json(evaluation, "evaluation results"))
    _ship_objects(config.get("env_options", {}), out / SHIPPED_OBJECTS)
    write_json(
        out / "policy.json",
        {
            "run": str(run),
            "checkpoint": str(model_path),
            "steps": int(model.num_timesteps),
            "training_seconds": training.get("seconds"),
            "seed": config.get("seed"),
            "command": config.get("command"),
            "env_options": config.get("env_options"),
        },
    )
    return out


def _ship_objects(env_options: dict[str, Any], folder: Path) -> None:
    """Save the built-in objects the policy was trained on beside it (``objects/NAME``), so
    it meets the same objects when the library's generators change."""
    from graff.objects.registry import resolve_object

    names = env_options.get("object", [])
    for name in [names] if isinstance(names, str) else names:
        asset = resolve_object(name) if isinstance(name, str) else None
        if asset is not None and asset.source == "builtin":
            asset.save(folder / name)
