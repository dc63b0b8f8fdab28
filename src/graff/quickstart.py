"""``graff quickstart``: the whole GRAFF pipeline on the built-in objects, in one command.

Stages (each resumable: a finished stage leaves ``stages/<name>.json`` and is skipped):

1. ``affordance-data``   render (image, affordance mask) pairs of the seen categories
2. ``affordance-train``  train the FPN affordance model (Dice loss)
3. ``affordance-eval``   IoU on the test split of seen and novel categories, a figure
4. ``policies``          train GRAFF and the No-Prior and CoM baselines with PPO
5. ``evaluate``          success, stability and functionality on seen and novel objects
6. ``shipped``           the policies shipped in ``policies/``: evaluated, one video each
7. ``report``            figures, tables and episode videos in ``report/report.md``

The default preset (``cpu``) is sized for a 2-core CPU. Before the first stage it runs, the
quickstart calibrates: it times a few units of each stage's work on this machine (a Stage I
training batch at the chosen precision, two rendered samples, a short PPO run, evaluation
episodes, a short video; :func:`calibrate`) and prints each stage's estimate from those
costs; ``stages/<name>.json`` keeps the estimate beside the time the stage took, and the
report tabulates both. ``--preset paper`` runs the paper's configuration through the same
code path (meant for a GPU machine).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable, Sequence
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
    """Sizes of every stage (see :data:`PRESETS`).

    The ``cpu`` sizes are the same on every machine (never picked from its speed), so the
    results do not depend on the CPU. They are chosen so that the whole quickstart fits 15
    minutes on a 2-core CPU that trains Stage I in float32 (no native bfloat16), the slowest
    case, with room to spare: Stage I's brief training is what was shrunk to fit (three
    epochs over 50 views of each seen category, rather than more epochs over fewer views,
    which scored no better for the same training time: ``results/quickstart_stage1_sizes``);
    the brief policies and the shipped policies' evaluation keep their sizes.
    """

    affordance_objects: tuple[str, ...] = ("seen",)
    """Stage I training categories (``seen``: the 16 seen built-in categories); Stage I is
    tested on their held-out instances and on ``novel_objects``."""
    affordance_per_object: int = 50
    """Rendered views per category (split 80:10:10 into train, val and test)."""
    affordance_instances: int = 1
    affordance_split: str = "sample"
    """``sample``: new views of the training objects (the paper's ContactDB protocol; fast);
    ``instance``: held-out instances of each category (harder, needs ~10 instances)."""
    affordance_preset: str = "cpu"
    affordance_epochs: int | None = 3
    """Stage I epochs (None: the preset's), with the preset's cosine decay over them."""
    affordance_precision: str = "auto"
    """Stage I training precision (``auto``: bf16 where the CPU runs it natively, else fp32;
    resolved once, when the quickstart starts)."""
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


COSTS: dict[str, str] = {
    "worker": "start the render worker processes (their imports)",
    "instance": "build one object instance's scene and renderer",
    "image": "render and write one (image, mask, depth) sample",
    "fpn_train": "one image through a Stage I training step, at the run's precision",
    "fpn_predict": "one image through the Stage I FPN in evaluation",
    "ppo_start": "start a PPO run on one object: worker processes, envs, learner",
    "ppo_step": "one PPO env step, learning included",
    "policy_load": "load a trained policy",
    "env": "make one evaluation env",
    "episode": "one evaluation episode of a trained policy (random actions if none is shipped)",
    "expert_episode": "one evaluation episode of the scripted expert, stability test included",
    "frame": "render and encode one video frame",
    "panel": "draw one example (image, truth, prediction) of the Stage I figure",
    "plot": "draw and save one chart of the report",
}
"""The unit costs (seconds) the stage estimates are made of, measured by :func:`calibrate`."""

REFERENCE_COSTS: dict[str, float] = {
    "worker": 2.0,
    "instance": 1.3,
    "image": 0.055,
    "fpn_train": 0.18,
    "fpn_predict": 0.045,
    "ppo_start": 8.0,
    "ppo_step": 0.0012,
    "policy_load": 0.05,
    "env": 0.45,
    "episode": 0.2,
    "expert_episode": 2.0,
    "frame": 0.06,
    "panel": 0.12,
    "plot": 0.1,
}
"""Fallback unit costs, for ``--no-calibrate`` (a dry run that measures nothing): nominal
costs of a quiet 2-core CPU without native bfloat16, whose estimates match the stage times
of a whole quickstart there (``results/quickstart_calibration.json``)."""
REPORT_VIDEOS = 2
"""Episode videos per method in the report (:func:`graff.experiment.report.record_videos`)."""
REPORT_PLOTS = 2
"""Charts of the report: success bars (one condition) and training curves."""
VIDEO_STEPS = 200
"""Steps of an episode (``graff/Grasp-v0``'s time limit)."""
VIDEO_FRAMES = VIDEO_STEPS // 2 + 1
"""Frames of one episode's video: the first, then every second step's."""


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline: its work, its settings, its estimate from unit costs."""

    name: str
    description: str
    run: Callable[[QuickstartConfig, Path], dict[str, Any]]
    settings: Callable[[QuickstartConfig], dict[str, Any]] = field(default=lambda c: {})
    estimate_s: Callable[[QuickstartConfig, dict[str, float]], float] = field(
        default=lambda c, costs: 0.0
    )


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
    from graff.affordance.train import train

    run = out / "affordance" / "model"
    summary = train(out / "affordance" / "data" / "seen", run, _stage1(config), resume=True)
    return {
        "checkpoint": str(run / "best.pt"),
        "best_val_iou": summary["best_val_iou"],
        "train_time_s": summary["train_time_s"],
        "precision": summary["precision"],
    }


def _stage1(config: QuickstartConfig):
    """The Stage I training config of the quickstart."""
    from graff.affordance.config import preset

    return preset(
        config.affordance_preset,
        seed=config.seed,
        epochs=config.affordance_epochs,
        precision=config.affordance_precision,
    )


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
        "## Time taken",
        "",
        "Each stage's estimate (from the unit costs calibrated on this machine before the "
        "first stage ran: `calibration.json`) beside the time it took:",
        "",
        *timing_table(out),
        "",
    ]
    report = write_report(out / "stage2", extra_sections=stage1, folder=out / "report")
    return {"report": str(report)}


# --------------------------------------------------------------- estimates
def _render_counts(config: QuickstartConfig) -> dict[str, dict[str, int]]:
    """Dataset name -> scenes built and samples per split, as ``affordance-data`` renders."""
    from graff.affordance.dataset import plan_counts

    return {
        name: plan_counts(
            objects, config.affordance_per_object, config.affordance_instances, split, config.seed
        )
        for name, (objects, split) in _affordance_sets(config).items()
    }


def _data_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """Each dataset: its worker pool's start, then its scenes and samples shared by the
    workers (as many at once as there are cores)."""
    total = 0.0
    for counts in _render_counts(config).values():
        images = counts["train"] + counts["val"] + counts["test"]
        processes = min(config.workers, counts["instances"])
        parallel = max(1, min(processes, os.cpu_count() or 1))
        work = counts["instances"] * costs["instance"] + images * costs["image"]
        total += (costs["worker"] if processes > 1 else 0.0) + work / parallel
    return total


def _train_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """Each epoch: a training step over the train split, a prediction over the val split."""
    seen = _render_counts(config)["seen"]
    per_epoch = seen["train"] * costs["fpn_train"] + seen["val"] * costs["fpn_predict"]
    return _stage1(config).epochs * per_epoch


def _eval_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """A prediction over the test split of each dataset; a figure of one example of each
    object (:func:`graff.affordance.evaluate.pick_examples`)."""
    images = sum(counts["test"] for counts in _render_counts(config).values())
    objects = sum(len(objects) for objects, _ in _affordance_sets(config).values())
    return images * costs["fpn_predict"] + objects * costs["panel"]


def _policies_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """Each trained method: a PPO run's start (each env of a worker, and the check env in
    this process, builds every training object's scene: one more env per object beyond the
    first, as calibrated), then its env steps with learning."""
    ppo = _ppo_config(config).ppo
    envs_per_worker = -(-ppo.n_envs // ppo.workers)
    parallel = max(1, min(ppo.workers, os.cpu_count() or 1))  # the workers build side by side
    more_objects = (len(config.policy_objects) - 1) * (envs_per_worker + 1) * costs["env"]
    more_objects /= parallel
    start = costs["ppo_start"] + more_objects
    return len(_trained(config)) * (start + config.policy_steps * costs["ppo_step"])


def _ppo_config(config: QuickstartConfig, objects: Sequence[str] | None = None):
    """The PPO training config of the quickstart's policies (on ``objects``: all)."""
    from graff.policy.config import TrainConfig

    return TrainConfig.from_preset(
        config.policy_preset,
        objects=tuple(config.policy_objects if objects is None else objects),
        obs=config.policy_obs,
    )


def _episode_cost(method: str, costs: dict[str, float]) -> float:
    """One evaluation episode of ``method``: the expert's, or a trained policy's."""
    from graff.experiment.grid import METHODS

    return costs["expert_episode"] if METHODS[method] is None else costs["episode"]


def _setup_cost(method: str, costs: dict[str, float]) -> float:
    """Before ``method``'s episodes on an object: an env, and a trained policy loaded."""
    from graff.experiment.grid import METHODS

    return costs["env"] + (0.0 if METHODS[method] is None else costs["policy_load"])


def _evaluate_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """Each method on each object: an env (and its policy), then its evaluation episodes."""
    objects = len(config.policy_objects) + len(config.novel_objects)
    return sum(
        objects * (_setup_cost(m, costs) + config.eval_episodes * _episode_cost(m, costs))
        for m in config.methods
    )


def _video_cost(episode: float, costs: dict[str, float]) -> float:
    """One episode video: the episode (``episode`` seconds) and its frames."""
    return episode + VIDEO_FRAMES * costs["frame"]


def _shipped_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """Each shipped policy: loaded, its evaluation episodes and one video, an env for each."""
    episode = costs["episode"]
    per_policy = (
        costs["policy_load"]
        + 2 * costs["env"]
        + config.shipped_episodes * episode
        + _video_cost(episode, costs)
    )
    return len(shipped_policies(config.shipped_policies)) * per_policy


def _report_estimate(config: QuickstartConfig, costs: dict[str, float]) -> float:
    """The report's charts (success bars, training curves); for each method an env (and
    its policy) and its episode videos."""
    return REPORT_PLOTS * costs["plot"] + sum(
        _setup_cost(m, costs) + REPORT_VIDEOS * _video_cost(_episode_cost(m, costs), costs)
        for m in config.methods
    )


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
        _data_estimate,
    ),
    Stage(
        "affordance-train",
        "train the FPN affordance model (Dice loss)",
        _affordance_train,
        lambda c: {
            "preset": c.affordance_preset,
            "epochs": c.affordance_epochs,
            "precision": c.affordance_precision,
        },
        _train_estimate,
    ),
    Stage(
        "affordance-eval",
        "test IoU on seen and novel categories",
        _affordance_eval,
        lambda c: {"split": "test"},
        _eval_estimate,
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
        _policies_estimate,
    ),
    Stage(
        "evaluate",
        "success, stability, functionality on seen and novel objects",
        _evaluate,
        lambda c: {"episodes": c.eval_episodes, "novel": c.novel_objects},
        _evaluate_estimate,
    ),
    Stage(
        "shipped",
        "evaluate the policies shipped in policies/, one video each",
        _shipped,
        lambda c: {"folder": c.shipped_policies, "episodes": c.shipped_episodes},
        _shipped_estimate,
    ),
    Stage(
        "report",
        "figures, tables and episode videos",
        _report,
        lambda c: {},
        _report_estimate,
    ),
)


