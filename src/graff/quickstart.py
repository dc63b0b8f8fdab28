"""``graff quickstart``: the whole GRAFF pipeline on the built-in objects, in one command.

Stages (each resumable: a finished stage leaves ``stages/<name>.json`` and is skipped):

1. ``affordance-data``   render (image, affordance mask) pairs of the seen categories
2. ``affordance-train``  train the FPN affordance model (Dice loss)
3. ``affordance-eval``   IoU on the test split of seen and novel categories, a figure
4. ``policies``          train GRAFF and the No-Prior and CoM baselines with PPO
5. ``evaluate``          success, stability and functionality on seen and novel objects
6. ``shipped``           the policies shipped in ``policies/``: evaluated, one video each
7. ``report``            figures, tables and episode videos in ``report/report.md``

The default preset (``cpu``) is sized for a 2-core CPU (each stage prints its estimate);
``--preset paper`` runs the paper's configuration through the same code path (meant for a
GPU machine).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from graff.io import read_json, write_json
from graff.objects.builtin import CATEGORIES

if TYPE_CHECKING:
    from graff.sim.grasp_env import GraspEnv

SEEN = ("mug", "hammer", "pan", "knife")
NOVEL = ("saucepan", "axe")
"""Objects of the ``cpu`` preset's policies; ``paper`` uses every built-in category."""
ALL_SEEN = tuple(name for name, spec in CATEGORIES.items() if spec.split == "seen")
ALL_NOVEL = tuple(name for name, spec in CATEGORIES.items() if spec.split == "novel")


@dataclass(frozen=True)
class QuickstartConfig:
    """Sizes of every stage (see :data:`PRESETS`)."""

    affordance_objects: tuple[str, ...] = ("seen",)
    """Stage I training categories (``seen``: the 16 seen built-in categories); Stage I is
    tested on their held-out instances and on ``novel_objects``."""
    affordance_per_object: int = 50
    affordance_instances: int = 1
    affordance_split: str = "sample"
    """``sample``: new views of the training objects (the paper's ContactDB protocol; fast);
    ``instance``: held-out instances of each category (harder, needs ~10 instances)."""
    affordance_preset: str = "cpu"
    affordance_epochs: int | None = 12
    methods: tuple[str, ...] = ("graff", "com", "none", "expert")
    """Trained methods, plus the scripted expert as a reference (evaluated, not trained)."""
    policy_objects: tuple[str, ...] = SEEN
    novel_objects: tuple[str, ...] = NOVEL
    policy_preset: str = "cpu"
    policy_steps: int = 20_480
    policy_obs: tuple[str, ...] = ("proprio", "distances")
    eval_episodes: int = 4
    shipped_policies: str = "policies"
    """Folder of shipped policies (``graff export`` folders) evaluated beside the trained ones."""
    shipped_episodes: int = 10
    seed: int = 0
    workers: int = 2


PRESETS: dict[str, QuickstartConfig] = {
    "cpu": QuickstartConfig(),
    "paper": QuickstartConfig(
        affordance_per_object=940,  # ~15k pairs over 16 objects
        affordance_instances=10,
        affordance_split="instance",
        affordance_preset="paper",
        affordance_epochs=None,
        policy_objects=ALL_SEEN,
        novel_objects=ALL_NOVEL,
        policy_preset="paper",
        policy_steps=150_000_000,
        policy_obs=("image", "proprio", "distances"),
        eval_episodes=100,
        workers=16,
    ),
}


