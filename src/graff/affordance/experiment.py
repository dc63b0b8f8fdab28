"""The whole Stage I experiment, one resumable command (``graff affordance reproduce``).

1. render the training set: every built-in *seen* category (``train_on="builtin"``),
   ``instances`` instances each, split 80:10:10 by instance (``split="instance"``: test
   instances are shapes never trained on) or by sample (``split="sample"``, the paper's
   protocol with one instance per category: test images are new views of the training
   objects); or the ContactDB scans (``train_on="contactdb"``), split by sample;
2. render evaluation sets: the built-in *novel* categories, unseen instances of the seen
   ones and, for a built-in model when found, the ContactDB objects, all in test;
3. train the preset on the training set;
4. score the best checkpoint on its own test and train splits and each evaluation set, and
   the test masks as a perfect model at the FPN's output stride would draw them
   (``test_stride_ceiling``); write the results JSON (IoU, training time, sizes) and a
   figure of predictions vs. truth.

Every step resumes: rendering skips finished samples, training continues from ``last.pt``.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from graff import __version__
from graff.affordance.config import HELD_OUT_INSTANCES, TRAIN_VIEWS, Experiment, preset
from graff.affordance.dataset import expand_objects, render_dataset
from graff.affordance.evaluate import evaluate, pick_examples, save_figure, score, stride_ceiling
from graff.affordance.train import train
from graff.io import command_line, write_json
from graff.objects.contactdb import contactdb_names


def reproduce(experiment: Experiment, out_dir: str | Path, results_path: str | Path) -> dict:
    """Run (or resume) the experiment in ``out_dir``; write and return the results.

    The results hold the IoU of the best checkpoint on its own ``test`` and ``train``
    splits and on each evaluation set: ``novel`` (built-in novel categories), ``instances``
    (unseen seeds of the built-in seen categories) and, for a built-in model with ContactDB
    found, ``contactdb``.
    """
    out = Path(out_dir)
    config = preset(
        experiment.preset,
        epochs=experiment.epochs,
        precision=experiment.precision,
        threads=experiment.threads,
    )
    size = config.model.image_size
    render: dict[str, Any] = {
        "seed": experiment.seed,
        "image_size": size,
        "workers": experiment.workers,
        "views": experiment.views,
    }
    have_contactdb = bool(contactdb_names(experiment.contactdb_root))
    evaluation: dict[str, Any] = {
        "split": "test",
        "n_per_object": experiment.eval_per_object,
        **render,
    }
    if experiment.train_on == "contactdb":
        if not have_contactdb:
            raise FileNotFoundError(
                "train_on='contactdb' needs the ContactDB folder (set GRAFF_CONTACTDB or "
                "--contactdb-root)"
            )
        train_dir = out / "data" / "contactdb"
        objects = expand_objects(["contactdb"], experiment.contactdb_root)
        per_object = _per_object(experiment, len(objects))
        own = render_dataset(
            objects, train_dir, split="sample", n_per_object=per_object,
            contactdb_root=experiment.contactdb_root, **render,
        )  # fmt: skip
    else:
        train_dir = out / "data" / "seen"
        objects = expand_objects(["seen"])
        per_object = _per_object(experiment, len(objects))
        own = render_dataset(
            objects, train_dir, split=experiment.split, n_per_object=per_object,
            instances=experiment.instances, **render,
        )  # fmt: skip
    experiment = replace(experiment, per_object=per_object)  # recorded as resolved
    sets = {"own": own}
    sets["novel"] = render_dataset(
        expand_objects(["novel"]), out / "data" / "novel", instances=experiment.eval_instances,
        **evaluation,
    )  # fmt: skip
    held_out = [
        f"{name}-{seed}"
        for name in expand_objects(["seen"])
        for seed in range(1, HELD_OUT_INSTANCES + 1)
    ]
    sets["instances"] = render_dataset(
        held_out, out / "data" / "instances", **{
            **evaluation, "n_per_object": max(1, experiment.eval_per_object // HELD_OUT_INSTANCES)
        },
    )  # fmt: skip
    if have_contactdb and experiment.train_on == "builtin":
        sets["contactdb"] = render_dataset(
            expand_objects(["contactdb"], experiment.contactdb_root), out / "data" / "contactdb",
            contactdb_root=experiment.contactdb_root, **evaluation,
        )  # fmt: skip

    summary = train(train_dir, out / "run", config, resume=True)
    checkpoint = out / "run" / "best.pt"
    results: dict = {
        "command": command_line(),
        "graff_version": __version__,
        "experiment": {
            k: str(v) if isinstance(v, Path) else v for k, v in asdict(experiment).items()
        },
        "train_config": asdict(replace(config, precision=summary["precision"])),
        "images": {name: manifest["counts"] for name, manifest in sets.items()},
        "render_time_s": {name: manifest["render_time_s"] for name, manifest in sets.items()},
        "train_time_s": summary["train_time_s"],
        "best_val_iou": summary["best_val_iou"],
        "checkpoint": str(checkpoint),
        "metric": "per-image IoU at threshold 0.5, mean over each object's images "
        "(images empty in truth and prediction left out), then mean over objects",
    }
    panels = []
    for name, split, data_dir in (
        ("test", "test", train_dir),
        ("train", "train", train_dir),
        *((name, "test", out / "data" / name) for name in sets if name != "own"),
    ):
        scores, data, preds = evaluate(checkpoint, data_dir, split)
        results[name] = scores
        if name == "test":
            ceiling = score(stride_ceiling(data.masks), data)
            results["test_stride_ceiling"] = {k: ceiling[k] for k in ("mean_iou", "per_object")}
        if name != "train":
            panels.append((data, preds, pick_examples(data, preds)))
    results["figure"] = str(save_figure(out / "predictions.png", panels, columns=4))
    write_json(results_path, results)
    return results


def _per_object(experiment: Experiment, objects: int) -> int:
    """Training views per object: the experiment's, or :data:`TRAIN_VIEWS` shared."""
    if experiment.per_object is not None:
        return experiment.per_object
    return max(1, TRAIN_VIEWS // objects)