# ------------------------------------------------------------- calibration
def calibrate(config: QuickstartConfig) -> dict[str, float]:
    """Measure every unit cost of :data:`COSTS` on this machine, with ``config``'s models
    and settings (``config.affordance_precision`` resolved); seconds each."""
    import graff.affordance.model  # noqa: F401  (torchvision before any EGL context)

    costs: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="graff-calibrate-") as scratch:
        for measure in (_time_fpn, _time_rendering, _time_ppo, _time_episodes, _time_figures):
            costs.update(measure(config, Path(scratch)))
    missing = set(COSTS) - set(costs)
    if missing:
        raise RuntimeError(f"calibration measured no {', '.join(sorted(missing))}")
    return costs


def _time_fpn(config: QuickstartConfig, scratch: Path) -> dict[str, float]:
    """A Stage I training batch and a prediction batch, each after a warm-up one."""
    from graff.affordance.train import time_steps

    seconds = time_steps(_stage1(config), steps=1, warmup=1)
    return {"fpn_train": seconds["train"], "fpn_predict": seconds["predict"]}


def _time_rendering(config: QuickstartConfig, scratch: Path) -> dict[str, float]:
    """Rendering as ``affordance-data`` does it: a pool of its workers, each building a scene
    and rendering two samples at the Stage I size, side by side."""
    from graff.affordance.dataset import RenderConfig, time_rendering

    size = _stage1(config).model.image_size
    parallel = max(1, min(config.workers, os.cpu_count() or 1))
    objects = config.policy_objects
    names = [objects[k % len(objects)] for k in range(parallel)]  # scenes of several objects
    return time_rendering(
        names, scratch / "render", 2, RenderConfig(image_size=size), workers=len(names)
    )


