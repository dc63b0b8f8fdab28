"""The whole Stage I experiment, one resumable command (``graff affordance reproduce``).

1. render the training set: every built-in *seen* category, ``instances`` instances each,
   split 80:10:10 by instance (``split="instance"``: test instances are shapes never trained
   on; their contact blobs are drawn at random on the functional part, so they cannot be
   predicted exactly) or by sample (``split="sample"``, the paper's protocol with one
   instance per category: test images are new views of the training objects);
2. render evaluation sets: the built-in *novel* categories and, when found, the ContactDB
   objects (real scans with real human contact maps), all in test;
3. train the preset on the training set;
4. score the best checkpoint on the seen test split, the novel set and ContactDB; write the
   results JSON (IoU, training time, sizes) and a figure of predictions vs. truth.

Every step resumes: rendering skips finished samples, training continues from ``last.pt``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from graff import __version__
from graff.affordance.dataset import expand_objects, render_dataset
from graff.affordance.evaluate import evaluate, pick_examples, save_figure
from graff.affordance.train import preset, train
from graff.io import write_json
from graff.objects.contactdb import contactdb_names

SEEN_SPLITS = ("instance", "sample")
"""Split rules of the seen set (the evaluation sets are all test)."""


@dataclass(frozen=True)
class Experiment:
    """Sizes of the experiment.

    Attributes:
        preset: training preset (``cpu`` or ``paper``).
        epochs: training epochs (None: the preset's).
        per_object: training-set samples per seen category (spread over its instances).
        instances: instances (seeds) of each seen category.
        split: split rule of the seen set, ``"instance"`` or ``"sample"``.
        eval_per_object: samples per object of the novel and ContactDB sets.
        eval_instances: instances of each novel category.
        workers: render processes.
        seed: seed of the rendered views.
        contactdb_root: ContactDB folder (default: found as :mod:`graff.objects.contactdb`
            finds it); without one the ContactDB set is skipped.
    """

    preset: str = "cpu"
    epochs: int | None = None
    per_object: int = 80
    instances: int = 1
    split: str = "sample"
    eval_per_object: int = 20
    eval_instances: int = 10
    workers: int = 2
    seed: int = 0
    contactdb_root: str | Path | None = None

    def __post_init__(self) -> None:
        if self.split not in SEEN_SPLITS:
            raise ValueError(f"unknown split {self.split!r}; allowed: {', '.join(SEEN_SPLITS)}")


def reproduce(experiment: Experiment, out_dir: str | Path, results_path: str | Path) -> dict:
    """Run (or resume) the experiment in ``out_dir``; write and return the results."""
    out = Path(out_dir)
    config = preset(experiment.preset, epochs=experiment.epochs)
    size = config.model.image_size
    render = {"seed": experiment.seed, "image_size": size, "workers": experiment.workers}
    sets = {
        "seen": render_dataset(
            expand_objects(["seen"]), out / "data" / "seen", split=experiment.split,
            n_per_object=experiment.per_object, instances=experiment.instances, **render,
        ),
        "novel": render_dataset(
            expand_objects(["novel"]), out / "data" / "novel", split="test",
            n_per_object=experiment.eval_per_object, instances=experiment.eval_instances,
            **render,
        ),
    }  # fmt: skip
    if contactdb_names(experiment.contactdb_root):
        sets["contactdb"] = render_dataset(
            expand_objects(["contactdb"], experiment.contactdb_root), out / "data" / "contactdb",
            split="test", n_per_object=experiment.eval_per_object,
            contactdb_root=experiment.contactdb_root, **render,
        )  # fmt: skip

    summary = train(out / "data" / "seen", out / "run", config, resume=True)
    checkpoint = out / "run" / "best.pt"
    results: dict = {
        "graff_version": __version__,
        "experiment": {
            k: str(v) if isinstance(v, Path) else v for k, v in asdict(experiment).items()
        },
        "train_config": asdict(config),
        "images": {name: manifest["counts"] for name, manifest in sets.items()},
        "render_time_s": {name: manifest["render_time_s"] for name, manifest in sets.items()},
        "train_time_s": summary["train_time_s"],
        "best_val_iou": summary["best_val_iou"],
        "checkpoint": str(checkpoint),
        "metric": "per-image IoU at threshold 0.5, mean over each object's images "
        "(images empty in truth and prediction left out), then mean over objects",
    }
    panels = []
    for name in sets:
        scores, data, preds = evaluate(checkpoint, out / "data" / name, "test")
        results[name] = scores
        panels.append((data, preds, pick_examples(data, preds)))
    results["figure"] = str(save_figure(out / "predictions.png", panels, columns=4))
    write_json(results_path, results)
    return results