SECONDS_PER = {
    "instance": 1.0,  # build one object instance's scene and renderer
    "image": 0.03,  # render and write one (image, mask, depth) sample
    "image_epoch": 0.07,  # one training image through the FPN, one epoch
    "policy_step": 1 / 450,  # one PPO env step, learning included (16 envs, 2 workers)
    "episode": 0.6,  # one evaluation episode with its stability test
    "video": 6.0,  # record one episode video
}
"""Costs behind the time estimates, per unit of work on a quiet 2-core CPU."""
N_SEEN = sum(spec.split == "seen" for spec in CATEGORIES.values())


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline."""

    name: str
    description: str
    run: Callable[[QuickstartConfig, Path], dict[str, Any]]
    settings: Callable[[QuickstartConfig], dict[str, Any]] = field(default=lambda c: {})
    estimate_s: Callable[[QuickstartConfig], float] = field(default=lambda c: 0.0)


# ----------------------------------------------------------------- Stage I
def _affordance_sets(config: QuickstartConfig) -> dict[str, tuple[list[str], str]]:
    """Dataset name -> (objects, split): seen categories split by instance, novel all test."""
    from graff.affordance.dataset import expand_objects

    return {
        "seen": (expand_objects(list(config.affordance_objects)), config.affordance_split),
        "novel": (expand_objects(list(config.novel_objects)), "test"),
    }


def _affordance_data(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    from graff.affordance.config import preset
    from graff.affordance.dataset import render_dataset

    counts = {}
    for name, (objects, split) in _affordance_sets(config).items():
        manifest = render_dataset(
            objects,
            out / "affordance" / "data" / name,
            n_per_object=config.affordance_per_object,
            seed=config.seed,
            instances=config.affordance_instances,
            split=split,
            workers=config.workers,
            image_size=preset(config.affordance_preset).model.image_size,
        )
        counts[name] = manifest["counts"]
    return {"data": str(out / "affordance" / "data"), "counts": counts}


def _affordance_train(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    from graff.affordance.config import preset
    from graff.affordance.train import train

    settings = preset(config.affordance_preset, seed=config.seed, epochs=config.affordance_epochs)
    run = out / "affordance" / "model"
    summary = train(out / "affordance" / "data" / "seen", run, settings, resume=True)
    return {
        "checkpoint": str(run / "best.pt"),
        "best_val_iou": summary["best_val_iou"],
        "train_time_s": summary["train_time_s"],
    }


def _affordance_eval(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    from graff.affordance.evaluate import evaluate, pick_examples, save_figure

    checkpoint = out / "affordance" / "model" / "best.pt"
    scores, panels = {}, []
    for name in _affordance_sets(config):
        result, data, preds = evaluate(checkpoint, out / "affordance" / "data" / name, "test")
        scores[name] = {"mean_iou": result["mean_iou"], "per_object": result["per_object"]}
        panels.append((data, preds, pick_examples(data, preds)))
    figure = save_figure(out / "report" / "affordance_predictions.png", panels, columns=4)
    write_json(out / "affordance" / "iou.json", scores)
    return {**scores, "figure": str(figure)}


# ---------------------------------------------------------------- Stage II
def _grid(config: QuickstartConfig, out: Path):
    from graff.experiment.grid import GridSpec

    return GridSpec.from_dict(
        {
            "name": "quickstart",
            "methods": list(config.methods),
            "seeds": [config.seed],
            "conditions": ["clean"],
            "objects": list(config.policy_objects),
            "eval_objects": {
                "seen": list(config.policy_objects),
                "novel": list(config.novel_objects),
            },
            "train": {
                "preset": config.policy_preset,
                "steps": config.policy_steps,
                "obs": list(config.policy_obs),
            },
            "eval": {
                "episodes": config.eval_episodes,
                "affordance_checkpoint": str(out / "affordance" / "model" / "best.pt"),
            },
        }
    )


def _trained(config: QuickstartConfig) -> list[str]:
    from graff.experiment.grid import METHODS

    return [m for m in config.methods if METHODS[m] is not None]


def _policies(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    from graff.experiment.grid import train_cell

    spec = _grid(config, out)
    write_json(out / "stage2" / "grid.json", asdict(spec))
    runs = [train_cell(asdict(spec), m, config.seed, str(out / "stage2")) for m in _trained(config)]
    return {"runs": runs}


def _evaluate(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    from graff.experiment.grid import collect, eval_cell

    spec = _grid(config, out)
    write_json(out / "stage2" / "grid.json", asdict(spec))  # what the report describes
    for method in config.methods:
        for objects in spec.eval_objects.values():
            for obj in objects:
                eval_cell(asdict(spec), method, config.seed, "clean", obj, str(out / "stage2"))
    return {"results": str(collect(spec, out / "stage2"))}


def shipped_policies(folder: str | Path) -> list[Path]:
    """The ``graff export`` folders under ``folder`` (none when it does not exist)."""
    return sorted(p.parent for p in Path(folder).glob("*/policy.json"))


def _shipped(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    import gymnasium as gym

    from graff.evaluation.protocol import EvalConfig, evaluate
    from graff.experiment.policies import policy_factory
    from graff.sim.video import record_episode

    results = {}
    for folder in shipped_policies(config.shipped_policies):
        make_policy, options = policy_factory(str(folder))
        objects = list(options.get("object", ["mug"]))
        eval_options = {k: v for k, v in options.items() if k != "object"}
        result = evaluate(
            make_policy,
            objects,
            eval_options,
            EvalConfig(episodes=config.shipped_episodes, seed=config.seed),
            progress=False,
        )
        env = gym.make("graff/Grasp-v0", object=objects[0], render_mode="rgb_array", **eval_options)
        yaw = float(np.mean(cast("GraspEnv", env.unwrapped).yaw_range))
        videos = [out / "report" / f"shipped-{folder.name}.{ext}" for ext in ("mp4", "gif")]
        episode = record_episode(env, make_policy(env), videos, seed=config.seed, yaw=yaw)
        env.close()
        results[folder.name] = {
            "policy": str(folder),
            "mean": result.mean.as_dict(),
            "per_object": {name: row.as_dict() for name, row in result.per_object.items()},
            "video": videos[1].name,
            "video_held": episode["held_last_50"],
        }
    write_json(out / "stage2" / "shipped.json", results)
    return {"policies": results}


def _shipped_section(out: Path) -> list[str]:
    marker = out / "stages" / "shipped.json"
    shipped = read_json(marker)["outputs"]["policies"] if marker.is_file() else {}
    lines = ["## Shipped policies", ""]
    if not shipped:
        return [*lines, "No shipped policies were found (`policies/`).", ""]
    lines += [
        "Policies trained at length and shipped in `policies/` (see each folder's "
        "`policy.json`), evaluated here with the same protocol:",
        "",
        "| policy | object | episodes | success % | stability % |",
        "|---|---|---|---|---|",
    ]
    for name, row in shipped.items():
        for obj, metrics in row["per_object"].items():
            lines.append(
                f"| {name} | {obj} | {metrics['episodes']:.0f} | "
                f"{100 * metrics['success']:.0f} | {100 * metrics['stability']:.0f} |"
            )
    for name, row in shipped.items():
        outcome = "holds the object" if row["video_held"] else "does not hold the object"
        lines += ["", f"{name} ({outcome} in this episode):", "", f"![{name}]({row['video']})"]
    return [*lines, ""]


def _report(config: QuickstartConfig, out: Path) -> dict[str, Any]:
    from graff.experiment.report import write_report

    iou = read_json(out / "stages" / "affordance-eval.json")["outputs"]
    stage1 = [
        "## Stage I: affordance anticipation",
        "",
        f"Mean test IoU (threshold 0.5): seen categories **{iou['seen']['mean_iou']:.3f}**, "
        f"novel categories **{iou['novel']['mean_iou']:.3f}** (paper: 0.804 on ContactDB).",
        "",
        "| object | split | IoU |",
        "|---|---|---|",
        *[
            f"| {name} | {split} | {value:.3f} |"
            for split in ("seen", "novel")
            for name, value in iou[split]["per_object"].items()
        ],
        "",
        "![predictions beside ground truth](affordance_predictions.png)",
        "",
        *_shipped_section(out),
    ]
    report = write_report(out / "stage2", extra_sections=stage1, folder=out / "report")
    return {"report": str(report)}


STAGES: tuple[Stage, ...] = (
    Stage(
        "affordance-data",
        "render (image, affordance mask) pairs",
        _affordance_data,
        lambda c: {
            "objects": c.affordance_objects,
            "per_object": c.affordance_per_object,
            "instances": c.affordance_instances,
            "split": c.affordance_split,
        },
        lambda c: (
            (N_SEEN * c.affordance_instances + len(c.novel_objects)) * SECONDS_PER["instance"]
            + (N_SEEN + len(c.novel_objects)) * c.affordance_per_object * SECONDS_PER["image"]
        ),
    ),
    Stage(
        "affordance-train",
        "train the FPN affordance model (Dice loss)",
        _affordance_train,
        lambda c: {"preset": c.affordance_preset, "epochs": c.affordance_epochs},
        lambda c: (
            0.8
            * N_SEEN
            * c.affordance_per_object
            * (c.affordance_epochs or 20)
            * SECONDS_PER["image_epoch"]
        ),
    ),
    Stage(
        "affordance-eval",
        "test IoU on seen and novel categories",
        _affordance_eval,
        lambda c: {"split": "test"},
        lambda c: 20.0,
    ),
    Stage(
        "policies",
        "train GRAFF, CoM and No-Prior policies with PPO",
        _policies,
        lambda c: {
            "methods": _trained(c),
            "objects": c.policy_objects,
            "steps": c.policy_steps,
            "preset": c.policy_preset,
            "obs": c.policy_obs,
        },
        lambda c: len(_trained(c)) * c.policy_steps * SECONDS_PER["policy_step"],
    ),
    Stage(
        "evaluate",
        "success, stability, functionality on seen and novel objects",
        _evaluate,
        lambda c: {"episodes": c.eval_episodes, "novel": c.novel_objects},
        lambda c: (
            len(c.methods)
            * (len(c.policy_objects) + len(c.novel_objects))
            * c.eval_episodes
            * SECONDS_PER["episode"]
        ),
    ),
    Stage(
        "shipped",
        "evaluate the policies shipped in policies/, one video each",
        _shipped,
        lambda c: {"folder": c.shipped_policies, "episodes": c.shipped_episodes},
        lambda c: (
            len(shipped_policies(c.shipped_policies))
            * (c.shipped_episodes * SECONDS_PER["episode"] + SECONDS_PER["video"])
        ),
    ),
    Stage(
        "report",
        "figures, tables and episode videos",
        _report,
        lambda c: {},
        lambda c: 2 * len(c.methods) * SECONDS_PER["video"],
    ),
)


# --------------------------------------------------------------------- run
def run(config: QuickstartConfig, out: Path, dry_run: bool = False) -> list[dict[str, Any]]:
    """Run (or list, with ``dry_run``) every stage not yet finished."""
    rows = []
    total = len(STAGES)
    for index, stage in enumerate(STAGES, start=1):
        marker = out / "stages" / f"{stage.name}.json"
        done = marker.is_file()
        estimate = stage.estimate_s(config)
        row = {
            "stage": stage.name,
            "description": stage.description,
            "done": done,
            "estimate_s": round(estimate),
            "settings": stage.settings(config),
        }
        rows.append(row)
        status = "done, skipped" if done else f"about {_minutes(estimate)}"
        print(f"[{index}/{total}] {stage.name}: {stage.description} ({status})", flush=True)
        if dry_run or done:
            continue
        start = time.perf_counter()
        outputs = stage.run(config, out)
        elapsed = time.perf_counter() - start
        write_json(
            marker,
            {
                "stage": stage.name,
                "seconds": elapsed,
                "outputs": outputs,
                "settings": stage.settings(config),
            },
        )
        print(f"      finished in {_minutes(elapsed)}", flush=True)
    return rows


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "quickstart",
        help="the whole pipeline on the built-in objects: Stage I, PPO policies, report",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", choices=tuple(PRESETS), default="cpu")
    parser.add_argument("--out", type=Path, default=Path("runs/quickstart"))
    parser.add_argument("--dry-run", action="store_true", help="list the stages and settings")
    parser.add_argument("--seed", type=int, default=0)
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    config = replace(PRESETS[args.preset], seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.dry_run:
        write_json(args.out / "quickstart.json", {"preset": args.preset, "config": asdict(config)})
    rows = run(config, args.out, dry_run=args.dry_run)
    if args.dry_run:
        for row in rows:
            print(f"    {row['stage']}: {row['settings']}")
    else:
        print(f"report: {args.out / 'report' / 'report.md'}")
    return 0