def _time_ppo(config: QuickstartConfig, scratch: Path) -> dict[str, float]:
    """A short PPO run of the policy preset on the first training object (its envs and
    workers, rollouts cut short and its minibatch size kept): the start, then env steps with
    learning after a warm-up rollout; then the learned policy saved and loaded."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from graff.policy.train import make_vec_env, normalize_observations, ppo_kwargs

    full = _ppo_config(config, config.policy_objects[:1])
    n_steps = 32
    minibatches = max(1, round(n_steps * full.ppo.n_minibatches / full.ppo.n_steps))
    short = full.with_ppo(n_steps=n_steps, n_minibatches=minibatches)
    rollout = short.ppo.n_envs * n_steps
    start = time.perf_counter()
    torch.set_num_threads(short.ppo.torch_threads)
    venv = normalize_observations(make_vec_env(short), short)
    try:
        model = PPO("MultiInputPolicy", venv, **ppo_kwargs(short, run=None))
        model.set_logger(Logger(folder=None, output_formats=[]))
        started = time.perf_counter()
        model.learn(rollout)  # warm-up
        learned = time.perf_counter()
        model.learn(rollout, reset_num_timesteps=False)
        step = (time.perf_counter() - learned) / rollout
        model.save(scratch / "policy.zip")
        loading = time.perf_counter()
        PPO.load(scratch / "policy.zip", device="cpu")
        load = time.perf_counter() - loading
    finally:
        venv.close()
    return {"ppo_start": started - start, "ppo_step": step, "policy_load": load}


def _time_episodes(config: QuickstartConfig, scratch: Path) -> dict[str, float]:
    """Evaluations on the first training object: of a trained policy (the first shipped
    one; random actions where none is shipped) over one and over three episodes (their
    difference: two episodes; the rest: the env), of the scripted expert over one; then two
    videos of different lengths (their difference: frames)."""
    import gymnasium as gym

    from graff.evaluation.protocol import EvalConfig, evaluate
    from graff.experiment.policies import policy_factory
    from graff.sim.video import record_episode

    name = config.policy_objects[0]
    shipped = shipped_policies(config.shipped_policies)
    trained = str(shipped[0]) if shipped else "random"

    def seconds(policy: str, episodes: int) -> float:
        make_policy, options = policy_factory(policy)
        options = {"obs": config.policy_obs, **{k: v for k, v in options.items() if k != "object"}}
        start = time.perf_counter()
        evaluate(make_policy, [name], options, EvalConfig(episodes=episodes, seed=config.seed),
                 progress=False)  # fmt: skip
        return time.perf_counter() - start

    one, three = seconds(trained, 1), seconds(trained, 3)
    episode = max(three - one, 0.0) / 2
    env_s = max(one - episode, 0.0)
    expert = max(seconds("expert", 1) - env_s, 0.0)
    make_policy, _ = policy_factory("random")

    def video_seconds(steps: int) -> float:
        env = gym.make("graff/Grasp-v0", object=name, render_mode="rgb_array",
                       max_episode_steps=steps, obs=config.policy_obs)  # fmt: skip
        start = time.perf_counter()
        record_episode(env, make_policy(env), [scratch / "video.mp4", scratch / "video.gif"])
        seconds = time.perf_counter() - start
        env.close()
        return seconds

    # Two lengths: their difference is frames only (the renderer's start cancels out).
    short, long = 20, 60
    extra = video_seconds(long) - video_seconds(short) - episode * (long - short) / VIDEO_STEPS
    frame = max(extra, 0.0) / ((long - short) // 2)
    return {"env": env_s, "episode": episode, "expert_episode": expert, "frame": frame}


def _time_figures(config: QuickstartConfig, scratch: Path) -> dict[str, float]:
    """The Stage I figure with a few examples, and one bar chart, each saved as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from graff.affordance.evaluate import save_figure
    from graff.affordance.storage import SplitData
    from graff.io import save_png

    size, examples = _stage1(config).model.image_size, 4
    rng = np.random.default_rng(config.seed)
    masks = rng.random((examples, size, size)) > 0.5
    records = [{"object": f"o{k}", "instance": f"o{k}", "object_split": "seen"}
               for k in range(examples)]  # fmt: skip
    data = SplitData(rng.integers(0, 256, (examples, size, size, 3), np.uint8), masks, records)
    start = time.perf_counter()
    save_figure(scratch / "figure.png", [(data, masks, list(range(examples)))], columns=4)
    panel = (time.perf_counter() - start) / examples
    start = time.perf_counter()
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(np.arange(12), rng.random(12), yerr=0.1 * rng.random(12))
    ax.set_title("calibration")
    fig.tight_layout()
    save_png(fig, scratch / "plot.png")
    return {"panel": panel, "plot": time.perf_counter() - start}


