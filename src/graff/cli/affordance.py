"""``graff affordance``: Stage I data, training, evaluation and prediction."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from graff.affordance.config import (
    LOSSES,
    LR_SCHEDULES,
    PRECISIONS,
    SEEN_SPLITS,
    TRAIN_SETS,
    VIEW_SETS,
    Experiment,
    TrainConfig,
)
from graff.cli.objects import add_contactdb_option
from graff.cli.options import add_config_options, overrides

TRAIN_FIELDS = (
    "epochs", "seed", "threads", "lr", "lr_schedule", "batch_size", "loss", "precision",
)  # fmt: skip
"""Stage I ``TrainConfig`` fields ``graff affordance train`` offers as options."""
EXPERIMENT_FIELDS = (
    "train_on", "epochs", "precision", "threads", "per_object", "instances", "split",
    "eval_per_object", "eval_instances", "workers", "seed", "views",
)  # fmt: skip
"""``Experiment`` fields ``graff affordance reproduce`` offers as options."""

RENDER_OPTIONS = (
    "n_per_object", "instances", "seed", "workers", "image_size", "split", "views",
)  # fmt: skip
"""Parameters of :func:`graff.affordance.dataset.render_dataset` offered as options."""

_OBJECTS_HELP = (
    "objects: built-in names (mug; mug-3 for one seed), contactdb:NAME, asset folders or mesh "
    "files, or the groups 'seen', 'novel' (built-in categories) and 'contactdb' (all found)"
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``affordance`` command group to the ``graff`` parser."""
    parser = subparsers.add_parser(
        "affordance",
        help="Stage I: affordance masks from images (render, train, eval, predict)",
        description="Stage I of GRAFF: predict the visible affordance region of an object.",
    )
    actions = parser.add_subparsers(dest="affordance_command", metavar="ACTION", required=True)

    render = actions.add_parser(
        "render",
        help="render an (image, mask) dataset",
        description="Render object-centred egocentric crops with their visible-affordance "
        "masks, depth and cameras into DIR (resumable: rerun the same command to continue).",
    )
    render.add_argument("--objects", nargs="+", required=True, help=_OBJECTS_HELP)
    render.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset folder")
    from graff.affordance.dataset import SPLIT_RULES, render_dataset

    add_config_options(
        render, render_dataset, RENDER_OPTIONS, flags={"n_per_object": ("--per-object",)},
        choices={"split": SPLIT_RULES, "views": VIEW_SETS}, metavars={"n_per_object": "K"},
    )  # fmt: skip
    add_contactdb_option(render)
    render.set_defaults(func=_render)

    train = actions.add_parser(
        "train",
        help="train the FPN on a dataset",
        description="Train the affordance FPN on DIR's train split, keeping the checkpoint "
        "with the best validation IoU (RUN/best.pt); --resume continues an interrupted run.",
    )
    train.add_argument("--data", type=Path, required=True, metavar="DIR", help="dataset folder")
    train.add_argument("--out", type=Path, required=True, metavar="RUN", help="run folder")
    train.add_argument(
        "--preset",
        choices=("cpu", "paper"),
        default="cpu",
        help="cpu: ResNet-18 from scratch, 256 px; paper: ResNet-50, 256 px",
    )
    add_config_options(train, TrainConfig, TRAIN_FIELDS, defaults="the preset's",
                       choices={"loss": LOSSES, "lr_schedule": LR_SCHEDULES,
                                "precision": PRECISIONS})  # fmt: skip
    train.add_argument(
        "--imagenet",
        action="store_true",
        help="start from ImageNet encoder weights (downloaded by smp)",
    )
    train.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    train.set_defaults(func=_train)

    evaluate = actions.add_parser(
        "eval",
        help="IoU of a checkpoint on a dataset split",
        description="Score a checkpoint: IoU per object and mean, and a figure of "
        "predictions beside the ground truth.",
    )
    evaluate.add_argument("checkpoint", type=Path, metavar="CKPT")
    evaluate.add_argument("--data", type=Path, required=True, metavar="DIR", help="dataset folder")
    evaluate.add_argument("--split", default="test", help="train, val, test or all (test)")
    evaluate.add_argument("--json", action="store_true", help="print the scores as JSON")
    evaluate.add_argument(
        "--figure",
        type=Path,
        metavar="FILE.png",
        help="figure to write (default: beside CKPT, eval_<DIR>_<split>.png)",
    )
    evaluate.set_defaults(func=_eval)

    predict = actions.add_parser(
        "predict",
        help="predict masks for image files",
        description="Write one mask PNG (0/255, the image's size) per input image. Inputs "
        "should be object-centred crops like the training images.",
    )
    predict.add_argument("checkpoint", type=Path, metavar="CKPT")
    predict.add_argument("images", type=Path, nargs="+", metavar="IMAGE")
    predict.add_argument("--out", type=Path, required=True, metavar="DIR", help="mask folder")
    predict.set_defaults(func=_predict)

    reproduce = actions.add_parser(
        "reproduce",
        help="render, train and evaluate: seen, novel and ContactDB IoU as JSON",
        description="The whole Stage I experiment: render the training set (built-in seen "
        "categories or the ContactDB scans) and the evaluation sets (novel categories, unseen "
        "instances, ContactDB), train, evaluate, write RESULTS (resumable: rerun the same "
        "command to continue).",
    )
    reproduce.add_argument(
        "--preset", choices=("cpu", "paper"), default="cpu", help="training preset (cpu)"
    )
    reproduce.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="experiment folder: data, run, figure (runs/affordance_<preset>, "
        "runs/affordance_contactdb_<preset> with --train-on contactdb)",
    )
    reproduce.add_argument(
        "--results",
        type=Path,
        metavar="JSON",
        help="results file (results/affordance_<preset>.json, "
        "results/affordance_contactdb_<preset>.json with --train-on contactdb)",
    )
    add_config_options(
        reproduce, Experiment, EXPERIMENT_FIELDS, flags={"per_object": ("--per-object",)},
        choices={"train_on": TRAIN_SETS, "split": SEEN_SPLITS, "precision": PRECISIONS,
                 "views": VIEW_SETS},
    )  # fmt: skip
    add_contactdb_option(reproduce)
    reproduce.set_defaults(func=_reproduce)