def estimates(
    config: QuickstartConfig, costs: dict[str, float], stages: Sequence[Stage] = STAGES
) -> dict[str, float]:
    """Stage name -> estimated seconds, from unit costs (:data:`COSTS`)."""
    return {stage.name: stage.estimate_s(config, costs) for stage in stages}


def timing_table(out: Path, stages: Sequence[Stage] = STAGES) -> list[str]:
    """Markdown lines: the calibration's time, then each stage's estimate beside the time it
    took (from its marker; a stage not finished shows its estimate alone)."""
    path = out / "calibration.json"
    calibration = read_json(path) if path.is_file() else {}
    lines = ["| stage | estimate | took |", "|---|---|---|"]
    if calibration:
        lines.append(f"| calibration | — | {_minutes(calibration['seconds'])} |")
    for stage in stages:
        marker = out / "stages" / f"{stage.name}.json"
        row = read_json(marker) if marker.is_file() else {}
        estimate = row.get("estimate_s", calibration.get("estimates", {}).get(stage.name))
        took = row.get("seconds")
        if estimate is None and took is None:
            continue
        cells = ["—" if value is None else _minutes(value) for value in (estimate, took)]
        lines.append(f"| {stage.name} | {cells[0]} | {cells[1]} |")
    return lines


# --------------------------------------------------------------------- run
def run(
    config: QuickstartConfig,
    out: Path,
    dry_run: bool = False,
    measure: bool = True,
    stages: Sequence[Stage] = STAGES,
) -> list[dict[str, Any]]:
    """Run (or list, with ``dry_run``) every stage not yet finished.

    The Stage I precision is resolved first (if it is ``auto``: :func:`resolve`); then,
    unless every stage is done, the unit costs are measured (:func:`calibrate`; with
    ``measure=False``, :data:`REFERENCE_COSTS`) and each stage's estimate printed. A
    finished stage's marker ``stages/<name>.json`` holds its estimate, the seconds it took
    and the costs the estimate came from.
    """
    if config.affordance_precision == "auto":
        config = resolve(config)
    pending = [s for s in stages if not (out / "stages" / f"{s.name}.json").is_file()]
    costs, source = dict(REFERENCE_COSTS), "reference"
    if pending and measure:
        print("calibrating: timing each stage's unit costs on this machine", flush=True)
        start = time.perf_counter()
        costs, source = calibrate(config), "measured"
        seconds = time.perf_counter() - start
        print(
            f"      calibrated in {_minutes(seconds)}: a Stage I training step "
            f"{1000 * costs['fpn_train']:.0f} ms per image ({config.affordance_precision}), "
            f"a PPO step {1000 * costs['ppo_step']:.1f} ms, an episode {costs['episode']:.1f} s",
            flush=True,
        )
        if not dry_run:
            write_json(out / "calibration.json", {
                "seconds": seconds, "precision": config.affordance_precision,
                "cpu_count": os.cpu_count(),
                "costs": costs, "estimates": estimates(config, costs, stages),
            })  # fmt: skip
    elif pending:
        print("estimates from reference costs (no calibration)", flush=True)
    rows = []
    for index, stage in enumerate(stages, start=1):
        marker = out / "stages" / f"{stage.name}.json"
        done = marker.is_file()
        estimate = stage.estimate_s(config, costs)
        row = {
            "stage": stage.name,
            "description": stage.description,
            "done": done,
            "estimate_s": round(estimate),
            "settings": stage.settings(config),
        }
        rows.append(row)
        status = "done, skipped" if done else f"about {_minutes(estimate)}"
        print(f"[{index}/{len(stages)}] {stage.name}: {stage.description} ({status})", flush=True)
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
                "estimate_s": estimate,
                "costs": {"source": source, **costs},
                "outputs": outputs,
                "settings": stage.settings(config),
            },
        )
        print(f"      finished in {_minutes(elapsed)} (estimate {_minutes(estimate)})", flush=True)
    return rows


def resolve(config: QuickstartConfig) -> QuickstartConfig:
    """``config`` with its Stage I precision resolved on this machine; prints the choice."""
    from graff.affordance.train import describe_precision, resolve_precision

    resolved = resolve_precision(config.affordance_precision)
    print(describe_precision(config.affordance_precision, resolved), flush=True)
    return replace(config, affordance_precision=resolved)


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def register(subparsers: argparse._SubParsersAction) -> None:
    from graff.affordance.config import PRECISIONS

    parser = subparsers.add_parser(
        "quickstart",
        help="the whole pipeline on the built-in objects: Stage I, PPO policies, report",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", choices=tuple(PRESETS), default="cpu")
    parser.add_argument("--out", type=Path, default=Path("runs/quickstart"))
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="list the stages, their settings and estimates (after the calibration)",
    )
    parser.add_argument(
        "--no-calibrate",
        action="store_true",
        help="estimate from reference unit costs instead of timing this machine (instant)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=None,
        help="Stage I training precision (default: the preset's, auto: bf16 where the CPU "
        "runs it natively, else fp32)",
    )
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    config = replace(PRESETS[args.preset], seed=args.seed)
    if args.precision is not None:
        config = replace(config, affordance_precision=args.precision)
    config = resolve(config)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.dry_run:
        write_json(args.out / "quickstart.json", {"preset": args.preset, "config": asdict(config)})
    rows = run(config, args.out, dry_run=args.dry_run, measure=not args.no_calibrate)
    if args.dry_run:
        for row in rows:
            print(f"    {row['stage']}: {row['settings']}")
    else:
        print(f"report: {args.out / 'report' / 'report.md'}")
    return 0