def _render(args: argparse.Namespace) -> int:
    from graff.affordance.dataset import expand_objects, render_dataset

    manifest = render_dataset(
        expand_objects(args.objects, args.contactdb_root),
        args.out,
        contactdb_root=args.contactdb_root,
        **overrides(args, render_dataset, RENDER_OPTIONS),
    )
    print(json.dumps({"out": str(args.out), "counts": manifest["counts"]}))
    return 0


def _train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from graff.affordance.config import preset
    from graff.affordance.train import train

    config = preset(args.preset, **overrides(args, TrainConfig, TRAIN_FIELDS))
    if args.imagenet:
        config = replace(config, model=replace(config.model, encoder_weights="imagenet"))
    summary = train(args.data, args.out, config, resume=args.resume)
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}))
    return 0


def _eval(args: argparse.Namespace) -> int:
    from graff.affordance.evaluate import evaluate, pick_examples, save_figure

    scores, data, preds = evaluate(args.checkpoint, args.data, args.split)
    figure = args.figure or args.checkpoint.parent / f"eval_{args.data.name}_{args.split}.png"
    save_figure(figure, [(data, preds, pick_examples(data, preds))])
    if args.json:
        print(json.dumps({"mean_iou": scores["mean_iou"], "per_object": scores["per_object"]}))
    else:
        for name, value in scores["per_object"].items():
            print(f"{name:28s} {value:.3f}")
        print(f"{'mean':28s} {scores['mean_iou']:.3f}   ({scores['images']} images)")
        print(f"figure: {figure}")
    return 0


def _predict(args: argparse.Namespace) -> int:
    import numpy as np
    from PIL import Image

    from graff.affordance.files import read_image, write_png
    from graff.affordance.model import Predictor

    missing = [path for path in args.images if not path.is_file()]
    if missing:  # all checked before any mask is written
        raise FileNotFoundError(f"{', '.join(map(str, missing))}: image file not found")
    predictor = Predictor(args.checkpoint)
    size = predictor.config.image_size
    args.out.mkdir(parents=True, exist_ok=True)
    for path in args.images:
        image = Image.fromarray(read_image(path, mode="RGB"))
        crop = np.asarray(image.resize((size, size), Image.Resampling.BILINEAR))
        mask = Image.fromarray(predictor.predict(crop[None])[0].astype(np.uint8) * 255)
        target = args.out / f"{path.stem}.png"
        write_png(target, np.asarray(mask.resize(image.size, Image.Resampling.NEAREST)))
        print(target)
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from graff.affordance.experiment import reproduce

    given = overrides(args, Experiment, EXPERIMENT_FIELDS)
    stem = "affordance_contactdb" if given.get("train_on") == "contactdb" else "affordance"
    out = args.out or Path("runs") / f"{stem}_{args.preset}"
    results_path = args.results or Path("results") / f"{stem}_{args.preset}.json"
    results = reproduce(
        Experiment(preset=args.preset, contactdb_root=args.contactdb_root, **given),
        out,
        results_path,
    )
    shown = ("test", "train", "instances", "novel", "contactdb")
    print(json.dumps({k: results[k]["mean_iou"] for k in shown if k in results}))
    return 0
